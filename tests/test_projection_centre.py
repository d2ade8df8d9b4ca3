"""Trajectories of the projection centre itself (``trajectory_kind: projection_centre``).

Such a trajectory holds the exterior orientation as a satellite product or
an external orientation gives it: positions of the projection centre and
attitudes ``world_R_sensor``. The lever arm and the misalignment do not
apply to it. The simulated block is the ``small`` preset with
``trajectory_kind="projection_centre"``: the trajectory files hold the true
projection centre and attitude with the GPS/IMU errors of the preset.
"""

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest
from conftest import assert_graph_matches_batch, assert_model_jacobian, edit_json, moved_state
from scipy.stats import chi2

import ads40tri
from ads40tri import with_switches
from ads40tri.errors import InputError
from ads40tri.geometry.rotation import opk_to_matrix
from ads40tri.io.block_files import read_block, write_block
from ads40tri.model.block import Calibration
from ads40tri.model.trajectory import Trajectory
from ads40tri.settings import QualitySettings
from ads40tri.solve.layout import Layout
from ads40tri.solve.problem import ProjectionCentreNote, build_problem

PC = dict(seed=3, trajectory_kind="projection_centre", ideal=True)
NO_BLUNDERS = QualitySettings(blunder_detection=False)
ALPHA = 1e-3  # two-sided probability of sigma0 leaving its band by chance
SAME_RTOL = 1e-9  # the same model by two routes: agreement to round-off


def quiet_problem(block):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProjectionCentreNote)
        return build_problem(block)


def quiet_adjust(block):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProjectionCentreNote)
        return ads40tri.adjust(block, quality=NO_BLUNDERS)


@pytest.fixture(scope="module")
def pc_block():
    return ads40tri.simulate(ads40tri.preset("small", **PC))[0]


def as_gps_imu(block):
    """The same samples read as GPS antenna and IMU attitude, with zero lever arm and identity misalignment, fixed."""
    strips = tuple(replace(s, trajectory=replace(s.trajectory, kind="gps_imu")) for s in block.strips)
    b = replace(block, strips=strips, calibration=Calibration(np.zeros(3), np.zeros(3)))
    return with_switches(b, estimate_lever_arm=False, estimate_misalignment=False)


def mixed(block):
    """Strip S1 as a projection-centre trajectory, S2 as GPS/IMU with the block's a priori lever arm and misalignment."""
    cal = block.calibration
    s1 = block.strips[0]
    rot, centre = s1.trajectory.sensor_poses(s1.trajectory.time_s, cal.lever_arm_m, cal.sensor_R_imu)
    pc = replace(s1.trajectory, antenna_m=centre, world_R_imu=rot, kind="projection_centre")
    return replace(block, strips=(replace(s1, trajectory=pc),) + block.strips[1:])


# ---------------------------------------------------------------- the trajectory


def test_a_projection_centre_trajectory_ignores_lever_arm_and_misalignment():
    t = np.array([0.0, 1.0, 2.0])
    pos = np.array([[0.0, 0.0, 1000.0], [70.0, 0.0, 1000.0], [140.0, 1.0, 1001.0]])
    rot = opk_to_matrix(np.array([[1.0, 2.0, 30.0], [1.5, 2.0, 31.0], [2.0, 2.5, 32.0]]))
    lever, mis = np.array([0.1, 0.2, 1.2]), opk_to_matrix(np.array([0.5, -0.3, 0.2]))
    pc = Trajectory(t, pos, rot, kind="projection_centre")
    r, x = pc.sensor_poses([0.5, 1.25], lever, mis)
    p, q = pc.interpolate([0.5, 1.25])
    np.testing.assert_array_equal(r, q)
    np.testing.assert_array_equal(x, p)
    _, gi_x = Trajectory(t, pos, rot).sensor_poses([0.5, 1.25], lever, mis)
    assert np.abs(gi_x - x).max() > 1.0  # the GPS/IMU reading of the same samples moves by the lever arm
    with pytest.raises(InputError, match="trajectory kind 'centre' is unknown; valid: gps_imu, projection_centre"):
        Trajectory(t, pos, rot, kind="centre")


def test_the_block_file_keeps_the_kind(pc_block, tmp_path):
    folder = tmp_path / "block"
    folder.mkdir()
    write_block(pc_block, folder)
    data = json.loads((folder / "block.json").read_text())
    assert [s["trajectory_kind"] for s in data["strips"]] == ["projection_centre"] * 2
    back = read_block(folder)
    assert all(s.trajectory.is_projection_centre for s in back.strips)
    edit_json(folder / "block.json", lambda d: d["strips"][1].update(trajectory_kind="antenna"))
    with pytest.raises(InputError, match=r"strips\[1\]\.trajectory_kind 'antenna' is unknown; valid: gps_imu, "
                                         r"projection_centre") as err:
        read_block(folder)
    assert "block.json" in str(err.value)


def test_a_gps_imu_block_writes_no_kind(small_block_dir):
    data = json.loads((small_block_dir / "block.json").read_text())
    assert all("trajectory_kind" not in s and "camera" not in s for s in data["strips"])


# ---------------------------------------------------------------- the model


def test_a_block_of_projection_centres_has_no_lever_arm_and_no_misalignment(pc_block):
    with pytest.warns(ProjectionCentreNote, match="every strip's trajectory is the projection centre"):
        problem = build_problem(pc_block)
    layout = Layout.of(problem)
    assert not layout.lever and not layout.misalignment
    assert pc_block.settings.switches.estimate_lever_arm  # the block asked for them; they are left out
    from ads40tri.model import keys as K
    from ads40tri.solve.factor_graph import build_graph

    graph = build_graph(problem)
    keys = {k for i in range(graph.size()) for k in graph.at(i).keys()}  # noqa: SIM118 (a factor, not a dict)
    assert K.lever_arm_key() not in keys and K.misalignment_key() not in keys


def test_the_projection_centre_block_adjusts_as_the_equivalent_gps_imu_block(pc_block):
    """The same samples as a GPS/IMU trajectory with zero lever arm and identity misalignment, both fixed:
    the same adjustment."""
    a, b = quiet_adjust(pc_block), ads40tri.adjust(as_gps_imu(pc_block), quality=NO_BLUNDERS)
    sa, sb = a.solution, b.solution  # measured: equal to the last bit (sigma0, points, fixes, sigmas)
    assert sa.sigma0 == pytest.approx(sb.sigma0, rel=SAME_RTOL)
    assert sa.redundancy == sb.redundancy and len(sa.iterations) == len(sb.iterations)
    np.testing.assert_allclose(sa.state.points_m, sb.state.points_m, rtol=0, atol=1e-7)
    np.testing.assert_allclose(sa.state.fix_centre_m, sb.state.fix_centre_m, rtol=0, atol=1e-7)
    np.testing.assert_allclose(sa.state.world_R_fix, sb.state.world_R_fix, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.point_sigmas(), b.point_sigmas(), rtol=1e-7)


def test_the_projection_centre_block_fits_its_noise(pc_block):
    s = quiet_adjust(pc_block).summary()
    r = s["redundancy"]
    lo, hi = np.sqrt(chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], r) / r)
    assert lo < s["sigma0"] < hi, (s["sigma0"], lo, hi)  # measured: 0.986, band 0.913-1.088 at r = 707
    assert s["lever_arm_m"]["estimated"] is False and s["misalignment_deg"]["estimated"] is False
    assert "every strip's trajectory is the projection centre" in s["calibration_note"]
    assert s["check_points"]["rmse_gsd"][2] < 1.0


def test_mixed_trajectories_jacobians_match_numerical_derivatives(pc_block):
    """One projection-centre and one GPS/IMU strip, with datum and strip GPS: every factor against central differences.

    The lever arm and misalignment stay (the GPS/IMU strip needs them) and
    the projection-centre strip's rows do not depend on them.
    """
    block = with_switches(mixed(ads40tri.simulate(ads40tri.preset("small", seed=3))[0]), estimate_datum=True,
                          strip_gps="shift+drift")
    problem = build_problem(block)
    layout = Layout.of(problem)
    assert layout.lever and layout.misalignment
    assert problem.fix_projection_centre is not None and problem.fix_projection_centre.sum() == problem.fixes_of_strip(0).size
    state = moved_state(problem, np.random.default_rng(21))
    rng = np.random.default_rng(22)
    calib = np.arange(layout.lever_offset, layout.size)  # lever arm, misalignment, datum, strip GPS
    fixes = layout.fix_offset + np.concatenate([6 * problem.fixes_of_strip(0)[:2, None] + np.arange(6),
                                                6 * problem.fixes_of_strip(1)[:1, None] + np.arange(6)]).ravel()
    points = rng.choice(3 * block.n_points, 6, replace=False)
    assert_model_jacobian(problem, state, np.concatenate([calib, fixes, points]))
    from ads40tri.solve.residuals import evaluate

    lin = evaluate(problem, state, jacobians=True)
    pc = problem.fix_projection_centre
    assert not lin.gps_jlever[pc].any() and not lin.imu_jmis[pc].any()
    assert lin.gps_jlever[~pc].any() and lin.imu_jmis[~pc].any()


def test_mixed_trajectories_graph_matches_the_batch_model(pc_block):
    block = with_switches(mixed(ads40tri.simulate(ads40tri.preset("small", seed=3))[0]), estimate_datum=True)
    problem = build_problem(block)
    assert_graph_matches_batch(problem, moved_state(problem, np.random.default_rng(23)))
    pc_only = quiet_problem(pc_block)
    assert_graph_matches_batch(pc_only, moved_state(pc_only, np.random.default_rng(24)))


def test_the_command_line_says_once_why_there_is_no_lever_arm(run_cli, tmp_path):
    block = tmp_path / "block"
    assert run_cli(["simulate", block, "--preset", "small", "--seed", "3",
                    "--set", 'trajectory_kind="projection_centre"']).code == 0
    run = run_cli(["adjust", block, "-o", tmp_path / "res", "--no-blunder-detection"])
    assert run.code == 0
    notes = [ln for ln in run.err.splitlines() if ln.startswith("ads40tri: note: ")]
    assert len(notes) == 1 and "lever arm and the misalignment are not estimated" in notes[0]


def test_gtsam_levenberg_marquardt_on_the_graph_finds_the_batch_solution():
    """A tiny block of one projection-centre and one GPS/IMU strip: GTSAM's optimizer on the CustomFactor graph and
    the batch engine reach the same cost, points and lever arm."""
    from conftest import gtsam_optimum

    from ads40tri.solve.factor_graph import build_graph
    from ads40tri.solve.lm import solve

    block = mixed(ads40tri.simulate(ads40tri.preset("small", seed=3, strip_length_m=1500.0, tie_across=4,
                                                    n_check=2))[0])
    problem = build_problem(block)
    cost, theirs = gtsam_optimum(problem, build_graph(problem))
    ours = solve(problem)
    assert cost == pytest.approx(ours.cost, rel=1e-6)
    assert np.abs(theirs.points_m - ours.state.points_m).max() / problem.gsd_m() < 1e-3
    np.testing.assert_allclose(theirs.lever_arm_m, ours.state.lever_arm_m, atol=1e-5)
