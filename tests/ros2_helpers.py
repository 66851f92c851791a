"""Shared set-up of the ROS 2 tests: Cyclone DDS on ``lo`` only (no multicast, peers listed), a
domain per test, and the scripted base of ``tests/ros2_peer.py`` as a separate process."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
PEER = REPO / "tests" / "ros2_peer.py"
_domains = itertools.count()

LOOPBACK_URI = (
    '<CycloneDDS><Domain Id="any">'
    '<General><Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General>'
    '<Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>40</MaxAutoParticipantIndex>'
    '<Peers><Peer address="localhost"/></Peers></Discovery>'
    '</Domain></CycloneDDS>'
)
"""The test network: written out here (not from gazesel) so the peer's set-up is independent."""


def fresh_domain() -> int:
    """A DDS domain for one test (100-199, by process and counter), so tests never hear each other."""
    return 100 + (os.getpid() * 7 + next(_domains)) % 100


def dds_env(domain: int) -> dict[str, str]:
    env = dict(os.environ, CYCLONEDDS_URI=LOOPBACK_URI, ROS_DOMAIN_ID=str(domain))
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


class Peer:
    """``tests/ros2_peer.py`` in its own process; its log is read back as JSON lines."""

    def __init__(self, log: Path, domain: int, *args: str, timeout: float = 30.0) -> None:
        self.log = log
        self.popen = subprocess.Popen([sys.executable, str(PEER), "--log", str(log), "--domain", str(domain), *args],
                                      env=dds_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready = threading.Event()

        def wait_ready() -> None:
            assert self.popen.stdout is not None
            if self.popen.stdout.readline().strip() == "ready":
                ready.set()

        threading.Thread(target=wait_ready, daemon=True).start()
        if not ready.wait(timeout):
            self.stop()
            assert self.popen.stderr is not None
            raise RuntimeError(f"ros2 peer did not start within {timeout} s: {self.popen.stderr.read()[-2000:]}")

    def records(self) -> list[dict[str, Any]]:
        """Every complete line the peer has logged (a last line it is still writing is left for later)."""
        if not self.log.exists():
            return []
        text = self.log.read_text()
        lines = text.splitlines()
        if lines and not text.endswith("\n"):
            lines = lines[:-1]
        return [json.loads(line) for line in lines if line.strip()]

    def commands(self) -> list[dict[str, Any]]:
        return [r for r in self.records() if "v" in r]

    def odometry(self) -> list[dict[str, Any]]:
        return [r for r in self.records() if "odom" in r]

    def wait_for(self, pred: Any, timeout: float) -> list[dict[str, Any]]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            cmds = self.commands()
            if pred(cmds):
                return cmds
            time.sleep(0.02)
        raise AssertionError(f"the peer's log did not show it within {timeout} s: {self.commands()[-5:]}")

    def stop(self) -> int:
        if self.popen.poll() is None:
            terminate(self.popen)
        for s in (self.popen.stdout, self.popen.stderr):
            if s is not None:
                s.close()
        return self.popen.returncode


def terminate(popen: subprocess.Popen) -> None:
    """Stop a test's process: SIGTERM, then SIGKILL if it has not ended within 5 s."""
    popen.terminate()
    try:
        popen.wait(5)
    except subprocess.TimeoutExpired:
        popen.kill()
        popen.wait(5)
