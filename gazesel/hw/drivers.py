"""The driver registry: robot drivers by name, imported only when first used.

After python-can's interfaces (``can.interfaces.BACKENDS`` and the ``can.interface`` entry
points): a name maps to ``(module, class, config)``, and the module is imported when the
driver is loaded, so a registry lists drivers whose dependencies are not installed
(pyserial, cyclonedds) without importing them.

* the built-in drivers: ``"create"`` (:class:`~gazesel.hw.create.CreateRobot`), ``"ros2"``
  (:class:`~gazesel.hw.ros2_base.Ros2Base`) and ``"sim"`` (:class:`~gazesel.hw.twin.SimRobot`);
* :func:`register_driver` adds one (``register_driver("lab", "lab.base", "LabBase",
  {"host": "10.0.0.2"})``); an installed package can instead declare an entry point in the
  group ``gazesel.drivers`` (``lab = "lab.base:LabBase"``), found by name on first use;
* :func:`load_driver` gives the class and :func:`make_driver` an instance (not connected)
  for a name or a reference ``"module:Class"`` (``"lab.base:LabBase"``: any importable
  :class:`~gazesel.hw.base.Robot` subclass, registered or not).

A name or module that cannot be found, a class that is missing, or an import that fails
raises :class:`DriverLoadError` (a ``ValueError``) with a one-line message; a class that is
not a :class:`~gazesel.hw.base.Robot` subclass raises ``TypeError``. ``gazesel robot
--driver NAME|module:Class`` uses :data:`DRIVERS` (:mod:`gazesel.cli.hw_options`).
"""

from __future__ import annotations

import importlib
import re
import threading
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from .base import Robot, RobotError

__all__ = [
    "DRIVERS",
    "ENTRY_POINT_GROUP",
    "DriverLoadError",
    "DriverRegistry",
    "DriverSpec",
    "driver_names",
    "get_driver",
    "load_driver",
    "make_driver",
    "parse_reference",
    "register_driver",
    "unregister_driver",
]

ENTRY_POINT_GROUP = "gazesel.drivers"
"""The entry-point group in which installed packages declare drivers (``name = "module:Class"``)."""

_NAME = re.compile(r"^[a-z][a-z0-9_-]{0,63}$")
_MODULE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_RESERVED = frozenset({"none"})  # gazesel robot's "no driver"


class DriverLoadError(RobotError, ValueError):
    """A driver's name, module or class cannot be found, or its module fails to import."""


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def _check_module_class(module: Any, class_name: Any, what: str) -> tuple[str, str]:
    if not isinstance(module, str) or not _MODULE.match(module):
        raise ValueError(f"{what}: expected a dotted module name such as 'lab.base', got {module!r}")
    if not isinstance(class_name, str) or not _MODULE.match(class_name):
        raise ValueError(f"{what}: expected a class name such as 'LabBase', got {class_name!r}")
    return module, class_name


def parse_reference(ref: str) -> tuple[str, str]:
    """``"module:Class"`` -> ``("module", "Class")``; ``ValueError`` naming what is wrong."""
    module, sep, class_name = ref.partition(":")
    if not sep:
        raise ValueError(f"driver: expected a driver name or module:Class, got {ref!r}")
    return _check_module_class(module, class_name, f"driver {ref!r}")


@dataclass(frozen=True)
class DriverSpec:
    """One registered driver: ``name`` -> the class ``class_name`` of ``module``, built with ``config``.

    ``config`` holds keyword arguments the class gets before the caller's own (which win);
    ``description`` is a line for listings. Nothing is imported until :meth:`load`.
    """

    name: str
    module: str
    class_name: str
    config: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name) or self.name in _RESERVED:
            raise ValueError(f"name: expected a driver name of lower-case letters, digits, '_' or '-' "
                             f"(not 'none'), got {self.name!r}")
        _check_module_class(self.module, self.class_name, f"driver {self.name!r}")
        if not isinstance(self.config, Mapping) or not all(isinstance(k, str) for k in self.config):
            raise TypeError(f"config: expected a mapping of keyword arguments, got {type(self.config).__name__}")
        if not isinstance(self.description, str):
            raise TypeError(f"description: expected a string, got {type(self.description).__name__}")
        object.__setattr__(self, "config", MappingProxyType(dict(self.config)))

    @property
    def reference(self) -> str:
        """``"module:Class"``."""
        return f"{self.module}:{self.class_name}"

    def load(self) -> type[Robot]:
        """Import the module and return the class; :class:`DriverLoadError` or ``TypeError`` (see the module)."""
        return _import_class(self.module, self.class_name, self.name)

    def create(self, *args: Any, **kwargs: Any) -> Robot:
        """An instance (not connected): ``cls(*args, **{**config, **kwargs})``."""
        return self.load()(*args, **{**self.config, **kwargs})


def _import_class(module: str, class_name: str, label: str) -> type[Robot]:
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (module == exc.name or module.startswith(exc.name + ".")):
            raise DriverLoadError(f"driver {label!r}: no module named {module!r} "
                                  "(is it installed, or on PYTHONPATH?)") from None
        raise DriverLoadError(f"driver {label!r}: importing {module!r} failed: {_one_line(exc)}") from None
    except Exception as exc:
        raise DriverLoadError(f"driver {label!r}: importing {module!r} failed: {_one_line(exc)}") from None
    obj: Any = mod
    for part in class_name.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise DriverLoadError(f"driver {label!r}: module {module!r} has no class {class_name!r}") from None
    if not (isinstance(obj, type) and issubclass(obj, Robot)):
        kind = f"class {obj.__name__}" if isinstance(obj, type) else type(obj).__name__
        raise TypeError(f"driver {label!r}: {module}:{class_name} is a {kind}, "
                        "not a gazesel.hw.Robot subclass")
    return obj


def _entry_points() -> Iterable[Any]:
    from importlib.metadata import entry_points

    return entry_points(group=ENTRY_POINT_GROUP)


class DriverRegistry:
    """Drivers by name (see the module docstring); :data:`DRIVERS` is the one ``gazesel`` uses.

    ``DriverRegistry()`` is empty; :meth:`with_builtins` has the built-in drivers.
    ``entry_points`` (default on) makes names declared in the ``gazesel.drivers`` group
    known on first use.
    """

    def __init__(self, specs: Iterable[DriverSpec] = (), *, entry_points: bool = True) -> None:
        self._lock = threading.Lock()
        self._specs: dict[str, DriverSpec] = {}
        self.entry_points = bool(entry_points)
        for spec in specs:
            self.add(spec)

    @classmethod
    def with_builtins(cls, *, entry_points: bool = True) -> DriverRegistry:
        """A registry holding ``create``, ``ros2`` and ``sim``."""
        return cls(_BUILTINS, entry_points=entry_points)

    def add(self, spec: DriverSpec, *, replace: bool = False) -> DriverSpec:
        """Register ``spec``; a taken name is a ``ValueError`` unless ``replace``."""
        if not isinstance(spec, DriverSpec):
            raise TypeError(f"spec: expected a DriverSpec, got {type(spec).__name__}")
        with self._lock:
            old = self._specs.get(spec.name)
            if old is not None and not replace:
                raise ValueError(f"name: driver {spec.name!r} is registered already ({old.reference}); "
                                 "pass replace=True to replace it")
            self._specs[spec.name] = spec
        return spec

    def register(self, name: str, module: str, class_name: str, config: Mapping[str, Any] | None = None, *,
                 description: str = "", replace: bool = False) -> DriverSpec:
        """Register the class ``class_name`` of ``module`` as ``name`` (not imported now)."""
        spec = DriverSpec(name, module, class_name, {} if config is None else config, description)
        return self.add(spec, replace=replace)

    def unregister(self, name: str) -> None:
        """Remove ``name`` (``KeyError`` when it is not registered)."""
        with self._lock:
            if name not in self._specs:
                raise KeyError(f"name: no driver {name!r} is registered")
            del self._specs[name]

    def names(self) -> tuple[str, ...]:
        """The registered names, sorted (entry points count once they have been used)."""
        with self._lock:
            return tuple(sorted(self._specs))

    def __contains__(self, name: object) -> bool:
        with self._lock:
            return name in self._specs

    def get(self, name: str) -> DriverSpec:
        """The spec of ``name``: registered, else an entry point of that name; else :class:`DriverLoadError`."""
        if not isinstance(name, str):
            raise TypeError(f"name: expected a driver name, got {type(name).__name__}")
        with self._lock:
            spec = self._specs.get(name)
        if spec is not None:
            return spec
        if self.entry_points:
            for ep in _entry_points():
                if ep.name == name:
                    module, class_name = parse_reference(str(ep.value))
                    return self.add(DriverSpec(name, module, class_name, {}, f"entry point {ep.value}"),
                                    replace=True)
        known = ", ".join(self.names()) or "none registered"
        raise DriverLoadError(f"driver {name!r}: no such driver (known: {known}; or give module:Class)")

    def load(self, ref: str) -> type[Robot]:
        """The driver class of a name or ``"module:Class"``, imported now."""
        if isinstance(ref, str) and ":" in ref:
            return _import_class(*parse_reference(ref), ref)
        return self.get(ref).load()

    def make(self, ref: str, *args: Any, **kwargs: Any) -> Robot:
        """An instance (not connected) of a name or ``"module:Class"``: ``cls(*args, **{**config, **kwargs})``
        (a ``module:Class`` has no config)."""
        if isinstance(ref, str) and ":" in ref:
            return self.load(ref)(*args, **kwargs)
        return self.get(ref).create(*args, **kwargs)


_BUILTINS = (
    DriverSpec("create", "gazesel.hw.create", "CreateRobot", {},
               "an iRobot Create or Create 2 over its serial Open Interface (pyserial: the 'hw' extra)"),
    DriverSpec("ros2", "gazesel.hw.ros2_base", "Ros2Base", {},
               "any ROS 2 base: /cmd_vel out, /odom in (cyclonedds: the 'ros2' extra)"),
    DriverSpec("sim", "gazesel.hw.twin", "SimRobot", {}, "the simulated twin, on simulated time"),
)

DRIVERS = DriverRegistry.with_builtins()
"""The registry that :func:`register_driver`, :func:`make_driver` and ``gazesel robot --driver`` use."""


def register_driver(name: str, module: str, class_name: str, config: Mapping[str, Any] | None = None, *,
                    description: str = "", replace: bool = False) -> DriverSpec:
    """Register a driver in :data:`DRIVERS`: ``name`` -> the class ``class_name`` of ``module``, built
    with the keyword arguments ``config``; nothing is imported until it is used."""
    return DRIVERS.register(name, module, class_name, config, description=description, replace=replace)


def unregister_driver(name: str) -> None:
    """Remove ``name`` from :data:`DRIVERS`."""
    DRIVERS.unregister(name)


def driver_names() -> tuple[str, ...]:
    """The names registered in :data:`DRIVERS`."""
    return DRIVERS.names()


def get_driver(name: str) -> DriverSpec:
    """The :class:`DriverSpec` of ``name`` in :data:`DRIVERS`."""
    return DRIVERS.get(name)


def load_driver(ref: str) -> type[Robot]:
    """The class of a driver name or ``"module:Class"`` (imported now)."""
    return DRIVERS.load(ref)


def make_driver(ref: str, *args: Any, **kwargs: Any) -> Robot:
    """A robot (not connected) from a driver name or ``"module:Class"``: ``make_driver("sim", name="r1")``."""
    return DRIVERS.make(ref, *args, **kwargs)
