"""Recovery of the sigma and correlation time of simulated Gauss-Markov GPS/IMU errors by the adjustment's own estimate.

For each seed of a preset: simulate with Gauss-Markov GPS/IMU errors of
correlation time ``--tau`` (GPS and IMU alike), then estimate per group
(GPS, IMU) the sigma factor and the correlation time as ``adjust
--gps-imu-errors gauss-markov --estimate-tau`` does
(:func:`ads40tri.quality.markov_fit.fit`: restricted maximum likelihood with
the log-determinants, precision from its curvature).

``--at-fixes`` draws the errors at the fixes and linear in between
(``ideal=True, trajectory_errors="gauss-markov"``: the model exactly), at
fixes every ``--fix-interval`` seconds; otherwise at the trajectory's 100 Hz
(no white part) and the adjustment's fixes every ``--fix-interval`` seconds.
``--tau 0 --at-fixes`` is the ``--ideal`` block (white errors at the fixes).

Prints per seed the estimates with their standard deviations and the z-score
of log tau, and pooled how many seeds have tau within 30% and the sigma
factor within 15% of the truth per group, and how many the reported
standard deviations lead one to expect (the sum over the seeds of the
probability of falling within, for an unbiased normal estimate): a few seeds
tell whether a setting can hold 18 of 20.

    python benchmarks/markov_recovery.py [--preset demo] [--seeds 20] [--tau 10] [--at-fixes] [--fix-interval 2]
        [--set strip_length_m=12000 ...]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from math import erf

import numpy as np

import ads40tri
from ads40tri.api import with_fix_spacing
from ads40tri.quality.markov_fit import GROUPS, fit
from ads40tri.settings import GpsImuErrors
from ads40tri.solve.problem import build_problem


def within_probability(upper: float, lower: float, sd: float) -> float:
    """Probability that a normal error of ``sd`` falls within ``[lower, upper]``."""
    return float(0.5 * (erf(upper / (sd * np.sqrt(2))) - erf(lower / (sd * np.sqrt(2)))))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="demo")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--tau", type=float, default=10.0, help="true correlation time, seconds (0: white)")
    p.add_argument("--at-fixes", action="store_true", help="errors drawn at the fixes, linear in between")
    p.add_argument("--fix-interval", type=float, default=2.0, help="fix spacing, seconds (0: the default)")
    p.add_argument("--start-tau", type=float, default=20.0, help="correlation time the search starts from, seconds")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a simulation setting (JSON value)")
    args = p.parse_args()
    over = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    counts = {g: [0, 0] for g in GROUPS}
    ratios: dict[str, list[float]] = {g: [] for g in GROUPS}
    zs: dict[str, list[float]] = {g: [] for g in GROUPS}
    expect = {g: [0.0, 0.0] for g in GROUPS}  # seeds expected within 30% / 15% from the reported sds
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        t0 = time.perf_counter()
        kw = dict(gps_tau_s=args.tau, imu_tau_s=args.tau, trajectory_errors="gauss-markov" if args.tau > 0 else "sinusoids",
                  **over)
        if args.at_fixes:
            s = ads40tri.preset(args.preset, seed=seed, ideal=True, ideal_fix_interval_s=args.fix_interval, **kw)
            block, _ = ads40tri.simulate(s)
        else:
            s = ads40tri.preset(args.preset, seed=seed, gps_white_m=0.0, imu_white_deg=0.0, **kw)
            block, _ = ads40tri.simulate(s)
            if args.fix_interval > 0:
                block = with_fix_spacing(block, args.fix_interval, "seconds", s)
        errs = GpsImuErrors("gauss-markov", (args.start_tau,) * 3, (args.start_tau,) * 3, estimate=True)
        problem = build_problem(replace(block, settings=replace(block.settings, gps_imu_errors=errs)))
        f = fit(problem)
        parts = []
        for g in GROUPS:
            tau, fac, fsd = f.tau_s[g], f.sigma_factor[g], f.sigma_factor_sd[g]
            iv = f.tau_interval_s[g]
            sd_log = (np.log(iv[1]) - np.log(iv[0])) / (2 * 1.959964) if iv else float("nan")
            z = np.log(tau / args.tau) / sd_log if args.tau > 0 and iv else float("nan")
            counts[g][0] += bool(args.tau > 0 and abs(tau / args.tau - 1) <= 0.3)
            counts[g][1] += bool(abs(fac - 1) <= 0.15)
            ratios[g].append(tau / args.tau if args.tau > 0 else tau)
            zs[g].append(z)
            if iv:
                expect[g][0] += within_probability(np.log(1.3), np.log(0.7), sd_log)
            if fsd:
                expect[g][1] += within_probability(0.15, -0.15, fsd)
            parts.append(f"{g} tau {tau:7.2f} s" + (" (lower bound)" if f.at_lower_bound[g] else
                                                     f" sd(log) {sd_log:.2f} z {z:+.2f}")
                         + f", sigma x {fac:.3f}" + (f" sd {fsd:.3f}" if fsd is not None else ""))
        gain = f.minus_2_log_likelihood - f.white_minus_2_log_likelihood
        print(f"seed {seed:2d}: " + "; ".join(parts) + f"; -2logL gm-white {gain:+.1f}; {f.evaluations} adjustments, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    print(f"{args.preset} {over or ''}, true tau {args.tau:g} s, {'at the fixes' if args.at_fixes else '100 Hz'}, fixes every "
          f"{args.fix_interval:g} s, {args.seeds} seeds: " + "; ".join(
              f"{g} tau within 30% on {counts[g][0]}, sigma within 15% on {counts[g][1]}" for g in GROUPS))
    if args.tau > 0:
        print("  expected from the reported sds (estimates unbiased, normal in log tau and in the factor): "
              + "; ".join(f"{g} tau within 30% on {expect[g][0]:.1f}, sigma within 15% on {expect[g][1]:.1f}"
                          for g in GROUPS))
    for g in GROUPS:
        z = np.array(zs[g])
        z = z[np.isfinite(z)]
        print(f"  {g}: tau {'/ truth' if args.tau > 0 else 's'} median {np.median(ratios[g]):.2f} "
              f"[{min(ratios[g]):.2f}, {max(ratios[g]):.2f}]"
              + (f"; z of log tau: mean {z.mean():+.2f}, sd {z.std(ddof=1):.2f} ({z.size})" if z.size > 1 else ""))


if __name__ == "__main__":
    main()
