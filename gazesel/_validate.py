"""Input checks shared by the public functions.

Every check names the argument, what was expected and what came, and raises
``ValueError`` (wrong value, shape or range) or ``TypeError`` (not a number at all).
Nothing here mutates its input: each function returns a new float64 array or the
caller's array untouched.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import operator
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "as_real_array",
    "check_finite",
    "check_pose",
    "check_point",
    "check_label_list",
    "ROBOT_ID_RULE",
    "IDENTITY_RULE",
    "MAX_ROBOT_ID",
    "MAX_IDENTITY",
    "check_robot_id",
    "check_identity",
    "robot_ids_ok",
    "identities_ok",
    "MIN_SECRET_BYTES",
    "check_secret",
    "check_real",
    "check_number",
    "check_fraction",
    "check_points",
    "check_int",
    "check_uint64",
    "MAX_UINT64",
    "check_reals",
    "check_count",
    "show_value",
    "Range",
    "ranged",
    "field_range",
    "check_ranges",
]


# ---------------------------------------------------------------------------- scalars
# One set of scalar checks for every constructor and function argument. A value that is not
# a number at all (a string, None, a bool, a complex) raises TypeError; a number outside
# what is allowed (NaN, inf, out of range, 1.5 for an integer) raises ValueError. Messages
# read "<argument>: expected <what>, got <value>".


def _got(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"[:120]


def check_real(value: Any, name: str, *, unit: str | None = None) -> float:
    """A finite real number as ``float`` (ints, floats, numpy and other ``numbers.Real``).

    ``unit`` (e.g. ``"seconds"``) only words the message. Bools, strings, ``None`` and complex
    numbers raise ``TypeError``; NaN and inf ``ValueError``.
    """
    if type(value) is not float and (isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real)):
        raise TypeError(f"{name}: expected a real number, got {_got(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: expected a finite number{_of(unit)}, got {value!r}")
    return v


def _of(unit: str | None) -> str:
    return f" of {unit}" if unit else ""


def check_number(value: Any, name: str, allow_zero: bool = False, *, allow_inf: bool = False,
                 unit: str | None = None) -> float:
    """A number > 0 (``>= 0`` with ``allow_zero``) as ``float``; finite unless ``allow_inf``.

    ``unit`` (e.g. ``"seconds"``) only words the message. Bools, strings and ``None`` raise
    ``TypeError``; NaN, a negative number, zero (unless allowed) or inf (unless allowed)
    ``ValueError``.
    """
    if type(value) is not float and (isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real)):
        raise TypeError(f"{name}: expected a number, got {_got(value)}")
    v = float(value)
    if not (v > 0.0 or (allow_zero and v == 0.0)) or (v == math.inf and not allow_inf):
        sign = "non-negative" if allow_zero else "positive"
        what = f"a {sign} number{_of(unit)} (inf allowed)" if allow_inf else f"a {sign} finite number{_of(unit)}"
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return v


def check_fraction(value: Any, name: str, open_top: bool = False) -> float:
    """A number in ``[0, 1]`` (``[0, 1)`` with ``open_top``) as ``float``."""
    v = check_number(value, name, allow_zero=True)
    if v > 1.0 or (open_top and v >= 1.0):
        raise ValueError(f"{name}: expected a fraction in [0, 1{')' if open_top else ']'}, got {value!r}")
    return v


def check_points(value: Any, name: str) -> float:
    """Score points in ``[0, 100]`` (Eq 4's range: a threshold, a hysteresis) as ``float``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}: expected score points in [0, 100], got {_got(value)}")
    v = float(value)
    if not 0.0 <= v <= 100.0:  # also NaN
        raise ValueError(f"{name}: expected score points in [0, 100], got {value!r}")
    return v


def check_int(value: Any, name: str, low: int | None = None, high: int | None = None) -> int:
    """An integer (``int``, numpy integers, anything with ``__index__``) in ``[low, high]``.

    Either bound may be ``None`` (open). Bools, strings and ``None`` raise ``TypeError``;
    a float (even ``2.0``) or an integer out of range ``ValueError``.
    """
    if low is not None and high is not None:
        what = f"an integer in [{low}, {high}]"
    elif low is not None:
        what = f"an integer >= {low}"
    elif high is not None:
        what = f"an integer <= {high}"
    else:
        what = "an integer"
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: expected {what}, got {_got(value)}")
    if isinstance(value, (float, np.floating)):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise TypeError(f"{name}: expected {what}, got {_got(value)}") from None
    if (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return v


MAX_UINT64 = (1 << 64) - 1
"""The largest unsigned 64-bit integer (a frame's ``seq`` and ``epoch``)."""


def check_uint64(value: Any, name: str) -> int:
    """An integer in ``[0, 2**64)`` (``int`` or a numpy integer) as ``int``: a wire counter.

    Anything that is not an integer (a bool, a float, a string) raises ``TypeError``; an
    integer out of range ``ValueError``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an integer in [0, 2**64), got {type(value).__name__}")
    v = int(value)
    if not 0 <= v <= MAX_UINT64:
        raise ValueError(f"{name}: expected an integer in [0, 2**64), got {v}")
    return v


def check_reals(value: Any, n: int, name: str, expected: str) -> tuple[float, ...]:
    """A sequence (or 1-d array) of ``n`` finite real numbers as a tuple of floats.

    ``expected`` words the message of a value of another kind or length, e.g. ``"(x, y) in
    metres"``: ``"<name>: expected <expected>, got <value>"`` (``ValueError``); each item is
    :func:`check_real`'s, named ``<name>[i]``."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)) or len(value) != n:
        raise ValueError(f"{name}: expected {expected}, got {value!r}"[:200])
    return tuple(check_real(v, f"{name}[{i}]") for i, v in enumerate(value))


def check_count(value: Any, name: str) -> int:
    """A positive integer (a count or a size) as ``int``: :func:`check_int` with ``low=1``."""
    return check_int(value, name, low=1)


def show_value(value: Any, limit: int = 80) -> str:
    """``repr(value)`` for an error message, cut to about ``limit`` characters.

    A long string or list is cut with its length said (``'aaaa'... (900000 characters)``), and
    an integer too long to print (Python refuses more than 4300 digits) is described by its
    size, so no message ever echoes a hostile value whole.
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    if isinstance(value, str) and len(value) > limit:
        return f"{value[:limit - 20]!r}... ({len(value)} characters)"
    try:
        text = repr(value)
    except ValueError:  # e.g. an integer inside a container with more than 4300 digits
        return f"a {type(value).__name__}"
    if len(text) > limit:
        size = f"{len(value)} items, " if isinstance(value, (list, tuple, dict, set)) else ""
        return f"{text[:limit - 20]}... ({size}{len(text)} characters)"
    return text


# ---------------------------------------------------------------------------- config ranges
# One definition of each configuration field's valid values: a Range in the field's metadata
# (``x: float = ranged(0.1, Range(1e-6, 1e3, unit="metres"))``). The config's __post_init__
# checks every ranged field with check_ranges(self); the method-file loader goes through that
# constructor, and a command-line flag for the field checks field_range(Config, "x").


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


@dataclass(frozen=True)
class Range:
    """The valid values of one number: ``[low, high]`` (``low_open``/``high_open``: that end
    excluded), an integer when ``integer``; ``inf`` also accepts ``math.inf`` and ``none``
    also ``None`` (each meaning "off", as the field's docstring says). ``unit`` words the
    message: ``window: expected an integer in [1, 10000], got 0``.

    :meth:`check` returns the value as ``int`` or ``float`` (or ``None``); a value that is not
    a number at all raises ``TypeError``, a number outside the range ``ValueError``.
    """

    low: float
    high: float
    integer: bool = False
    low_open: bool = False
    high_open: bool = False
    inf: bool = False
    none: bool = False
    unit: str | None = None

    def describe(self) -> str:
        """``"an integer in [1, 10000]"``, ``"a number of metres in (0, 1000] (inf: off)"``."""
        what = f"an integer{_of(self.unit)}" if self.integer else f"a number{_of(self.unit)}"
        interval = (f"{'(' if self.low_open else '['}{_num(self.low)}, "
                    f"{_num(self.high)}{')' if self.high_open else ']'}")
        off = [w for w, on in (("inf", self.inf), ("null", self.none)) if on]
        return f"{what} in {interval}" + (f" ({' or '.join(off)}: off)" if off else "")

    def check(self, value: Any, name: str) -> Any:
        """``value`` as ``int``/``float`` (``None`` when allowed), or an error naming ``name``."""
        if value is None and self.none:
            return None
        if isinstance(value, (bool, np.bool_)) or (
                self.integer and isinstance(value, (float, np.floating))) or not isinstance(value, numbers.Real):
            kind = ValueError if isinstance(value, (float, np.floating)) else TypeError
            raise kind(f"{name}: expected {self.describe()}, got {show_value(value)}")
        v: float
        try:
            v = operator.index(value) if self.integer else float(value)
        except TypeError:  # a Real that is not an integer (a Fraction)
            raise ValueError(f"{name}: expected {self.describe()}, got {show_value(value)}") from None
        except OverflowError:  # an integer beyond the largest float: out of every range
            raise ValueError(f"{name}: expected {self.describe()}, got {show_value(value)}") from None
        if v == math.inf and self.inf:
            return v
        if not (self.low < v if self.low_open else self.low <= v) or not (
                v < self.high if self.high_open else v <= self.high):  # NaN fails both
            raise ValueError(f"{name}: expected {self.describe()}, got {show_value(value)}")
        return v


RANGE_KEY = "gazesel.range"
"""The key of a field's :class:`Range` in its ``dataclasses.field`` metadata."""


def ranged(default: Any, valid: Range) -> Any:
    """A dataclass field with ``default`` whose valid values are ``valid`` (see :class:`Range`)."""
    return dataclasses.field(default=default, metadata={RANGE_KEY: valid})


def field_range(cls: Any, name: str) -> Range:
    """The :class:`Range` of field ``name`` of the config class ``cls`` (``KeyError`` if none)."""
    for f in dataclasses.fields(cls):
        if f.name == name and RANGE_KEY in f.metadata:
            valid: Range = f.metadata[RANGE_KEY]
            return valid
    raise KeyError(f"{cls.__name__}.{name}: not a field with a range")


def check_ranges(obj: Any, prefix: str = "") -> None:
    """Check every ranged field of the frozen dataclass ``obj`` (its ``__post_init__`` calls
    this) and store each as its :meth:`Range.check` value; errors name ``prefix + field``."""
    for f in dataclasses.fields(obj):
        valid = f.metadata.get(RANGE_KEY)
        if valid is not None:
            object.__setattr__(obj, f.name, valid.check(getattr(obj, f.name), prefix + f.name))


MIN_SECRET_BYTES = 16
"""Shortest shared fleet secret accepted for HMAC tags."""


def check_secret(secret: Any) -> bytes | None:
    """A fleet secret (``None``, or at least :data:`MIN_SECRET_BYTES` bytes) as ``bytes``."""
    if secret is None:
        return None
    if not isinstance(secret, (bytes, bytearray)):
        raise TypeError(f"secret: expected bytes or None, got {type(secret).__name__}")
    if len(secret) < MIN_SECRET_BYTES:
        raise ValueError(f"secret: expected at least {MIN_SECRET_BYTES} bytes, got {len(secret)}")
    return bytes(secret)

# ---------------------------------------------------------------------------- names
# One rule for robot (and fleet) ids and one for identity names, enforced at every entry:
# the wire, report and pose files, enrolment, the gallery, CLI arguments, liveliness tokens.

MAX_ROBOT_ID = 64
"""Longest robot or fleet id (characters)."""

MAX_IDENTITY = 256
"""Longest identity name (characters)."""

ROBOT_ID_RULE = f"1-{MAX_ROBOT_ID} characters of [A-Za-z0-9_.-], not starting with '.' or '-'"
"""What a robot or fleet id is, in the words every error message uses. Ids become Zenoh key
chunks, so ``/``, ``*``, ``$``, ``?``, ``#`` and spaces are refused."""

IDENTITY_RULE = (
    f"1-{MAX_IDENTITY} characters, no control characters, no leading or trailing white space"
)
"""What an identity (a person's) name is, in the words every error message uses."""

_ID = f"[A-Za-z0-9_][A-Za-z0-9_.\\-]{{0,{MAX_ROBOT_ID - 1}}}"
_ROBOT_ID_RE = re.compile(_ID)
_ROBOT_IDS_RE = re.compile(f"{_ID}(?:\n{_ID})*")  # many ids joined by newlines: one match
_BAD_IDENTITY = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]|^\s|\s$")


def _shown(value: str) -> str:
    return repr(value) if len(value) <= 80 else f"{value[:60]!r}... ({len(value)} characters)"


def check_robot_id(value: Any, name: str) -> str:
    """A robot or fleet id (:data:`ROBOT_ID_RULE`); ``TypeError``/``ValueError`` naming *name*."""
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected a robot id ({ROBOT_ID_RULE}), got {type(value).__name__}")
    if not _ROBOT_ID_RE.fullmatch(value):
        raise ValueError(f"{name}: expected a robot id ({ROBOT_ID_RULE}), got {_shown(value)}")
    return value


def check_identity(value: Any, name: str) -> str:
    """An identity name (:data:`IDENTITY_RULE`); ``TypeError``/``ValueError`` naming *name*."""
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected an identity name ({IDENTITY_RULE}), got {type(value).__name__}")
    if not value or len(value) > MAX_IDENTITY or _BAD_IDENTITY.search(value):
        raise ValueError(f"{name}: expected an identity name ({IDENTITY_RULE}), got {_shown(value)}")
    return value


def robot_ids_ok(values: tuple[Any, ...]) -> bool:
    """Whether every item is a valid robot id (one regex over the joined ids: the fast path)."""
    if not values:
        return True
    if set(map(type, values)) != {str}:
        return False
    joined = "\n".join(values)
    return joined.count("\n") == len(values) - 1 and _ROBOT_IDS_RE.fullmatch(joined) is not None


def identities_ok(values: tuple[Any, ...]) -> bool:
    """Whether every item is a valid identity name (the fast path of a batch check)."""
    if not values:
        return True
    if set(map(type, values)) != {str}:
        return False
    lengths = list(map(len, values))
    if min(lengths) == 0 or max(lengths) > MAX_IDENTITY:
        return False
    return not any(map(_BAD_IDENTITY.search, values))


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of dtype {value.dtype} and shape {value.shape}"
    return f"{type(value).__name__} {value!r}"[:120]


def as_real_array(value: Any, name: str) -> NDArray[np.float64]:
    """Return *value* as a new float64 array; refuse strings, objects, complex and bools."""
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name}: expected real numbers, got {_describe(value)}")
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and other non-arrays
        raise ValueError(f"{name}: expected a rectangular array of real numbers ({exc})") from None
    if arr.dtype == object:
        if any(x is None for x in arr.flat):  # astype(float64) would make None a NaN
            raise TypeError(f"{name}: expected real numbers, got {_describe(value)}")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # complex -> real would discard the imaginary part
                arr = arr.astype(np.float64)
        except (TypeError, ValueError, Warning):
            raise TypeError(f"{name}: expected real numbers, got {_describe(value)}") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name}: expected real numbers, got {_describe(arr)}")
    return np.array(arr, dtype=np.float64, copy=True)


def check_finite(arr: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    """*arr* itself if every entry is finite, else a ``ValueError`` naming the first bad index."""
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        where = tuple(int(i) for i in bad)
        raise ValueError(
            f"{name}: expected finite numbers, got {arr[tuple(bad)]} at index {where}"
        )
    return arr


def check_pose(value: Any, name: str) -> NDArray[np.float64]:
    """A pose array of shape ``(..., 3)`` = ``(x, y, yaw)``, finite, as float64."""
    arr = as_real_array(value, name)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"{name}: expected poses of shape (..., 3) = (x, y, yaw), got shape {arr.shape}")
    return check_finite(arr, name)


def check_point(value: Any, name: str) -> NDArray[np.float64]:
    """World points of shape ``(..., 2)`` = ``(x, y)``; a pose ``(..., 3)`` gives its ``(x, y)``."""
    arr = as_real_array(value, name)
    if arr.ndim == 0 or arr.shape[-1] not in (2, 3):
        raise ValueError(
            f"{name}: expected points of shape (..., 2) = (x, y) or poses (..., 3), got shape {arr.shape}"
        )
    return check_finite(arr[..., :2], name)


def first_duplicate(values: Any) -> Any:
    """The first value of ``values`` (hashable) that appeared before it, or ``None``."""
    seen: set[Any] = set()
    for v in values:
        if v in seen:
            return v
        seen.add(v)
    return None


def check_label_list(labels: Any, n: int, name: str) -> list[Any]:
    """Labels for *n* rows or columns: a sequence of *n* distinct hashable items."""
    if isinstance(labels, (str, bytes)):
        raise TypeError(f"{name}: expected a sequence of {n} labels, got a string {labels!r}")
    try:
        out = list(labels)
    except TypeError:
        raise TypeError(f"{name}: expected a sequence of {n} labels, got {_describe(labels)}") from None
    if len(out) != n:
        raise ValueError(f"{name}: expected {n} labels to match the score matrix, got {len(out)}")
    try:
        distinct = len(set(out)) == len(out)
    except TypeError:
        raise TypeError(f"{name}: labels must be hashable, got {out!r}"[:200]) from None
    if not distinct:
        raise ValueError(f"{name}: labels must be distinct, {first_duplicate(out)!r} appears more than once")
    return out
