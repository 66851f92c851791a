"""The selection method as one object: every layer's settings, two presets, files for variants.

A :class:`Method` is composed of the per-layer configs a robot and the server run:

* ``perception`` — :class:`~gazesel.vision.pipeline.PerceptionConfig` (detection cadence,
  identity re-verification);
* ``tracker`` — :class:`~gazesel.tracking.TrackerConfig` (association, identity windows,
  track lifetime, ego-motion);
* ``smoothing`` — :class:`~gazesel.tracking.SmoothingConfig`, the Kalman filter on each
  track's pose and gaze (fixed numbers; ``None``: raw measurements);
* ``reporting`` — :class:`~gazesel.robot.ReportingConfig` (what a robot reports);
* ``server`` — :class:`~gazesel.fleet.server.ServerConfig` (the decision, its level or
  threshold, order and hysteresis, a report's ``ttl`` and ``max_age``);
* ``approach`` — :class:`~gazesel.hw.approach.ApproachConfig` (driving to the person).

Each config's own defaults are gazesel's, so :data:`GAZESEL` is ``Method("gazesel")`` and
``Perception()``, ``FaceTracker()``, ``SelectionServer()`` behave as it does; :data:`PAPER`
is the paper's method (section III, every number of the paper, nothing added). The same
object drives the simulation (:func:`gazesel.sim.run`), ``gazesel robot``, ``gazesel serve``,
``gazesel track`` and ``gazesel demo`` (``--method paper|gazesel|FILE``; ``--print-method``
prints :meth:`Method.to_dict` as JSON), so the numbers in docs/results.md describe what a
user runs.

A study keeps its variant in a file: :meth:`Method.to_dict` / :meth:`Method.from_dict` and
:func:`load_method` (JSON or TOML). A file holds ``name`` and any parts and fields to change;
``"base": "paper"`` starts from :data:`PAPER` instead of :data:`GAZESEL`; a file without a
``name`` is named after itself (its stem), never after its base::

    {"name": "paper+hysteresis", "base": "paper", "server": {"hysteresis": 10.0}}

The same change in code: ``PAPER.replace(name="paper+hysteresis", server={"hysteresis": 10.0})``
(:meth:`Method.replace`: a mapping changes those fields alone, as a file does; a whole config
is used as given).

Angles are in radians and every number in SI units, as in the configs. An infinite number is
written ``"inf"`` and a field that is off (``None``) ``null`` (TOML: ``"none"``).

This module sits above the layers it composes (vision, tracking, fleet, hw); none of them
imports it.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import typing
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._validate import show_value
from .fleet.server import ServerConfig
from .hw.approach import ApproachConfig
from .robot.reporter import ReportingConfig
from .tracking import SmoothingConfig, TrackerConfig
from .vision.pipeline import PerceptionConfig

__all__ = ["Method", "PAPER", "GAZESEL", "PRESETS", "load_method", "resolve_method"]

_PARTS: dict[str, type] = {
    "perception": PerceptionConfig,
    "tracker": TrackerConfig,
    "smoothing": SmoothingConfig,
    "reporting": ReportingConfig,
    "server": ServerConfig,
    "approach": ApproachConfig,
}

class _Keep:
    """The default of :meth:`Method.replace`'s ``smoothing``: keep it (``None`` turns it off)."""


_KEEP = _Keep()

MAX_METHOD_BYTES = 64 * 1024
"""The largest method file :func:`load_method` reads (64 KiB, JSON or TOML; a method is about
2 KB, and a hostile TOML file's parse time grows faster than its size)."""


@dataclass(frozen=True)
class Method:
    """One selection method: a name and the configs of every layer (see the module docstring).

    Built with keyword parts, e.g. ``Method("mine", server=ServerConfig(hysteresis=0.0))``, or
    from a preset with :meth:`replace`. The ``build_*`` methods make the composed objects.
    """

    name: str = "gazesel"
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    smoothing: SmoothingConfig | None = field(default_factory=SmoothingConfig)
    reporting: ReportingConfig = field(default_factory=ReportingConfig)
    server: ServerConfig = field(default_factory=ServerConfig)
    approach: ApproachConfig = field(default_factory=ApproachConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or len(self.name) > 64 or not self.name.isprintable():
            raise ValueError(f"name: expected a printable name of 1-64 characters, got {show_value(self.name)}")
        for part, cls in _PARTS.items():
            value = getattr(self, part)
            if value is None and part == "smoothing":
                continue
            if not isinstance(value, cls):
                raise TypeError(f"{part}: expected a {cls.__name__}, got {type(value).__name__}")

    def replace(self, *, name: str | None = None, perception: PerceptionConfig | Mapping[str, Any] | None = None,
                tracker: TrackerConfig | Mapping[str, Any] | None = None,
                smoothing: SmoothingConfig | Mapping[str, Any] | None | _Keep = _KEEP,
                reporting: ReportingConfig | Mapping[str, Any] | None = None,
                server: ServerConfig | Mapping[str, Any] | None = None,
                approach: ApproachConfig | Mapping[str, Any] | None = None) -> Method:
        """A copy with ``name`` or parts changed. A part given as a config is used as given
        (``PAPER.replace(smoothing=SmoothingConfig())``; ``smoothing=None``: off); a part given
        as a mapping of fields changes those fields alone and keeps the others, as a method
        file does: ``PAPER.replace(server={"threshold": 70})`` keeps the paper's order and
        hysteresis. A mapping's fields are checked as a file's are (``ValueError`` naming
        ``part.field``; an unknown field names the fields there are)."""
        changes: dict[str, Any] = {} if name is None else {"name": name}
        for part, given in (("perception", perception), ("tracker", tracker), ("smoothing", smoothing),
                            ("reporting", reporting), ("server", server), ("approach", approach)):
            if given is None and part != "smoothing" or isinstance(given, _Keep):
                continue
            if isinstance(given, Mapping):
                if part == "perception":
                    from .vision.runtime import check_no_runtime_fields

                    check_no_runtime_fields(dict(given), part)  # how it runs is not part of a method
                cfg_cls = _PARTS[part]
                current = getattr(self, part)
                changes[part] = _config(cfg_cls, cfg_cls() if current is None else current, dict(given), part)
            else:
                changes[part] = given
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        """Every setting as plain JSON values: ``{"name": .., "perception": {..}, ...}``
        (``"inf"`` for an infinite number, ``None`` for a part or field that is off)."""
        out: dict[str, Any] = {"name": self.name}
        for part in _PARTS:
            value = getattr(self, part)
            out[part] = None if value is None else {f.name: _plain(getattr(value, f.name))
                                                    for f in dataclasses.fields(value)}
        return out

    @classmethod
    def from_dict(cls, obj: Any, source: str = "method", *, default_name: str | None = None) -> Method:
        """The method ``obj`` describes (the form of :meth:`to_dict`; parts and fields left out
        keep the values of ``obj["base"]``, ``"gazesel"`` by default, or ``"paper"``).

        Without a ``"name"`` of its own the method is named ``default_name`` (:func:`load_method`
        passes the file's stem); without that, a dict that changes no part is its base (and
        keeps the base's name) and any other is named ``"custom"``: a variant never takes its
        base's name.

        Raises ``ValueError`` naming ``source``, the field, what was expected and what came:
        an unknown part or field, a value of the wrong type, or one the config refuses.
        """
        if not isinstance(obj, dict):
            raise ValueError(f"{source}: expected an object {{\"name\": .., \"tracker\": {{..}}, ..}}, "
                             f"got {type(obj).__name__}")
        unknown = set(obj) - set(_PARTS) - {"name", "base"}
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {_names(unknown)}; "
                             f"expected name, base and the parts {list(_PARTS)}")
        base_name = obj.get("base", "gazesel")
        if not isinstance(base_name, str) or base_name not in PRESETS:
            raise ValueError(f"{source}: base: expected one of {sorted(PRESETS)}, got {show_value(base_name)}")
        base = PRESETS[base_name]
        if "name" in obj:
            name = obj["name"]
        elif default_name is not None:
            name = default_name
        else:
            name = base.name if set(obj) <= {"base"} else "custom"
        if not isinstance(name, str):
            raise ValueError(f"{source}: name: expected a string, got {show_value(name)}")
        parts: dict[str, Any] = {}
        for part, cfg_cls in _PARTS.items():
            if part not in obj:
                continue
            given = obj[part]
            where = f"{source}: {part}"
            if given is None or (part == "smoothing" and (given is False or given == "none")):
                if part != "smoothing":
                    raise ValueError(f"{where}: expected an object of {cfg_cls.__name__} fields, got null")
                parts[part] = None
                continue
            if not isinstance(given, dict):
                raise ValueError(f"{where}: expected an object of {cfg_cls.__name__} fields, "
                                 f"got {type(given).__name__}")
            if part == "perception":  # a process detail is the runtime's, not the method's: say where it went
                from .vision.runtime import check_no_runtime_fields

                check_no_runtime_fields(given, where)
            current = getattr(base, part)
            if current is None:
                current = cfg_cls()
            parts[part] = _config(cfg_cls, current, given, where)
        try:
            return dataclasses.replace(cls(name=name, **{p: getattr(base, p) for p in _PARTS}), **parts)
        except (TypeError, ValueError) as exc:
            raise ValueError(_cut(f"{source}: {exc}")) from None

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`to_dict` to ``path`` as JSON (read back with :func:`load_method`); returns the path."""
        p = Path(path)
        p.write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n", encoding="utf-8")
        return p

    # ------------------------------------------------------------------ factories
    def build_tracker(self, identities: Sequence[Hashable] | int) -> Any:
        """A :class:`~gazesel.tracking.FaceTracker` with this method's tracker and smoothing."""
        from .tracking import FaceTracker

        return FaceTracker(identities, self.tracker, smoothing=self.smoothing)

    def build_perception(self, camera: Any = None, gallery: Any = None, *, runtime: Any = None,
                         for_file: bool = False, **components: Any) -> Any:
        """A :class:`~gazesel.vision.pipeline.Perception` with this method's perception, tracker
        and smoothing (``components``: the backends to replace, e.g. ``detector=``).

        ``runtime``: how it runs, a :class:`~gazesel.vision.runtime.PerceptionRuntime` (default:
        :meth:`~gazesel.vision.runtime.PerceptionRuntime.default_for` this method's perception: 2
        worker processes, in process for the paper's search every frame). ``for_file``: its frames
        are read from a file, faster than a camera gives them (the runtime's ``for_file()``: with
        workers, a frame waits for the first search and new faces' embeddings)."""
        from .vision.pipeline import Perception
        from .vision.runtime import PerceptionRuntime

        if runtime is None:
            runtime = PerceptionRuntime.default_for(self.perception)
        elif not isinstance(runtime, PerceptionRuntime):
            raise TypeError(f"runtime: expected a PerceptionRuntime or None, got {type(runtime).__name__}")
        return Perception(camera, gallery, self.perception, runtime=runtime.for_file() if for_file else runtime,
                          tracker=self.tracker, smoothing=self.smoothing, **components)

    def build_server(self, fleet: str = "default", **options: Any) -> Any:
        """A :class:`~gazesel.fleet.server.SelectionServer` with this method's server config,
        its ``ttl`` and ``max_age`` included (``options``: the server's other arguments, e.g.
        ``clock=``, with the server's own defaults: ``SelectionServer(fleet, method.server)``
        is the same server)."""
        from .fleet.server import SelectionServer

        return SelectionServer(fleet, self.server, **options)

    def build_controller(self) -> Any:
        """An :class:`~gazesel.hw.approach.ApproachController` with this method's approach."""
        from .hw.approach import ApproachController

        return ApproachController(self.approach)

    def build_feedback(self, robot: Any, *, speaker: Any = None, **options: Any) -> Any:
        """A :class:`~gazesel.hw.feedback.SelectionFeedback` for ``robot`` driven by this method's
        approach (:func:`gazesel.robot.build_feedback`; ``speaker``: default ``Speaker("auto")``)."""
        from .robot.compose import build_feedback

        return build_feedback(robot, self.approach, speaker=speaker, **options)

    def build_robot_loop(self, node: Any, perception: Any, poses: Any, *, robot: Any = None, speaker: Any = None,
                         **options: Any) -> Any:
        """A :class:`~gazesel.robot.RobotLoop` with this method's reporting and approach: the one
        composition, :func:`gazesel.robot.build_robot_loop` (``perception`` is e.g.
        :meth:`build_perception`'s; ``options`` the loop's other arguments, ``robots=``,
        ``clock=``, ...)."""
        from .robot.compose import build_robot_loop

        return build_robot_loop(node, perception, poses, reporting=self.reporting, approach=self.approach,
                                robot=robot, speaker=speaker, **options)


def _plain(value: Any) -> Any:
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


@functools.cache
def _field_types(cls: type) -> dict[str, tuple[type, bool]]:
    """``{field: (type, optional)}`` of the config class ``cls``, from its resolved type hints
    (``float | None`` -> ``(float, True)``)."""
    out: dict[str, tuple[type, bool]] = {}
    for name, hint in typing.get_type_hints(cls).items():
        args = typing.get_args(hint)
        optional = type(None) in args
        kinds = [a for a in args if a is not type(None)] if args else [hint]
        if len(kinds) != 1 or not isinstance(kinds[0], type):
            raise TypeError(f"{cls.__name__}.{name}: a field of type {hint} cannot be read from a file")
        out[name] = (kinds[0], optional)
    return out


_EXPECTED = {bool: "true or false", int: "an integer", float: 'a number (or "inf")', str: "a string"}


def _field_value(kind: type, value: Any, what: str) -> Any:
    """``value`` of a file as a value of the field type ``kind`` (an int for a float field as
    a float), or a ``ValueError`` naming ``what``; the field's range is its config's to check."""
    if kind is float and value in ("inf", "-inf"):
        return float(value)
    ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:
            ok = False
    if not ok:
        raise ValueError(f"{what}: expected {_EXPECTED.get(kind, kind.__name__)}, got {show_value(value)}")
    return value


def _config(cls: type, current: Any, given: dict[str, Any], where: str) -> Any:
    """``current`` with the fields of ``given`` replaced, each checked for its type (from the
    class's type hints), then for its range by the config's own constructor."""
    types = _field_types(cls)
    unknown = set(given) - set(types)
    if unknown:
        raise ValueError(_cut(f"{where}: unknown field(s) {_names(unknown)}; {cls.__name__} has {sorted(types)}",
                              1000))
    changes: dict[str, Any] = {}
    for key, value in given.items():
        kind, optional = types[key]
        what = f"{where}.{key}"
        if value is None or (optional and value == "none"):
            if not optional:
                raise ValueError(f"{what}: expected {_EXPECTED.get(kind, kind.__name__)}, got null")
            changes[key] = None
            continue
        changes[key] = _field_value(kind, value, what)
    try:
        return dataclasses.replace(current, **changes)
    except (TypeError, ValueError) as exc:
        message = str(exc).removeprefix(f"{cls.__name__}.")
        field_name = message.split(":", 1)[0]  # a config's message starts with its field's name
        at = f"{where}.{message}" if field_name in types else f"{where}: {message}"
        raise ValueError(_cut(at)) from None


def _names(keys: set[Any]) -> str:
    """The first few of ``keys`` for a message, sorted, each cut: ``['trackr']``."""
    shown = sorted(map(str, keys))
    listed = ", ".join(show_value(k, 40) for k in shown[:5])
    return f"[{listed}]" if len(shown) <= 5 else f"[{listed}, ... ({len(shown)} in all)]"


def _cut(message: str, limit: int = 600) -> str:
    """``message`` cut to ``limit`` characters (each value in it is cut already; this holds the line)."""
    return message if len(message) <= limit else message[:limit - 25] + f"... ({len(message)} characters)"


def load_method(path: str | os.PathLike[str]) -> Method:
    """The method saved in ``path``: JSON (``.json``) or TOML (``.toml``), in the form of
    :meth:`Method.to_dict` (or a part of it, see :meth:`Method.from_dict`).

    Both formats are read by gazesel's bounded readers (:mod:`gazesel._json`): at most
    :data:`MAX_METHOD_BYTES`, nesting at most 64 levels (TOML: arrays, inline tables, table
    headers and dotted keys alike, refused by a linear scan before parsing), integers of at
    most 40 digits. A file without a ``name`` names its method after the file: its stem
    (``slow-tracker.toml``: ``"slow-tracker"``), not its base. Raises ``ValueError`` with one
    line naming the file and the fault (``FileNotFoundError`` when absent).
    """
    from ._json import read_json_file, read_toml_file

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"method file: no such file {str(p)!r}")
    read = read_toml_file if p.suffix.lower() == ".toml" else read_json_file
    obj = read(p, ValueError, what="method file", max_bytes=MAX_METHOD_BYTES)
    return Method.from_dict(obj, str(p), default_name=_file_name(p))


def _file_name(path: Path) -> str:
    """The name of a method file's method when the file gives none: its stem (``study.json``:
    ``"study"``), cut to 64 characters; ``"custom"`` when the stem is not a printable name."""
    stem = path.stem[:64]
    return stem if stem and stem.isprintable() else "custom"


def resolve_method(spec: str | os.PathLike[str] | Method) -> Method:
    """A :class:`Method` from a preset name (``"paper"``, ``"gazesel"``), a file path or a
    :class:`Method` (returned as is): the value of the command line's ``--method``."""
    if isinstance(spec, Method):
        return spec
    if isinstance(spec, str) and spec in PRESETS:
        return PRESETS[spec]
    if isinstance(spec, (str, os.PathLike)):
        p = Path(spec)
        if not p.is_file():
            raise ValueError(f"method: expected {' or '.join(sorted(PRESETS))} or a method file "
                             f"(.json, .toml), got {str(spec)!r}"[:300])
        return load_method(p)
    raise TypeError(f"method: expected a preset name, a file path or a Method, got {type(spec).__name__}")


def print_method(method: Method) -> None:
    """Print ``method.to_dict()`` as one JSON object on a line (``--print-method``)."""
    print(json.dumps(method.to_dict(), allow_nan=False), flush=True)


GAZESEL = Method("gazesel")
"""gazesel's method: every config's defaults (docs/results.md: what it reaches)."""

PAPER = Method(
    "paper",
    perception=PerceptionConfig(detect_every=1, reverify_every=1, max_reverify_per_frame=10**9, reverify_jump=None,
                                follow="detect", search_first_pass=False, clear_match_margin=None),
    tracker=TrackerConfig(max_size_ratio=math.inf, window=5, remove_after=3, min_identity_confidence=0.0,
                          identity_hysteresis=0.0, ego_motion=False, confirm_on_identity=False),
    smoothing=None,
    reporting=ReportingConfig(hold_missed=False, max_jump=math.inf, pose_average=0.0),
    server=ServerConfig(decision="score", order="paper", hysteresis=0.0),
    approach=ApproachConfig(return_home=False, engage_hold=0.0, switch_hold=None, engage_margin=0.0),
)
"""The paper's method (section III): a full-frame detection and an embedding for every face
every frame, windows of 5, tracks removed after 3 missed frames, no smoothing, each frame's
poses reported as they are, solve then reject at 80 points with a memory-less server, and
the approach of Fig. 10 (stop when deselected)."""

PRESETS: dict[str, Method] = {"paper": PAPER, "gazesel": GAZESEL}
"""The two presets by name (``--method paper|gazesel``)."""
