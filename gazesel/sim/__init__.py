"""Simulated experiments: the paper's section IV-E with only the camera simulated.

* :mod:`gazesel.sim.world` — :class:`Person`, :class:`Scenario`, :func:`paper_scenarios`,
  :func:`visible`;
* :mod:`gazesel.sim.sensor` — the camera's sensor model and its noise presets
  (:data:`PAPER`, :data:`MEASURED`);
* :mod:`gazesel.sim.run` — :func:`run` one experiment with gazesel's real tracker,
  scoring, fleet transport, selection server and approach controller;
* :mod:`gazesel.sim.streams` — where a trial's noise comes from (its seed and scenario,
  never the method: :func:`~gazesel.sim.streams.trial_seed`);
* :mod:`gazesel.sim.stats` — Wilson intervals, the exact sign test on paired trials and the
  dispersion of per-seed success counts;
* :mod:`gazesel.sim.plot` — matplotlib figures (imported on use; the ``sim`` extra).
"""

from __future__ import annotations

from .sensor import MEASURED, NOISE_PRESETS, PAPER, NoiseModel, Observation, SensorModel, get_noise
from .world import Person, Scenario, paper_scenarios, visible
from .run import GAZESEL_METHOD, METHODS, PAPER_METHOD, Method, Outcome, Trace, run

__all__ = [
    "MEASURED",
    "NOISE_PRESETS",
    "PAPER",
    "NoiseModel",
    "Observation",
    "SensorModel",
    "get_noise",
    "Person",
    "Scenario",
    "paper_scenarios",
    "visible",
    "Method",
    "PAPER_METHOD",
    "GAZESEL_METHOD",
    "Outcome",
    "Trace",
    "METHODS",
    "run",
]

