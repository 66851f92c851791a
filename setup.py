"""Build of gazesel's three compiled extensions.

- ``gazesel.assign._native``: the assignment solver;
- ``gazesel.fleet._arith``: the selection server's per-report arithmetic;
- ``gazesel.vision._shape``: dlib's 68-point shape predictor on dlib's model file.

Everything else about the package is in ``pyproject.toml``. The extensions are C++17 and
need only a C++ compiler and numpy's headers (a build requirement). All are optional:
if one cannot be compiled, the package still installs and falls back to its reference
path (``gazesel.assign.BACKEND == "scipy"``; the server's numpy arithmetic; dlib's predictor).
"""

from __future__ import annotations

import os
import sys

from setuptools import Extension, setup


class _NumpyInclude:
    """numpy's include directory, looked up only when the build needs it."""

    def __str__(self) -> str:
        import numpy

        return numpy.get_include()


def _compile_args() -> list[str]:
    if sys.platform == "win32":
        return ["/O2", "/std:c++17"]
    args = ["-O3", "-std=c++17", "-fno-math-errno", "-fvisibility=hidden"]
    # Opt-in: tune for the building machine (not for wheels that travel).
    if os.environ.get("GAZESEL_NATIVE_MARCH"):
        args.append(f"-march={os.environ['GAZESEL_NATIVE_MARCH']}")
    return args


def _extension(name: str, source: str) -> Extension:
    return Extension(
        name,
        sources=[source],
        include_dirs=[_NumpyInclude()],  # type: ignore[list-item]
        extra_compile_args=_compile_args(),
        language="c++",
        optional=os.environ.get("GAZESEL_REQUIRE_NATIVE", "") == "",
    )


setup(ext_modules=[
    _extension("gazesel.assign._native", "gazesel/assign/_native.cpp"),
    _extension("gazesel.fleet._arith", "gazesel/fleet/_arith.cpp"),
    _extension("gazesel.vision._shape", "gazesel/vision/_shape.cpp"),
])
