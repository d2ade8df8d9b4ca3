"""Geocentric block CRSs and ECEF trajectory files: the same block in ECEF reads, writes and adjusts the same."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pyproj
import pytest
from conftest import edit_json
from pyproj.crs import GeocentricCRS

import ads40tri
from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.frames import FrameSettings, local_frame, mapping_crs
from ads40tri.geometry.geodesy import ecef_to_geodetic
from ads40tri.io import mapping_files as frameio
from ads40tri.io.block_files import write_block
from ads40tri.io.tables import read_header, read_table
from ads40tri.io.trajectory_files import ECEF, ECEF_COLUMNS
from ads40tri.settings import TrajectoryInterpolation

POSITION_ATOL_M = 1e-5  # geographic files hold 1e-11 degrees, ECEF files 1 micrometre
ROTATION_ATOL = 1e-9  # rotation matrix entries through 1e-10 degrees
CONTROL_ATOL_M = 2e-4  # control points are written to 0.1 mm


@pytest.fixture(scope="module")
def earth_block_dir(simulated_block):
    """A small block on the earth in WGS 84 geographic 3D (geographic trajectories, control in degrees)."""
    return simulated_block("small", seed=6, crs="EPSG:4979", earth_centre_deg=(23.5, 57.8))


def in_ecef(block, crs="EPSG:4978", **changes):
    """The same block with ECEF trajectory files and the mapping CRS ``crs`` (the same origin)."""
    frame = frameio.with_frame_settings(block.frame, **{"crs": crs, "heights": "", **changes})
    strips = tuple(replace(st, trajectory=replace(st.trajectory, file_frame=ECEF)) for st in block.strips)
    return replace(block, strips=strips, frame=frame)


def test_an_ecef_block_reads_back_as_the_geographic_one(earth_block_dir, tmp_path):
    block = ads40tri.read_block(earth_block_dir)
    folder = tmp_path / "ecef"
    folder.mkdir()
    write_block(in_ecef(block), folder)
    assert json.loads((folder / "block.json").read_text())["mapping"]["crs"] == "EPSG:4978"
    assert read_header(folder / "trajectory_S1.csv") == ["time_s", *ECEF_COLUMNS, "qw", "qx", "qy", "qz"]
    xyz = read_table(folder / "control_points.csv", {"x": float, "y": float, "z": float})
    radius = np.linalg.norm(np.column_stack([xyz["x"], xyz["y"], xyz["z"]]), axis=1)
    assert np.all((radius > 6.3e6) & (radius < 6.4e6))  # the control points are ECEF too
    read = ads40tri.read_block(folder)
    assert read.frame.is_geocentric and read.frame.origin == block.frame.origin
    for a, b in zip(block.strips, read.strips):
        assert np.abs(a.trajectory.antenna_m - b.trajectory.antenna_m).max() < POSITION_ATOL_M
        assert np.abs(a.trajectory.world_R_imu - b.trajectory.world_R_imu).max() < ROTATION_ATOL
        assert b.trajectory.file_frame == ECEF
    assert np.abs(block.control.xyz_m - read.control.xyz_m).max() < CONTROL_ATOL_M
    # written again, an ECEF block stays ECEF and moves by less than the files' last digit
    again = tmp_path / "again"
    again.mkdir()
    write_block(read, again)
    assert read_header(again / "trajectory_S1.csv")[1:4] == list(ECEF_COLUMNS)
    twice = ads40tri.read_block(again)
    for a, b in zip(read.strips, twice.strips):
        assert np.abs(a.trajectory.antenna_m - b.trajectory.antenna_m).max() < 2e-6
        assert np.abs(a.trajectory.world_R_imu - b.trajectory.world_R_imu).max() < 1e-13  # exact quaternions


def test_the_ecef_block_adjusts_like_the_geographic_one(earth_block_dir, tmp_path):
    block = ads40tri.read_block(earth_block_dir)
    folder = tmp_path / "ecef"
    folder.mkdir()
    write_block(in_ecef(block), folder)
    plain = ads40tri.QualitySettings(blunder_detection=False)
    how = replace(block.settings.adjustment, compute_covariances=False)
    a = ads40tri.adjust(block, how, quality=plain)
    b = ads40tri.adjust(folder, how, quality=plain)
    assert b.solution.sigma0 == pytest.approx(a.solution.sigma0, rel=1e-4)
    assert np.abs(a.solution.state.points_m - b.solution.state.points_m).max() < 1e-3


def test_an_ecef_trajectory_in_a_projected_block(earth_block_dir, tmp_path):
    """ECEF files are the datum's ECEF whatever the mapping CRS: here UTM zone 40N with ellipsoidal heights."""
    block = ads40tri.read_block(earth_block_dir)
    folder = tmp_path / "utm"
    folder.mkdir()
    write_block(in_ecef(block, "EPSG:32640", heights="ellipsoidal"), folder)
    read = ads40tri.read_block(folder)
    assert read_header(folder / "trajectory_S2.csv")[1:4] == list(ECEF_COLUMNS)
    assert np.abs(block.strips[1].trajectory.antenna_m - read.strips[1].trajectory.antenna_m).max() < POSITION_ATOL_M


def test_the_origin_comes_from_ecef_trajectories(earth_block_dir, tmp_path):
    block = ads40tri.read_block(earth_block_dir)
    folder = tmp_path / "centre"
    folder.mkdir()
    write_block(in_ecef(block), folder)
    edit_json(folder / "block.json", lambda d: d["mapping"].update(origin="centre"))
    read = ads40tri.read_block(folder)
    lat, lon = [], []
    for st in block.strips:
        la, lo, _ = block.frame.local_to_geographic(st.trajectory.antenna_m)
        lat.append(la)
        lon.append(lo)
    lat, lon = np.concatenate(lat), np.concatenate(lon)
    assert read.frame.origin[0] == pytest.approx(0.5 * (lat.min() + lat.max()), abs=1e-9)
    assert read.frame.origin[1] == pytest.approx(0.5 * (lon.min() + lon.max()), abs=1e-9)


def test_velocities_are_ecef_and_hermite_is_kept(earth_block_dir, tmp_path):
    block = ads40tri.read_block(earth_block_dir)
    st = block.strips[0]
    tr = st.trajectory
    v = np.gradient(tr.antenna_m, tr.time_s, axis=0)
    how = TrajectoryInterpolation("hermite")
    hermite = replace(tr, velocity_m_s=v, interpolation=how, file_frame=ECEF)
    ecef = in_ecef(block)
    ecef = replace(ecef, strips=(replace(st, trajectory=hermite), *ecef.strips[1:]))
    folder = tmp_path / "hermite"
    folder.mkdir()
    write_block(ecef, folder)
    cols = read_table(folder / "trajectory_S1.csv", {"vx": float, "vy": float, "vz": float})
    v_ecef = np.column_stack([cols["vx"], cols["vy"], cols["vz"]])
    assert np.abs(v_ecef - block.frame.local_to_ecef_vector(v)).max() < 1e-8  # rotated, not shifted
    read = ads40tri.read_block(folder).strips[0].trajectory
    assert read.interpolation == how and np.abs(read.velocity_m_s - v).max() < 1e-8


def test_an_ecef_file_needs_a_mapping_section(earth_block_dir, tmp_path, run_cli):
    block = ads40tri.read_block(earth_block_dir)
    folder = tmp_path / "b"
    folder.mkdir()
    write_block(in_ecef(block), folder)
    edit_json(folder / "block.json", lambda d: d.pop("mapping"))
    run = run_cli(["adjust", folder, "-o", tmp_path / "r"])
    assert run.code == 2
    problems = run.problem_lines()  # every trajectory file of the block is named
    assert [p.split(":")[0].rsplit("/", 1)[-1] for p in problems] == [f"trajectory_{s.name}.csv" for s in block.strips]
    assert all("ecef_x_m" in p and "EPSG:4978" in p for p in problems)
    assert not (tmp_path / "r").exists()


def test_geocentric_crs_of_another_body():
    """The Moon's body-fixed Cartesian frame (a geocentric CRS on the IAU sphere) as a block CRS."""
    moon = GeocentricCRS(name="Moon (2015) - Sphere / Ocentric", datum=pyproj.CRS("IAU_2015:30100").datum)
    frame = local_frame(FrameSettings(crs=moon.to_wkt(), origin=(10.0, 20.0, 0.0)))
    assert frame.is_geocentric and frame.ellipsoid.a_m == 1737400.0
    xyz = np.array([[1.6e6, 5.9e5, 3.0e5], [1.7e6, 1.0e5, -2.0e5]])
    local = frame.mapping_to_local(xyz)
    assert np.abs(frame.local_to_mapping(local) - xyz).max() < 1e-8
    lat, lon, h = frame.mapping_to_geographic(xyz)
    assert np.allclose(np.linalg.norm(xyz, axis=1) - 1737400.0, h, atol=1e-6)  # a sphere: height is radius - R
    assert np.allclose(frame.geographic_to_mapping(lat, lon, h), xyz, atol=1e-8)
    # the origin is on the sphere, the local z along its radius
    assert np.allclose(ecef_to_geodetic(frame.local_to_ecef(np.zeros(3)), frame.ellipsoid), (10.0, 20.0, 0.0),
                       atol=1e-9)


@pytest.mark.parametrize("text, expected", [
    ("EPSG:5703", "expected a projected, geographic or geocentric CRS"),
    ('GEODCRS["odd",DATUM["WGS 84",ELLIPSOID["WGS 84",6378137,298.257223563]],CS[Cartesian,3],'
     'AXIS["(X)",geocentricX,LENGTHUNIT["kilometre",1000]],AXIS["(Y)",geocentricY,LENGTHUNIT["kilometre",1000]],'
     'AXIS["(Z)",geocentricZ,LENGTHUNIT["kilometre",1000]]]', "expected geocentric X, Y, Z in metres"),
])
def test_refused_geocentric_crs(text, expected):
    with pytest.raises(SettingsError, match=expected):
        mapping_crs(text, "", "mapping.crs")


def test_a_trajectory_sample_outside_the_area_of_use(earth_block_dir, tmp_path):
    """An ECEF file in a block whose CRS has an area of use is checked against it, as a geographic one is."""
    block = ads40tri.read_block(earth_block_dir)
    folder = tmp_path / "b"
    folder.mkdir()
    write_block(in_ecef(block, "EPSG:4936", allow_outside_area=True), folder)
    edit_json(folder / "block.json", lambda d: d["mapping"].update(allow_outside_area=False, origin=[50.0, 10.0, 0.0]))
    with pytest.raises(InputError, match="outside the area of use") as err:
        ads40tri.read_block(folder)
    assert "trajectory_S1.csv" in str(err.value)


def test_attitudes_as_rotation_matrices(earth_block_dir, tmp_path):
    """``r11 .. r33`` (row by row) read as the quaternions they replace; a matrix that is no rotation is refused."""
    from conftest import read_rows, write_rows

    from ads40tri.geometry.rotation import quaternion_to_matrix

    block = ads40tri.read_block(earth_block_dir)
    folder = tmp_path / "matrices"
    folder.mkdir()
    write_block(in_ecef(block), folder)
    quaternions = ads40tri.read_block(folder)
    header, rows = read_rows(folder / "trajectory_S1.csv")
    q = np.array([[float(r[header.index(c)]) for c in ("qw", "qx", "qy", "qz")] for r in rows])
    m = quaternion_to_matrix(q).reshape(-1, 9)
    keep = [header.index(c) for c in ("time_s", *ECEF_COLUMNS)]
    names = [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
    write_rows(folder / "trajectory_S1.csv", [header[k] for k in keep] + names,
               [[r[k] for k in keep] + [repr(float(v)) for v in m[n]] for n, r in enumerate(rows)])
    read = ads40tri.read_block(folder)
    a, b = quaternions.strips[0].trajectory, read.strips[0].trajectory
    assert np.abs(a.world_R_imu - b.world_R_imu).max() < 1e-15 and np.array_equal(a.antenna_m, b.antenna_m)
    header, rows = read_rows(folder / "trajectory_S1.csv")
    rows[4][header.index("r11")] = repr(float(rows[4][header.index("r11")]) + 1e-4)
    write_rows(folder / "trajectory_S1.csv", header, rows)
    with pytest.raises(InputError, match=r"r11 \.\. r33 are not a rotation") as err:
        ads40tri.read_block(folder)
    assert err.value.row == 5
