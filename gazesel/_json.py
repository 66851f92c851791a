"""JSON (and TOML) from files and payloads that gazesel does not control: one reader per
format, one set of limits.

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

TOML (method files) is decoded by :func:`parse_toml` or :func:`read_toml_file` with the same
limits: a linear scan refuses nesting deeper than :data:`MAX_DEPTH` (arrays, inline tables,
table headers and dotted keys alike) before Python's parser runs, and integers are held to
:data:`MAX_INT_DIGITS` digits.
"""

from __future__ import annotations

import json
import os
import re
from typing import Any

__all__ = ["MAX_DEPTH", "MAX_INT_DIGITS", "DEFAULT_MAX_BYTES", "parse_json", "read_json_file", "parse_toml",
           "read_toml_file", "check_json5_file"]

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
        # some of Python's messages end with "at" ("Unterminated string starting at"): one "at" only
        msg = exc.msg.removesuffix(" at")
        raise error(f"{source}: not valid JSON: {msg} at line {exc.lineno} column {exc.colno}") from None
    return obj


def _read_bounded(path: str | os.PathLike[str], error: type[Exception], max_bytes: int, what: str) -> bytes:
    """The bytes of ``path``, at most ``max_bytes`` of them (more: ``error``), read once."""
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
    return raw


def read_json_file(path: str | os.PathLike[str], error: type[Exception] = ValueError, *,
                   max_bytes: int = DEFAULT_MAX_BYTES, what: str = "JSON file") -> Any:
    """Read and decode the JSON file ``path`` (at most ``max_bytes``); faults raise ``error``
    with a message that starts with the path (``what`` names the kind of file in them)."""
    return parse_json(_read_bounded(path, error, max_bytes, what), os.fspath(path), error)


# ---------------------------------------------------------------------------- TOML
# Python's TOML parser (tomllib) recurses once per level of arrays and inline tables and once
# per dotted-key segment, and spends time and memory quadratic in a key's segments (each
# prefix of the key is a new tuple): 20,000 segments in 40 KB take 23 s and 2.3 GB. So a TOML
# document is scanned first, in one linear pass, and refused when anything in it would sit
# more than MAX_DEPTH tables and arrays deep, the same bound as for JSON; its integers are
# then held to MAX_INT_DIGITS digits, as JSON's are.

_TOML_SPECIAL = re.compile(r"[\"'#\[\]{}=.,\n]")
_TOML_ML_BASIC_END = re.compile(r'(?:[^"\\]|\\.|"(?!""))*+"""', re.DOTALL)  # after the opening """
_TOML_BASIC_END = re.compile(r'(?:[^"\\\n]|\\.)*+"')  # after the opening "


def _toml_string_end(text: str, i: int) -> int:
    """The index just after the string that opens at ``text[i]`` (a quote); an unterminated
    string ends at its line's end (single-line) or the text's (multi-line): the parser says so."""
    n = len(text)
    if text.startswith('"""', i):
        m = _TOML_ML_BASIC_END.match(text, i + 3)
        end = n if m is None else m.end()
        quote = '"'
    elif text.startswith("'''", i):
        j = text.find("'''", i + 3)
        end = n if j < 0 else j + 3
        quote = "'"
    else:
        if text[i] == '"':
            m = _TOML_BASIC_END.match(text, i + 1)
            if m is not None:
                return m.end()
        else:
            j = text.find("'", i + 1)
            k = text.find("\n", i + 1)
            if j >= 0 and (k < 0 or j < k):
                return j + 1
        k = text.find("\n", i + 1)
        return n if k < 0 else k
    for _ in range(2):  # a multi-line string may end with one or two more quotes: """a""""
        if end < n and text[end] == quote:
            end += 1
    return end


def _toml_too_deep(text: str) -> bool:
    """Whether a value of the TOML ``text`` would sit more than :data:`MAX_DEPTH` tables and
    arrays deep (the root table counts, as JSON's outer object does): one pass over the text
    outside strings and comments, counting the segments of every dotted key and table header
    and the arrays and inline tables open around each value. Conservative on text that is not
    TOML (the parser refuses that)."""
    top = 1  # containers around the current table's keys: the root and the header's segments
    stack: list[tuple[str, int]] = []  # open arrays and inline tables: (bracket, containers so far)
    cur = top  # containers around the keys being read
    pending = top  # containers around the next value
    key, header, dots = True, False, 0
    i, n = 0, len(text)
    while i < n:
        m = _TOML_SPECIAL.search(text, i)
        if m is None:
            break
        i = m.start()
        ch = text[i]
        if ch == '"' or ch == "'":
            i = _toml_string_end(text, i)
            continue
        if ch == "#":
            i = text.find("\n", i)
            if i < 0:
                break
            continue
        if ch == "\n":
            if not stack:
                key, header, dots, cur = True, False, 0, top
        elif ch == "." and key:
            dots += 1
            if cur + dots > MAX_DEPTH:
                return True
        elif ch == "=" and key:
            key, pending = False, cur + dots
        elif ch == "[" and key and not stack and not header:  # a table header: [a.b] or [[a.b]]
            header, dots, cur = True, 0, 1
            if text.startswith("[[", i):
                dots, i = 1, i + 1  # an array of tables: one more level
        elif ch == "]" and header:
            top = cur = 1 + dots + 1
            if top > MAX_DEPTH:
                return True
            key, header = False, False  # a comment may follow, then the next line
            if text.startswith("]]", i):
                i += 1
        elif ch == "[" or ch == "{":
            depth = pending + 1
            if depth > MAX_DEPTH:
                return True
            stack.append((ch, depth))
            if ch == "[":
                key, pending = False, depth
            else:
                key, cur, dots = True, depth, 0
        elif ch == "]" or ch == "}":
            if stack:
                stack.pop()
            key = False
            if stack:
                pending = cur = stack[-1][1]
        elif ch == ",":
            if stack and stack[-1][0] == "{":
                key, cur, dots = True, stack[-1][1], 0
            elif stack:
                key, pending = False, stack[-1][1]
        i += 1
    return False


def _toml_long_int(obj: Any) -> tuple[str, int] | None:
    """The dotted path and value of the first integer of more than :data:`MAX_INT_DIGITS`
    digits in the decoded document ``obj`` (nested at most :data:`MAX_DEPTH` deep), or ``None``."""
    limit = 10**MAX_INT_DIGITS
    todo: list[tuple[str, Any]] = [("", obj)]
    while todo:
        path, value = todo.pop()
        if isinstance(value, dict):
            todo.extend((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
        elif isinstance(value, list):
            todo.extend((f"{path}[{j}]", v) for j, v in enumerate(value))
        elif isinstance(value, int) and not isinstance(value, bool) and abs(value) >= limit:
            return path, value
    return None


def parse_toml(text: str | bytes, source: str, error: type[Exception] = ValueError) -> Any:
    """Decode one TOML document with the limits of :func:`parse_json` (nesting, integer
    digits, UTF-8); any fault raises ``error("<source>: <fault>")``."""
    import tomllib

    if isinstance(text, (bytes, bytearray, memoryview)):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError:
            raise error(f"{source}: not UTF-8 text") from None
    if _toml_too_deep(text):
        raise error(f"{source}: tables, arrays or dotted keys nested more than {MAX_DEPTH} levels deep")
    try:
        obj = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not a TOML document ({exc})") from None
    except RecursionError:  # not reached after the scan; kept so that no input ends in a traceback
        raise error(f"{source}: tables, arrays or dotted keys nested more than {MAX_DEPTH} levels deep") from None
    except ValueError as exc:  # a decimal integer of more than 4300 digits: Python refuses to convert it
        if "digits" in str(exc):
            raise error(f"{source}: an integer literal of more than 4300 digits "
                        f"(at most {MAX_INT_DIGITS} are accepted)") from None
        raise error(f"{source}: not a TOML document ({str(exc)[:200]})") from None
    found = _toml_long_int(obj)
    if found is not None:
        from ._validate import show_value

        where, value = found
        raise error(f"{source}: {where}: expected an integer of at most {MAX_INT_DIGITS} digits, "
                    f"got {show_value(value)}")
    return obj


def read_toml_file(path: str | os.PathLike[str], error: type[Exception] = ValueError, *,
                   max_bytes: int = DEFAULT_MAX_BYTES, what: str = "TOML file") -> Any:
    """Read and decode the TOML file ``path`` as :func:`read_json_file` does JSON (same limits)."""
    return parse_toml(_read_bounded(path, error, max_bytes, what), os.fspath(path), error)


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
