"""JSON from files and payloads that gazesel does not control: one reader, one set of limits.

Every JSON document that comes from outside (report files, poses files, recordings, pose
payloads) is decoded by :func:`parse_json` or :func:`read_json_file`. Besides what
:func:`json.loads` refuses, they refuse, with one line that names the source and the fault:

- an integer literal of more than :data:`MAX_INT_DIGITS` digits (Python would parse it,
  and the first conversion to a float would then fail with ``OverflowError``; past 4300
  digits Python itself refuses it with an unrelated message);
- arrays and objects nested more than :data:`MAX_DEPTH` levels deep (Python's decoder
  fails with ``RecursionError`` at about a thousand levels, and code that walks a decoded
  document recursively can fail earlier);
- a file larger than its ``max_bytes`` or not UTF-8 text.

``NaN`` and ``Infinity`` are decoded as Python does (to floats): the validators of each
format refuse non-finite numbers with their own message, naming the field.
"""

from __future__ import annotations

import json
import os
import re
from typing import Any

__all__ = ["MAX_DEPTH", "MAX_INT_DIGITS", "DEFAULT_MAX_BYTES", "parse_json", "read_json_file", "check_json5_file"]

MAX_DEPTH = 64
"""Deepest nesting of arrays and objects accepted (gazesel's own formats use at most 4)."""

MAX_INT_DIGITS = 40
"""Longest integer literal accepted, in digits (a 64-bit sequence number has 20)."""

DEFAULT_MAX_BYTES = 16 * 1024 * 1024
"""Largest file :func:`read_json_file` reads unless told otherwise (16 MiB)."""


class _Fault(Exception):
    """A limit broken inside the decoder (carries the fault's description)."""


def _parse_int(text: str) -> int:
    digits = len(text) - text.startswith("-")
    if digits > MAX_INT_DIGITS:
        raise _Fault(f"an integer literal of {digits} digits (at most {MAX_INT_DIGITS} are accepted)")
    return int(text)


_LONG_DIGITS = re.compile(f"[0-9]{{{MAX_INT_DIGITS + 1}}}")
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"')  # a JSON string (the unrolled loop: fast)


def _scan(text: str) -> tuple[int, int]:
    """``(deepest nesting, longest run of digits)`` of ``text`` outside its strings: one
    linear pass in numpy, before the decoder runs (so it never recurses that deep). Short
    texts with few brackets (a recorded message) take a quicker path of the same answer's
    bounds: depth at most the bracket count, digits from a regular expression."""
    brackets = text.count("[") + text.count("{")
    if brackets <= MAX_DEPTH and len(text) <= 65536:
        return brackets, (MAX_INT_DIGITS + 1 if _LONG_DIGITS.search(text) else 0)
    import numpy as np

    code = np.frombuffer(_JSON_STRING.sub('""', text).encode("utf-8", "replace"), dtype=np.uint8)
    if code.size == 0:
        return 0, 0
    step = np.zeros(256, dtype=np.int32)
    step[[ord("["), ord("{")]], step[[ord("]"), ord("}")]] = 1, -1
    depth = int(np.cumsum(step[code]).max())
    digit = np.zeros(code.size + 2, dtype=np.int8)
    digit[1:-1] = (code >= ord("0")) & (code <= ord("9"))
    edges = np.flatnonzero(np.diff(digit))  # run starts and ends, alternating
    longest = int((edges[1::2] - edges[0::2]).max()) if edges.size else 0
    return depth, longest


_DEEP = f"arrays or objects nested more than {MAX_DEPTH} levels deep"


def parse_json(text: str | bytes, source: str, error: type[Exception] = ValueError) -> Any:
    """Decode one JSON document; any fault raises ``error("<source>: <fault>")``.

    ``text`` may be ``bytes`` (decoded as UTF-8). ``source`` names the file, payload or
    message in the error (e.g. a path).
    """
    if isinstance(text, (bytes, bytearray, memoryview)):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError:
            raise error(f"{source}: not UTF-8 text") from None
    depth, digits = _scan(text)
    if depth > MAX_DEPTH:
        raise error(f"{source}: {_DEEP}")
    # the integer hook costs a Python call per integer: used only when a long digit run exists
    hook = _parse_int if digits > MAX_INT_DIGITS else None
    try:
        obj = json.loads(text, parse_int=hook)
    except _Fault as exc:
        raise error(f"{source}: {exc}") from None
    except RecursionError:
        raise error(f"{source}: {_DEEP}") from None
    except json.JSONDecodeError as exc:
        raise error(f"{source}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    return obj


def read_json_file(path: str | os.PathLike[str], error: type[Exception] = ValueError, *,
                   max_bytes: int = DEFAULT_MAX_BYTES, what: str = "JSON file") -> Any:
    """Read and decode the JSON file ``path`` (at most ``max_bytes``); faults raise ``error``
    with a message that starts with the path (``what`` names the kind of file in them)."""
    source = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise error(f"{source}: cannot read: no such {what}") from None
    except IsADirectoryError:
        raise error(f"{source}: cannot read: a directory, not a {what}") from None
    except OSError as exc:
        raise error(f"{source}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > max_bytes:
        raise error(f"{source}: larger than {max_bytes} bytes, not a {what}")
    return parse_json(raw, source, error)


JSON5_MAX_BYTES = 256 * 1024
"""Largest JSON5 file :func:`check_json5_file` accepts (Zenoh configurations are a few KB)."""


_JSON5_SPECIAL = re.compile(r"[\"'/\[\]{}]")
_DQ_END = re.compile(r'(?:[^"\\]|\\.)*(?:"|\\?\Z)', re.DOTALL)  # the rest of a "string"
_SQ_END = re.compile(r"(?:[^'\\]|\\.)*(?:'|\\?\Z)", re.DOTALL)


def _json5_too_deep(text: str) -> bool:
    """Whether brackets outside strings and comments nest more than ``MAX_DEPTH`` (one pass)."""
    depth, i, n = 0, 0, len(text)
    while i < n:
        m = _JSON5_SPECIAL.search(text, i)
        if m is None:
            break
        i = m.start()
        ch = text[i]
        if ch == '"' or ch == "'":
            end = (_DQ_END if ch == '"' else _SQ_END).match(text, i + 1)
            # the closing quote (or the last character of an unterminated string)
            i = (len(text) if end is None else end.end()) - 1
        elif ch == "/" and text.startswith("//", i):
            i = text.find("\n", i)
            i = n if i < 0 else i
        elif ch == "/" and text.startswith("/*", i):
            i = text.find("*/", i + 2)
            i = n if i < 0 else i + 1
        elif ch == "[" or ch == "{":
            depth += 1
            if depth > MAX_DEPTH:
                return True
        elif ch == "]" or ch == "}":
            depth -= 1
        i += 1
    return False


def check_json5_file(path: str | os.PathLike[str], error: type[Exception] = ValueError, *,
                     max_bytes: int = JSON5_MAX_BYTES) -> None:
    """Refuse a JSON5 file that another parser will read (Zenoh's) when it nests arrays or
    objects more than :data:`MAX_DEPTH` levels deep or is larger than ``max_bytes``.

    Zenoh's JSON5 parser recurses once per level and overflows its stack (the process dies
    with SIGSEGV) somewhere between 10,000 and 100,000 levels. Strings and comments are
    skipped; the file is not otherwise checked (that parser says what else is wrong). A file
    that cannot be read is left to that parser too, so its message stays the same.
    """
    source = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError:
        return
    if len(raw) > max_bytes:
        raise error(f"{source}: larger than {max_bytes} bytes, not a configuration file")
    if _json5_too_deep(raw.decode("utf-8", errors="replace")):
        raise error(f"{source}: {_DEEP}")
