"""GPS/IMU errors correlated in time (ads40tri.solve.gauss_markov): the whitening, its limits, both paths alike."""

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import JACOBIAN_STEP, assert_graph_matches_batch, assert_jacobian, gtsam_optimum, moved_state

import ads40tri
from ads40tri.errors import SettingsError
from ads40tri.settings import GpsImuErrors
from ads40tri.solve import gauss_markov
from ads40tri.solve.factor_graph import build_graph
from ads40tri.solve.layout import Layout, sparse_jacobian
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem
from ads40tri.solve.residuals import evaluate

TINY = dict(strip_length_m=1500.0, tie_across=4, n_check=2)
TAUS = GpsImuErrors("gauss-markov", (30.0, 40.0, 50.0), (20.0, 25.0, 60.0))


def with_errors(block, errors):
    return replace(block, settings=replace(block.settings, gps_imu_errors=errors))


@pytest.fixture(scope="module")
def tiny_block():
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=5, **TINY))
    return block


def moved(problem, seed=3):
    """The shared moved state (fixes and calibration off the start), with the points moved too."""
    rng = np.random.default_rng(seed)
    state = moved_state(problem, rng)
    return replace(state, points_m=state.points_m + rng.normal(0, 0.3, state.points_m.shape))


def test_the_rows_whiten_the_exponential_covariance(tiny_block):
    """sum z^2 of the rows is r^T C^-1 r with C_ij = sigma^2 exp(-|t_i - t_j| / tau) per strip and axis."""
    problem = build_problem(with_errors(tiny_block, TAUS))
    rng = np.random.default_rng(1)
    r = rng.normal(size=(problem.n_fixes, 3))
    phi, scale = gauss_markov.coefficients(problem, TAUS.gps_tau_s)
    prev = gauss_markov.previous_fix(problem)
    z = scale * (r - phi * r[prev])
    for strip in range(len(problem.block.strips)):
        idx = problem.fixes_of_strip(strip)
        assert idx.size > 3
        t = problem.fix_time_s[idx]
        for axis, tau in enumerate(TAUS.gps_tau_s):
            c = np.exp(-np.abs(t[:, None] - t[None, :]) / tau)
            x = r[idx, axis]
            assert np.sum(z[idx, axis] ** 2) == pytest.approx(x @ np.linalg.solve(c, x), rel=1e-10)


def test_zero_correlation_times_are_the_white_model(tiny_block):
    white = build_problem(tiny_block)
    zero = build_problem(with_errors(tiny_block, GpsImuErrors("gauss-markov", (0, 0, 0), (0, 0, 0))))
    state = moved(white)
    a, b = evaluate(white, state, True), evaluate(zero, state, True)
    assert b.gps_jprev is not None and not np.any(b.gps_jprev) and not np.any(b.imu_jprev)
    ja, ra = sparse_jacobian(white, a, Layout.of(white))
    jb, rb = sparse_jacobian(zero, b, Layout.of(zero))
    np.testing.assert_array_equal(ra, rb)
    assert abs(ja - jb).max() == 0
    sa, sb = solve(white), solve(zero)
    assert sb.cost == pytest.approx(sa.cost, rel=1e-12)
    np.testing.assert_allclose(sb.state.points_m, sa.state.points_m, rtol=0, atol=1e-9)


def test_a_correlated_model_changes_the_solution(tiny_block):
    """The test above can fail: correlation times of a minute move the points."""
    sa, sb = solve(build_problem(tiny_block)), solve(build_problem(with_errors(tiny_block, TAUS)))
    assert np.abs(sb.state.points_m - sa.state.points_m).max() > 1e-3


@pytest.mark.parametrize("models", [{}, {"estimate_datum": True, "strip_gps": "shift+drift"}])
def test_graph_equals_batch_with_correlated_errors(tiny_block, models):
    block = ads40tri.with_switches(with_errors(tiny_block, TAUS), **models)
    problem = build_problem(block)
    assert_graph_matches_batch(problem, moved(problem))


@pytest.mark.parametrize("models", [{}, {"estimate_datum": True, "strip_gps": "shift+drift"}])
def test_jacobians_of_the_correlated_rows_are_numerical_derivatives(tiny_block, models):
    block = ads40tri.with_switches(with_errors(tiny_block, TAUS), **models)
    problem = build_problem(block)
    lay = Layout.of(problem)
    state = moved(problem)
    lin = evaluate(problem, state, True)
    jac, _ = sparse_jacobian(problem, lin, lay)
    n_img = lin.image_r.size
    rows = slice(n_img, n_img + lin.gps_r.size + lin.imu_r.size)

    def rows_at(dx):
        fix, pts, mis, lever = lay.split(dx)
        s = state.retract(fix, pts, mis, lever, lay.extra_tangent(dx), lay.extra)
        out = evaluate(problem, s)
        return np.concatenate([out.gps_r.ravel(), out.imu_r.ravel()])

    cols = np.arange(lay.fix_offset, lay.size)
    num = np.empty((rows.stop - rows.start, cols.size))
    for i, c in enumerate(cols):
        d = np.zeros(lay.size)
        d[c] = JACOBIAN_STEP
        num[:, i] = (rows_at(d) - rows_at(-d)) / (2 * JACOBIAN_STEP)
    assert_jacobian(jac[rows][:, cols].toarray(), num)


@pytest.mark.slow
def test_gtsam_finds_the_batch_solution_with_correlated_errors(tiny_block):
    problem = build_problem(with_errors(tiny_block, TAUS))
    cost, theirs = gtsam_optimum(problem, build_graph(problem))
    ours = solve(problem)
    assert cost == pytest.approx(ours.cost, rel=1e-6)
    assert np.abs(theirs.points_m - ours.state.points_m).max() / problem.gsd_m() < 1e-4


def test_settings_are_checked():
    with pytest.raises(SettingsError, match="gauss-markov"):
        GpsImuErrors("pink")
    with pytest.raises(SettingsError, match="gps_tau_s"):
        GpsImuErrors("gauss-markov", (1.0, -1.0, 1.0))
    assert GpsImuErrors("gauss-markov", 30.0).gps_tau_s == (30.0, 30.0, 30.0)


def test_block_json_carries_the_model(tiny_block, tmp_path):
    from ads40tri.io.block_files import read_block, write_block

    (tmp_path / "white").mkdir()
    write_block(tiny_block, tmp_path / "white")
    assert "gps_imu_errors" not in json.loads((tmp_path / "white" / "block.json").read_text())
    (tmp_path / "gm").mkdir()
    write_block(with_errors(tiny_block, TAUS), tmp_path / "gm")
    assert read_block(tmp_path / "gm").settings.gps_imu_errors == TAUS
    doc = json.loads((tmp_path / "white" / "block.json").read_text())
    doc["gps_imu_errors"] = "gauss-markov"
    (tmp_path / "white" / "block.json").write_text(json.dumps(doc))
    assert read_block(tmp_path / "white").settings.gps_imu_errors == GpsImuErrors("gauss-markov")


@pytest.mark.slow
def test_command_line_switches_the_model(simulated_block, run_cli, tmp_path):
    block = simulated_block("small", seed=5, **TINY)
    summary = run_cli(["adjust", block, "-o", tmp_path / "gm", "--gps-imu-errors", "gauss-markov", "--json",
                       "--no-blunder-detection"]).json()
    assert summary["settings"]["gps_imu_errors"]["model"] == "gauss-markov"
    white = run_cli(["adjust", block, "-o", tmp_path / "white", "--json", "--no-blunder-detection"]).json()
    assert white["settings"]["gps_imu_errors"]["model"] == "white"
    assert summary["sigma0"] != pytest.approx(white["sigma0"], rel=1e-6)
    bad = run_cli(["adjust", block, "-o", tmp_path / "bad", "--gps-imu-errors", "pink"])
    assert bad.code == 2 and "gauss-markov" in bad.error_line()


def test_the_gps_shift_nuisance_follows_the_correlated_rows(tiny_block):
    """Quality's free GPS shift: J^T J_n and J_n^T J_n with J_n the rows' derivative by a shift of all antennas."""
    from ads40tri.quality._nuisances import gps_shift

    problem = build_problem(with_errors(tiny_block, TAUS))
    lay = Layout.of(problem)
    state = moved(problem)
    lin = evaluate(problem, state, True)
    jac, _ = sparse_jacobian(problem, lin, lay)
    jn = np.empty((jac.shape[0], 3))
    for a in range(3):
        rows = []
        for sign in (1.0, -1.0):
            shifted = replace(problem, gps_antenna_m=problem.gps_antenna_m + sign * 1e-3 * np.eye(3)[a])
            rows.append(sparse_jacobian(shifted, evaluate(shifted, state, True), lay)[1])
        jn[:, a] = -(rows[0] - rows[1]) / 2e-3  # the residual is centre - antenna: a shift of the antenna enters with -1
    nuisance = gps_shift(problem, lin, lay)
    np.testing.assert_allclose(nuisance.c, jn.T @ jn, rtol=1e-6)
    np.testing.assert_allclose(nuisance.b, (jac[:, lay.fix_offset :].T @ jn), rtol=1e-6, atol=1e-6 * np.abs(nuisance.b).max())


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:the lever arm and the misalignment are not estimated")
@pytest.mark.parametrize("kind", [dict(trajectory_kind="projection_centre"), dict(second_camera=True)])
def test_graph_equals_batch_with_correlated_errors_on_other_blocks(kind):
    """Projection-centre trajectories and a block of two cameras: the same correlated rows on both paths."""
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=5, **TINY, **kind))
    problem = build_problem(with_errors(block, TAUS))
    assert_graph_matches_batch(problem, moved(problem))
