"""Simulated experiments: the paper's section IV-E with only the camera simulated.

* :mod:`gazesel.sim.world` — :class:`Person`, :class:`GazeChange` (a person's gaze over
  time), :class:`Scenario`, :func:`paper_scenarios`, :func:`visible`;
* :mod:`gazesel.sim.sensor` — the camera's sensor model and its noise presets
  (:data:`PAPER_NOISE`, :data:`MEASURED_NOISE`);
* :mod:`gazesel.sim.delay` — :class:`NamingDelay`: the measured time a real perception takes
  to report a face that came into view and to give it a first identity observation, which the
  sensor draws per sighting (:data:`GAZESEL_DELAY`, :data:`PAPER_DELAY`, :data:`NO_DELAY`;
  :func:`gazesel.sim.run` uses the method's, :func:`~gazesel.sim.delay.delay_for`);
* :mod:`gazesel.sim.perception` — :class:`SensorPerception`: the sensor model's
  observations as a robot's perception (the seam where a real robot has its camera);
* :mod:`gazesel.sim.run` — :func:`run` one experiment: every robot is the real
  :class:`~gazesel.robot.loop.RobotLoop` composed by a :class:`gazesel.methods.Method`
  (default :data:`gazesel.methods.GAZESEL`), with a real fleet transport and selection server;
  :func:`count_flicker` and :func:`switch_latency` measure a selection over time;
* :mod:`gazesel.sim.streams` — where a trial's noise comes from (its seed and scenario,
  never the method: :func:`~gazesel.sim.streams.trial_seed`);
* :mod:`gazesel.sim.stats` — Wilson intervals, the exact sign test on paired trials and the
  dispersion of per-seed success counts;
* :mod:`gazesel.sim.plot` — matplotlib figures (imported on use; the ``sim`` extra).
"""

from __future__ import annotations

from .delay import DELAY_PRESETS, GAZESEL_DELAY, NO_DELAY, PAPER_DELAY, NamingDelay, delay_for, get_delay
from .perception import SensorPerception
from .run import Outcome, Trace, count_flicker, run, switch_latency
from .sensor import MEASURED_NOISE, NOISE_PRESETS, PAPER_NOISE, NoiseModel, Observation, SensorModel, get_noise
from .world import GazeChange, Person, Scenario, paper_scenarios, visible

__all__ = [
    "NamingDelay",
    "NO_DELAY",
    "GAZESEL_DELAY",
    "PAPER_DELAY",
    "DELAY_PRESETS",
    "delay_for",
    "get_delay",
    "MEASURED_NOISE",
    "NOISE_PRESETS",
    "PAPER_NOISE",
    "NoiseModel",
    "Observation",
    "SensorModel",
    "get_noise",
    "GazeChange",
    "Person",
    "Scenario",
    "paper_scenarios",
    "visible",
    "SensorPerception",
    "Outcome",
    "Trace",
    "run",
    "count_flicker",
    "switch_latency",
]

