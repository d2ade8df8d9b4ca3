"""The Gauss-Markov sigmas and correlation times estimated (ads40tri.quality.markov_fit) and the consistency that
``evaluate`` reports (NEES of the check points, z-scores of the calibration)."""

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

import ads40tri
from ads40tri.errors import SettingsError
from ads40tri.quality import markov_fit
from ads40tri.settings import GpsImuErrors
from ads40tri.simulation.truth import calibration_z_scores, nees
from ads40tri.solve.elimination import factor_schur
from ads40tri.solve.layout import Layout
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem
from ads40tri.solve.residuals import evaluate

TINY = dict(strip_length_m=1500.0, tie_across=4, n_check=2)


def with_errors(block, errors):
    return replace(block, settings=replace(block.settings, gps_imu_errors=errors))


@pytest.fixture(scope="module")
def tiny_markov_block():
    s = ads40tri.preset("small", seed=4, ideal=True, trajectory_errors="gauss-markov", gps_tau_s=15.0, imu_tau_s=15.0,
                        ideal_fix_interval_s=3.0, **TINY)
    return ads40tri.simulate(s)


def test_the_likelihood_of_zero_correlation_times_is_the_white_models(tiny_markov_block):
    block, _ = tiny_markov_block
    values = []
    for errors in (GpsImuErrors(), GpsImuErrors("gauss-markov", (0.0,) * 3, (0.0,) * 3)):
        p = build_problem(with_errors(block, errors))
        values.append(markov_fit.restricted_likelihood(p, solve(p)))
    assert values[0] == pytest.approx(values[1], rel=1e-9)


def test_the_log_determinant_of_the_normal_matrix_is_that_of_the_inverted_system(tiny_markov_block):
    """From the Cholesky factor of the reduced matrix: the same as from its inverse and the points' blocks."""
    block, _ = tiny_markov_block
    p = build_problem(with_errors(block, GpsImuErrors("gauss-markov", (15.0,) * 3, (15.0,) * 3)))
    sol = solve(p)
    system = factor_schur(p, evaluate(p, sol.state, True), Layout.of(p))
    inverted = -np.sum(np.linalg.slogdet(system.hpp_inv)[1]) - np.linalg.slogdet(system.s_inv)[1]
    assert markov_fit.log_det_normal_matrix(p, sol) == pytest.approx(inverted, rel=1e-9, abs=1e-6)


def test_the_likelihood_carries_the_log_determinant_of_the_sigmas(tiny_markov_block):
    """The cost alone prefers larger sigmas; with log det C the simulated ones beat twice and half as large."""
    block, _ = tiny_markov_block
    values, costs = {}, {}
    for f in (0.5, 1.0, 2.0):
        p = build_problem(markov_fit.with_parameters(block, f, 15.0, f, 15.0))
        sol = solve(p)
        values[f], costs[f] = markov_fit.restricted_likelihood(p, sol), sol.cost
    assert costs[2.0] < costs[1.0] < costs[0.5]
    assert values[1.0] < values[2.0] and values[1.0] < values[0.5]


def test_the_estimate_is_the_most_likely_of_what_it_searched(tiny_markov_block):
    block, _ = tiny_markov_block
    start = with_errors(block, GpsImuErrors("gauss-markov", (40.0,) * 3, (40.0,) * 3, estimate=True))
    problem = build_problem(start)
    fit = markov_fit.fit(problem)
    p0 = build_problem(start)
    at_start = markov_fit.restricted_likelihood(p0, solve(p0))
    assert fit.correlated_minus_2_log_likelihood <= at_start + 1e-6
    assert fit.correlated_minus_2_log_likelihood <= fit.minus_2_log_likelihood <= fit.white_minus_2_log_likelihood + 1e-6
    lo, hi = markov_fit.tau_bounds(problem)
    for g in markov_fit.GROUPS:
        factor, tau = fit.correlated_estimate[g]
        assert lo <= tau <= hi and 0.1 <= factor <= 10.0 and 0.1 <= fit.sigma_factor[g] <= 10.0
        assert (lo <= fit.tau_s[g] <= hi) if fit.model[g] == "gauss-markov" else fit.tau_s[g] == 0.0
    applied = fit.apply(block).settings
    assert applied.gps_imu_errors.gps_tau_s == (fit.tau_s["gps"],) * 3
    assert applied.stochastic.imu_sigma_deg == pytest.approx(fit.sigma("imu"))
    d = json.loads(json.dumps(fit.as_dict()))
    assert set(d) == {"gps", "imu", "_meta"} and "tau_interval_95_s" in d["imu"]


def test_estimate_needs_the_correlated_model():
    with pytest.raises(SettingsError, match="gauss-markov"):
        GpsImuErrors("white", estimate=True)
    with pytest.raises(SettingsError, match="true or false"):
        GpsImuErrors("gauss-markov", estimate="yes")  # type: ignore[arg-type]


def test_command_line_refuses_estimate_tau_with_white(simulated_block, run_cli, tmp_path):
    block = simulated_block("small", seed=2, **TINY)
    r = run_cli(["adjust", block, "-o", tmp_path / "r", "--gps-imu-errors", "white", "--estimate-tau"])
    assert r.code == 2 and "gauss-markov" in r.err


@pytest.mark.slow
def test_adjust_estimates_sigma_and_tau_within_their_reported_precision(simulated_block, run_cli, tmp_path):
    """Errors drawn at fixes every 2 s as the model has them (tau 20 s): the estimates within 3 reported sigmas."""
    block = simulated_block("small", seed=3, ideal=True, trajectory_errors="gauss-markov", gps_tau_s=20.0,
                            imu_tau_s=20.0, ideal_fix_interval_s=2.0)
    res = tmp_path / "r"
    r = run_cli(["adjust", block, "-o", res, "--gps-imu-errors", "gauss-markov", "--estimate-tau"])
    assert r.code == 0 and "GPS/IMU errors estimated" in r.err
    est = json.loads((res / "summary.json").read_text())["gps_imu_errors_estimated"]
    imu = est["imu"]
    lo, hi = imu["tau_interval_95_s"]
    sd_log = (np.log(hi) - np.log(lo)) / (2 * 1.959964)
    assert abs(np.log(imu["tau_s"] / 20.0)) < 3 * sd_log
    for g in ("gps", "imu"):
        assert abs(est[g]["sigma_factor"] - 1.0) < 3 * est[g]["sigma_factor_sd"]


def test_nees_follows_its_chi_square_band():
    """Errors drawn from a known joint covariance: the NEES of many points inside the 99.9% band of its dof."""
    rng = np.random.default_rng(11)
    n = 200
    a = rng.normal(0, 1, (3 * n, 3 * n)) * 0.02
    cov = a @ a.T / (3 * n) + np.eye(3 * n) * 1e-4
    e = np.linalg.cholesky(cov) @ rng.normal(0, 1, 3 * n)
    sig = np.sqrt(np.diag(cov)).reshape(n, 3)
    r = nees(e.reshape(n, 3), sig, cov)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], 3 * n)
    assert r["dof"] == 3 * n and r["joint"] and lo < r["nees"] < hi
    assert r["band_95"] == pytest.approx(list(stats.chi2.ppf([0.025, 0.975], 3 * n)))
    diag = nees(e.reshape(n, 3), sig, None)
    assert not diag["joint"] and diag["nees"] == pytest.approx(np.sum((e / sig.ravel()) ** 2))


def test_calibration_z_scores_pool_every_parameter_with_a_sigma():
    cal = {"lever_arm_m": {"error": [1, 2, 3], "sigma": [1, 1, 1], "error_over_sigma": [1.0, -2.0, 3.0]},
           "additional_parameters": {"datum": {"shift_m": {"error_over_sigma": [0.5, float("nan")]}}}}
    z = calibration_z_scores(cal)
    assert z["all"] == {"count": 4, "mean_z2": pytest.approx((1 + 4 + 9 + 0.25) / 4), "max_abs_z": 3.0}
    assert z["lever_arm_m"]["count"] == 3 and z["additional_parameters"]["max_abs_z"] == 0.5


def test_evaluate_gives_the_nees_of_the_check_points_in_band(simulated_block, run_cli, tmp_path):
    """Ideal block (errors as the model has them), unscaled covariances: NEES inside the 99.9% band of its dof."""
    block = simulated_block("small", seed=7, ideal=True, datum_error=True, control_layout="corners+middle")
    res = tmp_path / "r"
    assert run_cli(["adjust", block, "-o", res, "--unscaled-covariances", "--datum"]).code == 0
    assert (res / "check_covariance.csv").is_file()
    r = run_cli(["evaluate", res, block / "truth", "--json"])
    ev = r.json()["consistency"]
    c = ev["check_points"]
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], c["dof"])
    assert c["joint"] and c["covariances_scaled_by_sigma0"] is False and lo < c["nees"] < hi
    z = ev["calibration"]["additional_parameters"]
    assert z["count"] == 7 and z["max_abs_z"] < 3.9  # seven z-scores: |z| > 3.9 has probability 7e-4
    assert "NEES" in r.err and "mean z^2" in r.err


def test_ideal_gauss_markov_errors_are_drawn_at_the_fixes():
    """ideal + gauss-markov: the errors at the block's fixes, whose whitened innovations have unit variance."""
    s = ads40tri.preset("small", seed=2, ideal=True, trajectory_errors="gauss-markov", gps_tau_s=20.0, imu_tau_s=10.0,
                        ideal_fix_interval_s=2.0)
    block, truth = ads40tri.simulate(s)
    assert block.settings.fix_spacing.value == 2.0
    z2 = []
    for t, gps, imu in truth.trajectory_errors.values():
        assert np.allclose(np.diff(t), 2.0)
        for e, sigma, tau in ((gps, np.asarray(s.gps_sigma_m), 20.0), (imu, np.radians(s.imu_sigma_deg), 10.0)):
            phi = np.exp(-2.0 / tau)
            z = np.vstack([e[:1], (e[1:] - phi * e[:-1]) / np.sqrt(1 - phi**2)]) / sigma
            z2.append(z.ravel() ** 2)
    z2 = np.concatenate(z2)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], z2.size)
    assert lo < z2.sum() < hi


def test_command_line_refuses_estimate_tau_with_sigmas_per_epoch(simulated_block, run_cli, tmp_path):
    """Estimated sigma factors would not scale the trajectory's own sigmas: refused, naming the columns' meaning."""
    block = simulated_block("small", seed=2, ideal=True, sigma_profile=((0.0, 1.0), (1.0, 3.0)), **TINY)
    r = run_cli(["adjust", block, "-o", tmp_path / "r", "--gps-imu-errors", "gauss-markov", "--estimate-tau"])
    assert r.code == 2 and "sigmas per epoch" in r.err
    assert not (tmp_path / "r").exists()
