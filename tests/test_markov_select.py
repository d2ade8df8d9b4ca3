"""The per-group test of tau -> 0 after the Gauss-Markov estimate (ads40tri.quality.markov_select) and its report."""

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

import ads40tri
from ads40tri.errors import SettingsError
from ads40tri.io.block_files import read_block, write_block
from ads40tri.quality import markov_fit
from ads40tri.quality.markov_select import backward_elimination, critical_value
from ads40tri.settings import GpsImuErrors
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem

# independent errors on a block too short to hold a GPS correlation time: the correlated estimate's GPS tau is 37 s
# (fixes 8 s apart), its likelihood flat
WHITE_BLOCK = dict(seed=4, ideal=True, strip_length_m=1500.0, tie_across=4, n_check=2)
# Gauss-Markov errors of tau 10 s at fixes 5 s apart, both groups about 0.5 m on the ground: both seen
MARKOV_TAU_S = 10.0
MARKOV_BLOCK = dict(seed=1, ideal=True, trajectory_errors="gauss-markov", gps_tau_s=MARKOV_TAU_S, imu_tau_s=MARKOV_TAU_S,
                    ideal_fix_interval_s=5.0, ground_speed_m_s=25.0, pitch_deg=0.3, gps_sigma_m=(0.5, 0.5, 0.8),
                    imu_sigma_deg=(0.01, 0.01, 0.0175), strip_length_m=2000.0, tie_across=4, n_check=2)
ESTIMATE = GpsImuErrors("gauss-markov", (20.0,) * 3, (20.0,) * 3, estimate=True)


def estimating(block):
    return build_problem(replace(block, settings=replace(block.settings, gps_imu_errors=ESTIMATE)))


@pytest.fixture(scope="module")
def white_fit():
    block, _ = ads40tri.simulate(ads40tri.preset("small", **WHITE_BLOCK))
    return block, markov_fit.fit(estimating(block))


@pytest.fixture(scope="module")
def markov_fit_result():
    block, _ = ads40tri.simulate(ads40tri.preset("small", **MARKOV_BLOCK))
    problem = estimating(block)
    return problem, markov_fit.fit(problem)


def test_the_critical_value_is_that_of_the_boundary_mixture():
    """Drawn from the 50:50 mixture of chi2(0) and chi2(1) (max(z, 0)^2): 5% above 2.71, within a 99.9% band."""
    assert critical_value(0.05) == pytest.approx(2.705543, abs=1e-6)
    n = 200_000
    z = np.random.default_rng(5).normal(size=n)
    above = int(np.sum(np.maximum(z, 0.0) ** 2 > critical_value(0.05)))
    lo, hi = stats.binom.ppf([0.0005, 0.9995], n, 0.05)
    assert lo <= above <= hi
    with pytest.raises(SettingsError, match=r"\(0, 0\.5\)"):
        critical_value(0.5)


def test_backward_elimination_drops_the_weakest_group_then_tests_the_other_against_both_white():
    values = {frozenset({"gps", "imu"}): 100.0, frozenset({"imu"}): 101.0, frozenset({"gps"}): 130.0,
              frozenset(): 102.0}
    calls = []

    def minimum(model):
        calls.append(model)
        return values[model]

    s = backward_elimination(("gps", "imu"), minimum, 0.05)
    assert s.correlated == frozenset()  # gps: 1.0 < 2.71, dropped; then imu against both white: 1.0, dropped
    assert s.tests["gps"].gain == pytest.approx(1.0) and s.tests["gps"].others_correlated == ("imu",)
    assert s.tests["imu"].gain == pytest.approx(1.0) and s.tests["imu"].others_correlated == ()
    assert not s.tests["gps"].correlated and not s.tests["imu"].correlated
    assert len(calls) == 4 and set(calls) == set(values)  # each model fitted once


def test_backward_elimination_keeps_a_group_significant_once_the_other_is_white():
    values = {frozenset({"gps", "imu"}): 100.0, frozenset({"imu"}): 101.0, frozenset({"gps"}): 130.0,
              frozenset(): 140.0}
    s = backward_elimination(("gps", "imu"), values.__getitem__, 0.05)
    assert s.correlated == frozenset({"imu"})
    assert not s.tests["gps"].correlated and s.tests["imu"].correlated
    assert s.tests["imu"].gain == pytest.approx(39.0) and s.tests["imu"].others_correlated == ()
    both = backward_elimination(("gps", "imu"), {**values, frozenset({"imu"}): 110.0}.__getitem__, 0.05)
    assert both.correlated == frozenset({"gps", "imu"}) and both.tests["gps"].gain == pytest.approx(10.0)


def test_the_test_takes_independent_errors_with_a_flat_likelihood_as_white(white_fit):
    block, f = white_fit
    assert f.correlated_estimate["gps"][1] > 8.0  # the correlated estimate's tau longer than the fix interval
    crit = critical_value(0.05)
    for g in markov_fit.GROUPS:
        assert f.model[g] == "white" and f.tau_s[g] == 0.0 and f.tau_interval_s[g] is None and f.tau_sd_s(g) is None
        assert f.tau_test[g] is not None and f.tau_test[g].gain < crit and f.tau_test[g].critical_value == crit
    assert f.correlated_minus_2_log_likelihood <= f.minus_2_log_likelihood + 1e-6
    applied = f.apply(block)
    assert applied.settings.gps_imu_errors.gps_tau_s == (0.0,) * 3 == applied.settings.gps_imu_errors.imu_tau_s
    # the adjustment with the selection is the white model's with the re-fitted sigmas
    white = replace(block, settings=replace(applied.settings, gps_imu_errors=GpsImuErrors()))
    a, b = solve(build_problem(applied)), solve(build_problem(white))
    assert np.allclose(a.state.points_m, b.state.points_m, rtol=0, atol=1e-9)
    assert a.sigma0 == pytest.approx(b.sigma0, rel=1e-9)


def test_the_test_keeps_gauss_markov_for_strong_correlated_errors(markov_fit_result):
    """tau within 4 of its sigmas of the truth: the limit sqrt(tau g / 3 T) of errors seen exactly (g = 3.4 at
    dt = tau / 2), times 1.3 for what the images see (docs/model.md, what the data can tell)."""
    problem, f = markov_fit_result
    t = problem.fix_time_s
    total_s = float(np.sum(np.diff(t)[problem.fix_local[1:] != 0]))
    x = 5.0 / MARKOV_TAU_S
    sd_log = 1.3 * np.sqrt(MARKOV_TAU_S * (np.exp(2 * x) - 1) / x / (3 * total_s))
    for g in markov_fit.GROUPS:
        assert f.model[g] == "gauss-markov" and f.tau_test[g].correlated
        assert f.tau_test[g].gain > 2 * critical_value(0.05)
        assert abs(np.log(f.tau_s[g] / MARKOV_TAU_S)) < 4 * sd_log
        assert (f.sigma_factor[g], f.tau_s[g]) == f.correlated_estimate[g]
        assert f.tau_interval_s[g] is not None
    assert f.minus_2_log_likelihood == f.correlated_minus_2_log_likelihood


@pytest.mark.parametrize("size", [0, 0.0, 0.5, 0.7, -0.05, float("nan"), True, "0.05", None])
def test_the_size_of_the_test_is_validated(size):
    with pytest.raises(SettingsError, match="tau_test_size"):
        GpsImuErrors("gauss-markov", estimate=True, tau_test_size=size)


def test_the_size_of_the_test_is_a_block_setting(tmp_path):
    assert GpsImuErrors().tau_test_size == 0.05
    assert GpsImuErrors(tau_test_size=np.float64(0.01)).tau_test_size == 0.01
    block, _ = ads40tri.simulate(ads40tri.preset("small", **WHITE_BLOCK))
    errs = GpsImuErrors("gauss-markov", estimate=True, tau_test_size=0.01)
    (tmp_path / "b").mkdir()
    write_block(replace(block, settings=replace(block.settings, gps_imu_errors=errs)), tmp_path / "b")
    data = json.loads((tmp_path / "b" / "block.json").read_text())
    assert data["gps_imu_errors"]["tau_test_size"] == 0.01
    assert read_block(tmp_path / "b").settings.gps_imu_errors.tau_test_size == 0.01
    data["gps_imu_errors"]["tau_test_size"] = 0.6
    (tmp_path / "b" / "block.json").write_text(json.dumps(data))
    with pytest.raises(SettingsError, match="tau_test_size"):
        read_block(tmp_path / "b")


def test_the_summary_console_and_report_say_which_model_was_selected(simulated_block, run_cli, tmp_path):
    block = simulated_block("small", **WHITE_BLOCK)
    res = tmp_path / "r"
    r = run_cli(["adjust", block, "-o", res, "--gps-imu-errors", "gauss-markov", "--estimate-tau"])
    assert r.code == 0
    summary = json.loads((res / "summary.json").read_text())
    est = summary["gps_imu_errors_estimated"]
    for g in ("gps", "imu"):
        e = est[g]
        assert e["model"] == "white" and e["tau_s"] == 0.0 and e["tau_sd_s"] is None and e["tau_interval_95_s"] is None
        assert set(e["tau_test"]) == {"gain", "critical_value", "size", "others_correlated", "correlated"}
        assert e["tau_test"]["critical_value"] == pytest.approx(2.7055, abs=1e-4) and e["tau_test"]["size"] == 0.05
        assert e["tau_test"]["gain"] < e["tau_test"]["critical_value"] and not e["tau_test"]["correlated"]
        assert e["correlated_estimate"]["tau_s"] > 0
    assert est["_meta"]["critical_value"] == pytest.approx(2.7055, abs=1e-4)
    assert summary["settings"]["gps_imu_errors"]["gps_tau_s"] == [0.0, 0.0, 0.0]  # adjusted with the selection
    gps_gain = est["gps"]["tau_test"]["gain"]
    assert "GPS sigma x" in r.err and "white: tau -> 0 not rejected" in r.err and f"{gps_gain:.1f} < 2.71" in r.err
    assert run_cli(["report", res]).code == 0
    text = (res / "report.txt").read_text()
    assert "critical value" in text and "white (not estimated)" in text
