"""Type errors a user could make: tests/test_typing.py checks that mypy reports each one."""

from __future__ import annotations

from gazesel.fleet import ServerConfig
from gazesel.methods import GAZESEL, Method

a: Method = GAZESEL.replace(name="x", server="mask")  # a part must be a config, not its name
b: ServerConfig = GAZESEL.tracker
c: int = GAZESEL.server.threshold
