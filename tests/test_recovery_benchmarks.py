"""What the recovery benchmarks predict: the expected z^2 of calibration parameters whose planted truth is fixed
(benchmarks/calibration_recovery.py) and the seeds expected within the tau and sigma limits (markov_recovery.py).

The camera case plants its truths at the prior sigmas by default; the one-sided bound of tau (consistency.py)
is where the profile rises by the given amount.

A linear model with a Gaussian prior: the posterior sigmas describe errors of truths drawn from the prior, and a
fixed truth smaller than the prior sigma gives z^2 below 1 by the amount the benchmark predicts.
"""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

from calibration_recovery import mean_z2_band, planted_error_law, planted_settings
from consistency import upper_bound
from markov_recovery import parse_seed_lines, summary, within_probability

import ads40tri
from ads40tri.api import with_switches
from ads40tri.settings import StochasticModel
from ads40tri.solve.problem import build_problem


def _linear_model(rng, n_params=4, n_obs=12):
    a = rng.standard_normal((n_obs, n_params)) * np.array([0.3, 1.0, 3.0, 0.1])
    prior = np.array([1.0, 0.5, 2.0, 1.0])
    c = np.linalg.inv(a.T @ a + np.diag(prior**-2.0))
    return a, prior, c


def _monte_carlo_z2(rng, a, prior, c, truth, draws=20000):
    t = truth(draws)
    y = t @ a.T + rng.standard_normal((draws, a.shape[0]))
    est = y @ a @ c  # c A^T y (c symmetric), the prior's mean 0
    return np.mean((est - t) ** 2 / np.diag(c), axis=0)


def test_a_fixed_truth_smaller_than_the_prior_gives_the_predicted_z2():
    rng = np.random.default_rng(3)
    a, prior, c = _linear_model(rng)
    truth = 0.3 * prior * np.array([1.0, -1.0, 1.0, -1.0])
    c_out, noise, bias = planted_error_law(c, prior, truth)
    expected = (np.diag(noise) + bias**2) / np.diag(c_out)
    measured = _monte_carlo_z2(rng, a, prior, c, lambda n: np.tile(truth, (n, 1)))
    assert measured == pytest.approx(expected, rel=0.05)
    assert expected.mean() < 0.9  # the prior carries part of these sigmas


def test_truths_drawn_from_the_prior_give_z2_one_and_fall_in_the_band():
    rng = np.random.default_rng(4)
    a, prior, c = _linear_model(rng)
    measured = _monte_carlo_z2(rng, a, prior, c, lambda n: rng.standard_normal((n, prior.size)) * prior)
    assert measured == pytest.approx(np.ones(prior.size), rel=0.05)
    lo, hi = mean_z2_band([(np.zeros(prior.size), c, c)] * 20)
    chi2_half_width = 1.96 * np.sqrt(2.0 / (20 * prior.size))
    assert lo < 1.0 < hi and hi - lo > 0.9 * 2 * chi2_half_width  # not narrower than independent parameters' band


def test_the_probability_within_the_limits_is_the_normal_ones():
    rng = np.random.default_rng(5)
    sd = 0.15
    draws = rng.standard_normal(200000) * sd
    measured = np.mean((draws <= np.log(1.3)) & (draws >= np.log(0.7)))
    assert within_probability(np.log(1.3), np.log(0.7), sd) == pytest.approx(measured, abs=0.003)
    assert within_probability(1.0, -1.0, 1.0) == pytest.approx(0.682689, abs=1e-6)


def test_pooled_seed_lines_count_as_the_run_did():
    text = """seed  3: gps tau   13.50 s sd(log) 0.15 z +2.00, sigma x 1.064 sd 0.058; imu tau    0.80 s (lower bound), \
sigma x 0.800 sd 0.055; -2logL gm-white -287.8; 115 adjustments, 202 s
seed 12: gps tau    9.60 s sd(log) 0.14 z -0.29, sigma x 0.976 sd 0.049; imu tau   10.69 s sd(log) 0.14 z +0.47, \
sigma x 1.047 sd 0.054; -2logL gm-white -314.8; 127 adjustments, 298 s
demo, true tau 10 s ...""".replace("\\\n", "")
    records = parse_seed_lines(text)
    assert sorted(records) == [3, 12]
    undetermined = "seed 4: gps tau 9.00 s sd(log) nan z +nan, sigma x 1.0 sd 0.05; imu tau 0.80 s (lower bound), sigma x 0.9"
    assert np.isnan(parse_seed_lines(undetermined)[4]["gps"][1])  # a seed without a curvature is kept
    assert records[3]["gps"] == (13.5, 0.15, 1.064, 0.058) and np.isnan(records[3]["imu"][1])
    gps, imu = summary([records[3], records[12]], 10.0)
    assert "tau within 30% on 1 of 2" in gps and "sigma within 15% on 2" in gps
    assert "tau within 30% on 1 of 2" in imu and "sigma within 15% on 1 " in imu


def test_the_camera_case_plants_every_parameter_at_its_prior_sigma_by_default():
    sto = StochasticModel(camera_focal_sigma_m=2e-4)  # the priors the adjustment uses, not fixed numbers
    block, truth = ads40tri.simulate(ads40tri.preset("demo", seed=2, **planted_settings("camera", sto)))
    block = with_switches(replace(block, settings=replace(block.settings, stochastic=sto)), self_calibration="all")
    prior = build_problem(block).params.prior_sigmas(sto)[: truth.camera_values.size]
    assert np.abs(truth.camera_values) == pytest.approx(prior, rel=1e-12)
    assert len(set(np.sign(truth.camera_values))) == 2  # random signs
    fixed = planted_settings("camera", sto, "fixed")
    assert fixed == {"camera_error": True}  # the simulator's own magnitudes
    assert planted_settings("camera", sto, over={"camera_focal_m": 1e-5})["camera_rotation_rad"] == 2e-4
    assert "camera_focal_m" not in planted_settings("camera", sto, over={"camera_focal_m": 1e-5})
    assert planted_settings("datum", sto) == {"datum_error": True}


def test_the_upper_bound_is_where_the_profile_rises_by_the_given_amount():
    calls = []

    def profile(x):  # -2 log L of a normal estimate of log tau: 1.5 with sd 0.4
        calls.append(x)
        return ((x - 1.5) / 0.4) ** 2

    up = upper_bound(profile, 1.5, 10.0, 0.0, rise=2.705543, tol=1e-4)
    assert up == pytest.approx(1.5 + 0.4 * 1.644854, abs=1e-3)  # the one-sided 95% quantile
    assert upper_bound(lambda x: 0.1 * x, 0.0, 5.0, 0.0) == 5.0  # never rises enough before the limit: the limit
    assert len(calls) < 30
