"""Benchmark: the ``huge`` preset (10^6 image observations), adjusted and with covariances.

Simulates the block into a folder once (timed), then runs the adjustment
``--runs`` times, each in a fresh process (so the peak memory is that run's
own): read the block, place the fixes and intersect the points
(``prepare``), Levenberg-Marquardt to convergence with the design check
(``adjust``), then the covariances of all points, fixes and calibration
variables (``covariances``). Prints one line per run and the medians.

    python benchmarks/bench_huge.py [--runs 3] [--seed 1] [--preset huge] [--gps-imu-errors white,gauss-markov --tau 20]

Targets (issue: scale): adjustment (prepare + LM) at most 60 s, covariances
at most 30 s more, peak memory at most 6 GiB, on a 2-core machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _runs import emit, medians, repeated


def child(block: str, errors: str, tau: float) -> None:
    from dataclasses import replace

    import numpy as np

    import ads40tri
    from ads40tri.settings import GpsImuErrors
    from ads40tri.solve.covariances import covariances
    from ads40tri.solve.lm import solve

    t0 = time.perf_counter()
    blk = ads40tri.read_block(block)
    blk = replace(blk, settings=replace(blk.settings, gps_imu_errors=GpsImuErrors(errors, (tau,) * 3, (tau,) * 3)))
    t1 = time.perf_counter()
    problem = ads40tri.prepare(blk)
    t2 = time.perf_counter()
    sol = solve(problem)
    t3 = time.perf_counter()
    cov = covariances(problem, sol)
    t4 = time.perf_counter()
    emit({
        "read_s": t1 - t0, "prepare_s": t2 - t1, "lm_s": t3 - t2, "adjust_s": t3 - t1, "covariances_s": t4 - t3,
        "iterations": len(sol.iterations), "converged": sol.converged, "sigma0": sol.sigma0,
        "observations": len(blk.observations), "points": blk.n_points, "fixes": problem.n_fixes,
        "points_with_sigmas": int(np.all(np.einsum("nii->ni", cov.points) > 0, axis=1).sum()),
    })


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--preset", default="huge")
    p.add_argument("--gps-imu-errors", default="white", help="white, gauss-markov (with --tau) or both, comma-separated")
    p.add_argument("--tau", type=float, default=20.0, help="gauss-markov: correlation time of GPS and IMU, seconds")
    p.add_argument("--child", nargs=3, metavar=("BLOCK", "ERRORS", "TAU"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(args.child[0], args.child[1], float(args.child[2]))
        return
    import ads40tri

    with tempfile.TemporaryDirectory() as tmp:
        block = Path(tmp) / args.preset
        t0 = time.perf_counter()
        blk, _ = ads40tri.simulate(ads40tri.preset(args.preset, seed=args.seed))
        t1 = time.perf_counter()
        block.mkdir()
        ads40tri.write_block(blk, block)
        t2 = time.perf_counter()
        print(f"simulated preset {args.preset!r} in {t1 - t0:.1f} s (written in {t2 - t1:.1f} s): "
              f"{len(blk.observations)} image observations, {blk.n_points} points", flush=True)
        del blk
        for errors in args.gps_imu_errors.split(","):  # each model on the same block files
            print(f"GPS/IMU errors {errors}" + (f", tau {args.tau:g} s" if errors == "gauss-markov" else ""), flush=True)
            runs = repeated(__file__, args.runs, lambda i, e=errors: (block, e, args.tau), lambda r: (
                f"read {r['read_s']:.1f} s, adjust {r['adjust_s']:.1f} s (prepare {r['prepare_s']:.1f}, "
                f"LM {r['lm_s']:.1f}, {r['iterations']} iterations, converged {r['converged']}), "
                f"covariances {r['covariances_s']:.1f} s ({r['points_with_sigmas']} of {r['points']} points), "
                f"sigma0 {r['sigma0']:.4f}, {r['fixes']} fixes, peak {r['peak_rss_gib']:.2f} GiB"))
            med = medians(runs, ("read_s", "adjust_s", "covariances_s", "peak_rss_gib"))
            print(f"median of {len(runs)}: adjust {med['adjust_s']:.1f} s (target 60), covariances "
                  f"{med['covariances_s']:.1f} s (target 30), peak memory {med['peak_rss_gib']:.2f} GiB (target 6); "
                  f"reading the block files {med['read_s']:.1f} s", flush=True)


if __name__ == "__main__":
    main()
