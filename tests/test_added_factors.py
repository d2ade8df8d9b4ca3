"""Factors and variables of the user's own on the fast path: the same steps, solutions and covariances as GTSAM
with every factor in its own graph, the checks on keys, the results API and the DEM-offset example's statistics."""

import json
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest
from conftest import gtsam_optimum

import ads40tri
from ads40tri.errors import InputError
from ads40tri.model import keys as K
from ads40tri.solve import _reduced_engine as engine
from ads40tri.solve.added_factors import AddedFactors
from ads40tri.solve.covariances import covariances
from ads40tri.solve.factor_graph import build_graph, state_to_values
from ads40tri.solve.layout import Layout
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem
from ads40tri.solve.residuals import evaluate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
import extend_the_graph as example  # the example's DEM factor and runs

TINY = dict(strip_length_m=1500.0, tie_across=4, n_check=2)
MARGINALS_ATOL = 1e-8  # agreement with gtsam.Marginals, relative to the largest variance of the kind
STEP_RTOL = 1e-9  # agreement of LM steps, relative to the largest component
SOLUTION_ATOL_M = 1e-6  # agreement of solutions, metres
OFFSET = gtsam.symbol("o", 0)
BORESIGHT = gtsam.symbol("b", 0)
ROTATION = gtsam.symbol("r", 0)


def height_factor(point: int, offset_key: int, z: float, sigma: float, robust: bool = False) -> gtsam.CustomFactor:
    """``z_point + o - z`` on a point and a Vector1 offset (metres)."""

    def error(this, values, jacobians):
        p = values.atPoint3(this.keys()[0])
        o = values.atVector(this.keys()[1])[0]
        if jacobians is not None:
            jacobians[0] = np.array([[0.0, 0.0, 1.0]])
            jacobians[1] = np.array([[1.0]])
        return np.array([p[2] + o - z])

    noise = gtsam.noiseModel.Isotropic.Sigma(1, sigma)
    if robust:
        noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.345), noise)
    return gtsam.CustomFactor(noise, [K.point_key(point), offset_key], error)


def user_graph(problem, truth, robust: bool = False, tie: bool = True) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """Every kind of added factor: point + user Vector1, two points tied (``tie``), a point alone, a fix, a user
    Pose3 on a fix, a user Rot3."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    values.insert(OFFSET, np.zeros(1))
    pts = truth.points_m
    for i in range(0, problem.block.n_points, 4):
        graph.add(height_factor(i, OFFSET, pts[i, 2] - 0.4, 0.1, robust))
    if tie:
        graph.add(gtsam.BetweenFactorPoint3(K.point_key(1), K.point_key(6), pts[6] - pts[1],
                                            gtsam.noiseModel.Isotropic.Sigma(3, 0.05)))
    graph.add(gtsam.PriorFactorPoint3(K.point_key(9), pts[9], gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
    fix = state_to_values(problem, problem.initial).atPose3(K.fix_key(2))
    graph.add(gtsam.PriorFactorPose3(K.fix_key(2), fix, gtsam.noiseModel.Isotropic.Sigma(6, 0.05)))
    # a pose of our own (a second sensor's mounting), tied to a fix and held by a prior
    values.insert(BORESIGHT, gtsam.Pose3(gtsam.Rot3.Rz(0.01), np.array([0.5, 0.0, 0.2])))
    graph.add(gtsam.BetweenFactorPose3(K.fix_key(3), BORESIGHT, gtsam.Pose3(gtsam.Rot3(), np.array([0.4, 0.1, 0.2])),
                                       gtsam.noiseModel.Isotropic.Sigma(6, 0.02)))
    fix3 = state_to_values(problem, problem.initial).atPose3(K.fix_key(3))
    graph.add(gtsam.PriorFactorPose3(BORESIGHT, fix3.compose(gtsam.Pose3(gtsam.Rot3(), np.array([0.4, 0.1, 0.2]))),
                                     gtsam.noiseModel.Isotropic.Sigma(6, 0.05)))
    values.insert(ROTATION, gtsam.Rot3.Rx(0.1))  # a rotation of our own, held by its prior alone
    graph.add(gtsam.PriorFactorRot3(ROTATION, gtsam.Rot3.Rx(0.12), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
    return graph, values


@pytest.fixture(scope="module")
def tiny():
    block, truth = ads40tri.simulate(ads40tri.preset("small", seed=5, **TINY))
    problem = build_problem(block)
    graph, values = user_graph(problem, truth)
    return problem, truth, graph, values, solve(problem, extra_factors=graph, extra_values=values)


def test_the_columns_keep_points_eliminated_unless_tied_together(tiny):
    problem, _, graph, values, _ = tiny
    added = AddedFactors(problem, graph, values)
    assert added.columns.joined.tolist() == [1, 6]  # only the two points of the BetweenFactorPoint3
    assert added.columns.user_keys == (BORESIGHT, OFFSET, ROTATION) and added.columns.user_dims == (6, 1, 3)


def test_the_step_equals_that_of_every_factor_in_gtsam(tiny):
    """Points eliminated, the added factors folded in: the same damped step as GTSAM on the whole linear graph."""
    problem, _, graph, values, _ = tiny
    added = AddedFactors(problem, graph, values)
    rng = np.random.default_rng(3)
    st = problem.initial
    state = st.retract(rng.normal(0, 1e-3, (problem.n_fixes, 6)), rng.normal(0, 0.5, st.points_m.shape),
                       rng.normal(0, 1e-4, 3), rng.normal(0, 0.02, 3))
    layout = Layout.of(problem)
    lin = evaluate(problem, state, jacobians=True)
    ne = engine.extended_normal_equations(problem, lin, layout, None, added, state)
    diag = np.concatenate([np.einsum("nii->ni", ne.hpp).ravel(), np.diag(ne.hff)])
    from ads40tri.solve.elimination import damped_step

    ours = damped_step(ne, diag, 1e-3, layout.n_points)
    theirs = engine.whole_graph_step(problem, lin, layout, None, added, state, added.columns, diag, 1e-3)
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=STEP_RTOL * np.abs(theirs).max())


def test_the_solution_equals_gtsam_and_the_gtsam_engine(tiny):
    problem, _, graph, values, sol = tiny
    other = solve(problem, extra_factors=graph, extra_values=values, engine="gtsam")
    assert other.cost == pytest.approx(sol.cost, rel=1e-9)
    np.testing.assert_allclose(other.state.points_m, sol.state.points_m, atol=SOLUTION_ATOL_M)
    full = build_graph(problem)
    full.push_back(graph)
    cost, theirs = gtsam_optimum(problem, full, values)  # from the initial values, as ours
    assert cost == pytest.approx(sol.cost, rel=1e-6)
    np.testing.assert_allclose(theirs.points_m, sol.state.points_m, atol=1e-4 * problem.gsd_m())
    assert sol.state.user.atVector(OFFSET)[0] == pytest.approx(-0.4, abs=0.2)  # z + o = z_true - 0.4
    assert sol.n_unknowns == Layout.of(problem).size + 10  # the offset, the pose and the rotation of our own
    assert gtsam.Rot3.Logmap(sol.state.user.atRot3(ROTATION))[0] == pytest.approx(0.12, abs=1e-9)


def assert_covariances_equal(problem, sol):
    a, b = covariances(problem, sol), covariances(problem, sol, method="marginals")
    for name in ("points", "fixes", "lever_arm", "misalignment"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=0, atol=MARGINALS_ATOL * np.abs(y).max(), err_msg=name)
    keys = [OFFSET, BORESIGHT, K.point_key(1), K.point_key(0), K.fix_key(3), K.lever_arm_key(), K.point_key(6),
            ROTATION]
    ja, jb = a.joint(keys), b.joint(keys)
    np.testing.assert_allclose(ja, jb, rtol=0, atol=MARGINALS_ATOL * np.abs(jb).max())
    np.testing.assert_allclose(a.joint_points([0, 1, 6]), b.joint_points([0, 1, 6]), rtol=0,
                               atol=MARGINALS_ATOL * np.abs(b.points).max())
    return a


def test_covariances_with_added_factors_equal_gtsam_marginals(tiny):
    problem, _, _, _, sol = tiny
    cov = assert_covariances_equal(problem, sol)
    assert cov.method == "schur" and cov.marginal(OFFSET).shape == (1, 1) and cov.marginal(BORESIGHT).shape == (6, 6)


def test_covariances_with_added_factors_equal_gtsam_marginals_on_small():
    """The acceptance case: the whole ``small`` preset, added factors and user variables."""
    block, truth = ads40tri.simulate(ads40tri.preset("small", seed=2))
    problem = build_problem(block)
    graph, values = user_graph(problem, truth)
    assert_covariances_equal(problem, solve(problem, extra_factors=graph, extra_values=values))


def test_keys_are_checked(tiny):
    problem, _, graph, values, _ = tiny
    clash = gtsam.Values()
    clash.insert(K.point_key(10**6), np.zeros(3))
    with pytest.raises(InputError, match="clashes with the model's key alphabet"):
        AddedFactors(problem, graph, clash)
    with pytest.raises(InputError, match="which has no initial value"):
        AddedFactors(problem, graph, None)
    unused = gtsam.Values(values)
    unused.insert(gtsam.symbol("u", 3), np.zeros(2))
    with pytest.raises(InputError, match="u3 is used by no added factor"):
        AddedFactors(problem, graph, unused)
    outside = gtsam.NonlinearFactorGraph()
    outside.add(gtsam.PriorFactorPoint3(K.point_key(10**6), np.zeros(3), gtsam.noiseModel.Unit.Create(3)))
    with pytest.raises(InputError, match="not a variable of the model"):
        ads40tri.adjust(problem, extra_factors=outside)
    with pytest.raises(InputError, match="need factors"):
        ads40tri.adjust(problem, extra_values=values)


def test_results_show_the_user_variables(tiny, tmp_path):
    """values(), the marginals, summary.json, the report and the residual file of the added factors."""
    problem, _, graph, values, _ = tiny
    results = ads40tri.adjust(problem, extra_factors=graph, extra_values=values)  # blunder detection on
    all_values = results.values()
    assert all_values.exists(OFFSET) and all_values.exists(BORESIGHT) and all_values.exists(K.point_key(0))
    assert all_values.size() == problem.n_fixes + problem.block.n_points + 2 + 3  # lever arm, misalignment
    cov = results.marginal_covariance(OFFSET)
    joint = results.joint_marginal_covariance([K.point_key(0), OFFSET])
    assert joint.shape == (4, 4) and joint[3, 3] == pytest.approx(cov[0, 0])
    np.testing.assert_allclose(joint[:3, :3], results.covariances.points[0], rtol=1e-10)
    folder = results.write(tmp_path / "res")
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["user_variables"]["o0"]["type"] == "Vector"
    assert summary["user_variables"]["b0"]["type"] == "Pose3" and summary["user_variables"]["r0"]["type"] == "Rot3"
    assert summary["user_variables"]["o0"]["tangent_sigmas"][0] == pytest.approx(np.sqrt(cov[0, 0]))
    assert summary["added_factors"]["count"] == graph.size()
    rows = (folder / "added_factors.csv").read_text().splitlines()
    assert rows[0].startswith("factor,keys,dim,error,norm,robust_weight,w_0") and len(rows) == graph.size() + 1
    ads40tri.write_report(folder)
    text = (folder / "report.txt").read_text()
    assert "variables of your own" in text and "o0" in text and "b0" in text


def test_a_robust_user_factor_is_downweighted(tiny):
    """A 5 m blunder among robust height factors barely moves the offset; its robust weight says why."""
    problem, truth, _, _, _ = tiny
    from ads40tri.solve.added_factors import factor_residuals

    graph, values = user_graph(problem, truth, robust=True)
    bad = gtsam.NonlinearFactorGraph(graph)
    bad.add(height_factor(2, OFFSET, truth.points_m[2, 2] - 0.4 + 5.0, 0.1, robust=True))
    clean = solve(problem, extra_factors=graph, extra_values=values)
    sol = solve(problem, extra_factors=bad, extra_values=values)
    assert abs(sol.state.user.atVector(OFFSET)[0] - clean.state.user.atVector(OFFSET)[0]) < 0.05
    table = factor_residuals(bad, sol.added.values(problem, sol.state))
    assert table["robust_weight"][-1] < 0.1 and np.median(table["robust_weight"]) == 1.0
    assert table["norm"][-1] > 20.0


def test_blunder_detection_and_variance_components_include_added_factors(tiny):
    problem, truth, graph, values, _ = tiny
    vce = ads40tri.QualitySettings(variance_components=True)
    results = ads40tri.adjust(problem, extra_factors=graph, extra_values=values, quality=vce)
    assert results.blunders is not None and results.variance_components is not None
    assert results.solution.added is not None and results.values().exists(OFFSET)
    # the added factors share the points' information: the model rows' redundancy grows (by what theirs lacks)
    graph, values = user_graph(problem, truth, tie=False)
    ls = ads40tri.QualitySettings(blunder_detection=False)
    with_added = ads40tri.adjust(problem, extra_factors=graph, extra_values=values, quality=ls)
    plain = ads40tri.adjust(problem, quality=ls)
    r_with, r_plain = (x.observation_quality().total_redundancy() for x in (with_added, plain))
    assert r_plain == pytest.approx(plain.solution.redundancy, abs=1e-6)  # sum of redundancy numbers = n - u
    added_rows = with_added.solution.added.n_rows
    assert r_plain < r_with < r_plain + added_rows - 10  # the user's 10 unknowns take theirs


@pytest.mark.slow
def test_the_dem_offset_example_recovers_the_offset_over_20_seeds():
    """Within 3 sigma in at least 19 of 20 seeds; the sigma agrees with the spread (mean z^2 in the 99% band)."""
    z = np.array([example.dem_offset(seed)["z"] for seed in range(1, 21)])
    assert np.sum(np.abs(z) < 3.0) >= 19
    assert 7.43 / 20 < np.mean(z**2) < 40.0 / 20  # chi-square, 20 degrees of freedom, 0.5% and 99.5%
