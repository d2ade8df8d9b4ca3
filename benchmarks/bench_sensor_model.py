"""Benchmark: ``SensorModel.ground_to_image`` of many points of one strip (target: 10^6 points in 5 s).

``--scene demo``: the points are the ground intersections (``image_to_ground``
on the plane of the mean terrain height) of random rows and columns of the
nadir line of the ``demo`` preset's first strip, under the a priori model
(``SensorModel.from_block``), in the world frame. ``--scene pleiades``: the
real Pleiades 1B scene of ``tests/data/pleiades`` (``dimap_block``: a
40,000-entry look table, Lagrange and cubic-SO(3) trajectory), the points on
the ellipsoidal height 500 m given as latitude, longitude, height
(``crs="EPSG:4979"``, so the conversion is timed too). ``ground_to_image`` of
them is timed (median of ``--repeat`` calls, after one call that tabulates
the strip's poses) and checked against the rows and columns they came from.

    python benchmarks/bench_sensor_model.py [--scene demo|pleiades] [--points 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import ads40tri

TARGET_S = 5.0
PLEIADES = Path(__file__).resolve().parents[1] / "tests" / "data" / "pleiades" / "PHRDIMAP_P1BP--2018122638935449CP.XML"


def scene(name: str, n: int):
    """The model, its line, the image positions drawn, the ground points, their CRS and the image_to_ground time."""
    rng = np.random.default_rng(0)
    if name == "pleiades":
        product = ads40tri.read_dimap(PLEIADES)
        block = ads40tri.dimap_block(product)
        model = ads40tri.SensorModel.from_block(block, block.strips[0].name)
        rows, cols = rng.uniform(1.0, product.rows, n), rng.uniform(1.0, product.cols, n)
        t0 = time.perf_counter()
        points = model.image_to_ground(rows, cols, "P", height=500.0, crs="EPSG:4979")
        return model, "P", rows, cols, points, "EPSG:4979", time.perf_counter() - t0
    block, truth = ads40tri.simulate(ads40tri.preset("demo", seed=1))
    strip = block.strips[0]
    model = ads40tri.SensorModel.from_block(block, strip.name)
    pixels = block.camera.lines[block.camera.line_names.index("N")].pixels
    rows, cols = rng.uniform(0.0, strip.n_rows - 1.0, n), rng.uniform(0.0, pixels - 1.0, n)
    t0 = time.perf_counter()
    points = model.image_to_ground(rows, cols, "N", height=float(np.mean(truth.points_m[:, 2])))
    return model, "N", rows, cols, points, None, time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--points", type=int, default=1_000_000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--scene", choices=("demo", "pleiades"), default="demo")
    args = p.parse_args()
    model, line, rows, cols, points, crs, t_i2g = scene(args.scene, args.points)
    model.ground_to_image(points[:1000], line, crs)  # tabulates the poses once
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        r, c = model.ground_to_image(points, line, crs)
        times.append(time.perf_counter() - t0)
    seen = np.isfinite(r)
    err = max(float(np.max(np.abs(r[seen] - rows[seen]))), float(np.max(np.abs(c[seen] - cols[seen]))))
    median = statistics.median(times)
    verdict = "meets" if median <= TARGET_S else "misses"
    print(f"{args.scene}: ground_to_image of {args.points} points, median of {args.repeat}: {median:.2f} s "
          f"({verdict} the target of {TARGET_S:.0f} s; runs {', '.join(f'{t:.2f}' for t in times)} s); "
          f"{int(seen.sum())} seen, largest round-trip error {err:.1e} px; image_to_ground {t_i2g:.2f} s")


if __name__ == "__main__":
    main()
