"""The CSM line-scan ISD reader and sensor model against usgscsm's and ISIS's published test values.

Sources of the expected numbers (the ISDs are copied into tests/data, see each folder's PROVENANCE.md):

* usgscsm ``tests/LineScanCameraTests.cpp`` (DOI-USGS/usgscsm ``ba32d13``): ``ConstVelocityLineScanSensorModel``
  ``Center``, ``OffBody`` and ``RemoteImageLocus`` (tolerance 1e-10 m), ``OrbitalLineScanSensorModel``
  ``Center`` (1e-9 m), ``ImageToGroundHeight`` (exact) and ``InversionReallyHigh`` (0.002 px), on
  ``constVelocityLineScan.json`` and ``orbitalLineScan.json``.
* ISIS ``isis/tests/FunctionalTestsLrolola2isis.cpp`` ``FunctionalTestLrolola2isisTwoImage`` (DOI-USGS/ISIS3
  ``e9c539550``): the LOLA points of ``data/lrolola2isis/Lrolola2isisTruth.json``, back-projected by ISIS's
  ``LroNarrowAngleCamera`` into the two ``lidarObservationPair`` images, compared at 0.01 px.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from ads40tri.errors import InputError
from ads40tri.io.csm_isd import parse_csm_isd, read_csm_isd
from ads40tri.model.csm_distortion import Distortion
from ads40tri.model.csm_linescan import LineScanRate, uniform_lagrange

DATA = Path(__file__).parent / "data"
USGSCSM = DATA / "usgscsm_isds"
LIDAR = DATA / "isis_lidar_pair"
PAIR = DATA / "isis_observation_pair"

USGSCSM_CONST_VELOCITY_ATOL_M = 1e-10   # LineScanCameraTests.cpp, ConstVelocityLineScanSensorModel
USGSCSM_ORBITAL_ATOL_M = 1e-9           # LineScanCameraTests.cpp, OrbitalLineScanSensorModel, Center
ISIS_LOLA_TOLERANCE_PX = 0.01           # FunctionalTestsLrolola2isis.cpp: "use a 0.01 pixel tolerance"
ROUND_TRIP_PX = 1e-6
LIDAR_SERIALS = {"LRO/1/286265995:36824/NACL": "lidarObservationImage1.isd",
                 "LRO/1/286272781:34203/NACL": "lidarObservationImage2.isd"}


@pytest.fixture(scope="module")
def const_velocity():
    return read_csm_isd(USGSCSM / "constVelocityLineScan.json")


@pytest.fixture(scope="module")
def orbital():
    return read_csm_isd(USGSCSM / "orbitalLineScan.json")


@pytest.fixture(scope="module")
def lidar_isds():
    return {serial: read_csm_isd(LIDAR / name) for serial, name in LIDAR_SERIALS.items()}


def test_const_velocity_center_and_off_body_match_usgscsm(const_velocity):
    model = const_velocity.model("usgscsm")
    ground, hits = model.image_to_ground(8.0, 8.0, 0.0)
    np.testing.assert_allclose(ground, [9.99999500000, 0.0, 0.00999999500], atol=USGSCSM_CONST_VELOCITY_ATOL_M)
    assert hits
    ground, hits = model.image_to_ground(0.0, 4.0, 0.0)      # the ray misses the 10 m body
    np.testing.assert_allclose(ground, [0.04799688020, -7.99961602495, 16.00004799688],
                               atol=USGSCSM_CONST_VELOCITY_ATOL_M)
    assert not hits


def test_const_velocity_remote_locus_is_the_pose_of_the_line(const_velocity):
    model = const_velocity.model("usgscsm")
    origin, direction = model.ray(8.5, 8.0)
    np.testing.assert_allclose(origin, [1000.0, 0.0, 0.0], atol=USGSCSM_CONST_VELOCITY_ATOL_M)
    ground, _ = model.image_to_ground(8.5, 8.0)
    look = (ground - origin) / np.linalg.norm(ground - origin)
    np.testing.assert_allclose(direction, look, atol=USGSCSM_CONST_VELOCITY_ATOL_M)


def test_orbital_center_height_and_inversion_match_usgscsm(orbital):
    model = orbital.model("usgscsm")
    ground, _ = model.image_to_ground(8.5, 8.0, 0.0)
    np.testing.assert_allclose(ground, [999999.67004351015, 0.0, -812.35021438796923], atol=USGSCSM_ORBITAL_ATOL_M)
    ground, _ = model.image_to_ground(8.5, 8.0, 100.0)
    assert np.linalg.norm(ground) == pytest.approx(1000100.0, rel=1e-15)
    lines = np.arange(0.5, 16.0)
    ground, _ = model.image_to_ground(lines, np.full_like(lines, 8.0), 4900.0)
    line, sample = model.ground_to_image(ground)
    np.testing.assert_allclose(line, lines, atol=ROUND_TRIP_PX)          # usgscsm asks 0.002 px
    np.testing.assert_allclose(sample, 8.0, atol=ROUND_TRIP_PX)


def test_line_times_follow_the_line_scan_rate(const_velocity):
    rate = const_velocity.line_scan_rate
    assert rate.time(8.5) == pytest.approx(0.0, abs=1e-15)     # usgscsm's getImageTime: -0.85 + 0.1 (8.5 + 0.5 - 0.5)
    lro = read_csm_isd(PAIR / "observationImageL.isd")     # the top edge of line 0 at the ISD's starting time
    assert lro.line_scan_rate.time(0.0) == pytest.approx(lro.starting_ephemeris_time_s - lro.center_ephemeris_time_s,
                                                         abs=1e-9)
    two = LineScanRate(np.array([0.5, 100.5]), np.array([-1.0, 0.05]), np.array([0.01, 0.02]))
    lines = np.array([0.0, 50.0, 100.4, 100.6, 300.0])
    np.testing.assert_allclose(two.line(two.time(lines)), lines, atol=1e-12)
    assert two.time(100.6) == pytest.approx(0.05 + 0.02 * 0.6)


def test_lola_points_reproject_as_isis_does(lidar_isds):
    truth = json.loads((LIDAR / "Lrolola2isisTruth.json").read_text())["points"]
    for serial, isd in lidar_isds.items():
        ground, isis = [], []
        for point in truth:
            lat, lon, r = np.radians(point["latitude"]), np.radians(point["longitude"]), point["radius"] * 1000.0
            for m in point["measures"]:
                if m["serialNumber"] == serial:
                    ground.append(r * np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)]))
                    isis.append((m["line"], m["sample"]))
        isis = np.array(isis)
        line, sample = isd.model("direct").ground_to_image(np.array(ground))
        assert len(isis) == 53
        assert np.abs(line + 0.5 - isis[:, 0]).max() < ISIS_LOLA_TOLERANCE_PX    # ISIS = CSM + 0.5
        assert np.abs(sample + 0.5 - isis[:, 1]).max() < ISIS_LOLA_TOLERANCE_PX
        # usgscsm's resampling of the same tables moves these points by up to about 0.15 px
        line_u, sample_u = isd.model("usgscsm").ground_to_image(np.array(ground))
        assert 0.01 < max(np.abs(line_u - line).max(), np.abs(sample_u - sample).max()) < 0.2


@pytest.mark.parametrize("name,scheme", [("ctxLineScan.json", "usgscsm"), ("ctxLineScan.json", "direct"),
                                         ("toughLroNacLineScan.json", "usgscsm"),
                                         ("toughLroNacLineScan.json", "direct"),
                                         ("../ale_isds/chandrayaan2_tmc2_isd.json", "usgscsm"),
                                         ("../ale_isds/kaguyatc_isd.json", "usgscsm"),
                                         ("../ale_isds/kaguyatc_isd.json", "direct"),
                                         ("../isis_observation_pair/observationImageL.isd", "usgscsm"),
                                         ("../isis_lidar_pair/lidarObservationImage2.isd", "direct")])
def test_image_ground_image_round_trip(name, scheme):
    isd = read_csm_isd(USGSCSM / name)
    model = isd.model(scheme)
    rng = np.random.default_rng(4)
    lines = rng.uniform(0.5, isd.lines - 0.5, 20)
    samples = rng.uniform(0.5, isd.samples - 0.5, 20)
    ground, hits = model.image_to_ground(lines, samples, 1000.0)
    assert hits.all()
    origin, _ = model.ray(lines, samples)
    assert np.all(np.linalg.norm(ground - origin, axis=1) < np.linalg.norm(origin, axis=1))   # the near side
    line, sample = model.ground_to_image(ground)
    np.testing.assert_allclose(line, lines, atol=ROUND_TRIP_PX)
    np.testing.assert_allclose(sample, samples, atol=ROUND_TRIP_PX)


def test_usgscsm_cam_test_round_trip_on_the_tough_lro_nac():
    """usgscsm's tests/CMakeLists.txt runs usgscsm_cam_test on toughLroNacLineScan.json with --sample-rate 100
    --subpixel-offset 0.3 --height-above-datum 2307.5 --desired-precision 1e-8."""
    isd = read_csm_isd(USGSCSM / "toughLroNacLineScan.json")
    assert (isd.camera.line_summing, isd.camera.sample_summing) == (2.0, 2.0)
    model = isd.model()
    lines, samples = np.meshgrid(np.arange(0, isd.lines, 100) + 0.3, np.arange(0, isd.samples, 100) + 0.3)
    ground, hits = model.image_to_ground(lines, samples, 2307.5)
    assert hits.all()
    line, sample = model.ground_to_image(ground)
    assert np.abs(line - lines).max() < 1e-8 and np.abs(sample - samples).max() < 1e-8


def test_look_direction_and_image_position_are_inverse(lidar_isds):
    camera = next(iter(lidar_isds.values())).camera
    samples = np.linspace(0.5, 5063.5, 11)
    direction = camera.look_direction(samples)
    np.testing.assert_allclose(np.linalg.norm(direction, axis=1), 1.0, atol=1e-15)
    line, sample = camera.image_position(direction)
    np.testing.assert_allclose(sample, samples, atol=1e-9)
    np.testing.assert_allclose(line, 0.0, atol=1e-9)
    assert camera.boresight_sign == 1.0 and camera.focal_length_m == pytest.approx(0.69962)


def test_pose_is_body_fixed_and_a_rotation(lidar_isds):
    isd = next(iter(lidar_isds.values()))
    position, rotation = isd.model().pose(np.array([0.5, 26112.0, 52223.5]))
    height = np.linalg.norm(position, axis=1) - isd.semi_major_m
    assert np.all((height > 40e3) & (height < 80e3))         # LRO's orbit, 40-80 km above the Moon
    np.testing.assert_allclose(rotation @ np.swapaxes(rotation, 1, 2), np.broadcast_to(np.eye(3), (3, 3, 3)),
                               atol=1e-12)
    direct = isd.model("direct").pose(np.array([26112.0]))
    assert np.linalg.norm(direct[0][0] - position[1]) < 0.05    # the two schemes: centimetres apart


def test_reader_fields_and_notes():
    isd = read_csm_isd(PAIR / "observationImageL.isd")
    assert (isd.lines, isd.samples, isd.body_naif_id) == (52224, 5064, 301)
    assert isd.semi_major_m == isd.semi_minor_m == 1737400.0
    assert isd.camera.detector_center_sample == 2548.0      # the older ALE form (ISIS's camera: 2547.5)
    assert isd.camera.distortion.model == "lrolrocnac"
    assert any("scalar" in note for note in isd.notes)
    assert isd.naif_keywords["INS-85600_ADDITIONAL_PREROLL"] == 1024
    assert isd.line_scan_rate.line_durations_s[0] == pytest.approx(0.000986133)
    assert isd.instrument_position.positions_m.shape == (24, 3)
    assert np.abs(isd.instrument_position.positions_m).max() > 1e6    # km -> m


def test_body_crs():
    moon = read_csm_isd(PAIR / "observationImageL.isd").geographic_crs()
    assert moon.to_authority() == ("IAU_2015", "30100")
    synthetic = read_csm_isd(USGSCSM / "orbitalLineScan.json").geographic_crs()    # no NAIF id: from the radii
    assert synthetic.ellipsoid.semi_major_metre == 1e6 and synthetic.is_geographic


def test_uniform_lagrange_is_exact_on_polynomials():
    t = np.arange(20) * 0.5 - 3.0
    values = np.stack([t ** 7 - 2 * t ** 3, np.cos(t)], axis=1)
    at = np.array([-2.9, 0.1, 4.3, 6.2])
    got = uniform_lagrange(values, -3.0, 0.5, at)
    np.testing.assert_allclose(got[1:3, 0], at[1:3] ** 7 - 2 * at[1:3] ** 3, rtol=1e-12)   # order 8 inside


@pytest.mark.parametrize("distortion", [
    Distortion("radial", np.array([-7.3433925920054505e-03, 2.8375878636241697e-05, 1.2841989124027099e-08])),
    Distortion("transverse", np.r_[[1e-4, 1.0, 2e-4, 1e-6, -2e-6, 3e-7, 1e-8, -2e-9, 3e-9, 1e-9],
                                   [-2e-4, 1e-4, 1.0, -1e-6, 2e-6, 1e-7, -1e-9, 2e-8, 1e-9, -3e-9]]),
    Distortion("lrolrocnac", np.array([1.81e-05])),
    Distortion("kaguyalism", np.array([-0.0725, -0.00096499, 0.00098441, 8.5773e-06, -3.7438e-06,       # kaguyatc_isd
                                       0.0214, -0.0013796, 1.3502e-05, 2.7251e-06, -6.1938e-06])),
    Distortion("none", np.zeros(0)),
])
def test_distortion_inverse(distortion):
    x = np.linspace(-0.02, 0.02, 9)[:, None] * np.ones(5)      # metres on the focal plane
    y = np.linspace(-0.018, 0.018, 5)[None, :] * np.ones((9, 1))
    u, v = distortion.undistort(x, y)
    back = distortion.distort(u, v)
    np.testing.assert_allclose(back[0], x, atol=1e-15)
    np.testing.assert_allclose(back[1], y, atol=1e-15)


def test_distortion_models_follow_isis():
    x, y = 1e-3 * np.array([3.0, -4.0]), 1e-3 * np.array([17.0, -12.0])
    u, v = Distortion("lrolrocnac", np.array([1.81e-05])).undistort(x, y)
    np.testing.assert_allclose(v * 1e3, y * 1e3 / (1 + 1.81e-05 * (y * 1e3) ** 2), rtol=1e-15)    # ISIS SetFocalPlane
    np.testing.assert_array_equal(u, x)
    k = np.array([1e-3, 2e-5, 3e-8])
    u, v = Distortion("radial", k).undistort(x, y)
    r2 = (x * 1e3) ** 2 + (y * 1e3) ** 2
    np.testing.assert_allclose(u, x * (1 - (k[0] + k[1] * r2 + k[2] * r2 ** 2)), rtol=1e-15)
    c = np.array([-0.0725, -0.00096499, 0.00098441, 8.5773e-06, -3.7438e-06, 0.0214, -0.0013796, 1.3502e-05,
                  2.7251e-06, -6.1938e-06])
    u, v = Distortion("kaguyalism", c).undistort(x, y)          # usgscsm's removeDistortion, KAGUYALISM
    r = np.hypot(x * 1e3, y * 1e3)
    np.testing.assert_allclose(u * 1e3, x * 1e3 + np.polyval(c[4:0:-1], r) + c[0], rtol=1e-14)
    np.testing.assert_allclose(v * 1e3, y * 1e3 + np.polyval(c[9:5:-1], r) + c[5], rtol=1e-14)


# ---------------------------------------------------------------------------------------------------- bad input
def _isd():
    return json.loads((USGSCSM / "constVelocityLineScan.json").read_text())


@pytest.mark.parametrize("change,element", [
    (lambda d: d.pop("focal2pixel_lines"), "focal2pixel_lines"),
    (lambda d: d["instrument_pointing"].pop("quaternions"), "instrument_pointing.quaternions"),
    (lambda d: d.update(name_model="USGS_ASTRO_FRAME_SENSOR_MODEL"), "name_model"),
    (lambda d: d["instrument_position"].update(positions=[[1, 2]] * 9), "instrument_position.positions"),
    (lambda d: d["instrument_pointing"]["quaternions"].__setitem__(0, [2.0, 0, 0, 0]),
     "instrument_pointing.quaternions"),
    (lambda d: d.update(line_scan_rate=[[0.5, -0.85]]), "line_scan_rate"),
    (lambda d: d.update(optical_distortion={"cahvor": {"coefficients": [0, 0, 0, 0, 0]}}), "optical_distortion"),
    (lambda d: d["radii"].update(semiminor=20.0), "radii"),
    (lambda d: d["instrument_position"].update(ephemeris_times=[999.2] * 9), "instrument_position.ephemeris_times"),
])
def test_bad_isd_names_the_file_and_element(change, element):
    isd = copy.deepcopy(_isd())
    change(isd)
    with pytest.raises(InputError) as e:
        parse_csm_isd(isd, "some/image.json")
    assert str(e.value).startswith("some/image.json: ") and repr(element) in str(e.value)


def test_units_other_than_km_are_read_and_noted():
    isd = _isd()
    isd["instrument_position"]["unit"] = "m"
    isd["instrument_position"]["positions"] = (np.array(isd["instrument_position"]["positions"]) * 1000).tolist()
    isd["instrument_position"]["velocities"] = (np.array(isd["instrument_position"]["velocities"]) * 1000).tolist()
    read = parse_csm_isd(isd, "m.json")
    np.testing.assert_allclose(read.instrument_position.positions_m,
                               parse_csm_isd(_isd()).instrument_position.positions_m, rtol=1e-15)
    assert read.notes == ("instrument_position.unit is 'm': read so (usgscsm ignores the unit and reads km)",)


def test_unreadable_isd(tmp_path):
    (tmp_path / "broken.json").write_text('{"name_model": ')
    with pytest.raises(InputError, match=r"broken\.json: not JSON"):
        read_csm_isd(tmp_path / "broken.json")
    with pytest.raises(InputError, match="cannot read"):
        read_csm_isd(tmp_path / "missing.json")
    with pytest.raises(InputError, match="unknown interpolation scheme"):
        read_csm_isd(USGSCSM / "constVelocityLineScan.json").model("spline")


def test_focal_plane_of_a_rotated_summed_detector():
    """usgscsm's computeDistortedFocalPlaneCoordinates and its inverse, on HRSC-like transforms (ALE's
    mexhrsc_isd.json: a slightly rotated focal2pixel with offsets, 4 x 4 summing)."""
    from ads40tri.model.csm_linescan import CsmCamera
    f2l = np.array([-7113.11359717265, 0.062856784318668, 142.857129028729])
    f2s = np.array([-0.778052433438109, -142.857129028729, 0.062856784318668])
    camera = CsmCamera(0.175, 0.0, 2592.0, 0.0, 80.0, 4.0, 4.0, f2l, f2s, Distortion("none", np.zeros(0)))
    sample = np.array([0.5, 644.0, 1287.5])
    x, y = camera.focal_plane(sample)
    det_sample, det_line = sample * 4.0 + 80.0, 0.0
    expected = np.linalg.solve(np.array([f2l[1:], f2s[1:]]), np.stack([det_line - 0.0 - f2l[0] + 0 * sample,
                                                                        det_sample - 2592.0 - f2s[0]]))
    np.testing.assert_allclose(np.stack([x, y]) * 1e3, expected, rtol=1e-13)
    line, back = camera.pixel(x, y)
    np.testing.assert_allclose(back, sample, atol=1e-9)
    np.testing.assert_allclose(line, 0.0, atol=1e-9)
