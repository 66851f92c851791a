"""Zenoh's errors as one line for a person: the text without the Rust source locations.

A ``zenoh.ZError`` message ends with where in Zenoh's Rust build it was raised (``... at
/root/.cargo/git/checkouts/zenoh-.../orchestrator.rs:388.``): of no use to a user, and a
path of the build machine. :func:`error_text` keeps the message and drops those locations.
"""

from __future__ import annotations

import re

__all__ = ["error_text"]

_RUST_LOCATION = re.compile(r"\s+at\s+\S+\.rs:\d+(?::\d+)?\.?")


def error_text(exc: BaseException) -> str:
    """``str(exc)`` without Rust source locations (``" at /path/file.rs:123."``), stripped."""
    text = _RUST_LOCATION.sub("", str(exc)).strip()
    return text or type(exc).__name__
