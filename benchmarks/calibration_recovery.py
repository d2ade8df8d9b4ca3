"""Recovery of a planted datum, strip GPS errors and camera errors, and what they do to the check points.

For each case and seed three adjustments by plain least squares (no
blunder detection): the block without the planted error, the block with it
adjusted without the model, and with the model switched on. Printed per
case, pooled over the seeds:

- the check-point RMSE (3D, metres) of the three, and the ratios
  ``without model / with model`` and ``with model / undisturbed``;
- the estimated parameters against the planted truth: the largest
  ``|error / sigma|``, the fraction within 3 sigma and the mean of
  ``(error / sigma)^2`` (1 for sigmas that describe the errors), on the
  unscaled covariance.

Cases: ``datum`` (7 parameters, ``corners+middle`` control: 6 points),
``strip`` (shift and drift per strip, ``corners+middle``), ``camera``
(``--self-calibration all``: focal length, line offsets, rotations and
bending). ``--errors ideal`` plants GPS/IMU errors white at the fixes, as
the stochastic model assumes; ``real`` the slowly varying ones of the
default simulation (part of them looks like a strip shift and drift).

``--gps-imu-errors gauss-markov --tau 30`` adjusts every block with the
GPS/IMU errors as Gauss-Markov processes of that correlation time (GPS and
IMU alike) instead of white.

The camera case plants every parameter at its prior sigma (the block's
``stochastic``: focal 100 um, line offsets 20 um, rotations 200 urad,
bending 20 um), with random signs (``--camera-truths prior``, the default):
truths of the prior's size, for which sigmas that describe the errors give
a mean z^2 of 1 (the band for truths from the prior applies).
``--camera-truths fixed`` plants the simulator's own magnitudes (focal
30 um, offsets 5-10 um, rotations 20 urad, bending 3 um), well inside the
priors, which pull those estimates towards zero: their expected mean z^2 is
below 1 (about 0.7, printed with its band). ``--set camera_focal_m=...``
overrides either.

    python benchmarks/calibration_recovery.py [--preset demo] [--seeds 1,2,3,4,5] [--cases datum,strip,camera]
                                              [--errors ideal,real] [--control corners+middle]
                                              [--gps-imu-errors white|gauss-markov] [--tau SECONDS]
                                              [--camera-truths prior|fixed] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np

from ads40tri.api import with_switches
from ads40tri.model.addparams import reported
from ads40tri.settings import GpsImuErrors, StochasticModel
from ads40tri.simulation.settings import preset
from ads40tri.simulation.simulate import simulate
from ads40tri.solve import lm
from ads40tri.solve.covariances import covariances as marginal_covariances
from ads40tri.solve.problem import build_problem

CONTROL = "corners+middle"
CASES = {
    "datum": (dict(datum_error=True, control_layout=CONTROL), dict(estimate_datum=True)),
    "strip": (dict(strip_gps_error="shift+drift", control_layout=CONTROL), dict(strip_gps="shift+drift")),
    "camera": (dict(camera_error=True), dict(self_calibration="all")),
}

CAMERA_TRUTHS = ("prior", "fixed")


def camera_truths_at_prior(sto: StochasticModel) -> dict:
    """Simulation settings that plant each camera parameter of ``all`` at its prior sigma in ``sto`` (random signs)."""
    return dict(camera_focal_m=sto.camera_focal_sigma_m, camera_offset_m=(sto.camera_offset_sigma_m,) * 2,
                camera_rotation_rad=sto.camera_rotation_sigma_rad, camera_bending_m=sto.camera_bending_sigma_m)


def planted_settings(case: str, sto: StochasticModel, camera_truths: str = "prior", over: dict | None = None) -> dict:
    """The simulation settings of a case's disturbed block beyond the undisturbed one's (``over`` left out: it wins).

    ``sto`` the stochastic model the adjustment uses (its camera priors); ``camera_truths`` one of
    :data:`CAMERA_TRUTHS`.
    """
    if camera_truths not in CAMERA_TRUTHS:
        raise ValueError(f"camera truths {camera_truths!r}; valid: {', '.join(CAMERA_TRUTHS)}")
    extra = {k: v for k, v in CASES[case][0].items() if k != "control_layout"}
    if case == "camera" and camera_truths == "prior":
        extra = {**camera_truths_at_prior(sto), **extra}
    return {k: v for k, v in extra.items() if k not in (over or {})}


ERRORS = GpsImuErrors()  # the GPS/IMU error model of every adjustment (--gps-imu-errors, --tau)


def _adjust(block, truth, covariances=False):
    p = build_problem(replace(block, settings=replace(block.settings, gps_imu_errors=ERRORS)))
    sol = lm.solve(p)
    cov = marginal_covariances(p, sol, scale_by_sigma0=False) if covariances else None
    chk = block.control.point[block.control.kind == "check"]
    return p, sol, cov, sol.state.points_m[chk] - truth.points_m[chk]


def _truth_vector(case, truth, params):
    if case == "datum":
        d = truth.datum
        return np.concatenate([d.rotation_rad, d.shift_m, [np.log(d.scale)]])
    if case == "strip":
        return np.array([np.r_[truth.strip_gps[n].shift_m, truth.strip_gps[n].drift_m_s]
                         for n in params.strip_names]).ravel()
    return truth.camera_values


def planted_error_law(c, prior_sigma, truth):
    """Covariance ``c`` of the estimates, and the law of their errors for this fixed truth: covariance and mean.

    With a Gaussian prior ``N(0, P)`` on the parameters, ``c`` (the posterior covariance) describes the
    errors of truths drawn from the prior. For one fixed truth ``t`` the errors (linear model) have mean
    ``-c P^-1 t`` (the pull towards the prior) and covariance ``c - c P^-1 c``: the expected ``z^2`` is
    ``1 - (c P^-1 c)_ii / c_ii + (c P^-1 t)_i^2 / c_ii``, below 1 where the truth is smaller than the prior sigma.
    """
    cp = c / prior_sigma[None, :] ** 2
    return c, c - cp @ c, -cp @ truth


def mean_z2_band(laws, draws=4000, seed=0):
    """95% band of the pooled mean ``z^2`` if each seed's errors follow ``N(mean, cov)``, ``z`` over ``sqrt(diag c)``.

    ``laws``: per seed ``(mean, cov, c)``. Monte Carlo over ``draws``; the parameters of a seed are correlated,
    so the band is wider than a chi-square band of independent parameters.
    """
    rng = np.random.default_rng(seed)
    total = np.zeros(draws)
    n = 0
    for mean, cov, c in laws:
        w, v = np.linalg.eigh((cov + cov.T) / 2)
        e = mean + (rng.standard_normal((draws, len(w))) * np.sqrt(np.clip(w, 0, None))) @ v.T
        total += np.sum(e**2 / np.diag(c), axis=1)
        n += len(w)
    return tuple(float(q) for q in np.quantile(total / n, [0.025, 0.975]))


def run_case(name, case, errors, seeds, over=None, camera_truths="prior"):
    planted, model = CASES[case]
    e0, e1, e2, z = [], [], [], []
    fixed: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    sigma0 = []
    for seed in seeds:
        kw = dict(seed=seed, ideal=errors == "ideal", **{k: v for k, v in planted.items() if k == "control_layout"},
                  **(over or {}))
        b0, t0 = simulate(preset(name, **kw))
        b1, t1 = simulate(preset(name, **kw, **planted_settings(case, b0.settings.stochastic, camera_truths, over)))
        e0.append(_adjust(b0, t0)[3])
        e1.append(_adjust(b1, t1)[3])
        p, sol, cov, err = _adjust(with_switches(b1, **model), t1, covariances=True)
        e2.append(err)
        sigma0.append(sol.sigma0)
        est, c = reported(p.params, sol.state.extra, cov.extra)
        truth_vec = _truth_vector(case, t1, p.params)
        z.append((est - truth_vec) / np.sqrt(np.diag(c)))
        fixed.append(planted_error_law(c, p.params.prior_sigmas(p.block.settings.stochastic), truth_vec))
    rmse = [float(np.sqrt(np.mean(np.concatenate(e) ** 2) * 3)) for e in (e0, e1, e2)]
    z = np.concatenate(z)
    expected = float(np.mean(np.concatenate([(np.diag(n) + b**2) / np.diag(c) for c, n, b in fixed])))
    band_prior = mean_z2_band([(np.zeros(len(b)), c, c) for c, _, b in fixed])
    band_fixed = mean_z2_band([(b, n, c) for c, n, b in fixed])
    return {"case": case, "errors": errors, "seeds": len(seeds), "rmse_undisturbed": rmse[0], "rmse_without": rmse[1],
            "rmse_with": rmse[2], "worse_without": rmse[1] / rmse[2], "with_over_undisturbed": rmse[2] / rmse[0],
            "n_parameters": int(z.size), "max_abs_z": float(np.abs(z).max()), "within_3_sigma": float(np.mean(np.abs(z) < 3)),
            "mean_z2": float(np.mean(z**2)), "expected_z2": expected, "band_prior": band_prior,
            "band_fixed": band_fixed, "sigma0_mean": float(np.mean(sigma0))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--cases", default="datum,strip,camera")
    ap.add_argument("--errors", default="ideal,real")
    ap.add_argument("--control", default=CONTROL, help="control layout of the datum and strip cases")
    ap.add_argument("--gps-imu-errors", default="white", help="white or gauss-markov")
    ap.add_argument("--tau", type=float, default=60.0, help="gauss-markov: correlation time, seconds")
    ap.add_argument("--camera-truths", choices=CAMERA_TRUTHS, default="prior",
                    help="camera case: plant the parameters at their prior sigmas, or the simulator's fixed magnitudes")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a simulation setting (JSON value), e.g. camera_focal_m=1e-4")
    args = ap.parse_args()
    over = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    global ERRORS
    ERRORS = GpsImuErrors(args.gps_imu_errors, (args.tau,) * 3, (args.tau,) * 3)
    for case in ("datum", "strip"):
        CASES[case][0]["control_layout"] = args.control
    seeds = [int(s) for s in args.seeds.split(",")]
    print(f"preset {args.preset} {over or ''}, seeds {seeds}, control {args.control} (datum, strip), GPS/IMU errors {ERRORS}, "
          f"camera truths {args.camera_truths}; RMSE 3D of the check points, metres, pooled over the seeds")
    print(f"{'case':<7} {'errors':<6} {'undisturbed':>11} {'no model':>9} {'model':>7} {'no/with':>8} {'with/undist':>11} "
          f"{'params':>6} {'max|z|':>7} {'<3 sigma':>8} {'mean z^2':>8} {'sigma0':>6} {'seconds':>7}  "
          "band if truths from the prior; expected and band for the planted truths")
    for case in args.cases.split(","):
        for errors in args.errors.split(","):
            t = time.perf_counter()
            r = run_case(args.preset, case, errors, seeds, over, args.camera_truths)
            print(f"{case:<7} {errors:<6} {r['rmse_undisturbed']:11.3f} {r['rmse_without']:9.3f} {r['rmse_with']:7.3f} "
                  f"{r['worse_without']:8.2f} {r['with_over_undisturbed']:11.3f} {r['n_parameters']:6d} "
                  f"{r['max_abs_z']:7.2f} {r['within_3_sigma']:8.3f} {r['mean_z2']:8.2f} {r['sigma0_mean']:6.3f} "
                  f"{time.perf_counter() - t:7.1f}  {r['band_prior'][0]:.2f}-{r['band_prior'][1]:.2f}; "
                  f"{r['expected_z2']:.2f} {r['band_fixed'][0]:.2f}-{r['band_fixed'][1]:.2f}", flush=True)


if __name__ == "__main__":
    main()
