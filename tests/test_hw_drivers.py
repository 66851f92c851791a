"""The driver registry (gazesel.hw.drivers) and `gazesel robot --driver NAME|module:Class`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from gazesel.cli import hw_options as cli
from gazesel.cli import main
from gazesel.hw import drivers
from gazesel.hw.base import Limits, Robot, SensorState
from gazesel.hw.create import CreateRobot
from gazesel.hw.drivers import DriverLoadError, DriverRegistry, DriverSpec
from gazesel.hw.ros2_base import Ros2Base
from gazesel.hw.twin import SimRobot


class LabDriver(Robot):
    """A user's driver, defined in this test module: the four hooks and its own options."""

    def __init__(self, host: str = "localhost", speed: float = 0.4, watchdog_timeout: float | None = 0.5,
                 name: str = "lab") -> None:
        super().__init__(Limits(max_v=speed, max_omega=1.0), watchdog_timeout=watchdog_timeout)
        self.host = host
        self.name = name
        self.sent: list[tuple[float, float]] = []

    def open_link(self) -> None:
        pass

    def apply_velocity(self, v: float, omega: float) -> None:
        self.sent.append((v, omega))

    def close_link(self) -> None:
        pass

    def read_sensors(self) -> SensorState:
        return SensorState()


class BareDriver(LabDriver):
    """A driver whose constructor takes neither a watchdog time-out nor a name."""

    def __init__(self, host: str = "bare") -> None:
        super().__init__(host)


NOT_A_ROBOT = 3


def parse(*argv):
    p = argparse.ArgumentParser()
    cli.add_driver_arguments(p)
    return p.parse_args(list(argv))


def test_the_builtin_drivers_are_registered_by_module_and_class():
    reg = DriverRegistry.with_builtins(entry_points=False)
    assert reg.names() == ("create", "ros2", "sim")
    assert drivers.driver_names()[:3] == ("create", "ros2", "sim")
    assert reg.get("create").reference == "gazesel.hw.create:CreateRobot"
    assert reg.load("create") is CreateRobot and reg.load("ros2") is Ros2Base and reg.load("sim") is SimRobot
    robot = reg.make("sim", (1.0, 2.0, 0.0), name="r1")
    assert isinstance(robot, SimRobot) and robot.name == "r1" and not robot.is_connected


def test_a_registered_driver_is_imported_only_when_used_and_gets_its_config(tmp_path, monkeypatch):
    (tmp_path / "lab_base_lazy.py").write_text(
        "from test_hw_drivers import LabDriver\n\nclass LabBase(LabDriver):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = DriverRegistry(entry_points=False)
    spec = reg.register("lab", "lab_base_lazy", "LabBase", {"host": "10.0.0.2", "speed": 0.3},
                        description="the lab's base")
    assert "lab_base_lazy" not in sys.modules and "lab" in reg and reg.names() == ("lab",)
    assert spec.config == {"host": "10.0.0.2", "speed": 0.3} and spec.description == "the lab's base"
    robot = reg.make("lab", speed=0.2)  # the caller's keywords win over the config
    assert "lab_base_lazy" in sys.modules and isinstance(robot, LabDriver)
    assert type(robot).__name__ == "LabBase" and robot.host == "10.0.0.2" and robot.limits.max_v == 0.2
    with pytest.raises(TypeError):
        spec.config["host"] = "x"  # type: ignore[index]
    with pytest.raises(ValueError, match="'lab' is registered already"):
        reg.register("lab", "elsewhere", "Other")
    reg.register("lab", "test_hw_drivers", "BareDriver", replace=True)
    assert reg.load("lab") is BareDriver
    reg.unregister("lab")
    assert "lab" not in reg
    with pytest.raises(KeyError, match="no driver 'lab'"):
        reg.unregister("lab")


def test_the_module_level_functions_use_the_one_registry():
    drivers.register_driver("lab-test", "test_hw_drivers", "LabDriver", {"host": "h"})
    try:
        assert "lab-test" in drivers.driver_names() and "lab-test" in drivers.DRIVERS
        assert drivers.get_driver("lab-test").config == {"host": "h"}
        assert drivers.load_driver("lab-test") is LabDriver
        robot = drivers.make_driver("lab-test")
        assert isinstance(robot, LabDriver) and robot.host == "h"
    finally:
        drivers.unregister_driver("lab-test")
    assert "lab-test" not in drivers.driver_names()


def test_module_colon_class_loads_any_robot_subclass():
    assert drivers.load_driver("test_hw_drivers:LabDriver") is LabDriver
    robot = drivers.make_driver("test_hw_drivers:LabDriver", host="x")
    assert isinstance(robot, LabDriver) and robot.host == "x"
    with robot:
        robot.drive(1.0, 0.0)
    assert robot.sent == [(0.4, 0.0)]


@pytest.mark.parametrize("ref,err,words", [
    ("no_such_module_xyz:Robot", DriverLoadError, "no module named 'no_such_module_xyz' (is it installed"),
    ("test_hw_drivers:NoSuchClass", DriverLoadError, "module 'test_hw_drivers' has no class 'NoSuchClass'"),
    ("test_hw_drivers:NOT_A_ROBOT", TypeError, "test_hw_drivers:NOT_A_ROBOT is a int, not a gazesel.hw.Robot"),
    ("collections:OrderedDict", TypeError, "is a class OrderedDict, not a gazesel.hw.Robot subclass"),
    ("gazesel.hw.base:Robot.drive", TypeError, "gazesel.hw.base:Robot.drive is a function, not a gazesel.hw.Robot"),
    ("no such:Thing", ValueError, "expected a dotted module name"),
    ("mod:", ValueError, "expected a class name"),
    ("nosuchdriver", DriverLoadError, "driver 'nosuchdriver': no such driver (known: create, ros2, sim"),
])
def test_a_missing_or_wrong_driver_is_one_line_naming_it(ref, err, words):
    with pytest.raises(err) as info:
        drivers.load_driver(ref)
    assert words in str(info.value) and "\n" not in str(info.value)
    assert issubclass(DriverLoadError, ValueError)


def test_a_module_that_fails_to_import_is_reported_with_its_error(tmp_path, monkeypatch):
    (tmp_path / "lab_needs_dep.py").write_text("import lab_missing_dependency_xyz\n")
    (tmp_path / "lab_raises.py").write_text("raise RuntimeError('no licence\\nsecond line')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(DriverLoadError, match=r"importing 'lab_needs_dep' failed: ModuleNotFoundError: "
                                              r"No module named 'lab_missing_dependency_xyz'$"):
        drivers.load_driver("lab_needs_dep:Base")
    with pytest.raises(DriverLoadError, match=r"importing 'lab_raises' failed: RuntimeError: no licence$"):
        drivers.load_driver("lab_raises:Base")


def test_spec_and_registry_validation():
    for bad in ("none", "Lab", "", "a b", "x:y", "a" * 65):
        with pytest.raises(ValueError, match="name: expected a driver name"):
            DriverSpec(bad, "m", "C")
    with pytest.raises(ValueError, match="dotted module name"):
        DriverSpec("lab", "lab/base", "C")
    with pytest.raises(TypeError, match="config"):
        DriverSpec("lab", "m", "C", [("host", 1)])  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="spec: expected a DriverSpec"):
        DriverRegistry().add("lab")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="name: expected a driver name"):
        DriverRegistry().get(3)  # type: ignore[arg-type]
    assert DriverRegistry(entry_points=False).names() == ()


def test_an_entry_point_of_the_group_is_found_by_name(monkeypatch):
    ep = SimpleNamespace(name="labep", value="test_hw_drivers:LabDriver")
    monkeypatch.setattr(drivers, "_entry_points", lambda: [ep])
    reg = DriverRegistry.with_builtins()
    assert "labep" not in reg
    assert reg.load("labep") is LabDriver and "labep" in reg  # registered on first use
    assert reg.get("labep").description == "entry point test_hw_drivers:LabDriver"
    off = DriverRegistry.with_builtins(entry_points=False)
    with pytest.raises(DriverLoadError, match="no such driver"):
        off.get("labep")


# -- the command line -----------------------------------------------------------------------------


def test_driver_module_colon_class_builds_the_users_driver_with_its_options():
    args = parse("--driver", "test_hw_drivers:LabDriver", "--driver-option", 'host="10.0.0.9"',
                 "--driver-option", "speed=0.25", "--watchdog", "0.3")
    robot = cli.build_robot(args, name="robot_7")
    assert isinstance(robot, LabDriver) and not robot.is_connected
    assert (robot.host, robot.limits.max_v, robot.watchdog_timeout, robot.name) == ("10.0.0.9", 0.25, 0.3, "robot_7")
    robot = cli.build_robot(parse("--driver", "test_hw_drivers:LabDriver", "--driver-option", "host=lab.local",
                                  "--watchdog", "0"))
    assert robot.host == "lab.local" and robot.watchdog_timeout is None  # not JSON: the text as is
    bare = cli.build_robot(parse("--driver", "test_hw_drivers:BareDriver"))  # no watchdog_timeout or name taken
    assert isinstance(bare, BareDriver) and bare.host == "bare" and bare.watchdog_timeout == 0.5


def test_a_registered_driver_from_the_command_line_and_a_replaced_builtin():
    reg = DriverRegistry.with_builtins(entry_points=False)
    reg.register("lab", "test_hw_drivers", "LabDriver", {"host": "from-config"})
    robot = cli.build_robot(parse("--driver", "lab"), registry=reg)
    assert isinstance(robot, LabDriver) and robot.host == "from-config"
    robot = cli.build_robot(parse("--driver", "lab", "--driver-option", 'host="given"'), registry=reg)
    assert robot.host == "given"
    reg.register("sim", "test_hw_drivers", "LabDriver", replace=True)  # a user's driver under a built-in's name
    assert isinstance(cli.build_robot(parse("--driver", "sim"), registry=reg), LabDriver)
    assert isinstance(cli.build_robot(parse("--driver", "sim")), SimRobot)  # the default registry is untouched


@pytest.mark.parametrize("argv,words", [
    (["--driver", "no_such_module_xyz:Base"], "--driver: driver 'no_such_module_xyz:Base': no module named"),
    (["--driver", "test_hw_drivers:Nope"], "--driver: driver 'test_hw_drivers:Nope': module 'test_hw_drivers' "
                                           "has no class 'Nope'"),
    (["--driver", "collections:OrderedDict"], "not a gazesel.hw.Robot subclass"),
    (["--driver", "crate"], "--driver: driver 'crate': no such driver (known: create, ros2, sim"),
    (["--driver", "test_hw_drivers:LabDriver", "--driver-option", "colour=1"],
     "--driver test_hw_drivers:LabDriver: "),
    (["--driver", "test_hw_drivers:LabDriver", "--driver-option", "host"], "--driver-option: expected KEY=VALUE"),
    (["--driver", "test_hw_drivers:LabDriver", "--driver-option", "a=1", "--driver-option", "a=2"],
     "--driver-option: a given twice"),
    (["--driver", "sim", "--driver-option", "a=1"], "--driver-option: --driver sim takes its own options"),
])
def test_bad_drivers_on_the_command_line_are_one_line_value_errors(argv, words):
    with pytest.raises(ValueError) as info:
        cli.build_robot(parse(*argv))
    assert words in str(info.value) and "\n" not in str(info.value)


def test_gazesel_robot_ends_with_exit_2_and_one_line_for_a_missing_driver(capsys):
    report = Path(__file__).resolve().parents[1] / "examples" / "paper_table3" / "robot_0.json"
    base = ["robot", "--connect", "tcp/127.0.0.1:9", "--id", "robot_0", "--replay", str(report)]
    for ref, words in (("no_such_module_xyz:Base", "no module named 'no_such_module_xyz'"),
                       ("test_hw_drivers:Nope", "has no class 'Nope'"),
                       ("test_hw_drivers:NOT_A_ROBOT", "not a gazesel.hw.Robot subclass")):
        assert main(base + ["--driver", ref]) == 2, ref
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("gazesel robot: error: --driver: ") and words in err[0], err


def test_the_driver_in_docs_hardware_md_runs_and_prints_what_it_says():
    import contextlib
    import io
    import re

    text = (Path(__file__).resolve().parents[1] / "docs" / "hardware.md").read_text()
    block = text.split("<!-- this block runs in tests/test_hw_drivers.py -->\n```python\n", 1)[1].split("```", 1)[0]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "docs/hardware.md", "exec"), {"__name__": "hardware_md"})
    printed = out.getvalue().splitlines()
    said = [m.group(1) for m in re.finditer(r"print\(.*\)  # (.*?)(?::|$)", block, flags=re.M)]
    assert printed == said == ["0.4 0.2 True", "1 False", "[(0.4, 0.2), (0.0, 0.0), (0.0, 0.0)]"]
    for name in ("driver_names", "load_driver", "make_driver", "register_driver", "unregister_driver",
                 "get_driver", "DriverRegistry", "DriverLoadError", "DRIVERS"):
        assert name in text and hasattr(drivers, name), name
