"""ISIS lidar data (LOLA points of ISIS's LidarNetwork): the reader, ``import isis --lidar``, the check of known points
through sensor models, and the LidarNetwork acceptance (slow)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from ads40tri.errors import InputError
from ads40tri.io.block_files import read_block
from ads40tri.io.csm_isd import read_csm_isd
from ads40tri.io.isis_lidar import read_isis_lidar
from ads40tri.model.sensor_model import SensorModel
from ads40tri.quality.ray_check import check_known_points, intersect

DATA = Path(__file__).parent / "data" / "isis_lidar_pair"
NETWORK = DATA / "network.pvl"
IMAGES = [DATA / "lidarObservationImage1.isd", DATA / "lidarObservationImage2.isd"]
LIDAR = DATA / "lidarData.json"
SERIALS = ("LRO/1/286265995:36824/NACL", "LRO/1/286272781:34203/NACL")


def test_the_reader_gives_the_points_their_sigmas_and_measures():
    lidar = read_isis_lidar(LIDAR)
    raw = json.loads(LIDAR.read_text())["points"]
    assert lidar.point_ids.size == 53 and lidar.measures.line.size == 106
    assert lidar.point_ids[0] == "Lidar0024" and set(lidar.measures.serial_numbers) == set(SERIALS)
    # body-fixed coordinates on the sphere of the point's radius (km -> m)
    assert np.allclose(np.linalg.norm(lidar.xyz_m, axis=1), [p["radius"] * 1e3 for p in raw], rtol=0, atol=1e-6)
    lat = np.degrees(np.arcsin(lidar.xyz_m[:, 2] / lidar.radius_m))
    lon = np.degrees(np.arctan2(lidar.xyz_m[:, 1], lidar.xyz_m[:, 0]))
    assert np.allclose(lat, [p["latitude"] for p in raw], atol=1e-10)
    assert np.allclose(lon, [p["longitude"] for p in raw], atol=1e-10)
    # lrolola2isis was run with 10 m in latitude, longitude and radius (the ISIS fixture's comment)
    assert np.allclose(lidar.sigmas_m(), 10.0, atol=1e-3)
    assert np.allclose(lidar.range_m, [p["range"] * 1e3 for p in raw]) and np.all(lidar.range_sigma_m == 10.0)
    assert all(s == (SERIALS[0],) for s in lidar.simultaneous)
    first = lidar.measures.point_index == 0
    assert np.allclose(lidar.measures.line[first], [m["line"] for m in raw[0]["measures"]])
    assert np.allclose(lidar.measures.sample[first], [m["sample"] for m in raw[0]["measures"]])
    assert list(lidar.image_index({SERIALS[1]: 0})[:2]) == [-1, 0]


def test_the_measures_are_the_lola_points_seen_through_the_isds():
    """lrolola2isis made the measures by projecting each shot through ISIS's camera: the ISDs read directly put the
    LOLA points there within 0.01 px (ISIS's own tolerance for this file)."""
    lidar = read_isis_lidar(LIDAR)
    for k, path in enumerate(IMAGES):
        model = read_csm_isd(path).model("direct")
        sel = lidar.measures.serial_numbers == SERIALS[k]
        line, sample = model.ground_to_image(lidar.xyz_m[lidar.measures.point_index[sel]])
        assert np.abs(line + 0.5 - lidar.measures.line[sel]).max() < 0.01
        assert np.abs(sample + 0.5 - lidar.measures.sample[sel]).max() < 0.01


def _edit(tmp_path, change, name="lidar.json"):
    data = json.loads(LIDAR.read_text())
    change(data["points"])
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


BAD = {
    "missing_radius": (lambda p: p[2].pop("radius"), "point 'Lidar0026': expected 'radius' a number (km)"),
    "short_matrix": (lambda p: p[0].update(aprioriMatrix=[1.0, 0.0]), "point 'Lidar0024': expected 'aprioriMatrix' a list of 6"),
    "text_line": (lambda p: p[1]["measures"][1].update(line="12"), "point 'Lidar0025', measures[1]: expected 'line'"),
    "no_serial": (lambda p: p[1]["measures"][0].pop("serialNumber"), "measures[0]: expected 'serialNumber'"),
    "repeated_id": (lambda p: p[3].update(id="Lidar0024"), "point 'Lidar0024': expected unique ids"),
    "no_id": (lambda p: p[4].pop("id"), "points[4]: expected 'id'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_malformed_element_is_named(tmp_path, case):
    change, message = BAD[case]
    path = _edit(tmp_path, change)
    with pytest.raises(InputError) as err:
        read_isis_lidar(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_a_file_that_is_not_json_text_is_refused(tmp_path):
    path = tmp_path / "lidar.bin"
    path.write_bytes(b"\xd9\xd9\xf7\xa1\x66points")
    with pytest.raises(InputError, match="not JSON text"):
        read_isis_lidar(path)
    path.write_text('{"points": []}')
    with pytest.raises(InputError, match="non-empty list 'points'"):
        read_isis_lidar(path)


@pytest.mark.parametrize("role", ["check", "control"])
def test_import_adds_the_lola_points_in_their_role(tmp_path, run_cli, role):
    out = tmp_path / role
    run = run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", out, "--lidar", LIDAR, "--lidar-as", role,
                   "--json"])
    assert run.code == 0, run.err
    counts = json.loads(run.out)["counts"]
    assert (counts["points_used"], counts["lidar_points_used"], counts["lidar_measures_used"]) == (311, 53, 106)
    assert counts["lidar_role"] == role and counts["lidar_points_too_few_measures"] == 0
    assert "lidar lidarData.json: 53 points, 106 measures" in run.err and "range constraints not applied" in run.err
    block = read_block(out)
    assert block.n_points == 364 and len(block.observations) == 728 and len(block.control) == 53
    assert set(block.control.kind) == {"check" if role == "check" else "full"}
    lidar = read_isis_lidar(LIDAR)
    ids = block.point_ids[block.control.point]
    order = np.argsort(ids)
    assert list(ids[order]) == sorted(lidar.point_ids)
    got = block.frame.local_to_ecef(block.control.xyz_m[order])
    assert np.abs(got - lidar.xyz_m[np.argsort(lidar.point_ids)]).max() < 1e-3      # written to 1e-11 deg, 0.1 mm
    assert np.allclose(block.control.sigma_m, 10.0, atol=1e-3)
    record = json.loads((out / "import.json").read_text())
    assert record["lidar_as"] == role and record["lidar"].endswith("lidarData.json")


def test_a_lidar_id_of_the_network_and_a_bad_file_exit_2_and_write_nothing(tmp_path, run_cli):
    clash = _edit(tmp_path, lambda p: p[0].update(id="lro_pair00002"))
    bad = _edit(tmp_path, lambda p: p[5].update(latitude=None), "bad.json")
    for path, expected in ((clash, "'lro_pair00002' is also a point of the network"), (bad, "'latitude'")):
        out = tmp_path / "out" / "block"
        run = run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", out, "--lidar", path])
        lines = run.err.strip().splitlines()
        assert run.code == 2 and len(lines) == 1 and expected in lines[0] and str(path) in lines[0], run.err
        assert not out.exists()


def test_a_control_point_needs_its_sigmas(tmp_path, run_cli):
    path = _edit(tmp_path, lambda p: p[7].pop("aprioriMatrix"))
    run = run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", tmp_path / "b", "--lidar", path,
                   "--lidar-as", "control"])
    assert run.code == 2 and "'Lidar0031': expected 'aprioriMatrix' with positive variances" in run.err
    # as check points they need none
    assert run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", tmp_path / "c", "--lidar", path]).code == 0


def test_rays_meet_where_they_were_drawn_from():
    """Two and three rays through known points, shifted across: the meeting point and the miss distance."""
    rng = np.random.default_rng(3)
    points = rng.normal(size=(5, 3)) * 100
    point = np.repeat(np.arange(5), [2, 2, 3, 2, 2])
    direction = rng.normal(size=(point.size, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    origin = points[point] - 500 * direction
    xyz, miss = intersect(origin, direction, point, 5)
    assert np.abs(xyz - points).max() < 1e-9 and np.abs(miss).max() < 1e-9
    # two rays pushed apart along their common perpendicular by 0.4 m: they miss by 0.4 m, meet half-way
    d0, d1 = direction[0], direction[1]
    n = np.cross(d0, d1) / np.linalg.norm(np.cross(d0, d1))
    shifted = origin.copy()
    shifted[1] += 0.4 * n
    xyz, miss = intersect(shifted, direction, point, 5)
    assert miss[0] == pytest.approx(0.4, abs=1e-9) and np.abs(xyz[0] - (points[0] + 0.2 * n)).max() < 1e-9
    assert np.isnan(intersect(origin[:1], direction[:1], point[:1], 1)[0]).all()


def test_known_points_through_the_a_priori_model(tmp_path, run_cli):
    """The LOLA points through the imported block's own model: within 0.01 px of their measures and where their rays
    meet within 2 cm of the shots; a known point moved by 1 m east shows its image residual in columns."""
    assert run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", tmp_path / "b"]).code == 0
    block = read_block(tmp_path / "b")
    lidar = read_isis_lidar(LIDAR)
    strip = lidar.image_index({s: k for k, s in enumerate(SERIALS)})
    models = [SensorModel.from_block(block, s.name) for s in block.strips]
    known = block.frame.ecef_to_local(lidar.xyz_m)
    m = lidar.measures
    line = np.zeros(strip.size, dtype=int)
    check = check_known_points(models, block.frame, m.point_index, strip, line, m.line, m.sample, known)
    fig = check.figures()
    assert fig["image_max_px"] < 0.01 and fig["ground_max_m"] < 0.02 and fig["miss_mean_m"] < 0.01
    moved = known.copy()
    moved[0] += block.frame.ecef_to_local_vector(
        np.cross([0.0, 0.0, 1.0], lidar.xyz_m[0]) / np.linalg.norm(np.cross([0.0, 0.0, 1.0], lidar.xyz_m[0])))
    check = check_known_points(models, block.frame, m.point_index, strip, line, m.line, m.sample, moved)
    assert check.ground_enu_m[0] == pytest.approx([-1.0, 0.0, 0.0], abs=0.02)
    gsd = 0.5  # m, about: the NAC at 50 km
    assert 0.5 / gsd < np.abs(check.image_residuals_px[m.point_index == 0, 1]).min() < 3.0 / gsd


def _benchmark():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "lro_nac_lidar.py"
    spec = importlib.util.spec_from_file_location("lro_nac_lidar", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def lidar_rows():
    """The rows of ``benchmarks/lro_nac_lidar.py`` (fixes every 19, 5 and 2 s; the LOLA rows at 5 s)."""
    return {r["row"]: r for r in _benchmark().run((19.0, 5.0, 2.0), 5.0)}


@pytest.mark.slow
def test_lidar_network_a_priori_as_published(lidar_rows):
    """Read independently: 0.54 px mean, almost all along the track; the rays miss each other by 0.63 m; the LOLA
    points project onto their measures (made by ISIS through the same camera) within 0.01 px."""
    net, lola = lidar_rows["a priori"]["network"], lidar_rows["a priori"]["lola"]
    assert net["image_mean_px"] == pytest.approx(0.5436, abs=5e-4) and net["col_mean_abs_px"] < 0.01
    assert net["miss_mean_m"] == pytest.approx(0.635, abs=5e-3)
    assert lola["image_max_px"] < 0.01 and lola["ground_max_m"] < 0.02


@pytest.mark.slow
@pytest.mark.parametrize("row", ["network, 19 s", "network, 5 s", "network, 2 s", "network, 5 s, positions 10 m",
                                 "LOLA as check, 5 s", "LOLA as control, 5 s", "LOLA as control, 5 s, positions 100 m"])
def test_lidar_network_adjusted_to_at_most_half_the_a_priori(lidar_rows, row):
    """Measured 0.104, 0.098, 0.093 px (network alone, fixes every 19, 5, 2 s; 0.096 with positions held by 10 m)
    and 0.118 px with the LOLA points' measures in (0.114 with positions 100 m), against 0.544 px a priori; the rays
    then miss each other by 0.11-0.14 m."""
    a_priori = lidar_rows["a priori"]["network"]["image_mean_px"]
    net = lidar_rows[row]["network"]
    assert net["image_mean_px"] <= 0.5 * a_priori and net["miss_mean_m"] < 0.2
    assert net["image_max_px"] < 1.05  # one point (lro_pair01056) keeps about 1 px on both rays: a mismatch


@pytest.mark.slow
def test_lola_points_checked_through_the_adjusted_model(lidar_rows):
    """The LOLA points out of the adjustment, checked through the model adjusted to the network (fixes every 5 s):
    their measures are ISIS's a priori projections, so their residuals after the adjustment are what it moved
    the images by at the shots: 0.539 px mean, along the track, the rays missing each other by 0.62 m (as the
    network's did a priori), their meeting points within 0.1 m horizontally and 0.33 m lower on average."""
    lola = lidar_rows["network, 5 s"]["lola"]
    assert lola["image_mean_px"] == pytest.approx(0.5392, abs=2e-3)
    assert lola["row_mean_abs_px"] > 0.95 * lola["image_mean_px"]
    assert lola["miss_mean_m"] == pytest.approx(0.619, abs=5e-3)
    assert lola["horizontal_mean_m"] < 0.1 and lola["radial_mean_m"] == pytest.approx(-0.331, abs=0.02)


@pytest.mark.slow
def test_lola_points_as_check_points_and_as_control(lidar_rows):
    """Their measures in the adjustment, made through the a priori camera, hold the images against the network's
    correction (network 0.118 px instead of 0.098). As check points (coordinates free) the points' heights drift
    1.70 m down from LOLA's; held by LOLA's coordinates (10 m) the drift is 0.22 m."""
    check, control = lidar_rows["LOLA as check, 5 s"], lidar_rows["LOLA as control, 5 s"]
    alone = lidar_rows["network, 5 s"]["network"]["image_mean_px"]
    for r in (check, control):
        assert alone < r["network"]["image_mean_px"] < 1.3 * alone
        assert r["lola"]["image_mean_px"] < 0.7
    assert check["lola"]["radial_mean_m"] == pytest.approx(-1.70, abs=0.05)
    assert control["lola"]["radial_mean_m"] == pytest.approx(-0.22, abs=0.05)
    assert abs(control["lola"]["radial_mean_m"]) < abs(lidar_rows["network, 5 s"]["lola"]["radial_mean_m"])


@pytest.mark.slow
def test_why_the_positions_are_held(lidar_rows):
    """Held by 10 m instead of 1 m, the network alone fits as well (0.096 px) but takes the pair 13.4 m down at the
    shots (position against attitude, which two images cannot tell apart); with LOLA control and positions held by
    100 m the heights stay (0.19 m) but the projection centres end up 131 m farther from the shots than LOLA's ranges
    say (jigsaw's range constraint, not applied here, would hold them)."""
    loose = lidar_rows["network, 5 s, positions 10 m"]
    assert loose["network"]["image_mean_px"] < lidar_rows["network, 5 s"]["network"]["image_mean_px"]
    assert loose["lola"]["radial_mean_m"] == pytest.approx(-13.4, abs=0.5)
    free = lidar_rows["LOLA as control, 5 s, positions 100 m"]
    assert abs(free["lola"]["radial_mean_m"]) < 0.3 and free["range_mean_m"] == pytest.approx(131.0, abs=3.0)
    assert abs(lidar_rows["LOLA as control, 5 s"]["range_mean_m"]) < 0.5


def test_check_points_coordinates_stay_out_of_the_adjustment(tmp_path, run_cli):
    """Moving the LOLA check points by 50 m changes no adjusted value; their errors move by exactly that."""
    from dataclasses import replace

    import ads40tri

    assert run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", tmp_path / "b", "--lidar", LIDAR]).code == 0
    block = read_block(tmp_path / "b")
    st = block.settings
    block = replace(block, settings=replace(st, fix_spacing=replace(st.fix_spacing, mode="seconds", value=19.0),
                                            adjustment=replace(st.adjustment, compute_covariances=False)))
    moved = replace(block, control=replace(block.control, xyz_m=block.control.xyz_m + [50.0, -20.0, 30.0]))
    plain = ads40tri.QualitySettings(blunder_detection=False, robust_loss="none")
    a, b = ads40tri.adjust(block, quality=plain), ads40tri.adjust(moved, quality=plain)
    assert np.abs(a.solution.state.points_m - b.solution.state.points_m).max() < 1e-9
    assert np.allclose(a.check_point_errors() - b.check_point_errors(), [50.0, -20.0, 30.0], atol=1e-9)
    assert a.summary()["check_points"]["count"] == 53
