"""QoS profiles as ROS 2 nodes expect them, as plain values (cyclonedds loads only in :meth:`QosProfile.to_dds`).

* :data:`DEFAULT` - ROS 2's default for topics (``rmw_qos_profile_default``): reliable,
  volatile, keep-last 10. ``/cmd_vel``, ``/tf``, the REP-155 id lists and matches.
* :data:`SENSOR_DATA` - ``rmw_qos_profile_sensor_data``: best-effort, volatile, keep-last 5.
  High-rate perception streams (face regions) and the ``/odom`` subscription: a best-effort
  reader matches a base's reliable *and* best-effort odometry writers.
* :data:`LATCHED` - "latched" state: reliable, transient-local, keep-last 1, so a late
  subscriber with a transient-local reader gets the last sample (``/gazesel/selection``).

Every profile asks for plain CDR (XCDR1, encapsulation ``CDR_LE``), which is what the
ROS 2 middlewares put on the wire.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .._validate import check_int

__all__ = ["QosProfile", "DEFAULT", "SENSOR_DATA", "LATCHED"]


@dataclass(frozen=True)
class QosProfile:
    """``reliability`` ``"reliable"``/``"best_effort"``, ``durability`` ``"volatile"``/``"transient_local"``,
    keep-last ``depth`` samples."""

    reliability: str = "reliable"
    durability: str = "volatile"
    depth: int = 10

    def __post_init__(self) -> None:
        if self.reliability not in ("reliable", "best_effort"):
            raise ValueError(f"reliability: expected 'reliable' or 'best_effort', got {self.reliability!r}")
        if self.durability not in ("volatile", "transient_local"):
            raise ValueError(f"durability: expected 'volatile' or 'transient_local', got {self.durability!r}")
        object.__setattr__(self, "depth", check_int(self.depth, "depth", 1, 10000))

    def to_dds(self) -> Any:
        """The ``cyclonedds.core.Qos`` of this profile (needs the ``ros2`` extra)."""
        from cyclonedds.core import Policy, Qos

        reliability = (Policy.Reliability.Reliable(max_blocking_time=100_000_000)  # 100 ms, in ns, as ROS 2
                       if self.reliability == "reliable" else Policy.Reliability.BestEffort)
        durability = Policy.Durability.Volatile if self.durability == "volatile" else Policy.Durability.TransientLocal
        return Qos(reliability, durability, Policy.History.KeepLast(self.depth),
                   Policy.DataRepresentation(use_cdrv0_representation=True))


DEFAULT = QosProfile("reliable", "volatile", 10)
SENSOR_DATA = QosProfile("best_effort", "volatile", 5)
LATCHED = QosProfile("reliable", "transient_local", 1)
