"""Recovery of the sigma and correlation time of simulated Gauss-Markov GPS/IMU errors by the adjustment's own estimate.

For each seed of a preset: simulate with Gauss-Markov GPS/IMU errors of
correlation time ``--tau`` (GPS and IMU alike), then estimate per group
(GPS, IMU) the sigma factor and the correlation time as ``adjust
--gps-imu-errors gauss-markov --estimate-tau`` does
(:func:`ads40tri.quality.markov_fit.fit`: restricted maximum likelihood with
the log-determinants, precision from its curvature), then tests per group
``tau -> 0`` (:mod:`ads40tri.quality.markov_select`): a group selected white
prints tau 0 with its gain and the critical value (and counts as not
recovered); a group kept prints its gain.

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
tell whether a setting can hold 18 of 20. Then per group on how many seeds
Gauss-Markov was selected, and the counts of the estimate with both groups
correlated, before the selection.

    python benchmarks/markov_recovery.py [--preset demo] [--seeds 20] [--tau 10] [--at-fixes] [--fix-interval 2]
        [--set strip_length_m=12000 ...]
    python benchmarks/markov_recovery.py --tau 10 --pool part1.txt part2.txt   # seeds run in parts, pooled
"""

from __future__ import annotations

import argparse
import json
import re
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


SEED_LINE = re.compile(r"seed +(\d+): (.*)")
GROUP_PART = re.compile(r"(gps|imu) tau +([\d.]+) s(?: sd\(log\) ([\d.]+|nan) z [^,]+| \(lower bound\)| \(white[^)]*\)), "
                        r"sigma x ([\d.]+)"
                        r"(?: sd ([\d.]+))?")


def parse_seed_lines(text: str) -> dict[int, dict[str, tuple[float, float, float, float]]]:
    """The per-seed estimates of printed ``seed N: ...`` lines: per group ``(tau, sd(log tau), factor, sd)``.

    NaN where not determined (tau at its lower bound, no curvature).
    """
    out: dict[int, dict[str, tuple[float, float, float, float]]] = {}
    for line in text.splitlines():
        m = SEED_LINE.match(line.strip())
        if not m:
            continue
        rec = {}
        for g, tau, sd_log, fac, fsd in GROUP_PART.findall(m.group(2)):
            rec[g] = (float(tau), float(sd_log) if sd_log else float("nan"), float(fac),
                      float(fsd) if fsd else float("nan"))
        if set(rec) == set(GROUPS):
            out[int(m.group(1))] = rec
    return out


def _sd(x: np.ndarray) -> float:
    return float(x.std(ddof=1)) if x.size > 1 else float("nan")


def summary(records: list[dict[str, tuple[float, float, float, float]]], true_tau: float) -> list[str]:
    """Pooled lines: seeds within 30% (tau) and 15% (sigma), the number expected from the reported sds, the
    medians and the z-scores (log tau, sigma factor: mean and sd)."""
    lines = []
    for g in GROUPS:
        tau, sd_log, fac, fsd = (np.array([r[g][i] for r in records]) for i in range(4))
        ok = np.isfinite(sd_log)
        line = f"  {g}: "
        if true_tau > 0:
            n_tau = int(np.sum(np.abs(tau / true_tau - 1) <= 0.3))
            e_tau = sum(within_probability(np.log(1.3), np.log(0.7), v) for v in sd_log[ok])
            z = np.log(tau[ok] / true_tau) / sd_log[ok]
            line += (f"tau within 30% on {n_tau} of {len(records)} (expected from the sds {e_tau:.1f}), "
                     f"tau / truth median {np.median(tau / true_tau):.2f} [{tau.min() / true_tau:.2f}, "
                     f"{tau.max() / true_tau:.2f}], z of log tau mean {z.mean():+.2f} sd {_sd(z):.2f}; ")
        else:
            line += f"tau median {np.median(tau):.2f} s [{tau.min():.2f}, {tau.max():.2f}], at the lower bound on " \
                    f"{int(np.sum(~ok))} of {len(records)}; "
        okf = np.isfinite(fsd)
        n_f = int(np.sum(np.abs(fac - 1) <= 0.15))
        e_f = sum(within_probability(0.15, -0.15, v) for v in fsd[okf])
        zf = (fac[okf] - 1) / fsd[okf]
        line += (f"sigma within 15% on {n_f} (expected {e_f:.1f}), factor mean {fac.mean():.3f}, "
                 f"z mean {zf.mean():+.2f} sd {_sd(zf):.2f}")
        lines.append(line)
    return lines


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
    p.add_argument("--pool", nargs="+", metavar="FILE",
                   help="pool the seed lines of earlier runs' outputs (seeds run in parts) instead of running; --tau the truth")
    args = p.parse_args()
    if args.pool:
        pooled: dict[int, dict[str, tuple[float, float, float, float]]] = {}
        for name in args.pool:
            with open(name, encoding="utf-8") as fh:
                pooled.update(parse_seed_lines(fh.read()))
        print(f"pooled {len(pooled)} seeds ({', '.join(str(k) for k in sorted(pooled))}), true tau {args.tau:g} s")
        print("\n".join(summary([pooled[k] for k in sorted(pooled)], args.tau)))
        return
    over = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    records = []
    before: dict[str, list[tuple[float, float]]] = {g: [] for g in GROUPS}  # the estimate with both correlated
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
        rec = {}
        for g in GROUPS:
            tau, fac, fsd = f.tau_s[g], f.sigma_factor[g], f.sigma_factor_sd[g]
            iv = f.tau_interval_s[g]
            test = f.tau_test[g]
            sd_log = (np.log(iv[1]) - np.log(iv[0])) / (2 * 1.959964) if iv else float("nan")
            z = np.log(tau / args.tau) / sd_log if args.tau > 0 and iv else float("nan")
            rec[g] = (tau, sd_log, fac, fsd if fsd is not None else float("nan"))
            before[g].append(f.correlated_estimate[g])
            if f.model[g] == "white":
                prec = (f" (white, gain {test.gain:.1f} < {test.critical_value:.2f}, estimate "
                        f"{f.correlated_estimate[g][1]:.2f} s)" if test is not None else " (white)")
            else:
                prec = " (lower bound)" if f.at_lower_bound[g] else f" sd(log) {sd_log:.2f} z {z:+.2f}"
            parts.append(f"{g} tau {tau:7.2f} s" + prec + f", sigma x {fac:.3f}" + (f" sd {fsd:.3f}" if fsd is not None else "")
                         + (f", gain {test.gain:.1f}" if test is not None and test.correlated else ""))
        records.append(rec)
        gain = f.correlated_minus_2_log_likelihood - f.white_minus_2_log_likelihood
        print(f"seed {seed:2d}: " + "; ".join(parts) + f"; -2logL gm-white {gain:+.1f}; {f.evaluations} adjustments, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    print(f"{args.preset} {over or ''}, true tau {args.tau:g} s, {'at the fixes' if args.at_fixes else '100 Hz'}, fixes every "
          f"{args.fix_interval:g} s, {args.seeds} seeds:")
    print("\n".join(summary(records, args.tau)))
    for g in GROUPS:
        kept = sum(r[g][0] > 0 for r in records)
        line = f"  {g}: Gauss-Markov selected on {kept} of {len(records)}"
        if args.tau > 0:
            tau, fac = (np.array([b[i] for b in before[g]]) for i in (1, 0))
            line += (f"; the estimate with both correlated (before the selection): tau within 30% on "
                     f"{int(np.sum(np.abs(tau / args.tau - 1) <= 0.3))}, sigma within 15% on "
                     f"{int(np.sum(np.abs(fac - 1) <= 0.15))}")
        print(line)


if __name__ == "__main__":
    main()
