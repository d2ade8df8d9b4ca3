"""The demo preset as the issue states it: corner control, check points, calibration."""

import json

import numpy as np
import pytest

import ads40tri
from ads40tri.geometry.rotation import log_so3, matrix_to_opk
from ads40tri.io.tables import read_table

MAX_XY_GSD, MAX_Z_GSD = 0.5, 0.8  # check-point RMSE targets
SIGMA0_BAND = (0.9, 1.1)
N_SIGMA = 3.0  # calibration recovered within this many sigmas
# what the results files keep of a number: half a unit of the last decimal written, and a little for binary round-off
FILE_MM = 0.51e-4  # coordinates, %.4f metres
FILE_MICRO = 0.51e-6  # sigmas (%.6f metres) and times (%.6f seconds)
FILE_ANGLE_DEG = 0.51e-8  # angles and angle sigmas, %.8f degrees
FILE_PX = 0.51e-5  # image residuals, %.5f pixels


@pytest.fixture(scope="module")
def demo():
    block, truth = ads40tri.simulate(ads40tri.preset("demo", seed=1))
    return block, truth, ads40tri.adjust(block)


def test_converges_with_sigma0_near_one(demo):
    _, _, res = demo
    assert res.solution.converged
    assert SIGMA0_BAND[0] <= res.sigma0 <= SIGMA0_BAND[1]


def test_check_point_rmse_within_targets(demo):
    block, _, res = demo
    s = res.summary()
    assert s["check_points"]["count"] >= 8
    rx, ry, rz = s["check_points"]["rmse_gsd"]
    assert rx <= MAX_XY_GSD and ry <= MAX_XY_GSD and rz <= MAX_Z_GSD
    assert int(np.sum(block.control.kind == "full")) == 4


def test_calibration_recovered_within_three_sigma(demo):
    _, truth, res = demo
    st = res.solution.state
    lever_z = (st.lever_arm_m - truth.calibration.lever_arm_m) / np.sqrt(np.diag(res.covariances.lever_arm))
    assert np.all(np.abs(lever_z[:2]) < N_SIGMA)  # lever arm z is not determinable (test_determinability.py)
    mis = log_so3(truth.calibration.sensor_R_imu.T @ st.sensor_R_imu)
    mis_z = mis / np.sqrt(np.diag(res.covariances.misalignment))
    assert np.all(np.abs(mis_z) < N_SIGMA)


def test_results_folder_round_trip(demo, tmp_path):
    block, _truth, res = demo
    out = res.write(tmp_path / "results", orientation_step=50)
    names = {p.name for p in out.iterdir()}
    assert names == {"summary.json", "points.csv", "fixes.csv", "residuals.csv", "control_residuals.csv", "fix_residuals.csv",
                     "blunders.csv", "precision.csv", "orientation_S1.csv", "orientation_S2.csv", "orientation_S3.csv",
                     "check_covariance.csv"}
    chk = block.control.point[block.control.kind == "check"]
    cc = read_table(out / "check_covariance.csv", {"point_i": str, "axis_i": str, "point_j": str, "axis_j": str,
                                                   "covariance_m2": float})
    joint = res.covariances.joint_points(chk)
    i, j = np.triu_indices(joint.shape[0])
    assert list(cc["point_i"]) == [block.point_ids[chk[k]] for k in i // 3]
    np.testing.assert_allclose(cc["covariance_m2"], joint[i, j], rtol=1e-8, atol=0)
    summary = json.loads((out / "summary.json").read_text())
    expected = res.summary()
    for key in ("sigma0", "converged", "iterations", "n_observations", "n_unknowns", "redundancy", "n_points"):
        assert summary[key] == expected[key], key
    for key in ("misalignment_deg", "lever_arm_m"):
        assert summary[key]["values"] == list(expected[key]["values"]), key
        assert summary[key]["sigmas"] == list(expected[key]["sigmas"]), key
    assert summary["check_points"]["rmse_m"] == list(expected["check_points"]["rmse_m"])

    st = res.solution.state
    pts = read_table(out / "points.csv", {"point_id": str, "x": float, "y": float, "z": float, "sx": float,
                                          "sy": float, "sz": float, "n_rays": int, "n_active_rays": int, "kind": str})
    assert list(pts["point_id"]) == list(block.point_ids)
    np.testing.assert_allclose(np.column_stack([pts["x"], pts["y"], pts["z"]]), st.points_m, rtol=0, atol=FILE_MM)
    np.testing.assert_allclose(np.column_stack([pts["sx"], pts["sy"], pts["sz"]]), res.point_sigmas(), rtol=0,
                               atol=FILE_MICRO)
    np.testing.assert_array_equal(pts["n_rays"], block.rays_per_point())
    np.testing.assert_array_equal(pts["n_active_rays"], res.active_rays())
    assert list(pts["kind"]) == list(res.point_kinds())

    fixes = read_table(out / "fixes.csv", {"strip": str, "index": int, "time_s": float, "x": float, "y": float,
                                           "z": float, "omega_deg": float, "phi_deg": float, "kappa_deg": float,
                                           "sx": float, "sy": float, "sz": float})
    prob = res.problem
    assert list(fixes["strip"]) == [block.strip_names[i] for i in prob.fix_strip]
    np.testing.assert_array_equal(fixes["index"], prob.fix_local)
    np.testing.assert_allclose(fixes["time_s"], prob.fix_time_s, rtol=0, atol=FILE_MICRO)
    np.testing.assert_allclose(np.column_stack([fixes["x"], fixes["y"], fixes["z"]]), st.fix_centre_m, rtol=0,
                               atol=FILE_MM)
    opk = np.column_stack([fixes["omega_deg"], fixes["phi_deg"], fixes["kappa_deg"]])
    np.testing.assert_allclose(opk, matrix_to_opk(st.world_R_fix), rtol=0, atol=FILE_ANGLE_DEG)
    position_sigma = np.sqrt(np.einsum("nii->ni", res.covariances.fix_position_world))
    np.testing.assert_allclose(np.column_stack([fixes["sx"], fixes["sy"], fixes["sz"]]), position_sigma, rtol=0,
                               atol=FILE_MICRO)

    resid = read_table(out / "residuals.csv", {"point_id": str, "vx_px": float, "vy_px": float, "flagged": str})
    assert list(resid["point_id"]) == list(block.point_ids[block.observations.point])
    np.testing.assert_allclose(np.column_stack([resid["vx_px"], resid["vy_px"]]), res.image_residuals_px(), rtol=0,
                               atol=FILE_PX)
    np.testing.assert_array_equal(resid["flagged"] == "true", res.flagged("image"))
