"""Blocks and results in a mapping CRS: files, round trips and bad input through the command line.

The fixture ``earth_block_dir`` is a small block simulated on the earth in
ETRS89 / UTM zone 32N with ellipsoidal heights: geographic trajectories
(NED roll, pitch, heading), control points in the CRS. Tests copy it
before changing anything.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import edit_json, folder_digest, read_rows, set_value

import ads40tri
from ads40tri.geometry.frames import block_centre
from ads40tri.geometry.rotation import log_so3, matrix_to_opk, opk_to_matrix
from ads40tri.io import mapping_files as frameio
from ads40tri.io.block_files import write_block
from ads40tri.io.tables import read_table

FILE_POSITION_ATOL_M = 1e-5  # positions through the files' decimals (1e-11 degrees, 1 micrometre)
FILE_ANGLE_ATOL = 1e-9  # rotation matrix entries through 1e-10 degrees
CONTROL_ATOL_M = 2e-4  # control points are written to 0.1 mm
RESULTS_ATOL_M = 2e-3  # results files hold millimetres and 1e-8 degrees
CRS = "EPSG:25832"


@pytest.fixture(scope="module")
def earth_block_dir(simulated_block):
    """A small block on the earth (preset ``small``, seed 4, EPSG:25832 with ellipsoidal heights)."""
    return simulated_block("small", seed=4, crs=CRS, crs_heights="ellipsoidal", earth_centre_deg=(51.0, 10.2))


@pytest.fixture()
def earth_copy(earth_block_dir, block_copy):
    return block_copy(earth_block_dir)


def edit_mapping(folder: Path, **changes) -> None:
    """Change keys of block.json's mapping section (None removes a key)."""

    def change(data):
        for key, value in changes.items():
            if value is None:
                data["mapping"].pop(key, None)
            else:
                data["mapping"][key] = value

    edit_json(folder / "block.json", change)


def same_trajectories(a, b, atol_m=FILE_POSITION_ATOL_M) -> None:
    for sa, sb in zip(a.strips, b.strips):
        assert np.abs(sa.trajectory.antenna_m - sb.trajectory.antenna_m).max() < atol_m
        assert np.abs(sa.trajectory.world_R_imu - sb.trajectory.world_R_imu).max() < FILE_ANGLE_ATOL


def test_files_are_geographic_and_read_back(earth_block_dir):
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=4, crs=CRS, crs_heights="ellipsoidal",
                                                 earth_centre_deg=(51.0, 10.2)))
    read = ads40tri.read_block(earth_block_dir)
    header, rows = read_rows(earth_block_dir / "trajectory_S1.csv")
    assert header == list(frameio.GEOGRAPHIC_COLUMNS)
    assert abs(float(rows[0][1]) - 51.0) < 0.1 and abs(float(rows[0][2]) - 10.2) < 0.2
    ctrl = read_table(earth_block_dir / "control_points.csv", {"x": float, "y": float})
    assert np.all(ctrl["x"] > 4e5) and np.all(ctrl["y"] > 5.5e6)  # UTM eastings and northings
    same_trajectories(block, read)
    assert np.abs(block.control.xyz_m - read.control.xyz_m).max() < CONTROL_ATOL_M
    assert read.frame.origin == block.frame.origin and read.frame.settings.crs == CRS


def test_origin_derived_from_the_block_centre(earth_copy, earth_block_dir):
    edit_mapping(earth_copy, origin="centre")
    given, derived = ads40tri.read_block(earth_block_dir), ads40tri.read_block(earth_copy)
    lat = np.concatenate([read_table(p, {"lat_deg": float})["lat_deg"] for p in sorted(earth_copy.glob("traj*.csv"))])
    lon = np.concatenate([read_table(p, {"lon_deg": float})["lon_deg"] for p in sorted(earth_copy.glob("traj*.csv"))])
    assert derived.frame.origin == pytest.approx(block_centre(lat, lon))
    # another origin moves the frame rigidly: distances stay
    d_given = np.linalg.norm(given.control.xyz_m[1:] - given.control.xyz_m[0], axis=1)
    d_derived = np.linalg.norm(derived.control.xyz_m[1:] - derived.control.xyz_m[0], axis=1)
    assert np.abs(d_given - d_derived).max() < 1e-6


@pytest.mark.parametrize("changes", [{"local_level": "ENU"}, {"control": "local"}])
def test_other_conventions_round_trip(earth_block_dir, tmp_path, changes):
    block = ads40tri.read_block(earth_block_dir)
    other = replace(block, frame=frameio.with_frame_settings(block.frame, **changes))
    (tmp_path / "b").mkdir()
    write_block(other, tmp_path / "b")
    read = ads40tri.read_block(tmp_path / "b")
    same_trajectories(block, read)
    assert np.abs(block.control.xyz_m - read.control.xyz_m).max() < CONTROL_ATOL_M
    assert json.loads((tmp_path / "b" / "block.json").read_text())["mapping"][next(iter(changes))] == \
        next(iter(changes.values()))


def test_diagnostic_switch_reads_like_the_helper(earth_copy, earth_block_dir):
    edit_mapping(earth_copy, local_level_rotation=False)
    off = ads40tri.read_block(earth_copy)
    helper = frameio.ignore_local_level_rotation(ads40tri.read_block(earth_block_dir))
    same_trajectories(off, helper)
    on = ads40tri.read_block(earth_block_dir).strips[0].trajectory.world_R_imu
    turned = np.degrees(np.linalg.norm(log_so3(np.swapaxes(on, 1, 2) @ off.strips[0].trajectory.world_R_imu), axis=1))
    assert 0.003 < turned.max() < 0.05  # a few kilometres from the origin: hundredths of a degree


def test_results_in_mapping_and_geographic_terms(earth_block_dir, tmp_path):
    block = ads40tri.read_block(earth_block_dir)
    res = ads40tri.adjust(block, quality=ads40tri.QualitySettings(blunder_detection=False))
    out = res.write(tmp_path / "results", orientation_step=500)
    frame = block.frame
    pts = read_table(out / "points.csv", {"x": float, "y": float, "z": float})
    mp = read_table(out / frameio.POINTS_FILE, {"x": float, "y": float, "z": float})
    local = frame.mapping_to_local(np.column_stack([mp["x"], mp["y"], mp["z"]]))
    assert np.abs(local - np.column_stack([pts["x"], pts["y"], pts["z"]])).max() < RESULTS_ATOL_M
    geo = read_table(out / "geographic_orientation_S1.csv", dict.fromkeys(frameio.GEOGRAPHIC_COLUMNS[1:], float))
    ori = read_table(out / "orientation_S1.csv", dict.fromkeys(("x", "y", "z", "omega_deg", "phi_deg", "kappa_deg"), float))
    centre = frame.geographic_to_local(geo["lat_deg"], geo["lon_deg"], geo["h_m"])
    assert np.abs(centre - np.column_stack([ori["x"], ori["y"], ori["z"]])).max() < RESULTS_ATOL_M
    level = frameio.level_R_body(geo["roll_deg"], geo["pitch_deg"], geo["heading_deg"], "NED")
    local_R = frame.level_to_local_attitude(geo["lat_deg"], geo["lon_deg"], level)
    opk = np.column_stack([ori["omega_deg"], ori["phi_deg"], ori["kappa_deg"]])
    assert np.abs(matrix_to_opk(local_R) - opk).max() < 1e-6
    assert np.abs(local_R - opk_to_matrix(opk)).max() < 1e-7
    meta = json.loads((out / frameio.MAPPING_FILE).read_text())
    assert meta["crs"] == CRS and meta["origin_lat_lon_h"] == list(frame.origin)


# ---------------------------------------------------------------- bad input, exit 2


def assert_one_line_error(run, *needles) -> None:
    """Exit code 2 and one line ``ads40tri: error: ...`` on stderr (after any progress) holding every needle, or
    with several problems listed, the first of them holding them."""
    assert run.code == 2, run.err
    line = run.first_problem() if run.problem_lines() else run.error_line(alone=False)
    for needle in needles:
        assert needle in line, line


def corrupt_mapping(folder: Path, **changes):
    edit_mapping(folder, **changes)


def corrupt_control_far(folder: Path):
    set_value(folder / "control_points.csv", 2, "x", "100000.0")


def corrupt_trajectory_far(folder: Path):
    set_value(folder / "trajectory_S1.csv", 3, "lon_deg", "2.5")


def drop_mapping(folder: Path):
    edit_json(folder / "block.json", lambda data: data.pop("mapping"))


BAD_BLOCKS = {
    "unknown EPSG code": (lambda f: corrupt_mapping(f, crs="EPSG:999999"),
                          ("block.json", "mapping.crs 'EPSG:999999'", "not a CRS", "EPSG:4937", "EPSG:25832")),
    "no vertical component": (lambda f: corrupt_mapping(f, heights=None),
                              ("block.json", "EPSG:25832 (ETRS89 / UTM zone 32N) is 2D", "heights 'ellipsoidal'",
                               "3D CRS")),
    "gravity-related heights": (lambda f: corrupt_mapping(f, crs="EPSG:25832+5783"),
                                ("block.json", "gravity-related", "ellipsoidal")),
    "control point outside the area": (corrupt_control_far,
                                       ("control_points.csv, row 2", "point C2", "outside the area of use",
                                        "longitude 6.00 .. 12.01")),
    "trajectory sample outside the area": (corrupt_trajectory_far,
                                           ("trajectory_S1.csv, row 3", "outside the area of use of EPSG:25832")),
    "geographic trajectory without a CRS": (drop_mapping, ("trajectory_S1.csv", "needs a 'mapping' section")),
    "unknown attitude frame": (lambda f: corrupt_mapping(f, local_level="XYZ"),
                               ("block.json", "mapping.local_level 'XYZ' is unknown; valid: NED, ENU")),
    "unknown key": (lambda f: corrupt_mapping(f, datum="x"), ("block.json", "unknown key 'datum'; valid: crs")),
    "origin not a position": (lambda f: corrupt_mapping(f, origin=[1, 2]),
                              ("block.json", "mapping.origin must be \"centre\" or [lat_deg, lon_deg, h_m]")),
}


@pytest.mark.parametrize("case", sorted(BAD_BLOCKS))
def test_bad_mapping_input_exits_2(case, earth_copy, run_cli):
    corrupt, needles = BAD_BLOCKS[case]
    corrupt(earth_copy)
    before = folder_digest(earth_copy)
    out = earth_copy.parent / "results"
    res = run_cli(["adjust", earth_copy, "-o", out])
    assert_one_line_error(res, *needles)
    assert folder_digest(earth_copy) == before and not out.exists()
    assert not list(earth_copy.parent.glob(".results.*"))


@pytest.mark.parametrize("argv, needles", [
    (["--crs", "EPSG:999999"], ("--crs 'EPSG:999999' is not a CRS", "EPSG:4937")),
    (["--crs", "EPSG:25832"], ("--crs EPSG:25832 (ETRS89 / UTM zone 32N) is 2D", "--heights")),
    (["--heights", "ellipsoidal"], ("--heights needs --crs",)),
    (["--crs", "EPSG:2056", "--heights", "ellipsoidal", "--set", "earth_centre_deg=[46.5,5.99]"],
     ("does not fit", "outside the area of use of EPSG:2056", "latitude 45.82 .. 47.81")),
])
def test_bad_simulate_crs_exits_2(argv, needles, tmp_path, run_cli):
    res = run_cli(["simulate", tmp_path / "sim", *argv])
    assert_one_line_error(res, *needles)
    assert not (tmp_path / "sim").exists()


def test_simulate_crs_command(tmp_path, run_cli):
    res = run_cli(["--json", "simulate", tmp_path / "sim", "--preset", "small", "--crs", "EPSG:4937"])
    info = res.json()
    assert res.code == 0 and info["crs"] == "EPSG:4937" and info["crs_name"] == "ETRS89"
    block = ads40tri.read_block(tmp_path / "sim")
    assert block.frame.settings.local_level == "NED" and block.frame.crs.is_geographic
    header, _ = read_rows(tmp_path / "sim" / "control_points.csv")
    assert header[:4] == ["point_id", "x", "y", "z"]


def test_local_trajectories_need_an_origin(small_block_dir, block_copy, tmp_path, run_cli):
    """A block in local coordinates may name its CRS, but must then say where its origin is."""
    folder = block_copy(small_block_dir)
    edit_json(folder / "block.json", lambda data: data.update(mapping={"crs": "EPSG:4937", "control": "local"}))
    res = run_cli(["adjust", folder, "-o", tmp_path / "results"])
    assert_one_line_error(res, "block.json", "mapping.origin is needed", "[lat_deg, lon_deg, h_m]")
    edit_json(folder / "block.json", lambda data: data["mapping"].update(origin=[48.0, 11.0, 0.0]))
    local, framed = ads40tri.read_block(small_block_dir), ads40tri.read_block(folder)
    assert framed.frame.origin == (48.0, 11.0, 0.0)
    assert np.array_equal(local.control.xyz_m, framed.control.xyz_m)
    same_trajectories(local, framed, atol_m=1e-12)
