"""Where a simulated trial's random numbers come from.

A trial is a scenario and a seed. Its noise is drawn from
``numpy.random.SeedSequence([seed, NOISE_TAG, *scenario_key(scenario.name)])``
(:func:`trial_seed`): the scenario's name enters through a stable hash (BLAKE2b, the same
in every process and Python version; never Python's ``hash()``), so trial ``s`` of two
scenarios draws independent noise, while the method being run is not part of the key, so
two methods run on the same trial see the same noise (common random numbers, which keep
their comparison sharp). A random scenario's name carries the seed that generated it
(``random-17``), so each random scenario has its own streams too.

Inside a trial, :func:`child` derives deterministic sub-streams by a path of integers
(``SeedSequence.spawn_key``); :class:`~gazesel.sim.sensor.SensorModel` gives every robot,
and in it every noise component, its own stream, so adding a robot or a false positive
does not shift another robot's or component's draws.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from .._validate import check_int

__all__ = ["NOISE_TAG", "scenario_key", "trial_seed", "child", "as_seed_sequence"]

NOISE_TAG = 0x5E45E1
"""The word that separates the sensor noise's streams from any other use of the same seed
(e.g. :func:`~gazesel.sim.world.random_scenario`'s geometry)."""


def scenario_key(name: str) -> tuple[int, int]:
    """Two 32-bit words of the BLAKE2b-64 digest of ``name`` (UTF-8): a stable key."""
    if not isinstance(name, str) or not name:
        raise TypeError(f"name: expected a non-empty scenario name, got {name!r}"[:160])
    d = hashlib.blake2b(name.encode("utf-8"), digest_size=8).digest()
    return int.from_bytes(d[:4], "little"), int.from_bytes(d[4:], "little")


def trial_seed(scenario: Any, seed: int) -> np.random.SeedSequence:
    """The root :class:`numpy.random.SeedSequence` of trial ``seed`` of ``scenario``.

    ``scenario`` is a :class:`~gazesel.sim.world.Scenario` or its name (two scenarios with
    the same name share their streams: name scenarios apart to make their trials
    independent); ``seed`` an integer >= 0.
    """
    name = scenario if isinstance(scenario, str) else getattr(scenario, "name", None)
    if not isinstance(name, str):
        raise TypeError(f"scenario: expected a Scenario or its name, got {type(scenario).__name__}")
    return np.random.SeedSequence([check_int(seed, "seed", low=0), NOISE_TAG, *scenario_key(name)])


def child(root: np.random.SeedSequence, *path: int) -> np.random.SeedSequence:
    """The sub-stream of ``root`` at ``path`` (non-negative integers).

    The same as ``root.spawn(...)`` would give for child ``path[0]``, then its child
    ``path[1]``, ..., but without ``spawn``'s counter: the result depends only on ``root``'s
    entropy and spawn key and on ``path``, never on what was spawned before.
    """
    if not isinstance(root, np.random.SeedSequence):
        raise TypeError(f"root: expected a numpy.random.SeedSequence, got {type(root).__name__}")
    keys = tuple(check_int(p, f"path[{i}]", low=0) for i, p in enumerate(path))
    return np.random.SeedSequence(root.entropy, spawn_key=tuple(root.spawn_key) + keys, pool_size=root.pool_size)


def as_seed_sequence(seed: Any) -> np.random.SeedSequence:
    """``seed`` as a :class:`numpy.random.SeedSequence`.

    An integer >= 0 is the entropy; a ``SeedSequence`` is used as is;
    a :class:`numpy.random.Generator` gives one (128 bits drawn from it, so successive calls
    give different streams); ``None`` fresh entropy from the operating system.
    """
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        return np.random.SeedSequence([int(w) for w in seed.integers(0, 2**32, size=4, dtype=np.uint64)])
    if seed is None:
        return np.random.SeedSequence()
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        return np.random.SeedSequence(check_int(seed, "seed", low=0))
    raise TypeError(("seed: expected an integer >= 0, a SeedSequence or a Generator, "
                     f"got {type(seed).__name__} {seed!r}")[:160])
