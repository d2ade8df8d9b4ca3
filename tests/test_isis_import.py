"""`ads40tri import csm` and `ads40tri import isis`: blocks made from CSM line-scan ISDs and ISIS control networks,
held against the readers' own sensor models (the "direct" scheme, ISIS's reading of the ISDs)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ads40tri.io.block_files import read_block
from ads40tri.io.csm_block import csm_block
from ads40tri.io.csm_isd import read_csm_isd
from ads40tri.io.csm_observations import prepare_images
from ads40tri.io.isis_network import read_isis_network
from ads40tri.model.sensor_model import SensorModel

DATA = Path(__file__).parent / "data"
PAIR = DATA / "isis_observation_pair"
NETWORK = PAIR / "observationPair.net"
IMAGES = [PAIR / "observationImageL.isd", PAIR / "observationImageR.isd"]
OTHER_ISDS = [DATA / "usgscsm_isds" / "ctxLineScan.json", DATA / "usgscsm_isds" / "toughLroNacLineScan.json",
              DATA / "ale_isds" / "chandrayaan2_tmc2_isd.json", DATA / "ale_isds" / "kaguyatc_isd.json"]


@pytest.fixture(scope="module")
def pair_folder(tmp_path_factory):
    """The observationPair network imported by the command line, heights held, a strip per image."""
    from ads40tri import cli

    folder = tmp_path_factory.mktemp("import") / "pair"
    assert cli.main(["import", "isis", str(NETWORK), "--images", *map(str, IMAGES), "-o", str(folder),
                     "--hold-heights", "0.01", "--separate-images"]) == 0
    return folder


def image_grid(isd, n=9):
    """CSM (line, sample) on a grid over the image, edges included."""
    lines, samples = np.meshgrid(np.linspace(0.5, isd.lines - 0.5, n), np.linspace(0.5, isd.samples - 0.5, n))
    return lines.ravel(), samples.ravel()


def block_misfit(block, isds, heights=(-2000.0, 0.0, 2000.0)):
    """Largest |row|, |col| difference (px) between the block's ground_to_image and the readers' image positions."""
    worst = 0.0
    for k, isd in enumerate(isds):
        model = isd.model("direct")
        sensor = SensorModel.from_block(block, block.strips[k].name)
        for h in heights:
            line, sample = image_grid(isd)
            ground, hits = model.image_to_ground(line, sample, h)
            row, col = sensor.ground_to_image(block.frame.ecef_to_local(ground[hits]))
            assert hits.sum() >= 0.8 * hits.size and np.all(np.isfinite(row)) and np.all(np.isfinite(col))
            worst = max(worst, np.abs(row - (line[hits] + 0.5)).max(), np.abs(col - (sample[hits] + 0.5)).max())
    return worst


def test_the_imported_pair_reproduces_the_readers_model(pair_folder):
    """Measured 4e-4 px over the images at -2, 0 and 2 km (trajectory samples every 0.01 s), against the ISDs
    with ISIS's NAC model applied as the import applies it."""
    block = read_block(pair_folder)
    isds = prepare_images([str(p) for p in IMAGES], [p.stem for p in IMAGES]).isds
    assert block_misfit(block, isds) < 1e-3


@pytest.mark.parametrize("path", OTHER_ISDS, ids=lambda p: p.stem)
def test_other_line_scanners_make_blocks_of_their_own_model(path):
    """usgscsm's CTX and LRO NAC test ISDs and ALE's TMC-2 and Kaguya TC ISDs: the block sees the ground where the
    reader does (measured 1e-4, 2e-4, 2e-5 and 2e-4 px)."""
    isd = read_csm_isd(path)
    step = min(0.01, 0.2 * float(isd.line_scan_rate.line_durations_s[0]) * isd.lines)
    block = csm_block([isd], step_s=max(step, 5e-4))
    assert block_misfit(block, [isd], heights=(0.0,)) < 1e-3


def test_the_block_is_the_networks(pair_folder):
    block = read_block(pair_folder)
    net = read_isis_network(NETWORK)
    # two strips, each with its own camera and a projection-centre trajectory in the body-fixed frame
    assert block.strip_names == ("observationImageL", "observationImageR") == block.camera_names
    assert [st.camera_index for st in block.strips] == [0, 1]
    assert all(st.trajectory.kind == "projection_centre" and st.trajectory.file_frame == "ecef" for st in block.strips)
    assert all(st.first_row == 1 and st.n_rows == 52224 for st in block.strips)
    assert all(cam.lines[0].first_col == 1 and cam.lines[0].pixels == 5064 for cam in block.cameras)
    assert block.frame.settings.crs == "IAU_2015:30100" and block.frame.settings.heights == "ellipsoidal"
    # measures as rows and columns: ISIS's line and sample unchanged
    order = np.lexsort((block.observations.col, block.observations.row))
    want = np.lexsort((net.measures.sample, net.measures.line))
    assert np.allclose(block.observations.row[order], net.measures.line[want], atol=1e-7)
    assert np.allclose(block.observations.col[order], net.measures.sample[want], atol=1e-7)
    # 2 Fixed points as full control at their a priori coordinates, the 44 free ones' heights held
    full = block.control.kind == "full"
    assert full.sum() == 2 and (block.control.kind == "vertical").sum() == 44
    fixed = np.isin(net.point_ids, block.point_ids[block.control.point[full]])
    got = block.frame.local_to_ecef(block.control.xyz_m[full])
    assert np.abs(got - net.apriori_xyz_m[fixed]).max() < 1e-3  # written to 1e-11 degrees and 0.1 mm


def test_the_command_reports_what_it_read(tmp_path, run_cli):
    out = tmp_path / "pair"
    run = run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", out, "--json"])
    assert run.code == 0, run.err
    info = json.loads(run.out)
    counts = info["counts"]
    assert (counts["points"], counts["fixed"], counts["free"], counts["measures_used"]) == (46, 2, 44, 92)
    assert counts["points_ignored"] == counts["measures_ignored"] == counts["heights_held"] == 0
    assert info["crs"] == "IAU_2015:30100" and info["body"]["naif_id"] == 301
    # ISIS's NAC timing applied: the image starts where the ISDs' tables do (as written, 1029 rows before them)
    assert [im["rows_outside_tables"] for im in info["images"]] == [[0, 0], [0, 0]]
    assert "body: radii 1737.4000, 1737.4000 km, CRS IAU_2015:30100" in run.err
    assert "note: optical_distortion.lrolrocnac.coefficients is a scalar" in run.err
    record = json.loads((out / "import.json").read_text())
    assert record["serial_numbers"] == {"observationImageL": "LRO/1/269182000:51104/NACL",
                                        "observationImageR": "LRO/1/269182000:51104/NACR"}
    # labels in place of ISDs, the ISDs beside them
    again = run_cli(["import", "isis", NETWORK, "--images", *[p.with_suffix(".pvl") for p in IMAGES], "-o",
                     tmp_path / "again"])
    assert again.code == 0, again.err
    # import csm: the images alone
    csm = run_cli(["import", "csm", *IMAGES, "-o", tmp_path / "csm", "--json"])
    assert csm.code == 0 and len(json.loads(csm.out)["images"]) == 2
    assert len(read_block(tmp_path / "csm").observations) == 0


def test_ignored_points_and_measures_are_left_out_and_counted(tmp_path, run_cli):
    text = NETWORK.read_text(encoding="latin-1")
    points = text.split("Object = ControlPoint")
    # the third point ignored; the first measure of the fourth ignored (leaving it one ray: left out too)
    points[3] = points[3].replace("PointType ", "Ignore = True\n    PointType ", 1)
    points[4] = points[4].replace("MeasureType", "Ignore = True\n      MeasureType", 1)
    network = tmp_path / "edited.net"
    network.write_text("Object = ControlPoint".join(points), encoding="latin-1")
    run = run_cli(["import", "isis", network, "--images", *IMAGES, "-o", tmp_path / "b", "--json"])
    assert run.code == 0, run.err
    counts = json.loads(run.out)["counts"]
    assert (counts["points_ignored"], counts["measures_ignored"], counts["points_too_few_measures"]) == (1, 1, 1)
    assert (counts["points_used"], counts["measures_used"], counts["measures_of_ignored_points"]) == (44, 88, 2)
    assert "left out: 1 ignored points, 1 ignored measures" in run.err


def _missing_key(tmp_path):
    isd = json.loads(IMAGES[0].read_text())
    del isd["focal_length_model"]
    path = tmp_path / "observationImageL.isd"
    path.write_text(json.dumps(isd))
    (tmp_path / "observationImageL.pvl").write_text((PAIR / "observationImageL.pvl").read_text(encoding="latin-1"),
                                                   encoding="latin-1")
    return ["isis", NETWORK, "--images", path, IMAGES[1]], [str(path), "'focal_length_model.focal_length'"]


def _missing_quaternions(tmp_path):
    isd = json.loads(IMAGES[1].read_text())
    del isd["instrument_pointing"]["quaternions"]
    path = tmp_path / "noquaternions.json"
    path.write_text(json.dumps(isd))
    return ["csm", IMAGES[0], path], [str(path), "'instrument_pointing.quaternions'"]


def _frame_camera(tmp_path):
    isd = json.loads(IMAGES[0].read_text())
    isd["name_model"] = "USGS_ASTRO_FRAME_SENSOR_MODEL"
    path = tmp_path / "frame.json"
    path.write_text(json.dumps(isd))
    return ["csm", path], [str(path), "'name_model'", "a line scanner"]


def _frame_camera_in_a_network(tmp_path):
    isd = json.loads(IMAGES[1].read_text())
    isd["name_model"] = "USGS_ASTRO_FRAME_SENSOR_MODEL"
    path = tmp_path / "frame.json"
    path.write_text(json.dumps(isd))
    return ["isis", NETWORK, "--images", IMAGES[0], f"LRO/1/269182000:51104/NACR={path}"], [str(path), "'name_model'"]


def _unknown_serial(tmp_path):
    return ["isis", NETWORK, "--images", IMAGES[0]], [str(NETWORK), "measure 1", "matches no image"]


def _wrong_serial(tmp_path):
    return ["isis", NETWORK, "--images", IMAGES[0], f"LRO/1/2:5/NACR={IMAGES[1]}"], \
        [str(NETWORK), "point 'M102128467LE_bndry_11', measure 1: serial number 'LRO/1/269182000:51104/NACR' "
                       "matches no image"]


def _truncated_binary(tmp_path):
    path = tmp_path / "control.net"
    path.write_bytes((DATA / "asp_ctx_network" / "control.net").read_bytes()[:-100])
    return ["isis", path, "--images", *IMAGES], [str(path), "run past the end of the file"]


def _binary_edited(tmp_path, at, value):
    data = bytearray((DATA / "asp_ctx_network" / "control.net").read_bytes())
    data[at] = value
    path = tmp_path / "control.net"
    path.write_bytes(bytes(data))
    return path


def _corrupt_point(tmp_path):
    path = _binary_edited(tmp_path, 65738, 0x0F)        # the first point's first key: wire type 7, which is none
    return ["isis", path, "--images", *IMAGES], [str(path), "point 1: corrupt or truncated protobuf message"]


def _corrupt_header(tmp_path):
    path = _binary_edited(tmp_path, 65536 + 200, 0x3A)  # a point's size in the header: the sizes no longer add up
    return ["isis", path, "--images", *IMAGES], [str(path), "header: the point message sizes add up to"]


def _corrupt_label(tmp_path):
    path = _binary_edited(tmp_path, 100, 0xFF)          # a byte of the PVL label that is not ASCII
    return ["isis", path, "--images", *IMAGES], [str(path), "expected an ASCII PVL label"]


@pytest.mark.parametrize("case", [_missing_key, _missing_quaternions, _frame_camera, _frame_camera_in_a_network,
                                  _unknown_serial, _wrong_serial, _truncated_binary, _corrupt_point, _corrupt_header,
                                  _corrupt_label], ids=lambda f: f.__name__.strip("_"))
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, run_cli, case):
    """Exit code 2, one line naming the file and the element, nothing written (not even the folder's parent)."""
    argv, expected = case(tmp_path)
    out = tmp_path / "out" / "block"
    run = run_cli(["import", *argv, "-o", out])
    assert run.code == 2 and run.out == ""
    line = run.error_line()
    assert all(e in line for e in expected), line
    assert not out.exists() and (not out.parent.exists() or not any(out.parent.iterdir()))


@pytest.mark.slow
@pytest.mark.parametrize("spacing, fixes, mean_px, max_px", [("60s", 2, 0.0917, 0.3720), ("17s", 4, 0.0843, 0.3272)])
def test_the_pair_adjusted_with_orientation_fixes(tmp_path, run_cli, spacing, fixes, mean_px, max_px):
    """observationPair's 46 points and 92 measures, the ISDs as written, a strip per image, heights held where the
    a priori rays meet, adjusted with 2 and 4 orientation fixes per image, positions held (1 cm),
    attitudes 0.02 degrees a priori, heights held (1 cm) where the a priori rays meet, no robust loss: the residuals
    computed as ISIS does (the mean and the largest of the measures' residual magnitudes) measured 0.0917 / 0.3720 px
    (2 fixes) and 0.0843 / 0.3272 px (4 fixes, 0.0910 / 0.3592 with 3), beside jigsaw's published 0.123064 /
    0.381344 px.

    The 2 Fixed points are adjusted as tie points (their control left out, their heights free): these older ISDs
    lack ISIS's 1024-line preroll (1.0143 s) and its 0.45% line-time correction of the NAC, so the Fixed points'
    ground coordinates (made with ISIS's timing) project 1042 to 1252 lines from their measures through the ISDs
    (checked here); held as control, they pull both images by about 0.6 degrees in pitch and leave 1.9 px on
    their own measures (0.209 px mean). The import applies ISIS's NAC model unless told not to (``--as-written``):
    tests/test_lro_nac.py and the acceptance in tests/test_lro_nac_pair.py.
    """
    folder = tmp_path / "pair"
    assert run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", folder, "--hold-heights", "0.01",
                    "--as-written", "--separate-images", "--heights-where-rays-meet"]).code == 0
    block = read_block(folder)
    net = read_isis_network(NETWORK)
    isds = [read_csm_isd(p) for p in IMAGES]
    fixed = np.flatnonzero(net.point_types == "Fixed")
    for k in fixed:
        for j in np.flatnonzero(net.measures.point_index == k):
            image = 0 if net.measures.serial_numbers[j].endswith("NACL") else 1
            line, _ = isds[image].model("direct").ground_to_image(net.apriori_xyz_m[k])
            assert 1040 < line - (net.measures.line[j] - 0.5) < 1255
    data = json.loads((folder / "block.json").read_text())
    data["stochastic"].update(gps_sigma_m=[0.01] * 3, imu_sigma_deg=[0.02] * 3)
    (folder / "block.json").write_text(json.dumps(data))
    rows = (folder / "control_points.csv").read_text().splitlines()
    (folder / "control_points.csv").write_text("\n".join(r for r in rows if not r.endswith(",full")) + "\n")
    assert len(block.control) == 46
    out = tmp_path / "results"
    run = run_cli(["adjust", folder, "-o", out, "--fix-spacing", spacing, "--no-blunder-detection",
                   "--robust-loss", "none", "--json"])
    assert run.code == 0, run.err
    assert f"{2 * fixes} fixes" in run.err and "divide by zero" not in run.err  # vertical control: sigmas 0, 0, s
    table = np.genfromtxt(out / "residuals.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    size = np.hypot(table["vx_px"], table["vy_px"])
    assert size.size == 92 and len(set(table["point_id"])) == 46
    assert size.mean() == pytest.approx(mean_px, abs=5e-4) and size.max() == pytest.approx(max_px, abs=5e-4)
    assert size.mean() <= 0.123064 and size.max() <= 0.381344  # jigsaw's, FunctionalTestJigsawCamSolveAll
