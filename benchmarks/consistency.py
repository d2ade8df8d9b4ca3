"""Consistency of the reported precision with the true errors, over many seeds, for white and correlated GPS/IMU errors.

For each seed of a preset: simulate once, then adjust with each GPS/IMU error
model (``white``, and ``gauss-markov`` with each correlation time of
``--taus``, the same for GPS and IMU), take the check points' errors against
truth and their joint covariance (from the a priori stochastic model, or
scaled by sigma0^2 with ``--scaled``), and accumulate ``e^T Sigma^-1 e``.
Prints per model the sum with its two-sided 95% chi-square band, the mean of
(error / sigma)^2 per coordinate, the check points' RMSE per coordinate,
sigma0, and the correlation time picked per seed by the restricted
likelihood over the grid (:func:`ads40tri.quality.markov_fit.restricted_likelihood`;
``--taus`` is the grid). ``--estimate`` adds the model with the sigma and
correlation time of each group estimated (``adjust --estimate-tau``) and
prints the estimates' spread over the seeds.

    python benchmarks/consistency.py [--seeds 20] [--preset small] [--ideal] [--taus 15,30,60,120,240]
        [--set trajectory_errors=gauss-markov --set gps_tau_s=30 ...] [--scaled] [--estimate]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np
from scipy import stats

import ads40tri
from ads40tri.quality.markov_fit import fit, restricted_likelihood
from ads40tri.settings import GpsImuErrors
from ads40tri.solve.covariances import covariances
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem


def adjust(block, truth, errors: GpsImuErrors, scale: bool) -> dict:
    problem = build_problem(replace(block, settings=replace(block.settings, gps_imu_errors=errors)))
    estimated = None
    if errors.estimate:  # as adjust --estimate-tau: the fitted sigmas and taus, then the adjustment with them
        estimated = fit(problem)
        problem = build_problem(estimated.apply(problem.block))
    sol = solve(problem)
    cov = covariances(problem, sol, scale_by_sigma0=scale)
    idx = block.control.point[block.control.kind == "check"]
    e = sol.state.points_m[idx] - truth.points_m[idx]
    joint = cov.joint_points(idx)
    return {"chi2": float(e.ravel() @ np.linalg.solve(joint, e.ravel())), "dof": e.size,
            "ratio": (e.ravel() / np.sqrt(np.diag(joint))).reshape(-1, 3) ** 2, "sq": e**2, "sigma0": sol.sigma0,
            "reml": restricted_likelihood(problem, sol), "fit": estimated}


def _value(text: str) -> object:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--preset", default="small")
    p.add_argument("--ideal", action="store_true", help="blocks with --ideal (errors white at the fixes)")
    p.add_argument("--taus", default="15,30,60,120,240", help="correlation times of the gauss-markov runs, seconds")
    p.add_argument("--scaled", action="store_true", help="covariances scaled by sigma0^2 (default: a priori)")
    p.add_argument("--estimate", action="store_true", help="also gauss-markov with sigma and tau estimated per group")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a simulation setting")
    args = p.parse_args()
    taus = [float(t) for t in args.taus.split(",") if t]
    models = [("white", GpsImuErrors())] + [(f"gauss-markov tau {t:g} s", GpsImuErrors("gauss-markov", (t,) * 3, (t,) * 3))
                                            for t in taus]
    if args.estimate:
        models.append(("gauss-markov estimated", GpsImuErrors("gauss-markov", (20.0,) * 3, (20.0,) * 3, estimate=True)))
    over = dict(kv.split("=", 1) for kv in args.set)
    runs: dict[str, list[dict]] = {name: [] for name, _ in models}
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        s = ads40tri.preset(args.preset, seed=seed, ideal=args.ideal, **{k: _value(v) for k, v in over.items()})
        block, truth = ads40tri.simulate(s)
        for name, errors in models:
            runs[name].append(adjust(block, truth, errors, args.scaled))
    reml = np.array([[r["reml"] for r in runs[name]] for name, _ in models])  # (models, seeds)
    searched = len(taus) + 1  # the grid's models (the estimated one has other sigmas: its REML is not comparable)
    best = [models[i][0] for i in np.argmin(reml[1:searched], axis=0) + 1] if taus else []
    print(f"{args.preset}, {args.seeds} seeds from {args.first_seed}, {'ideal' if args.ideal else 'realistic'}, "
          f"covariances {'x sigma0^2' if args.scaled else 'a priori'}, settings {over or 'preset'}")
    for i, (name, _) in enumerate(models):
        rs = runs[name]
        chi2, dof = sum(r["chi2"] for r in rs), sum(r["dof"] for r in rs)
        lo, hi = stats.chi2.ppf([0.025, 0.975], dof)
        ratio = np.concatenate([r["ratio"] for r in rs]).mean(axis=0)
        rmse = np.sqrt(np.concatenate([r["sq"] for r in rs]).mean(axis=0))
        s0 = np.array([r["sigma0"] for r in rs])
        picked = sum(b == name for b in best)
        print(f"{name:24s}: NEES {chi2:7.1f} for {dof} dof, 95% band {lo:.1f}..{hi:.1f} "
              f"({'inside' if lo < chi2 < hi else 'OUTSIDE'}); mean (e/s)^2 x {ratio[0]:.3f} y {ratio[1]:.3f} "
              f"z {ratio[2]:.3f}; RMSE x {rmse[0]:.4f} y {rmse[1]:.4f} z {rmse[2]:.4f} m; sigma0 {s0.mean():.3f}; "
              f"REML {np.mean(reml[i] - reml[0]):+9.2f} vs white, best on {picked} seeds", flush=True)
        fits = [r["fit"] for r in rs if r["fit"] is not None]
        for g in ("gps", "imu") if fits else ():
            t = np.array([f.tau_s[g] for f in fits])
            fa = np.array([f.sigma_factor[g] for f in fits])
            low = sum(f.at_lower_bound[g] for f in fits)
            print(f"{'':24s}  {g} tau median {np.median(t):.2f} s [{t.min():.2f}, {t.max():.2f}], at the lower bound on "
                  f"{low} of {len(fits)}; sigma factor median {np.median(fa):.3f} [{fa.min():.3f}, {fa.max():.3f}]")


if __name__ == "__main__":
    main()
