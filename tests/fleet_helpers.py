"""Helpers of the fleet tests: loopback ports, Table III report files, CLI processes.

Everything is loopback (127.0.0.1) only; every wait has a time-out; every process started
here is killed by :meth:`Procs.close` (used from a fixture's ``finally``).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from paper_reference import IDENTITIES, ROBOTS, TABLE_III

LOOPBACK = "127.0.0.1"
REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def zenoh_loopback_problem() -> str | None:
    """Why Zenoh cannot open a session on 127.0.0.1 here (no zenoh, no loopback sockets), or ``None``."""
    try:
        from gazesel.fleet.transport.zenoh_transport import ZenohConfig, ZenohTransport

        t = ZenohTransport(ZenohConfig.for_server(f"tcp/127.0.0.1:{free_port()}"))
        t.open(wait=2.0)
        t.close()
    except Exception as exc:  # the reason goes into the skip message
        return f"zenoh cannot open a loopback session here: {type(exc).__name__}: {exc}"
    return None


def endpoint(port: int) -> str:
    return f"tcp/{LOOPBACK}:{port}"


def write_table_iii(folder: Path) -> dict[str, Path]:
    """One report file per robot of the paper's Table III (the format of `gazesel select`)."""
    out = {}
    for r in ROBOTS:
        p = folder / f"{r}.json"
        p.write_text(json.dumps({"robot": r, "robots": ROBOTS, "identities": IDENTITIES, "scores": TABLE_III[r]}))
        out[r] = p
    return out


class Proc:
    """A CLI process whose stdout and stderr lines are collected by reader threads."""

    def __init__(self, args: list[str], env: dict[str, str] | None = None) -> None:
        self.args = args
        self.popen = subprocess.Popen(
            [sys.executable, "-m", "gazesel", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, bufsize=1, cwd=str(REPO), env={**os.environ, **(env or {})},
        )
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        self.out: list[tuple[float, str]] = []
        self.err: list[str] = []
        self._threads = [
            threading.Thread(target=self._pump, args=(self.popen.stdout, True), daemon=True),
            threading.Thread(target=self._pump, args=(self.popen.stderr, False), daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _pump(self, stream: Any, is_out: bool) -> None:
        for line in stream:
            line = line.rstrip("\n")
            if is_out:
                self.lines.put((time.monotonic(), line))
            else:
                self.err.append(line)

    def wait_line(self, pred: Callable[[str], bool], timeout: float) -> tuple[float, str]:
        """The first new stdout line matching ``pred`` within ``timeout`` s (else AssertionError)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no matching line within {timeout} s from {self.args[:3]}; "
                                     f"stderr: {self.err[-5:]}; exit {self.popen.poll()}")
            try:
                t, line = self.lines.get(timeout=min(left, 0.1))
            except queue.Empty:
                if self.popen.poll() is not None and self.lines.empty():
                    time.sleep(0.05)  # let the readers finish
                    if self.lines.empty():
                        raise AssertionError(
                            f"{self.args[:3]} exited {self.popen.returncode}; stderr: {self.err[-5:]}") from None
                continue
            self.out.append((t, line))
            if pred(line):
                return t, line

    def wait_stderr(self, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in e for e in self.err):
                return
            if self.popen.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError(f"{text!r} not on stderr of {self.args[:3]} within {timeout} s: {self.err[-5:]}")

    def drain(self) -> list[str]:
        while True:
            try:
                self.out.append(self.lines.get_nowait())
            except queue.Empty:
                return [line for _t, line in self.out]

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, wait (then SIGKILL); returns the exit status."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(5)
        self._close_pipes()
        return self.popen.returncode

    def _close_pipes(self) -> None:
        for t in self._threads:
            t.join(2)
        for stream in (self.popen.stdout, self.popen.stderr):
            if stream is not None and not stream.closed:
                stream.close()

    def kill(self) -> None:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.popen.send_signal(signal.SIGCONT)  # a stopped process must be able to die
            self.popen.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):  # pragma: no cover
            self.popen.wait(5)
        self._close_pipes()


class Procs:
    """Every process a test starts; ``close()`` kills them all."""

    def __init__(self) -> None:
        self.all: list[Proc] = []

    def start(self, *args: str, env: dict[str, str] | None = None) -> Proc:
        p = Proc(list(args), env)
        self.all.append(p)
        return p

    def close(self) -> None:
        for p in self.all:
            p.kill()


def json_lines(lines: list[str]) -> list[dict[str, Any]]:
    out = []
    for line in lines:
        with contextlib.suppress(json.JSONDecodeError):
            out.append(json.loads(line))
    return out
