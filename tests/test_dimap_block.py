"""`ads40tri import dimap` on two real Pleiades 1B products, held against the products' own RPC."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from ads40tri.geometry.geodesy import Ellipsoid, geodetic_to_ecef
from ads40tri.geometry.rotation import log_so3, quaternion_to_matrix
from ads40tri.io.block_files import read_block
from ads40tri.io.dimap import read_dimap
from ads40tri.io.dimap_block import VIEW_R_SENSOR, dimap_block
from ads40tri.model.sensor_model import SensorModel
from ads40tri.model.trajectory import Trajectory
from ads40tri.settings import TrajectoryInterpolation

DATA = Path(__file__).parent / "data" / "pleiades"
ALGERIA = DATA / "PHRDIMAP_P1BP--2018122638935449CP.XML"
OMAN = DATA / "PHRDIMAP_P1BP--2017030824934340CP.XML"
PRODUCTS = {"algeria": ALGERIA, "oman": OMAN}
WGS84 = Ellipsoid.from_inverse_flattening(6378137.0, 298.257223563, "WGS 84")
SMC = "/PHR_Dimap_Document/Geometric_Data/Sensor_Model_Characteristics"


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """Each product imported by the command line and read back as a block folder."""
    from ads40tri import cli

    out = {}
    for name, path in PRODUCTS.items():
        folder = tmp_path_factory.mktemp(name) / "block"
        assert cli.main(["import", "dimap", str(path), "-o", str(folder)]) == 0
        out[name] = (read_dimap(path), read_block(folder), folder)
    return out


def image_grid(rpc):
    """21 x 21 image positions over the RPC's image domain x 5 heights over its height range."""
    r0, c0, r1, c1 = rpc.image_domain
    grid = np.meshgrid(np.linspace(r0, r1, 21), np.linspace(c0, c1, 21), np.linspace(*rpc.height_range, 5))
    return [g.ravel() for g in grid]


@pytest.mark.parametrize("name", list(PRODUCTS))
def test_ground_to_image_reproduces_the_rpc(imported, name):
    """Measured: 0.0002 px rms, 0.0008 px max (Algeria); 0.0053 px rms, 0.0138 px max (Oman, whose RPC's own
    direct and inverse models disagree by up to 0.0084 px)."""
    product, block, _ = imported[name]
    rpc = product.rpc
    rows, cols, h = image_grid(rpc)
    lat, lon = rpc.direct(rows, cols, h)
    model = SensorModel.from_block(block, block.strips[0].name)
    got_rows, got_cols = model.ground_to_image(np.column_stack([lat, lon, h]), crs="EPSG:4979")
    d = np.hypot(got_rows - rows, got_cols - cols)
    assert np.all(np.isfinite(d))  # every grid point is seen, the domain's edges included
    assert np.sqrt(np.mean(d**2)) <= 0.01 and d.max() <= 0.02


@pytest.mark.parametrize("name", list(PRODUCTS))
def test_image_to_ground_reproduces_the_rpc(imported, name):
    """Measured in ECEF: 0.1 mm rms (Algeria), 2.7 mm rms and 6.9 mm max (Oman)."""
    product, block, _ = imported[name]
    rpc = product.rpc
    rows, cols, h = image_grid(rpc)
    lat, lon = rpc.direct(rows, cols, h)
    model = SensorModel.from_block(block, block.strips[0].name)
    ecef = model.image_to_ground(rows, cols, height=h, crs="EPSG:4978")
    miss = np.linalg.norm(ecef - geodetic_to_ecef(lat, lon, h, WGS84), axis=1)
    assert np.sqrt(np.mean(miss**2)) <= 0.005


@pytest.mark.parametrize("step", [0.05, 0.25])
@pytest.mark.parametrize("name", list(PRODUCTS))
def test_the_trajectory_is_the_products_own(name, step):
    """Positions: Lagrange 8 through the ephemeris; attitudes: the polynomial; at every row, any step."""
    product = read_dimap(PRODUCTS[name])
    block = dimap_block(product, step_s=step)
    st, frame = block.strips[0], block.frame
    rows = np.linspace(0.5, product.rows + 0.5, 2001)
    t = st.row_to_time(rows)
    pos, rot = st.trajectory.interpolate(t)
    eph = product.ephemeris
    orbit = Trajectory(eph.times_s, eph.positions_m, np.broadcast_to(np.eye(3), (eph.times_s.size, 3, 3)),
                       interpolation=TrajectoryInterpolation("lagrange", 8))
    want_pos, _ = orbit.interpolate(st.epoch_s + t)
    want_rot = quaternion_to_matrix(product.attitude.polynomial.evaluate(st.epoch_s + t)) @ VIEW_R_SENSOR
    assert np.linalg.norm(frame.local_to_ecef(pos) - want_pos, axis=1).max() < 1e-7  # measured 5e-8 m
    turn = log_so3(np.swapaxes(frame.local_to_ecef_rotation(rot), -1, -2) @ want_rot)
    assert np.linalg.norm(turn, axis=1).max() < 1e-12  # measured 2e-14 rad


def test_rows_and_columns_are_the_products_own(imported):
    product, block, _ = imported["algeria"]
    st, line = block.strips[0], block.camera.lines[0]
    assert (st.first_row, st.n_rows, st.last_row) == (1, product.rows, product.rows)
    assert (line.first_col, line.pixels, line.last_col) == (1, product.cols, product.cols)
    # t(row) = START + (row - 1) * period: row 1 at the strip's epoch, which is START
    assert st.epoch_s == product.line_dating.reference_time_s and st.row_to_time(1.0) == 0.0
    assert st.row_to_time(101.0) == pytest.approx(100 * product.line_dating.line_period_s, rel=1e-12)
    # the trajectory is the projection centre: no lever arm, no misalignment
    assert np.all(block.calibration.lever_arm_m == 0) and np.all(block.calibration.misalignment_deg == 0)
    assert not block.settings.switches.estimate_lever_arm
    assert block.frame.settings.crs == "EPSG:4979" and st.trajectory.file_frame == "ecef"


def test_the_folder_keeps_the_model(imported):
    """Written and read again, the model moves by less than 1e-5 px (ECEF positions are written to 1 um)."""
    product, block, _ = imported["oman"]
    again = SensorModel.from_block(block, block.strips[0].name)
    direct = SensorModel.from_block(dimap_block(product), block.strips[0].name)
    rows, cols, h = image_grid(product.rpc)
    ground = direct.image_to_ground(rows, cols, height=h, crs="EPSG:4979")
    r1, c1 = direct.ground_to_image(ground, crs="EPSG:4979")
    r2, c2 = again.ground_to_image(ground, crs="EPSG:4979")
    assert max(np.abs(r1 - r2).max(), np.abs(c1 - c2).max()) < 1e-5


def test_the_command_reports_what_it_read(tmp_path, run_cli):
    out = tmp_path / "scene"
    run = run_cli(["import", "dimap", ALGERIA, "-o", out, "--crs", "EPSG:4978", "--json"])
    assert run.code == 0
    info = json.loads(run.out)
    assert (info["rows"], info["cols"], info["ephemeris_points"], info["attitude_samples"]) == (38248, 40000, 10, 27)
    assert info["crs"] == "EPSG:4978" and info["epoch_utc"] == "2018-12-26T00:00:00Z"
    assert "38248 rows x 40000 columns" in run.err and "no measurements yet" in run.err
    record = json.loads((out / "import.json").read_text())
    assert record["epoch_utc"] == "2018-12-26T00:00:00Z" and record["start_utc_s_of_day"] == pytest.approx(38935.449)
    header = (out / f"trajectory_{info['strip']}.csv").read_text().splitlines()[0]
    assert header == "time_s,ecef_x_m,ecef_y_m,ecef_z_m,qw,qx,qy,qz"
    # an existing folder is kept, unless --force and it holds import.json
    again = run_cli(["import", "dimap", ALGERIA, "-o", out])
    assert again.code == 2 and "--force" in again.err
    assert run_cli(["import", "dimap", ALGERIA, "-o", out, "--force"]).code == 0
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    assert run_cli(["import", "dimap", ALGERIA, "-o", mine, "--force"]).code == 2
    assert (mine / "notes.txt").read_text() == "keep"


def without(text, element):
    out, n = re.subn(rf"<{element}>.*?</{element}>", "", text, count=1, flags=re.S)
    assert n == 1, element
    return out


def replaced(old, new):
    def edit(text):
        assert old in text, old
        return text.replace(old, new)
    return edit


BAD = {
    "no ephemeris": (lambda t: without(t, "Sensor_Ephemeris"), f"{SMC}/Sensor_Ephemeris/Point_List/Point"),
    "short quaternion": (replaced("<Q_VALUES>0.07913194121162098 -0.9142267174014219 0.04289766964369266 "
                                  "0.3950790237517574</Q_VALUES>", "<Q_VALUES>0.07913194121162098</Q_VALUES>"),
                         "WGS84_Attitudes[1]/Q_VALUES: 1 values, expected 4"),
    "no attitude polynomial": (lambda t: without(t, "Q0"), f"{SMC}/Sensor_Attitudes/Polynomial_Models/Q0"),
    "no line period": (lambda t: without(t, "SENSOR_LINE_PERIOD"), f"{SMC}/SENSOR_LINE_PERIOD"),
    "text line period": (replaced("<SENSOR_LINE_PERIOD>0.0735<", "<SENSOR_LINE_PERIOD>0,0735<"),
                         f"{SMC}/SENSOR_LINE_PERIOD: '0,0735' is not"),
    "no look angles": (lambda t: without(t, "PsiX_Model"), f"{SMC}/Sensor_Viewing_Model/Viewing_Directions/PsiX_Model"),
    "flat look angles": (replaced("<COEFFICIENTS>-0.01422 7.11e-07</COEFFICIENTS>", "<COEFFICIENTS>-0.01422 0"
                                  "</COEFFICIENTS>"), f"{SMC}/Sensor_Viewing_Model: the look angles do not change"),
    "rows outside the ephemeris": (replaced("<START>2018-12-26T10:48:55.4490000Z</START>\n        <END>2018-12-26T10:48:5",
                                            "<START>2018-12-26T10:58:55.4490000Z</START>\n        <END>2018-12-26T10:58:5"),
                                   f"{SMC}/UTC_Sensor_Model_Range: the image rows (UTC 39535.44"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_products_exit_2_with_one_line_and_write_nothing(tmp_path, run_cli, case):
    edit, expected = BAD[case]
    product = tmp_path / "PHRDIMAP_bad.XML"
    product.write_text(edit(ALGERIA.read_text(encoding="utf-8")), encoding="utf-8")
    out = tmp_path / "out" / "block"
    run = run_cli(["import", "dimap", product, "-o", out])
    assert run.code == 2 and run.out == ""
    lines = run.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ads40tri: error: {product}: "), run.err
    assert expected in lines[0]
    assert not out.exists() and (not out.parent.exists() or not any(out.parent.iterdir()))
