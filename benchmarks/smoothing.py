"""Benchmark of gazesel's Kalman track filter against filterpy's, side by side in one run.

    .venv/bin/python benchmarks/smoothing.py            # 3 x 20000 steps per filter and size
    .venv/bin/python benchmarks/smoothing.py --quick    # 3 x 2000

Peers: gazesel's ``KalmanFilterFactory`` filter (per component, numpy only) and
``filterpy.kalman.KalmanFilter`` set up as gazesel's filter used to be: one 2d-state filter
over all ``d`` components (``tests/filterpy_reference.py``, the reference of the tests; needs
the dev extra). Sizes: ``d = 3`` (a track's world face pose ``x, y, yaw``) and ``d = 1`` (its
gaze offset ``theta``), one angular component each, at gazesel's default numbers.

A sample is one frame of a tracked face: ``predict(dt)`` then ``update(z)``, timed with
``time.perf_counter_ns``. The filters are interleaved, every round feeds both the same random
measurements (a face wandering across the +-pi seam, random steps, one frame in ten missed),
the order alternating each round, so that the load of a shared machine falls on both alike.
Each cell gives the mean and the p99 (microseconds per frame) over all samples, the median
beside them. Before anything is timed, the largest difference between the two filters'
estimates and velocities over the same sequences is printed (relative to ``1 + |value|``; angles
compared on the circle). Not a test.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from gazesel.geometry import wrap_angle  # noqa: E402
from gazesel.tracking import SmoothingConfig  # noqa: E402

from filterpy_reference import FilterpyReference  # noqa: E402

SIZES = {3: [False, False, True], 1: [True]}


def _sequence(rng: np.random.Generator, angular: list[bool], n: int) -> tuple[list[float | None], list]:
    flags = np.array(angular)
    start = np.where(flags, math.pi - 0.05, 1.0)
    walk = np.cumsum(rng.normal(0.0, 0.05, (n, len(angular))), axis=0)
    zs = start + walk + rng.normal(0.0, 0.05, (n, len(angular)))
    zs[:, flags] = wrap_angle(zs[:, flags])
    dts: list[float | None] = [None if rng.random() < 0.3 else float(rng.uniform(0.01, 0.1)) for _ in range(n)]
    meas = [None if rng.random() < 0.1 else z for z in zs]
    return dts, meas


def _difference(a, b, flags) -> float:
    d = a.estimate - b.estimate
    d[flags] = wrap_angle(d[flags])
    e = np.max(np.abs(d) / (1.0 + np.abs(b.estimate)))
    v = np.max(np.abs(a.velocity - b.velocity) / (1.0 + np.abs(b.velocity)))
    return float(max(e, v))


def _time(f, dts, meas) -> np.ndarray:
    out = np.empty(len(dts))
    clock = time.perf_counter_ns
    for i, (dt, z) in enumerate(zip(dts, meas, strict=True)):
        t0 = clock()
        f.predict(dt)
        if z is not None:
            f.update(z)
        out[i] = clock() - t0
    return out / 1000.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="2000 steps per round instead of 20000")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    n = 2000 if args.quick else 20000
    config = SmoothingConfig()
    factory = config.factory()
    rng = np.random.default_rng(0)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
          f"{args.rounds} rounds x {n} frames per size")

    print("\nagreement with filterpy (max |difference| / (1 + |value|), estimates and velocities)")
    for d, angular in SIZES.items():
        worst = 0.0
        flags = np.array(angular)
        for _ in range(20):
            dts, meas = _sequence(rng, angular, 500)
            z0 = meas[0] if meas[0] is not None else np.zeros(d)
            ours, ref = factory.create_filter(np.asarray(z0), angular), FilterpyReference(config, z0, angular)
            for dt, z in zip(dts, meas, strict=True):
                ours.predict(dt)
                ref.predict(dt)
                if z is not None:
                    ours.update(z)
                    ref.update(z)
                worst = max(worst, _difference(ours, ref, flags))
        print(f"  d = {d}: {worst:.2e} over 20 sequences of 500 frames")

    print("\nmicroseconds per frame (predict + update)")
    header = f"{'d':>3} {'filter':<10} {'mean':>8} {'p99':>8} {'median':>8} {'max':>9}"
    print(header)
    print("-" * len(header))
    for d, angular in SIZES.items():
        samples: dict[str, list[np.ndarray]] = {"gazesel": [], "filterpy": []}
        for r in range(args.rounds):
            dts, meas = _sequence(rng, angular, n)
            z0 = np.where(angular, 3.0, 1.0)
            build = {
                "gazesel": lambda z0=z0, angular=angular: factory.create_filter(z0, angular),
                "filterpy": lambda z0=z0, angular=angular: FilterpyReference(config, z0, angular),
            }
            order = list(build) if r % 2 == 0 else list(build)[::-1]
            for name in order:
                samples[name].append(_time(build[name](), dts, meas))
        means = {}
        for name, parts in samples.items():
            t = np.concatenate(parts)
            means[name] = t.mean()
            print(f"{d:>3} {name:<10} {t.mean():8.2f} {np.percentile(t, 99):8.2f} {np.median(t):8.2f} {t.max():9.1f}")
        print(f"{'':>3} {'ratio':<10} {means['filterpy'] / means['gazesel']:7.1f}x (filterpy mean / gazesel mean)")


if __name__ == "__main__":
    main()
