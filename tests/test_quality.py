"""Blunder detection, redundancy numbers, MDB, variance components, error ellipses.

Every band is derived from the simulated noise: binomial counts for
detection rates, sqrt(2 / r) for variance factors, the chi-square
probability for ellipses.
"""

import dataclasses

import numpy as np
import pytest
from scipy import stats

import ads40tri
from ads40tri.quality import variance_components as vce
from ads40tri.quality.blunders import critical_value, detect_blunders
from ads40tri.quality.precision import ellipses
from ads40tri.quality.reliability import noncentrality, observation_quality
from ads40tri.settings import QualitySettings
from ads40tri.solve.covariances import covariances
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem

# control blunders in plan, as the usual misidentified point: control is tested per component, so the vertical
# part of a blunder in a random direction is found only where it exceeds the height's own MDB
# (test_trust.py tests vertical blunders)
BLUNDERS = dict(image_blunder_fraction=0.02, control_blunders=2, control_blunder_direction="horizontal")
N_BLUNDER_SEEDS = 10


def check_errors(block, solution):
    ctrl = block.control
    sel = ctrl.kind == "check"
    return solution.state.points_m[ctrl.point[sel]] - ctrl.xyz_m[sel]


@pytest.fixture(scope="module")
def blunder_runs():
    out = []
    for seed in range(1, N_BLUNDER_SEEDS + 1):
        block, truth = ads40tri.simulate(ads40tri.preset("small", seed=seed, **BLUNDERS))
        problem = build_problem(block)
        sol, run = detect_blunders(problem, QualitySettings())
        clean, _ = ads40tri.simulate(ads40tri.preset("small", seed=seed))
        clean_sol = solve(build_problem(clean))
        out.append((block, truth, sol, run, check_errors(block, sol), check_errors(clean, clean_sol)))
    return out


@pytest.mark.slow  # fixture `blunder_runs`: 20 blocks
def test_large_blunders_are_flagged(blunder_runs):
    found = total = 0
    for block, truth, _, run, *_ in blunder_runs:
        big = truth.image_blunder_px / block.observations.sigma_px > 8
        found += int((run.flagged("image") & big).sum())
        total += int(big.sum())
    assert found >= 0.95 * total, (found, total)


@pytest.mark.slow  # fixture `blunder_runs`
def test_few_good_observations_are_flagged(blunder_runs):
    false = good = 0
    for _block, truth, _, run, *_ in blunder_runs:
        ok = truth.image_blunder_px == 0
        false += int((run.flagged("image") & ok).sum())
        good += int(ok.sum())
    assert false <= 0.01 * good, (false, good)


@pytest.mark.slow  # fixture `blunder_runs`
def test_every_control_blunder_is_flagged(blunder_runs):
    for _block, truth, _, run, *_ in blunder_runs:
        planted = truth.control_blunder_m > 0
        assert planted.sum() == 2
        assert np.all(run.flagged("control")[planted])


@pytest.mark.slow  # fixture `blunder_runs`
def test_check_points_after_removal_match_the_clean_block(blunder_runs):
    """Check-point RMSE over all seeds within 10% of the same blocks without blunders."""
    after = np.sqrt(np.mean(np.concatenate([r[4] for r in blunder_runs]) ** 2))
    clean = np.sqrt(np.mean(np.concatenate([r[5] for r in blunder_runs]) ** 2))
    assert after <= 1.10 * clean, (after, clean)


def test_no_blunders_no_snooping_rounds_needed():
    """A block without blunders: the robust pre-filter excludes nothing and data snooping stops at its first look."""
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=4, ideal=True))
    _, run = detect_blunders(build_problem(block), QualitySettings())
    assert run.rounds == 0, run.history  # no round excluded anything
    assert run.history == [0]  # the one look at the least-squares solution found no |w| beyond the critical value
    assert run.count() == 0, {k: int(np.count_nonzero(v)) for k, v in run.flagged_by.items()}


@pytest.fixture(scope="module")
def small_solution():
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=8, ideal=True))
    problem = build_problem(block)
    return problem, solve(problem)


def test_redundancy_numbers_are_in_unit_interval_and_sum_to_n_minus_u(small_solution):
    problem, sol = small_solution
    q = observation_quality(problem, sol)
    for rq in (q.image, q.gps, q.imu, q.control):
        r = rq.redundancy[np.isfinite(rq.redundancy)]
        assert r.min() >= -1e-9 and r.max() <= 1 + 1e-9
    assert q.total_redundancy() == pytest.approx(sol.redundancy, rel=1e-6)


def test_redundancy_numbers_with_excluded_observations(small_solution):
    problem, _ = small_solution
    weights = ads40tri.ObservationWeights.ones(problem)
    weights = weights.without(image=np.arange(len(weights.image)) % 37 == 0, gps=np.arange(problem.n_fixes) == 3)
    sol = solve(problem, weights=weights)
    q = observation_quality(problem, sol)
    assert q.total_redundancy() == pytest.approx(sol.redundancy, rel=1e-6)


@pytest.mark.slow  # 60 adjustments
def test_mdb_is_detected_at_the_stated_power():
    """Plant a blunder of MDB size on one coordinate: the w-test finds it with ~80% power."""
    settings = dict(ideal=True, strip_length_m=2000.0, tie_across=5, n_check=0)
    base, _ = ads40tri.simulate(ads40tri.preset("small", seed=21, **settings))
    problem = build_problem(base)
    q = observation_quality(problem, solve(problem))
    r = q.image.redundancy[:, 1]
    j = int(np.argmin(np.abs(r - 0.5)))  # a tie observation of middling redundancy
    delta0 = noncentrality(0.001, 0.8)
    mdb_px = q.image.mdb(delta0)[j, 1] * base.observations.sigma_px[j]
    trials, hits = 60, 0
    for trial in range(trials):
        block, _ = ads40tri.simulate(ads40tri.preset("small", seed=21, noise_seed=1000 + trial, **settings))
        obs = block.observations
        col = obs.col.copy()
        col[j] += mdb_px
        block = dataclasses.replace(block, observations=dataclasses.replace(obs, col=col))
        p = build_problem(block)
        w = observation_quality(p, solve(p)).image.standardised[j, 1]
        hits += abs(w) > critical_value(0.001)
    lo, hi = stats.binom.ppf([0.0005, 0.9995], trials, 0.8)
    assert lo <= hits <= hi, (hits, trials, lo, hi)


@pytest.mark.slow  # 20 adjustments with VCE per case
@pytest.mark.parametrize("factors", [(2.0, 0.5, 3.0), (0.5, 3.0, 1.0)])
def test_variance_components_recover_the_true_factors(factors):
    """Sigma factors image / GPS / IMU of 0.5x-3x: estimates within 3 standard errors in >= 19 of 20 seeds."""
    within, sigma0 = 0, []
    for seed in range(1, 21):
        block, _ = ads40tri.simulate(ads40tri.preset("small", seed=seed, ideal=True, true_sigma_factors=factors))
        problem = build_problem(block)
        sol, comp = vce.estimate(problem, solve(problem), QualitySettings(variance_components=True))
        sigma0.append(sol.sigma0)
        truth = {"gps": factors[1] ** 2, "imu": factors[2] ** 2}
        ok = True
        for g, f, r in zip(comp.groups, comp.factors, comp.redundancy):
            if r >= 200:
                t = truth.get(g, factors[0] ** 2)
                ok &= abs(f - t) <= 3.0 * t * np.sqrt(2.0 / r)
        within += ok
    assert within >= 19, within
    assert np.all((np.array(sigma0) >= 0.95) & (np.array(sigma0) <= 1.05)), sigma0


def test_vce_unknown_groups_are_settings_errors(small_solution):
    problem, sol = small_solution
    with pytest.raises(ads40tri.SettingsError, match="valid: image:F"):
        vce.estimate(problem, sol, QualitySettings(variance_components=True, vce_groups=("gnss",)))
    # a block whose only control is check points has no control group
    with pytest.raises(ads40tri.SettingsError, match="unknown observation group 'control'"):
        nc, _ = ads40tri.simulate(ads40tri.preset("small", seed=2, control_layout="none"))
        p = build_problem(nc)
        vce.estimate(p, solve(p), QualitySettings(variance_components=True, vce_groups=("control",)))


def test_vce_group_without_redundancy_is_refused():
    """Two full control points that only fix what the images cannot check: no redundancy."""
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=3, ideal=True))
    problem = build_problem(block)
    ctrl = block.control
    weights = ads40tri.ObservationWeights.ones(problem).without(control=np.arange(len(ctrl)) > 0)
    sol = solve(problem, weights=weights)
    with pytest.raises(ads40tri.SettingsError, match="redundancy"):
        vce.estimate(problem, sol, QualitySettings(variance_components=True, vce_groups=("control",)))


@pytest.mark.slow  # 20 adjustments with covariances
def test_error_ellipses_cover_95_percent_of_check_points():
    inside = total = 0
    for seed in range(1, 21):
        block, truth = ads40tri.simulate(ads40tri.preset("small", seed=seed, ideal=True))
        problem = build_problem(block)
        sol = solve(problem)
        cov = covariances(problem, sol)
        idx = block.control.point[block.control.kind == "check"]
        err = sol.state.points_m[idx, :2] - truth.points_m[idx, :2]
        el = ellipses(cov.points[idx])
        inside += int(el.inside95(err, cov.points[idx, :2, :2]).sum())
        total += idx.size
    frac = inside / total
    assert 0.90 <= frac <= 0.99, frac


def test_customized_external_reliability_matches_a_dense_computation():
    from ads40tri.quality.reliability import customized_external_reliability
    from ads40tri.solve.layout import Layout, sparse_jacobian
    from ads40tri.solve.residuals import evaluate

    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=5, ideal=True, strip_length_m=1500.0, tie_across=4))
    problem = build_problem(block)
    weights = ads40tri.ObservationWeights.ones(problem).without(image=np.arange(len(block.observations)) == 7)
    sol = solve(problem, weights=weights)
    chosen = np.array([3, 10, 11, 20])
    rel = customized_external_reliability(problem, sol, chosen)
    layout = Layout.of(problem)
    jac_w, _ = sparse_jacobian(problem, evaluate(problem, sol.state, True, sol.weights), layout)
    q_dense = np.linalg.inv((jac_w.T @ jac_w).toarray())
    jac, _ = sparse_jacobian(problem, evaluate(problem, sol.state, True), layout)
    qual = observation_quality(problem, sol)
    mdb = qual.image.mdb(noncentrality(0.001, 0.8))
    s = sol.weights.image
    cols = (3 * chosen[:, None] + np.arange(3)).ravel()
    for j in (0, 5, 50, 120):
        for c in range(2):
            dx = q_dense @ jac[2 * j + c].toarray().ravel() * s[j] ** 2 * mdb[j, c]
            per_point = np.linalg.norm(dx[cols].reshape(-1, 3), axis=1)
            assert rel.shift_m[j, c] == pytest.approx(per_point.max(), rel=1e-6)
            assert rel.point[j, c] == chosen[np.argmax(per_point)]
    assert np.all(np.isnan(rel.shift_m[7]))


def test_user_defined_groups_per_strip(small_solution):
    problem, sol = small_solution
    qs = QualitySettings(variance_components=True, vce_groups=("image@S1", "image@S2", "gps", "imu"))
    _, comp = vce.estimate(problem, sol, qs)
    assert comp.groups == ["image@S1", "image@S2", "gps", "imu"]
    assert np.all(np.abs(comp.factors[:2] - 1.0) < 4 * np.sqrt(2.0 / comp.redundancy[:2]))
    with pytest.raises(ads40tri.SettingsError, match="overlap"):
        vce.estimate(problem, sol, QualitySettings(variance_components=True, vce_groups=("image", "image:N")))
    with pytest.raises(ads40tri.SettingsError, match="unknown observation group 'image:N@S7'"):
        vce.estimate(problem, sol, QualitySettings(variance_components=True, vce_groups=("image:N@S7",)))


def test_snooping_tolerance_stops_where_iterating_on_changes_nothing():
    """The snooping adjustments end after a step below 1e-6: iterating to 1e-10 flags the same, cost within 1e-10."""
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=1, image_blunder_fraction=0.02, control_blunders=2))
    quick, full = (ads40tri.adjust(block, quality=ads40tri.QualitySettings(snooping_tolerance=tol))
                   for tol in (1e-6, 1e-10))
    assert abs(quick.solution.cost - full.solution.cost) < 1e-10 * full.solution.cost  # measured: 3e-13
    for kind in ("image", "gps", "imu", "control"):
        assert np.array_equal(quick.flagged(kind), full.flagged(kind))
    assert quick.summary()["blunders_flagged"] > 0
