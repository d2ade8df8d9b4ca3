"""Benchmark: an adjustment with covariances and factors of the user's own, against the same without them.

Simulates the preset into a folder once, then per number of added factors
and run, in a fresh process: reads and prepares the block, adds height
priors on that many tie points (their true heights; ``PriorFactorPoint3`` with sigmas 100 m,
100 m, 0.1 m, or with ``--factor custom`` a 1-D ``gtsam.CustomFactor`` on the
height, which calls back into Python) and times
``ads40tri.adjust(problem, extra_factors=graph)`` as plain least squares
with the covariances of all points, fixes and calibration variables.
``--dem`` adds instead a ``CustomFactor`` on every chosen point and one
``Vector1`` variable of the user's own (a DEM's vertical offset). Prints one
line per run, then per count the median and its ratio to the median without
added factors (all from this one run of the script; each run adjusts with
every count in turn, so that a change in the machine's load touches all).

    python benchmarks/bench_added_factors.py [--preset large] [--counts 0,100,2000,20000] [--runs 3]
    python benchmarks/bench_added_factors.py --preset huge --counts 0,10000

Targets (issue 16): ``large`` with 100 priors at most 1.5 times the time
without added factors, with 20,000 at most 3 times; ``huge`` with 10,000
at most 2 times.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _runs import emit, medians, run_child

HEIGHT_SIGMA_M = 0.1  # sigma of a height prior, metres
LOOSE_SIGMA_M = 100.0  # sigma of the horizontal part of a PriorFactorPoint3 height prior, metres


def added_graph(problem, count: int, factor: str, dem: bool, true_heights):
    """``count`` height observations (the true heights) of the first tie points (and the DEM offset's initial value)."""
    import gtsam
    import numpy as np

    from ads40tri.model import keys as K

    block = problem.block
    tie = np.setdiff1d(np.arange(block.n_points), block.control.point)[:count]
    heights = true_heights[tie]
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    offset = gtsam.symbol("o", 0)
    if dem:
        values.insert(offset, np.zeros(1))
    for i, z in zip(tie.tolist(), heights.tolist()):
        key = K.point_key(i)
        if factor == "prior" and not dem:
            noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([LOOSE_SIGMA_M, LOOSE_SIGMA_M, HEIGHT_SIGMA_M]))
            target = problem.initial.points_m[i].copy()
            target[2] = z
            graph.add(gtsam.PriorFactorPoint3(key, target, noise))
        else:
            graph.add(height_factor(key, offset if dem else None, z))
    return graph, values


def height_factor(key: int, offset: int | None, z: float):
    """A 1-D CustomFactor ``z_point - offset - z`` (offset: a Vector1 key, or none)."""
    import gtsam
    import numpy as np

    def error(this, values, jacobians):
        p = values.atPoint3(this.keys()[0])
        d = values.atVector(this.keys()[1])[0] if offset is not None else 0.0
        if jacobians is not None:
            jacobians[0] = np.array([[0.0, 0.0, 1.0]])
            if offset is not None:
                jacobians[1] = np.array([[-1.0]])
        return np.array([p[2] - d - z])

    keys = [key] + ([offset] if offset is not None else [])
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, HEIGHT_SIGMA_M), keys, error)


def child(block: str, count: int, factor: str, dem: bool) -> None:
    import numpy as np

    import ads40tri

    problem = ads40tri.prepare(ads40tri.read_block(block))
    with open(Path(block) / "truth" / "points.csv", encoding="utf-8") as fh:
        rows = [line.split(",") for line in fh.read().splitlines()[1:]]
    z = {r[0]: float(r[3]) for r in rows}
    true_heights = np.array([z[p] for p in problem.block.point_ids])
    graph, values = added_graph(problem, count, factor, dem, true_heights)
    plain = ads40tri.QualitySettings(blunder_detection=False)
    t0 = time.perf_counter()
    results = ads40tri.adjust(problem, extra_factors=graph if count else None,
                              extra_values=values if count and dem else None, quality=plain)
    t1 = time.perf_counter()
    sol = results.solution
    emit({"count": count, "adjust_s": t1 - t0, "lm_s": sol.seconds, "covariances_s": t1 - t0 - sol.seconds,
          "iterations": len(sol.iterations), "sigma0": sol.sigma0, "observations": len(problem.block.observations),
          "points": problem.block.n_points})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="large")
    p.add_argument("--counts", default="0,100,2000,20000", help="numbers of added factors, comma-separated")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--factor", choices=("prior", "custom"), default="prior")
    p.add_argument("--dem", action="store_true", help="CustomFactors on the points and a DEM offset variable")
    p.add_argument("--child", nargs=4, metavar=("BLOCK", "COUNT", "FACTOR", "DEM"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(args.child[0], int(args.child[1]), args.child[2], args.child[3] == "1")
        return
    import ads40tri

    counts = [int(c) for c in args.counts.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "block"
        t0 = time.perf_counter()
        block, _ = ads40tri.simulate_to_folder(folder, ads40tri.preset(args.preset, seed=args.seed))
        print(f"{args.preset}: {len(block.observations)} observations, {block.n_points} points, simulated in "
              f"{time.perf_counter() - t0:.1f} s; factor {'dem' if args.dem else args.factor}", flush=True)
        records: dict[int, list[dict]] = {c: [] for c in counts}
        for i in range(args.runs):  # the counts in turn within each run, so that a change of load hits them all
            for count in counts:
                r = run_child(__file__, folder, count, args.factor, int(args.dem))
                records[count].append(r)
                print(f"run {i + 1}: {count} added: adjust {r['adjust_s']:.2f} s (LM {r['lm_s']:.2f} s, covariances "
                      f"{r['covariances_s']:.2f} s), {r['iterations']} iterations, sigma0 {r['sigma0']:.3f}, "
                      f"{r['peak_rss_gib']:.2f} GiB", flush=True)
        table = {c: medians(rs, ["adjust_s", "lm_s", "covariances_s"]) for c, rs in records.items()}
    base = table.get(0, {}).get("adjust_s")
    print(f"medians of {args.runs} runs (adjust with covariances, plain least squares):")
    for count, med in table.items():
        ratio = f", {med['adjust_s'] / base:.2f}x without added factors" if base else ""
        print(f"  {count:>6} added: {med['adjust_s']:.2f} s (LM {med['lm_s']:.2f} s, covariances "
              f"{med['covariances_s']:.2f} s){ratio}")


if __name__ == "__main__":
    main()
