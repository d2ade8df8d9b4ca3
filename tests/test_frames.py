"""Frames: mapping CRS <-> geographic <-> ECEF <-> local, and local-level attitudes.

Cross-checks against formulas written out here (closed-form geodetic ->
ECEF on the ellipsoid, the east-north-up rotation), independent of pyproj;
frames on other bodies' ellipsoids and spheres at orbital heights. The
geodesy itself is tested in ``tests/test_geodesy.py``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pyproj
import pytest

import ads40tri
from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.frames import FrameSettings, body_angles, ecef_R_enu, level_R_body, local_frame, mapping_crs
from ads40tri.model.camera import nominal_camera
from ads40tri.model.sensor import camera_coordinates, collinearity

ROUND_TRIP_ATOL_M = 1e-3  # 1 mm: the acceptance for mapping -> local -> mapping at 50 km (LAEA: 3e-4 m measured)
FORMULA_ATOL_M = 1e-9  # the frame against the closed-form ECEF and ENU here (measured: 0, the same expressions)
HEIGHT_ATOL_M = 2e-8  # ellipsoidal height back from the local frame (measured: 2.3e-9 m; 1.6e-7 m through PROJ's cart)
ORBIT_ATOL_M = 1e-6  # round trips of frames on other bodies, 0 .. 1000 km (measured: 4.1e-9 m, at f = 1/3)
ORBIT_HEIGHTS_M = (0.0, 10_000.0, 100_000.0, 700_000.0, 1_000_000.0)
PROJECTION_ATOL_PX = 1e-3  # the acceptance for one pose in two descriptions
ANGLE_ATOL_DEG = 1e-9
DISTANCE_M = 50_000.0  # from the origin
GRS80 = (6378137.0, 1.0 / 298.257222101)

FRAMES = {  # CRS, heights, origin (lat, lon, h), round-trip tolerance (m; measured: 2.6e-9, 2.0e-9, 3.0e-4)
    "utm": ("EPSG:25832", "ellipsoidal", (50.0, 9.5, 120.0), 1e-6),
    "geographic 3D": ("EPSG:4937", "", (47.0, 11.0, 0.0), 1e-6),
    "laea": ("EPSG:3035", "ellipsoidal", (52.0, 10.0, 0.0), ROUND_TRIP_ATOL_M),
}


def frame_of(name: str):
    crs, heights, origin, _ = FRAMES[name]
    return local_frame(FrameSettings(crs=crs, heights=heights, origin=origin))


def ring_local(radius_m: float = DISTANCE_M, n: int = 16) -> np.ndarray:
    """Local-frame points on a circle of ``radius_m`` around the origin at several heights (N, 3)."""
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    xy = radius_m * np.column_stack([np.cos(a), np.sin(a)])
    return np.vstack([np.column_stack([xy, np.full(n, z)]) for z in (-300.0, 400.0, 3000.0)])


def ecef_formula(lat_deg, lon_deg, h_m, ellipsoid=GRS80) -> np.ndarray:
    """Closed-form geodetic -> ECEF: ``N = a / sqrt(1 - e^2 sin^2 lat)``."""
    a, f = ellipsoid
    e2 = f * (2.0 - f)
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    return np.stack([(n + h_m) * np.cos(lat) * np.cos(lon), (n + h_m) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - e2) + h_m) * np.sin(lat)], axis=-1)


def enu_formula(ecef: np.ndarray, origin: tuple) -> np.ndarray:
    """ENU of ECEF points at the origin: rows east, north, up applied to ``X - X0``."""
    lat0, lon0, h0 = origin
    s_lat, c_lat, s_lon, c_lon = (np.sin(np.radians(lat0)), np.cos(np.radians(lat0)),
                                  np.sin(np.radians(lon0)), np.cos(np.radians(lon0)))
    rows = np.array([[-s_lon, c_lon, 0.0], [-s_lat * c_lon, -s_lat * s_lon, c_lat],
                     [c_lat * c_lon, c_lat * s_lon, s_lat]])
    return (ecef - ecef_formula(lat0, lon0, h0)) @ rows.T


@pytest.mark.parametrize("name", sorted(FRAMES))
def test_mapping_local_round_trip_at_50_km(name):
    frame = frame_of(name)
    mapping = frame.local_to_mapping(ring_local())
    local = frame.mapping_to_local(mapping)
    back = frame.local_to_mapping(local)
    assert np.allclose(np.linalg.norm(local[:, :2], axis=1), DISTANCE_M, rtol=0.01)
    lat, lon, h = frame.mapping_to_geographic(mapping)
    # mapping differences in metres: geographic CRS axes are degrees
    diff = frame.geographic_to_local(*frame.mapping_to_geographic(back)) - frame.geographic_to_local(lat, lon, h)
    tol = FRAMES[name][3]
    assert np.abs(diff).max() < tol
    if not frame.crs.is_geographic:
        assert np.abs(back - mapping).max() < tol


def test_local_tangent_plane_against_closed_form():
    frame = frame_of("utm")
    rng = np.random.default_rng(4)
    lat = 50.0 + rng.uniform(-0.45, 0.45, 200)
    lon = 9.5 + rng.uniform(-0.7, 0.7, 200)
    h = rng.uniform(-50.0, 4000.0, 200)
    assert np.abs(frame.geographic_to_ecef(lat, lon, h) - ecef_formula(lat, lon, h)).max() < FORMULA_ATOL_M
    expected = enu_formula(ecef_formula(lat, lon, h), frame.origin)
    assert np.abs(frame.geographic_to_local(lat, lon, h) - expected).max() < FORMULA_ATOL_M
    back = frame.local_to_geographic(expected)
    assert np.abs(back[0] - lat).max() < 1e-10 and np.abs(back[1] - lon).max() < 1e-10
    assert np.abs(back[2] - h).max() < HEIGHT_ATOL_M


def test_local_level_axes_follow_the_positions():
    """The rotation of a level frame is the direction of the conversion's own east, north and up there."""
    frame = frame_of("utm")
    lat, lon, h = 50.3, 10.1, 500.0
    r = frame.local_R_level(lat, lon)
    p = frame.geographic_to_local(lat, lon, h)
    up = frame.geographic_to_local(lat, lon, h + 1.0) - p
    north = frame.geographic_to_local(lat + 1e-5, lon, h) - frame.geographic_to_local(lat - 1e-5, lon, h)
    assert np.allclose(r[:, 2], up, atol=1e-8)
    assert np.allclose(r[:, 1], north / np.linalg.norm(north), atol=1e-7)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    angle = np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))
    assert 0.3 < angle < 0.8  # tens of kilometres away: a few tenths of a degree


def test_angle_conventions_known_values():
    east, north, up = np.eye(3)
    ned = level_R_body(0.0, 0.0, 90.0, "NED")  # heading 90: nose east
    assert np.allclose(ned[:, 0], east) and np.allclose(ned[:, 2], up)
    nose_up = level_R_body(0.0, 10.0, 0.0, "NED")
    assert nose_up[2, 0] > 0.17  # body x climbs
    right_down = level_R_body(10.0, 0.0, 0.0, "NED")
    assert right_down[2, 1] > 0.17  # body y (left wing) rises
    enu = level_R_body(0.0, 0.0, 90.0, "ENU")  # yaw 90 from east: nose north
    assert np.allclose(enu[:, 0], north)
    assert level_R_body(0.0, 10.0, 0.0, "ENU")[2, 0] < -0.17  # ENU pitch is nose down


@pytest.mark.parametrize("convention", ["NED", "ENU"])
def test_angles_round_trip(convention):
    rng = np.random.default_rng(2)
    rph = np.column_stack([rng.uniform(-30, 30, 50), rng.uniform(-60, 60, 50), rng.uniform(0, 359, 50)])
    back = body_angles(level_R_body(rph[:, 0], rph[:, 1], rph[:, 2], convention), convention)
    wrap = np.mod(back[:, 2] - rph[:, 2] + 180.0, 360.0) - 180.0
    assert np.abs(back[:, :2] - rph[:, :2]).max() < ANGLE_ATOL_DEG and np.abs(wrap).max() < ANGLE_ATOL_DEG


def pixels_in_ecef(lat, lon, h, level_R, point_lat, point_lon, point_h, camera):
    """Focal plane (pixels) of a ground point seen from a geographic pose, projected in ECEF (no pyproj)."""
    ecef_R = ecef_R_enu(lat, lon) @ level_R
    p = camera_coordinates(ecef_R, ecef_formula(lat, lon, h), ecef_formula(point_lat, point_lon, point_h))
    return collinearity(p, camera.focal_length_m) / camera.pixel_pitch_m


def test_one_pose_in_two_descriptions_projects_alike():
    """A pose 50 km from the origin, as lat/lon/h + roll/pitch/heading and in the local frame."""
    frame, camera = frame_of("utm"), nominal_camera()
    lat, lon, h = 50.0 + 0.35, 9.5 + 0.45, 2900.0
    assert abs(np.linalg.norm(frame.geographic_to_local(lat, lon, 0.0)[:2]) - DISTANCE_M) < 1000.0
    level = level_R_body(np.full(4, 2.0), np.full(4, -1.5), np.full(4, 73.0), "NED")
    ground = (lat + np.array([0.003, 0.0, -0.0005, 0.001]), lon + np.array([0.006, 0.006, -0.006, 0.0]),
              np.full(4, 400.0))
    in_ecef = pixels_in_ecef(lat, lon, h, level, *ground, camera)
    local_R = frame.level_to_local_attitude(lat, lon, level)
    centre = np.broadcast_to(frame.geographic_to_local(lat, lon, h), (4, 3))
    p = camera_coordinates(local_R, centre, frame.geographic_to_local(*ground))
    in_local = collinearity(p, camera.focal_length_m) / camera.pixel_pitch_m
    assert np.all(p[:, 2] < 0)
    assert np.abs(in_local - in_ecef).max() < PROJECTION_ATOL_PX
    # the test sees the rotation: without it the same pose images the points tens of pixels off
    off = local_frame(replace(frame.settings, local_level_rotation=False))
    p_off = camera_coordinates(off.level_to_local_attitude(lat, lon, level), centre, frame.geographic_to_local(*ground))
    assert np.abs(collinearity(p_off, camera.focal_length_m) / camera.pixel_pitch_m - in_ecef).max() > 50.0


def test_simulated_points_project_alike_through_geographic_poses():
    """The simulator's true poses, in a local frame 50 km away and in geographic terms, image its points alike."""
    block, truth = ads40tri.simulate(ads40tri.preset("small", seed=5, strip_length_m=12000.0, crs="EPSG:25832",
                                                     crs_heights="ellipsoidal", earth_centre_deg=(50.0, 10.5)))
    sim, obs = block.frame, block.observations
    far = local_frame(replace(sim.settings, origin=(50.0 - 0.35, 10.5 - 0.45, 0.0)))  # the block 50 km away
    sel = np.nonzero(obs.strip == 0)[0][::7]
    t = block.strips[0].row_to_time(truth.row_noise_free[sel])
    sim_R, sim_centre = truth.flights[0].poses(t)
    lat, lon, h = sim.local_to_geographic(sim_centre)  # description 1: geographic and local level
    level = sim.local_to_level_attitude(sim_centre, sim_R)
    ground = sim.local_to_geographic(truth.points_m[obs.point[sel]])
    centre, local_R = far.geographic_to_local(lat, lon, h), far.level_to_local_attitude(lat, lon, level)
    assert np.linalg.norm(centre[:, :2], axis=1).min() > 0.9 * DISTANCE_M
    p = camera_coordinates(local_R, centre, far.geographic_to_local(*ground))  # description 2: the local frame
    in_local = collinearity(p, block.camera.focal_length_m) / block.camera.pixel_pitch_m
    in_ecef = pixels_in_ecef(lat, lon, h, level, *ground, block.camera)
    assert sel.size > 50 and np.abs(in_local - in_ecef).max() < PROJECTION_ATOL_PX


@pytest.mark.parametrize("text, heights, expected", [
    ("EPSG:999999", "", "not a CRS in the EPSG database"),
    ("EPSG:25832", "", "is 2D: it has no vertical component"),
    ("EPSG:25832+5783", "", "gravity-related"),
    ("EPSG:5703", "", "expected a projected, geographic or geocentric CRS"),
    ("UTM32", "", "expected an EPSG code"),
    ("IAU_2015:49901", "ellipsoidal", "longitudes are positive west"),
    ("IAU_2015:49912", "ellipsoidal", "latitudes are planetocentric"),
])
def test_refused_crs_names_the_choices(text, heights, expected):
    with pytest.raises(SettingsError, match=expected) as err:
        mapping_crs(text, heights, "mapping.crs")
    assert "EPSG:4937" in str(err.value) and "mapping.crs" in str(err.value)


def test_outside_area_of_use_is_refused_unless_allowed():
    frame = frame_of("utm")
    with pytest.raises(InputError, match=r"outside the area of use of EPSG:25832.*longitude 6\.00 \.\. 12\.01"):
        frame.check_area(np.array([50.0, 50.0]), np.array([9.0, 2.0]), "point X", "f.csv", np.array([1, 2]))
    allowed = local_frame(FrameSettings("EPSG:25832", "ellipsoidal", (50.0, 9.5, 0.0), allow_outside_area=True))
    allowed.check_area(np.array([50.0]), np.array([2.0]), "point X")


def test_frame_settings_refuse_unknown_choices():
    with pytest.raises(SettingsError, match="local_level 'XYZ' is unknown; valid: NED, ENU"):
        FrameSettings("EPSG:4937", local_level="XYZ")
    with pytest.raises(SettingsError, match="origin must be"):
        FrameSettings("EPSG:4937", origin=(95.0, 0.0, 0.0))


def test_wkt_names_the_same_crs_as_its_code():
    wkt = pyproj.CRS("EPSG:25832").to_wkt()
    by_code, by_wkt = frame_of("utm"), local_frame(FrameSettings(wkt, "ellipsoidal", FRAMES["utm"][2]))
    local = ring_local()
    assert np.abs(by_code.local_to_mapping(local) - by_wkt.local_to_mapping(local)).max() < FORMULA_ATOL_M
    assert by_wkt.label == "(ETRS89 / UTM zone 32N)"
    with pytest.raises(SettingsError, match="the WKT is not a valid CRS definition"):
        mapping_crs('PROJCRS["broken"', "ellipsoidal", "mapping.crs")


BODIES = {  # mapping CRS (EPSG code or WKT of a geographic CRS, east longitudes), heights, a (m), b (m)
    "Moon sphere": ("IAU_2015:30100", "ellipsoidal", 1737400.0, 1737400.0),
    "Mars ellipsoid": (pyproj.CRS("+proj=longlat +a=3396190 +b=3376200 +type=crs").to_wkt(), "ellipsoidal",
                       3396190.0, 3376200.0),
    "flattened 1/3": (pyproj.CRS("+proj=longlat +a=6378137 +rf=3 +type=crs").to_wkt(), "ellipsoidal",
                      6378137.0, 6378137.0 * 2.0 / 3.0),
    "WGS 84": ("EPSG:4979", "", 6378137.0, 6356752.314245179),
}


@pytest.mark.parametrize("name", sorted(BODIES))
def test_frames_on_other_bodies_hold_at_orbital_heights(name):
    crs, heights, a, b = BODIES[name]
    frame = local_frame(FrameSettings(crs, heights, origin=(-62.0, 135.0, 0.0)))
    assert frame.ellipsoid.a_m == a and frame.ellipsoid.b_m == pytest.approx(b, rel=1e-15)
    rng = np.random.default_rng(11)
    lat, lon = -62.0 + rng.uniform(-3.0, 3.0, 400), 135.0 + rng.uniform(-5.0, 5.0, 400)
    lat[:2], lon[:2] = [-90.0, -60.0], [0.0, 135.0]
    for height in ORBIT_HEIGHTS_M:
        local = frame.geographic_to_local(lat, lon, np.full(lat.size, height))
        ecef = frame.local_to_ecef(local)
        assert np.abs(frame.ecef_to_local(ecef) - local).max() < ORBIT_ATOL_M
        assert np.abs(frame.geographic_to_ecef(*frame.ecef_to_geographic(ecef)) - ecef).max() < ORBIT_ATOL_M
        assert np.abs(frame.mapping_to_local(frame.local_to_mapping(local)) - local).max() < ORBIT_ATOL_M
        back_lat, back_lon, back_h = frame.local_to_geographic(local)
        assert np.abs(back_h - height).max() < ORBIT_ATOL_M
        assert np.abs(np.radians(back_lat - lat)).max() * a < ORBIT_ATOL_M
        assert np.abs(np.radians(back_lon - lon)[1:] * np.cos(np.radians(lat[1:]))).max() * a < ORBIT_ATOL_M
