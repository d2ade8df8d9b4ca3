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
``--taus`` is the grid, ``--taus ''`` none). ``--estimate`` adds the model with the sigma and
correlation time of each group estimated (``adjust --estimate-tau``) and
prints the estimates' spread over the seeds.

``--per-seed`` prints a line per seed: each model's NEES and 3D check-point RMSE, and with
``--estimate`` per group the estimated tau with its precision (the sd of
log tau from the curvature, none at the short end of the search), the
one-sided 95% upper bound of tau from the likelihood ratio (the tau where
``-2 log L_R``, minimised over that group's sigma factor, rises 2.71 above
the estimate's; the limit of the search if it never does), and the
correlation ``phi = exp(-dt / tau)`` of the errors of neighbouring fixes
``dt`` apart at both (0: the white model), with the sigma factor and its sd;
and ``-2 log L_R`` of the estimate minus that of the white model with the
a priori sigmas (four parameters more).

    python benchmarks/consistency.py [--seeds 20] [--preset small] [--ideal] [--taus 15,30,60,120,240]
        [--set trajectory_errors=gauss-markov --set gps_tau_s=30 ...] [--scaled] [--estimate] [--per-seed]
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from scipy import stats
from scipy.optimize import minimize_scalar

import ads40tri
from ads40tri.quality.markov_fit import GROUPS, MarkovFit, fit, restricted_likelihood, tau_bounds, with_parameters
from ads40tri.settings import GpsImuErrors
from ads40tri.solve.covariances import covariances
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem

RISE_95 = 2.705543  # one-sided 95% of the likelihood ratio: chi2(1) at 0.90 (also the 95% of the mixture at a bound)


def upper_bound(profile: Callable[[float], float], log_start: float, log_limit: float, minimum: float,
                rise: float = RISE_95, step: float = np.log(2.0), tol: float = 0.02) -> float:
    """The log tau above ``log_start`` where ``profile(log tau)`` first rises ``rise`` above ``minimum``.

    Steps of ``step`` upwards, then bisection to ``tol`` (log units); ``log_limit`` if it does not rise so far
    before the limit.
    """
    lo = log_start
    hi = min(lo + step, log_limit)
    while profile(hi) - minimum < rise:
        if hi >= log_limit:
            return log_limit
        lo, hi = hi, min(hi + step, log_limit)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if profile(mid) - minimum < rise:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def tau_upper_bounds(problem, estimated: MarkovFit) -> dict[str, float]:
    """Per group the one-sided 95% upper bound of tau (likelihood ratio, profiled over the group's sigma factor;
    the other group at its estimate), seconds."""
    block = problem.block
    hi = tau_bounds(problem)[1]
    last: list = []

    def value(params: dict[str, tuple[float, float]]) -> float:
        p = build_problem(with_parameters(block, *params["gps"], *params["imu"]))
        sol = solve(p, start=last[-1] if last else None, check=False)
        last[:] = [sol.state]
        return restricted_likelihood(p, sol)

    out = {}
    for g in GROUPS:
        est = {k: (estimated.sigma_factor[k], estimated.tau_s[k]) for k in GROUPS}
        f_hat = np.log(estimated.sigma_factor[g])

        def profile(log_tau: float, g=g, est=est, f_hat=f_hat) -> float:
            def at(log_f: float) -> float:
                return value({**est, g: (float(np.exp(log_f)), float(np.exp(log_tau)))})
            r = minimize_scalar(at, bounds=(max(np.log(0.1), f_hat - 1.5), min(np.log(10.0), f_hat + 1.5)),
                                method="bounded", options={"xatol": 0.01})
            return float(r.fun)

        out[g] = float(np.exp(upper_bound(profile, np.log(estimated.tau_s[g]), np.log(hi),
                                          estimated.minus_2_log_likelihood)))
    return out


def adjust(block, truth, errors: GpsImuErrors, scale: bool, bounds: bool = False) -> dict:
    problem = build_problem(replace(block, settings=replace(block.settings, gps_imu_errors=errors)))
    estimated, upper, dt = None, None, None
    if errors.estimate:  # as adjust --estimate-tau: the fitted sigmas and taus, then the adjustment with them
        estimated = fit(problem)
        if bounds:
            upper = tau_upper_bounds(problem, estimated)
            dt = 10.0 * tau_bounds(problem)[0]  # the shortest fix interval
        problem = build_problem(estimated.apply(problem.block))
    sol = solve(problem)
    cov = covariances(problem, sol, scale_by_sigma0=scale)
    idx = block.control.point[block.control.kind == "check"]
    e = sol.state.points_m[idx] - truth.points_m[idx]
    joint = cov.joint_points(idx)
    return {"chi2": float(e.ravel() @ np.linalg.solve(joint, e.ravel())), "dof": e.size,
            "ratio": (e.ravel() / np.sqrt(np.diag(joint))).reshape(-1, 3) ** 2, "sq": e**2, "sigma0": sol.sigma0,
            "reml": restricted_likelihood(problem, sol), "fit": estimated, "upper": upper,
            "fix_interval": dt}


def seed_line(seed: int, results: dict[str, dict]) -> str:
    """One seed's NEES and 3D check-point RMSE per model and, for the estimated model, its tau per group with their
    precision."""
    parts = [f"NEES {name} {r['chi2']:.1f}" for name, r in results.items()]
    rmse = [f"{np.sqrt(r['sq'].sum(axis=1).mean()):.4f}" for r in results.values()]
    line = (f"seed {seed:2d}: " + ", ".join(parts) + f" for {next(iter(results.values()))['dof']} dof; RMSE 3D "
            + " / ".join(rmse) + " m")
    for r in results.values():
        f, up, dt = r["fit"], r["upper"], r["fix_interval"]
        if f is None or up is None:
            continue
        line += (f"; -2logL_R gm-white {f.minus_2_log_likelihood - f.white_minus_2_log_likelihood:+.1f} "
                 "(the estimate against white with the a priori sigmas)")
        for g in GROUPS:
            tau = f.tau_s[g]
            iv = f.tau_interval_s[g]
            prec = (" (lower bound)" if f.at_lower_bound[g] else
                    f" sd(log) {(np.log(iv[1]) - np.log(iv[0])) / (2 * 1.959964):.2f}" if iv else " sd(log) nan")
            fsd = f.sigma_factor_sd[g]
            line += (f"\n    {g} tau {tau:7.2f} s{prec}, 95% upper {up[g]:7.2f} s; phi at {dt:g} s "
                     f"{np.exp(-dt / tau):.3f} (upper {np.exp(-dt / up[g]):.3f}); sigma x {f.sigma_factor[g]:.3f}"
                     + (f" sd {fsd:.3f}" if fsd is not None else ""))
    return line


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
    p.add_argument("--per-seed", action="store_true",
                   help="a line per seed: NEES per model; with --estimate each group's tau, its precision and upper bound")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a simulation setting")
    args = p.parse_args()
    taus = [float(t) for t in args.taus.split(",") if t]
    models = [("white", GpsImuErrors())] + [(f"gauss-markov tau {t:g} s", GpsImuErrors("gauss-markov", (t,) * 3, (t,) * 3))
                                            for t in taus]
    if args.estimate:
        models.append(("gauss-markov estimated", GpsImuErrors("gauss-markov", (20.0,) * 3, (20.0,) * 3, estimate=True)))
    over = dict(kv.split("=", 1) for kv in args.set)
    runs: dict[str, list[dict]] = {name: [] for name, _ in models}
    print(f"{args.preset}, {args.seeds} seeds from {args.first_seed}, {'ideal' if args.ideal else 'realistic'}, "
          f"covariances {'x sigma0^2' if args.scaled else 'a priori'}, settings {over or 'preset'}", flush=True)
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        s = ads40tri.preset(args.preset, seed=seed, ideal=args.ideal, **{k: _value(v) for k, v in over.items()})
        block, truth = ads40tri.simulate(s)
        for name, errors in models:
            runs[name].append(adjust(block, truth, errors, args.scaled, bounds=args.per_seed))
        if args.per_seed:
            print(seed_line(seed, {name: runs[name][-1] for name, _ in models}), flush=True)
    reml = np.array([[r["reml"] for r in runs[name]] for name, _ in models])  # (models, seeds)
    searched = len(taus) + 1  # the grid's models (the estimated one has other sigmas: its REML is not comparable)
    best = [models[i][0] for i in np.argmin(reml[1:searched], axis=0) + 1] if taus else []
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
            ups = [(r["upper"][g], r["fix_interval"]) for r in rs if r["upper"] is not None]
            if ups:
                up = np.array([u for u, _ in ups])
                phi = np.array([np.exp(-dt / u) for u, dt in ups])
                phi_hat = np.exp(-np.array([dt for _, dt in ups]) / t)
                print(f"{'':24s}    95% upper bound of tau median {np.median(up):.2f} s [{up.min():.2f}, {up.max():.2f}]; "
                      f"phi of neighbouring fixes at the estimate median {np.median(phi_hat):.3f} max {phi_hat.max():.3f}, "
                      f"at the upper bound median {np.median(phi):.3f} max {phi.max():.3f}, below 0.05 on "
                      f"{int(np.sum(phi < 0.05))} of {len(ups)}")


if __name__ == "__main__":
    main()
