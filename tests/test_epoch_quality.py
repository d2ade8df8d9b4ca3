"""GPS/IMU sigmas per epoch and GPS outages: files, weights per fix, both paths alike, seeded statistics."""

import json
import re
from dataclasses import fields, replace

import numpy as np
import pytest
from conftest import assert_graph_matches_batch, assert_model_jacobian, moved_state, set_value
from scipy import stats

import ads40tri
from ads40tri.errors import InputError, SettingsError, SingularDesignError
from ads40tri.io import block_files
from ads40tri.io import mapping_files as frameio
from ads40tri.io.tables import read_header
from ads40tri.io.trajectory_files import ECEF
from ads40tri.io.trajectory_sigmas import ATTITUDE_SIGMA_COLUMNS, OUTAGE_COLUMN, POSITION_SIGMA_COLUMNS
from ads40tri.model import checks
from ads40tri.model.block import ImageObservations
from ads40tri.model.epoch_quality import outage_at
from ads40tri.settings import GpsImuErrors
from ads40tri.solve import lm
from ads40tri.solve.covariances import covariances
from ads40tri.solve.layout import Layout
from ads40tri.solve.problem import build_problem
from ads40tri.solve.residuals import evaluate, fix_misalignments, gps_residuals, imu_residuals

PROFILE = ((0.0, 0.5), (0.5, 12.0), (1.0, 0.5))  # the sigmas vary 24-fold along each strip
OUTAGE = (2, 20.0, 40.0)  # 20 s without GPS in the middle of strip S2 (its scan lasts about 57 s)
SEEDS = (1, 2, 3, 4)
LEVEL = 0.999  # two-sided level of the chi-square bands
SIGMA_RTOL = 1e-5  # sigmas are written to six significant digits
TAUS = GpsImuErrors("gauss-markov", (30.0, 40.0, 50.0), (20.0, 25.0, 60.0))


def chi2_band(dof, level=LEVEL):
    return stats.chi2.ppf((1 - level) / 2, dof), stats.chi2.ppf(1 - (1 - level) / 2, dof)


def block_wide(block):
    """The same block with the trajectories' quality columns left out (block.json's sigmas, no outage)."""
    strips = tuple(replace(s, trajectory=replace(s.trajectory, quality=None)) for s in block.strips)
    return replace(block, strips=strips)


def adjusted(block, truth):
    """Problem, solution, check-point errors (adjusted - true, m) and their a posteriori covariances (unscaled)."""
    problem = build_problem(block)
    sol = lm.solve(problem)
    cov = covariances(problem, sol, scale_by_sigma0=False)
    chk = block.control.point[block.control.kind == "check"]
    return problem, sol, sol.state.points_m[chk] - truth.points_m[chk], cov.points[chk], cov


@pytest.fixture(scope="module")
def profiled():
    return ads40tri.simulate(ads40tri.preset("small", seed=5, ideal=True, sigma_profile=PROFILE, gps_outage=OUTAGE))


# ---- files ----------------------------------------------------------------------------------------------------------
def test_the_simulator_writes_the_sigmas_and_the_outage(simulated_block):
    folder = simulated_block("demo", seed=1, ideal=True, sigma_profile=PROFILE, gps_outage=OUTAGE)
    header = read_header(folder / "trajectory_S2.csv")
    assert [*POSITION_SIGMA_COLUMNS, *ATTITUDE_SIGMA_COLUMNS, OUTAGE_COLUMN] == header[-7:]
    block = ads40tri.read_block(folder)
    nominal = ads40tri.preset("demo")
    for i, st in enumerate(block.strips):
        tr, q = st.trajectory, st.trajectory.quality
        scan = st.row_to_time(st.last_row) - st.row_to_time(st.first_row)
        factor = np.interp(np.clip((tr.time_s - st.row_to_time(st.first_row)) / scan, 0, 1), *zip(*PROFILE))
        np.testing.assert_allclose(q.attitude_sigma_deg, np.outer(factor, nominal.imu_sigma_deg), rtol=SIGMA_RTOL)
        flagged = (tr.time_s >= OUTAGE[1]) & (tr.time_s <= OUTAGE[2]) & (i == 1)
        if i == 1:
            np.testing.assert_array_equal(q.gps_outage, flagged)
            assert OUTAGE_COLUMN in read_header(folder / f"trajectory_{st.name}.csv")
        else:  # the strips without an outage carry no flags
            assert q.gps_outage is None
        outside = ~flagged
        np.testing.assert_allclose(q.position_sigma_m[outside], np.outer(factor, nominal.gps_sigma_m)[outside],
                                   rtol=SIGMA_RTOL)
        assert np.all(q.position_sigma_m[flagged] >= np.outer(factor, nominal.gps_sigma_m)[flagged] * (1 - 1e-5))
    truth = json.loads((folder / "truth" / "calibration.json").read_text())
    assert truth["gps_outage"]["strip"] == "S2" and truth["gps_outage"]["start_s"] == OUTAGE[1]
    assert truth["sigma_profile"] == [list(p) for p in PROFILE]


def test_quality_columns_survive_writing_and_reading_in_every_file_form(simulated_block, tmp_path):
    folder = simulated_block("small", seed=6, crs="EPSG:4979", earth_centre_deg=(23.5, 57.8), sigma_profile=PROFILE,
                             gps_outage=(1, 5.0, 15.0))
    geographic = ads40tri.read_block(folder)  # the simulator writes geographic trajectories on the earth
    frame = frameio.with_frame_settings(geographic.frame, crs="EPSG:4978", heights="")
    ecef = replace(geographic, frame=frame, strips=tuple(
        replace(st, trajectory=replace(st.trajectory, file_frame=ECEF)) for st in geographic.strips))
    flat = ads40tri.read_block(simulated_block("small", seed=6, sigma_profile=PROFILE, gps_outage=(1, 5.0, 15.0)))
    for name, block in (("ecef", ecef), ("flat", flat), ("geographic", geographic)):
        out = tmp_path / name
        out.mkdir()
        block_files.write_block(block, out)
        assert OUTAGE_COLUMN in read_header(out / "trajectory_S1.csv")
        for a, b in zip(block.strips, ads40tri.read_block(out).strips):
            qa, qb = a.trajectory.quality, b.trajectory.quality
            np.testing.assert_allclose(qb.position_sigma_m, qa.position_sigma_m, rtol=SIGMA_RTOL)
            np.testing.assert_allclose(qb.attitude_sigma_deg, qa.attitude_sigma_deg, rtol=SIGMA_RTOL)
            np.testing.assert_array_equal(qb.gps_outage, qa.gps_outage)
        assert ads40tri.read_block(out).strips[0].trajectory.quality.has_outage


@pytest.mark.parametrize(("column", "value", "expected"), [
    ("sigma_y_m", "-0.05", "sigma_y_m is -0.05; expected a positive finite sigma"),
    ("sigma_kappa_deg", "0", "sigma_kappa_deg is 0.0; expected a positive finite sigma"),
    ("sigma_x_m", "nan", "sigma_x_m"),
    ("gps_outage", "2", "gps_outage is 2; expected 1 (no GPS solution) or 0"),
])
def test_a_bad_quality_value_names_the_file_and_row(simulated_block, block_copy, column, value, expected):
    folder = block_copy(simulated_block("small", seed=6, sigma_profile=PROFILE, gps_outage=(1, 5.0, 15.0)))
    set_value(folder / "trajectory_S1.csv", 17, column, value)
    with pytest.raises(InputError) as err:
        ads40tri.read_block(folder)
    text = str(err.value)
    assert "trajectory_S1.csv" in text and "row 17" in text and expected in text and "\n" not in text


def test_a_triple_given_in_part_is_refused(simulated_block, block_copy):
    folder = block_copy(simulated_block("small", seed=6, sigma_profile=PROFILE))
    path = folder / "trajectory_S2.csv"
    lines = path.read_text().splitlines()
    drop = lines[0].split(",").index("sigma_phi_deg")
    path.write_text("\n".join(",".join(c for j, c in enumerate(ln.split(",")) if j != drop) for ln in lines) + "\n")
    with pytest.raises(InputError, match=r"trajectory_S2.csv.*'sigma_omega_deg' needs sigma_phi_deg too"):
        ads40tri.read_block(folder)


@pytest.mark.parametrize("bad", [{"sigma_profile": ((0.5, 1.0), (0.2, 2.0))}, {"sigma_profile": ((0.0, -1.0),)},
                                 {"gps_outage": (4, 10.0, 20.0)}, {"gps_outage": (1, 20.0, 10.0)},
                                 {"gps_outage": (1, 10.0)}, {"gps_outage_error_m": -1.0}])
def test_bad_simulator_settings_are_refused(bad):
    with pytest.raises(SettingsError):
        ads40tri.preset("small", **bad)


# ---- weights per fix ----------------------------------------------------------------------------------------------
def test_each_fix_is_weighted_by_its_own_interpolated_sigma(profiled):
    """Whitened GPS and IMU rows are the raw residuals over the sigma interpolated at the fix time; none in the outage."""
    block = profiled[0]
    problem = build_problem(block)
    state = moved_state(problem, np.random.default_rng(4))
    lin = evaluate(problem, state)
    gps_sigma, imu_sigma, outage = np.empty((problem.n_fixes, 3)), np.empty((problem.n_fixes, 3)), []
    for i, st in enumerate(block.strips):  # independently of the model's interpolation: one fix at a time
        tr, q = st.trajectory, st.trajectory.quality
        for k in problem.fixes_of_strip(i):
            t = problem.fix_time_s[k]
            j = np.searchsorted(tr.time_s, t) - 1
            s = (t - tr.time_s[j]) / (tr.time_s[j + 1] - tr.time_s[j])
            gps_sigma[k] = (1 - s) * q.position_sigma_m[j] + s * q.position_sigma_m[j + 1]
            imu_sigma[k] = (1 - s) * q.attitude_sigma_deg[j] + s * q.attitude_sigma_deg[j + 1]
            outage.append(q.gps_outage is not None and bool(q.gps_outage[j] or q.gps_outage[j + 1]))
    outage = np.array(outage)
    assert 2 <= outage.sum() < problem.fixes_of_strip(1).size and gps_sigma.max() > 10 * gps_sigma.min()
    raw_gps = gps_residuals(state.world_R_fix, state.fix_centre_m, state.lever_arm_m, problem.gps_antenna_m)[0]
    raw_imu = imu_residuals(state.world_R_fix, fix_misalignments(state.sensor_R_imu, None), problem.imu_R)[0]
    np.testing.assert_allclose(lin.gps_r[~outage], raw_gps[~outage] / gps_sigma[~outage], rtol=1e-12)
    assert not np.any(lin.gps_r[outage])
    np.testing.assert_allclose(lin.imu_r, raw_imu / np.radians(imu_sigma), rtol=1e-12)
    np.testing.assert_array_equal(problem.gps_outage(), outage)
    counted = lm.count_observations(evaluate(problem, state, True))
    priors = sum(r.size for r in lin.prior_residuals())
    control = int(np.count_nonzero(lin.ctrl_w))
    assert counted == 2 * len(block.observations) + 3 * (2 * problem.n_fixes - outage.sum()) + priors + control


def test_without_quality_columns_the_block_wide_sigmas_apply(profiled):
    problem = build_problem(block_wide(profiled[0]))
    assert problem.quality is None
    sto = problem.block.settings.stochastic
    np.testing.assert_array_equal(problem.gps_sigma_m(), np.tile(sto.gps_sigma_m, (problem.n_fixes, 1)))
    assert not np.any(problem.gps_outage())


def test_outage_flags_of_times_between_samples():
    t = np.arange(6.0)
    flags = np.array([0, 0, 1, 1, 0, 0], bool)
    got = outage_at(t, flags, np.array([0.5, 1.0, 1.5, 2.0, 3.5, 4.0, 4.5]))
    np.testing.assert_array_equal(got, [False, False, True, True, True, False, False])


@pytest.mark.parametrize("errors", [None, TAUS])
def test_graph_equals_batch_with_sigmas_per_fix_and_an_outage(profiled, errors):
    block = profiled[0] if errors is None else replace(profiled[0], settings=replace(profiled[0].settings,
                                                                                      gps_imu_errors=errors))
    problem = build_problem(block)
    assert_graph_matches_batch(problem, moved_state(problem, np.random.default_rng(8)))


def test_the_correlated_gps_process_starts_afresh_after_an_outage(profiled):
    block = replace(profiled[0], settings=replace(profiled[0].settings, gps_imu_errors=TAUS))
    problem, white = build_problem(block), build_problem(profiled[0])
    state = moved_state(problem, np.random.default_rng(9))
    lin, lin_white = evaluate(problem, state, True), evaluate(white, state, True)
    outage = problem.gps_outage()
    after = np.nonzero(~outage & np.r_[False, outage[:-1]])[0]
    assert after.size == 1
    np.testing.assert_array_equal(lin.gps_r[after], lin_white.gps_r[after])
    assert not np.any(lin.gps_jprev[after]) and not np.any(lin.gps_r[outage]) and not np.any(lin.gps_jprev[outage])
    assert np.any(lin.gps_jprev[after + 1])  # and correlated again from the next fix on


def test_jacobians_with_sigmas_per_fix_are_numerical_derivatives(profiled):
    problem = build_problem(profiled[0])
    state = moved_state(problem, np.random.default_rng(10))
    layout = Layout.of(problem)
    out = np.nonzero(problem.gps_outage())[0]
    fixes = layout.fix_offset + np.concatenate([6 * out[:1] + np.arange(6), 6 * (out[:1] + 2) + np.arange(6)])
    calib = layout.lever_offset + np.arange(6)  # lever arm and misalignment
    assert_model_jacobian(problem, state, np.concatenate([calib, fixes, [0, 1, 2]]))


# ---- seeded statistics --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def profile_runs():
    runs = []
    for seed in SEEDS:
        block, truth = ads40tri.simulate(ads40tri.preset("demo", seed=seed, ideal=True, sigma_profile=PROFILE))
        runs.append((adjusted(block, truth), adjusted(block_wide(block), truth)))
    return runs


def test_per_epoch_sigmas_give_sigma0_within_the_redundancy_band(profile_runs):
    for (_, sol, *_), _ in profile_runs:
        lo, hi = chi2_band(sol.redundancy)
        assert lo < sol.sigma0**2 * sol.redundancy < hi, sol.sigma0
    # the test can fail: with the block-wide sigma the same blocks are far outside
    assert all(wide[1].sigma0 > 1.5 for _, wide in profile_runs)


def test_per_epoch_sigmas_give_check_points_at_their_predicted_accuracy(profile_runs):
    z2 = np.concatenate([np.einsum("ni,nij,nj->n", e, np.linalg.inv(c), e) for (_, _, e, c, _), _ in profile_runs])
    lo, hi = chi2_band(3 * z2.size)
    assert lo < z2.sum() < hi, z2.sum()
    epoch = np.sqrt(np.mean(np.concatenate([run[0][2] for run in profile_runs]) ** 2))
    wide = np.sqrt(np.mean(np.concatenate([run[1][2] for run in profile_runs]) ** 2))
    assert epoch < 0.8 * wide, (epoch, wide)  # measured: 0.087 m against 0.176 m


@pytest.fixture(scope="module")
def outage_runs():
    runs = []
    for seed in SEEDS:
        block, truth = ads40tri.simulate(ads40tri.preset("demo", seed=seed, ideal=True, gps_outage=OUTAGE))
        plain, plain_truth = ads40tri.simulate(ads40tri.preset("demo", seed=seed, ideal=True))
        runs.append((adjusted(block, truth), adjusted(plain, plain_truth)))
    return runs


def test_an_outage_still_adjusts_with_larger_sigmas_in_the_outage(outage_runs):
    for (problem, sol, _, _, cov), _ in outage_runs:
        out, strip = problem.gps_outage(), problem.fix_strip == 1
        assert out.sum() >= 2 and sol.converged
        lo, hi = chi2_band(sol.redundancy)
        assert lo < sol.sigma0**2 * sol.redundancy < hi, sol.sigma0
        horizontal = np.sqrt(cov.fix_position_world[:, 0, 0] + cov.fix_position_world[:, 1, 1])
        assert horizontal[out].min() > 1.3 * np.median(horizontal[strip & ~out]), horizontal[strip]


def test_an_outage_keeps_the_check_points_at_their_predicted_accuracy(outage_runs):
    z2 = np.concatenate([np.einsum("ni,nij,nj->n", e, np.linalg.inv(c), e) for (_, _, e, c, _), _ in outage_runs])
    lo, hi = chi2_band(3 * z2.size)
    assert lo < z2.sum() < hi, z2.sum()
    with_outage = np.sqrt(np.mean(np.concatenate([run[0][2] for run in outage_runs]) ** 2))
    without = np.sqrt(np.mean(np.concatenate([run[1][2] for run in outage_runs]) ** 2))
    assert with_outage < 1.25 * without, (with_outage, without)


def test_an_outage_without_image_rays_is_named_by_the_design_check():
    block, _ = ads40tri.simulate(ads40tri.preset("demo", seed=1, ideal=True, gps_outage=(2, 10.0, 40.0)))
    problem = build_problem(block)
    out = np.nonzero(problem.gps_outage())[0]
    lo, hi = problem.fix_time_s[out[0] - 1], problem.fix_time_s[out[-1] + 1]
    obs = block.observations
    keep = ~((obs.strip == 1) & (problem.obs_time_s > lo) & (problem.obs_time_s < hi))
    kept = ImageObservations(*[getattr(obs, f.name)[keep] for f in fields(ImageObservations)])
    bare, _ = checks.drop_orphans(replace(block, observations=kept))
    with pytest.raises(SingularDesignError, match=r"fixes lie in a GPS outage") as err:
        lm.solve(build_problem(bare))
    assert "strip S2" in str(err.value)
    assert lm.solve(build_problem(block_wide(bare))).converged  # with GPS there the same block adjusts


# ---- results ------------------------------------------------------------------------------------------------------
@pytest.mark.slow  # simulates, adjusts with blunder detection and writes the report
def test_summary_report_and_command_line_state_the_outage(simulated_block, tmp_path, run_cli):
    folder = simulated_block("demo", seed=2, ideal=True, sigma_profile=PROFILE, gps_outage=OUTAGE)
    res = tmp_path / "res"
    run = run_cli(["adjust", folder, "-o", res])
    assert run.code == 0
    # the summary goes to stderr, as progress; the first and last sample flagged (100 Hz)
    assert re.search(r"GPS outage on strip S2, 20\.0\d \.\. (39\.99|40\.00) s: \d+ fixes without GPS", run.err), run.err
    summary = json.loads((res / "summary.json").read_text())
    ep = summary["gps_imu_epochs"]
    assert ep["per_epoch_sigmas"] and ep["n_fixes_without_gps"] >= 2
    (o,) = ep["gps_outages"]
    assert o["strip"] == "S2" and o["n_fixes_without_gps"] == ep["n_fixes_without_gps"]
    assert min(o["fix_position_sigma_m"][:2]) > max(o["median_sigma_with_gps_m"][:2])
    assert ep["gps_sigma_m"]["max"][0] > 10 * ep["gps_sigma_m"]["min"][0]
    fixes = (res / "fix_residuals.csv").read_text().splitlines()
    assert sum(",nan," in ln for ln in fixes if ln.startswith("gps,")) == ep["n_fixes_without_gps"]
    assert run_cli(["report", res]).code == 0
    assert "GPS outage on strip S2" in (res / "report.txt").read_text()
