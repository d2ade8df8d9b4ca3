"""`ads40tri export isd` and `ads40tri export isis-csv`: the adjusted observationPair written back as CSM ISDs (read
back by the package's own reader, held against the results' sensor model) and as jigsaw's CSV files."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

import ads40tri
from ads40tri.geometry.rotation import quaternion_to_matrix
from ads40tri.io.csm_export import (
    adjusted_isd,
    angular_velocities,
    camera_fit,
    camera_misfit,
    ephemeris_times,
    line_scan_rate_rows,
)
from ads40tri.io.csm_isd import parse_csm_isd, read_csm_isd
from ads40tri.io.isis_csv import spherical
from ads40tri.model.block import Strip
from ads40tri.model.csm_linescan import SCHEMES

DATA = Path(__file__).parent / "data"
PAIR = DATA / "isis_observation_pair"
NETWORK = PAIR / "observationPair.net"
IMAGES = [PAIR / "observationImageL.isd", PAIR / "observationImageR.isd"]
ISD_TOLERANCE_PX = 0.01      # the acceptance: the written ISD reproduces the adjusted model to this
GRID = 21                    # image positions per axis of the acceptance grid


def held_pair(folder):
    """Edit an imported observationPair block as ``test_isis_import`` adjusts it: positions held by 1 cm, attitudes
    0.02 degrees a priori, the Fixed points as control, 4 fixes, no robust loss."""
    data = json.loads((folder / "block.json").read_text())
    data["stochastic"].update(gps_sigma_m=[0.01] * 3, imu_sigma_deg=[0.02] * 3)
    data["fix_spacing"].update(mode="seconds", value=17.0)
    data["quality"].update(blunder_detection=False, robust_loss="none")
    (folder / "block.json").write_text(json.dumps(data))


@pytest.fixture(scope="module")
def adjusted(tmp_path_factory):
    """observationPair imported with heights held and adjusted (:func:`held_pair`); the Results in memory, its
    folder and the ISD export of it written by the command line."""
    from ads40tri import cli

    root = tmp_path_factory.mktemp("export")
    folder = root / "pair"
    assert cli.main(["import", "isis", str(NETWORK), "--images", *map(str, IMAGES), "-o", str(folder),
                     "--hold-heights", "0.01"]) == 0
    held_pair(folder)
    results = ads40tri.adjust(folder)
    results.write(root / "results")
    assert cli.main(["export", "isd", str(root / "results"), "-o", str(root / "isd")]) == 0
    return results, root


def test_the_written_isd_reproduces_the_adjusted_model(adjusted):
    """The acceptance: over 21 x 21 image positions x 3 heights, the results' SensorModel sees the ground where the
    written ISD, read by the package's reader, puts the point back on the image. Measured (every 0.01 s): 1.1e-3 px
    by the direct scheme, 4.8e-5 px by usgscsm's."""
    results, root = adjusted
    block = results.problem.block
    record = json.loads((root / "isd" / "export.json").read_text())
    assert [(im["image"], im["line"]) for im in record["images"]] == [("observationImageL", "observationImageL"),
                                                                      ("observationImageR", "observationImageR")]
    for image in record["images"]:
        st = block.strips[block.strip_names.index(image["strip"])]
        model = ads40tri.SensorModel.from_results(results, st.name)
        isd = read_csm_isd(root / "isd" / image["file"])
        r0, r1 = st.time_to_row(np.array(model.time_span_s))
        rows, cols = (g.ravel() for g in np.meshgrid(np.linspace(max(r0, 1.0), min(r1, st.last_row), GRID),
                                                    np.linspace(1.0, isd.samples, GRID)))
        for h in (-1000.0, 0.0, 1000.0):
            ground = block.frame.local_to_ecef(model.image_to_ground(rows, cols, line=image["line"], height=h))
            for scheme in SCHEMES:
                line, sample = isd.model(scheme).ground_to_image(ground)
                assert np.hypot(line + 0.5 - rows, sample + 0.5 - cols).max() < ISD_TOLERANCE_PX / 5
        assert max(image["agreement_px"].values()) < ISD_TOLERANCE_PX / 5


def test_the_written_isd_keeps_the_rest_of_the_input(adjusted):
    _, root = adjusted
    record = json.loads((root / "isd" / "export.json").read_text())
    for image, source in zip(record["images"], IMAGES):
        raw, written = json.loads(source.read_text()), json.loads((root / "isd" / image["file"]).read_text())
        assert set(written) == set(raw)
        changed = {k for k in raw if written[k] != raw[k]}
        assert changed == {"instrument_position", "instrument_pointing", "body_rotation", "line_scan_rate",
                           "starting_ephemeris_time", "detector_center"}
        # ISIS's NAC model that the import applied to these older ISDs: the 1024-line preroll, the 0.45% longer
        # line and the detector centre counted from 1
        assert written["line_scan_rate"][0][2] == pytest.approx(0.990570599e-3, rel=1e-8)
        assert written["starting_ephemeris_time"] - raw["starting_ephemeris_time"] == pytest.approx(1.014344, abs=1e-6)
        assert written["detector_center"]["sample"] == pytest.approx(raw["detector_center"]["sample"] - 0.5, abs=1e-6)
        assert image["line_times_written"] and image["sensor_frame_turned_urad"] == [0.0, 0.0, 0.0]
        for element in ("instrument_position", "instrument_pointing", "body_rotation"):
            assert set(written[element]) == set(raw[element])
        assert written["instrument_pointing"]["constant_rotation"] == raw["instrument_pointing"]["constant_rotation"]
        assert written["body_rotation"]["constant_rotation"] == raw["body_rotation"]["constant_rotation"]
        times = written["instrument_pointing"]["ephemeris_times"]
        assert written["instrument_position"]["ephemeris_times"] == times and len(times) == image["samples"] == 5175
        assert written["body_rotation"]["ephemeris_times"] == [times[0], times[-1]]
        read, original = parse_csm_isd(written), parse_csm_isd(raw)
        # the same body rotation: the two rows lie on the input's
        t = np.linspace(read.body_rotation.times_s[0], read.body_rotation.times_s[-1], 7)
        assert np.abs(read.body_rotation.matrix(t) - original.body_rotation.matrix(t)).max() < 1e-12
        # the tables span the image's lines (to the 6e-8 s of an ephemeris time): the reader extrapolates half a line
        rate, times = read.line_scan_rate, read.instrument_pointing.times_s
        assert times[0] <= rate.time(0.5) + 1e-6 and times[-1] >= rate.time(read.lines - 0.5) - 1e-6


def test_angular_velocities_are_as_ale_writes_them():
    """Against ALE's own ``angular_velocities`` of the observationPair ISD's pointing (rows 0.1 s apart, the
    spacecraft's measured rates): the central differences of the quaternions agree to 0.2% (median; 5.8% at
    worst, where the rate changes between the rows); the same vector in the sensor's axes would be 190% off."""
    raw = json.loads(IMAGES[0].read_text())
    p = raw["instrument_pointing"]
    t, rotations = np.array(p["ephemeris_times"]), quaternion_to_matrix(np.array(p["quaternions"]))
    got, want = angular_velocities(t, rotations), np.array(p["angular_velocities"])
    relative = np.linalg.norm(got - want, axis=1) / np.linalg.norm(want, axis=1)
    assert np.median(relative) < 0.005 and relative.max() < 0.1
    in_sensor_axes = np.einsum("nij,nj->ni", rotations, got)
    assert np.median(np.linalg.norm(in_sensor_axes - want, axis=1) / np.linalg.norm(want, axis=1)) > 1.0


@pytest.mark.parametrize("name", ["orbitalLineScan.json", "ctxLineScan.json"])
def test_an_isd_written_with_its_own_poses_is_its_own_model(name):
    """usgscsm's orbital test ISD (16 body-rotation rows, km, usgscsm's own t0/dt state keys) and the CTX ISD: the
    reader's direct poses, written back through :func:`adjusted_isd`, make the same model to 1e-6 px."""
    raw = json.loads((DATA / "usgscsm_isds" / name).read_text())
    isd = parse_csm_isd(raw, name)
    direct = isd.model("direct")
    et, t = ephemeris_times(isd.center_ephemeris_time_s, np.linspace(isd.line_scan_rate.time(0.0),
                                                                     isd.line_scan_rate.time(float(isd.lines)),
                                                                     4 * isd.lines + 1))
    written = adjusted_isd(raw, isd, et, direct.trajectory.position(t),
                           direct.trajectory.body_R_sensor(t))
    assert not {"t0_ephemeris", "dt_quaternion"} & set(written)
    back = parse_csm_isd(written, name).model("direct")
    lines, samples = (g.ravel() for g in np.meshgrid(np.linspace(0.5, isd.lines - 0.5, 5),
                                                    np.linspace(0.5, isd.samples - 0.5, 5)))
    ground, _ = direct.image_to_ground(lines, samples)
    line, sample = back.ground_to_image(ground)
    assert np.hypot(line - lines, sample - samples).max() < 1e-6


def test_line_times_and_detector_centre_of_a_corrected_import():
    """An import that moved the line times (a preroll and a longer line) and the detector centre: the written ISD
    carries the strip's line times and the moved centre."""
    raw = json.loads(IMAGES[0].read_text())
    isd = parse_csm_isd(raw, "L")
    period = float(isd.line_scan_rate.line_durations_s[0]) * 1.0045
    strip = Strip("L", isd.center_ephemeris_time_s, -26.5, period, isd.lines, None, None, 1)  # type: ignore[arg-type]
    rows = line_scan_rate_rows(strip, isd.center_ephemeris_time_s, isd.lines)
    assert len(rows) == 1 and rows[0][0] == 0.5 and rows[0][2] == pytest.approx(period, rel=1e-12)
    moved = copy.deepcopy(raw)
    moved["detector_center"]["sample"] -= 0.5
    camera = parse_csm_isd(moved).camera
    samples = np.linspace(0.5, isd.samples - 0.5, 50)
    assert camera_misfit(isd, samples, camera.look_direction(samples)) > 0.49
    d_sample, rotation, misfit = camera_fit(isd, samples, camera.look_direction(samples))
    assert d_sample == pytest.approx(-0.5, abs=1e-6) and np.abs(rotation).max() < 1e-11 and misfit < 1e-6
    d_line = 0.0
    model = isd.model("direct")
    et, t = ephemeris_times(isd.center_ephemeris_time_s, np.linspace(-27.0, 27.0, 301))
    written = adjusted_isd(raw, isd, et, model.trajectory.position(t),
                           model.trajectory.body_R_sensor(t), strip, (d_line, d_sample))
    back = parse_csm_isd(written)
    assert back.camera.detector_center_sample == pytest.approx(camera.detector_center_sample, abs=1e-9)
    lines = np.arange(0, isd.lines, 997) + 0.5
    np.testing.assert_allclose(back.center_ephemeris_time_s + back.line_scan_rate.time(lines),
                               strip.epoch_s + strip.row_to_time(lines + 0.5), atol=1e-9)
    assert written["starting_ephemeris_time"] == pytest.approx(isd.center_ephemeris_time_s - 26.5 - 0.5 * period)


def test_a_focal_plane_offset_is_a_turned_sensor_frame():
    """Per-line offsets of the undistorted focal plane (self-calibration's offset_x, offset_y; here 3 and 2 NAC
    pixels) are written as a turned sensor frame: the ISD's rays turned by the fit (and a moved detector centre)
    see the offset camera's to 3e-6 px (measured), the rotations the offsets over the focal length."""
    isd = read_csm_isd(IMAGES[0])
    cam = isd.camera
    samples = np.linspace(0.5, isd.samples - 0.5, 60)
    u, v = cam.distortion.undistort(*cam.focal_plane(samples))
    pixel = 7e-6
    d = np.stack([u + 3 * pixel, v + 2 * pixel, np.full_like(u, cam.focal_length_m)], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    assert camera_misfit(isd, samples, d) > 1.9
    d_sample, rotation, misfit = camera_fit(isd, samples, d)
    assert misfit < 1e-5 and abs(d_sample) < 0.2      # a sample shift and the turn across are almost the same
    assert rotation[0] == pytest.approx(-2 * pixel / cam.focal_length_m, rel=0.1)
    assert rotation[1] == pytest.approx(3 * pixel / cam.focal_length_m, rel=0.01)


def _csv(path):
    lines = path.read_text().splitlines()
    return lines[:3], [ln.split(",") for ln in lines[3:]]


def test_isis_csv_files_have_jigsaws_columns(adjusted, run_cli):
    results, root = adjusted
    run = run_cli(["export", "isis-csv", root / "results", "-o", root / "csv", "--json"])
    assert run.code == 0, run.err
    header, points = _csv(root / "csv" / "bundleout_points.csv")
    assert [len(h.split(",")) for h in header] == [14, 14, 14] and all(len(p) == 14 for p in points)
    assert header[1] == "Point,Point,Accepted,Rejected,Residual,Latitude,Longitude,Radius,Latitude,Longitude,Radius,X,Y,Z"
    assert len(points) == 46 and {p[2] for p in points} == {"2"}
    assert sorted(p[1] for p in points) == ["FIXED"] * 2 + ["FREE"] * 44      # the 2 Fixed points held by 1 mm
    block = results.problem.block
    xyz = block.frame.local_to_ecef(results.solution.state.points_m)
    got = np.array([[float(v) for v in p[11:14]] for p in points]) * 1e3
    order = [list(block.point_ids).index(p[0]) for p in points]
    assert np.abs(got - xyz[order]).max() < 1e-4                    # X, Y, Z in km to 1e-8 km
    lat, lon, radius = spherical(xyz[order])
    np.testing.assert_allclose([[float(v) for v in p[5:8]] for p in points],
                               np.column_stack([np.degrees(lat), np.degrees(lon), radius / 1e3]), atol=1e-8)
    corrections = np.array([[float(v) for v in p[8:11]] for p in points])
    fixed = np.array([p[1] == "FIXED" for p in points])
    assert np.abs(corrections[fixed]).max() < 0.01     # from their control coordinates, held by 1 mm
    # every height held (1 mm, 1 cm) in the local frame's z, not a kilometre (the rays meet 3 km high): the few m
    # left are the plan moves of a few hundred m across the curved surface
    assert np.abs(corrections[:, 2]).max() < 10.0
    assert np.abs(corrections[~fixed, :2]).max() > 1.0  # the free points' plan positions do move
    header, measures = _csv(root / "csv" / "residuals.csv")
    assert [len(h.split(",")) for h in header] == [10, 10, 11] and all(len(m) == 10 for m in measures)
    assert len(measures) == 92 and {m[2] for m in measures} == {"LRO/1/269182000:51104/NACL",
                                                                   "LRO/1/269182000:51104/NACR"}
    v = results.image_residuals_px()
    magnitude = np.array([float(m[9]) for m in measures])
    assert magnitude.mean() == pytest.approx(np.hypot(*v.T).mean(), abs=1e-5)  # the ISIS mean residual
    obs = block.observations
    first = np.flatnonzero((block.point_ids[obs.point] == measures[0][0]) & (np.abs(obs.col - float(measures[0][5]))
                                                                             < 1e-3))[0]
    assert float(measures[0][7]) == pytest.approx(-v[first, 1], abs=1e-5)     # measured minus computed, sample
    assert float(measures[0][8]) == pytest.approx(-v[first, 0], abs=1e-5)     # and line
    rms = np.array([float(p[4]) for p in points])
    assert rms.max() == pytest.approx(np.sqrt((v ** 2).reshape(-1, 4).mean(axis=1)).max(), abs=0.06)


def test_results_in_memory_export_as_their_folder(adjusted, tmp_path):
    """``ads40tri.export_isd`` and ``export_isis_csv`` of the Results themselves (every line's pose unrounded): the
    same files as from the folder, to its rounding."""
    results, root = adjusted
    made = ads40tri.export_isd(results, tmp_path / "isd")
    folder = json.loads((root / "isd" / "export.json").read_text())
    for mine, theirs in zip(made["images"], folder["images"]):
        assert mine["samples"] == theirs["samples"] and max(mine["agreement_px"].values()) < ISD_TOLERANCE_PX / 5
        a = parse_csm_isd(json.loads((tmp_path / "isd" / mine["file"]).read_text())).instrument_pointing.quaternions
        b = parse_csm_isd(json.loads((root / "isd" / theirs["file"]).read_text())).instrument_pointing.quaternions
        assert np.abs(a - b).max() < 1e-9                        # opk in the folder: 1e-8 degrees
    ads40tri.export_isis_csv(results, tmp_path / "csv")
    if not (root / "csv").exists():
        ads40tri.export_isis_csv(root / "results", root / "csv")
    for name in ("bundleout_points.csv", "residuals.csv"):
        _, mine = _csv(tmp_path / "csv" / name)
        _, theirs = _csv(root / "csv" / name)
        assert [m[:3] for m in mine] == [t[:3] for t in theirs]
        numbers = [[float(v) for v in m[5:]] for m in mine], [[float(v) for v in t[5:]] for t in theirs]
        assert np.abs(np.subtract(*numbers)).max() < 1e-4        # points.csv: 0.1 mm, residuals.csv: 1e-5 px


def _not_imported(root, tmp_path):
    return ["isd", tmp_path / "missing"], "no summary.json"


def _no_block(root, tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    (results / "summary.json").write_text(json.dumps({"block": str(tmp_path / "gone")}))
    return ["isis-csv", results], "element 'block'"


def _too_coarse(root, tmp_path):
    return ["isd", root / "results", "--step", "0.1"], "expected a smaller --step"


def _step_out_of_range(root, tmp_path):
    return ["isd", root / "results", "--step", "5"], "--step"


def _copied(root, tmp_path, change):
    """A copy of the results and their block whose import.json names an ISD edited by ``change``."""
    import shutil

    block, results = tmp_path / "pair", tmp_path / "results"
    shutil.copytree(root / "pair", block)
    shutil.copytree(root / "results", results)
    summary = json.loads((results / "summary.json").read_text())
    (results / "summary.json").write_text(json.dumps({**summary, "block": str(block)}))
    isd = json.loads(IMAGES[1].read_text())
    change(isd)
    path = tmp_path / "edited" / IMAGES[1].name
    path.parent.mkdir()
    path.write_text(json.dumps(isd))
    record = json.loads((block / "import.json").read_text())
    record["images"][1] = str(path)
    (block / "import.json").write_text(json.dumps(record))
    return results, path


def _frame_camera(root, tmp_path):
    results, path = _copied(root, tmp_path, lambda d: d.update(name_model="USGS_ASTRO_FRAME_SENSOR_MODEL"))
    return ["isd", results], f"{path}: element 'name_model'"


def _bad_line(root, tmp_path):
    results, _ = _copied(root, tmp_path, lambda d: None)
    rows = (results / "residuals.csv").read_text().splitlines()
    head = rows[0].split(",")
    first = rows[1].split(",")
    first[head.index("line")] = "BOGUS"
    (results / "residuals.csv").write_text("\n".join([rows[0], ",".join(first), *rows[2:]]) + "\n")
    return ["isis-csv", results], f"{results / 'residuals.csv'}: row 1: line 'BOGUS' is not a line of strip"


def _missing_key(root, tmp_path):
    results, path = _copied(root, tmp_path, lambda d: d["instrument_pointing"].pop("quaternions"))
    return ["isis-csv", results], f"{path}: element 'instrument_pointing.quaternions'"


@pytest.mark.parametrize("case", [_not_imported, _no_block, _too_coarse, _step_out_of_range, _frame_camera,
                                  _missing_key, _bad_line],
                         ids=lambda f: f.__name__.strip("_"))
def test_bad_input_exits_2_with_one_line_and_writes_nothing(adjusted, tmp_path, run_cli, case):
    argv, expected = case(adjusted[1], tmp_path)
    out = tmp_path / "out" / "export"
    run = run_cli(["export", *argv, "-o", out])
    assert run.code == 2 and run.out == ""
    assert expected in run.error_line()
    assert not out.exists() and (not out.parent.exists() or not any(out.parent.iterdir()))


def test_images_kept_apart_export_an_isd_each(tmp_path, run_cli):
    """NAC-L and NAC-R imported as a strip each (``--separate-images``) and adjusted with 2 fixes each: each
    strip's ISD reproduces its strip's adjusted model (over 9 x 9 positions at height 0)."""
    folder = tmp_path / "apart"
    assert run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", folder, "--hold-heights", "0.01",
                    "--separate-images"]).code == 0
    held_pair(folder)
    results = ads40tri.adjust(ads40tri.with_fix_spacing(ads40tri.read_block(folder), 60.0, "seconds", None))
    block = results.problem.block
    assert block.strip_names == ("observationImageL", "observationImageR")
    made = ads40tri.export_isd(results, tmp_path / "isd")
    assert [(im["image"], im["strip"], im["line"]) for im in made["images"]] == [
        ("observationImageL", "observationImageL", "CCD"), ("observationImageR", "observationImageR", "CCD")]
    for im, st in zip(made["images"], block.strips):
        assert max(im["agreement_px"].values()) < ISD_TOLERANCE_PX / 5
        model = ads40tri.SensorModel.from_results(results, st.name)
        isd = read_csm_isd(tmp_path / "isd" / im["file"])
        rows, cols = (g.ravel() for g in np.meshgrid(np.linspace(2.0, st.last_row - 1, 9), np.linspace(1, 5064, 9)))
        ground = block.frame.local_to_ecef(model.image_to_ground(rows, cols, height=0.0))
        got_line, got_sample = isd.model("direct").ground_to_image(ground)
        assert np.hypot(got_line + 0.5 - rows, got_sample + 0.5 - cols).max() < ISD_TOLERANCE_PX / 5
    ads40tri.export_isis_csv(results, tmp_path / "csv")
    _, measures = _csv(tmp_path / "csv" / "residuals.csv")
    assert {(m[1], m[2]) for m in measures} == {("observationImageL.isd", "LRO/1/269182000:51104/NACL"),
                                                ("observationImageR.isd", "LRO/1/269182000:51104/NACR")}
