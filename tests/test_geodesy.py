"""Geodesy: geographic <-> ECEF <-> east-north-up from the ground to 1000 km, on any ellipsoid.

The references are independent of the code under test and of PROJ:
geodetic -> ECEF evaluated in 40-digit decimal arithmetic (``decimal``,
with its own series for sine and cosine), and points generated in
geodetic coordinates, taken to ECEF that way, and back. Errors of geodetic
coordinates are measured in metres: latitude along the meridian, longitude
along the parallel, and the height.

The measured maxima are in the comments of the tolerances; ``python
tests/test_geodesy.py`` prints them (numpy 64-bit floats on x86-64; the
tolerances leave a margin of four or more for another libm). The
acceptance is ``ROUND_TRIP_ATOL_M``, 1e-6 m, from 0 to 1000 km; the rest is
round-off of coordinates of 7e6 m (one unit in the last place: 9e-10 m).
"""

from __future__ import annotations

from decimal import Decimal, localcontext

import numpy as np
import pyproj
import pytest

from ads40tri.errors import SettingsError
from ads40tri.geometry.frames import FrameSettings, local_frame
from ads40tri.geometry.geodesy import (
    GRS80,
    WGS84,
    Ellipsoid,
    TangentPlane,
    ecef_R_enu,
    ecef_to_geodetic,
    geodetic_to_ecef,
)

DIGITS = 40  # decimal digits of the reference
HEIGHTS_M = (0.0, 10_000.0, 100_000.0, 700_000.0, 1_000_000.0)  # the heights of the acceptance
ROUND_TRIP_ATOL_M = 1e-6  # the acceptance for every round trip, 0 .. 1000 km (measured: 7.5e-9 m, below)
ROUND_TRIP_MEASURED_M = {  # largest measured error of round_trip_error over the ELLIPSOIDS, by height (m)
    0.0: 6.5e-9, 10_000.0: 6.5e-9, 100_000.0: 6.7e-9, 700_000.0: 7.1e-9, 1_000_000.0: 7.5e-9}
ROUND_TRIP_GUARD = 8.0  # and they stay within this factor of the measured maxima (round-off, not a method error)
CLOSED_FORM_ATOL_M = 1e-8  # float closed form against 40 digits, -10 .. 1000 km (measured: 1.9e-9 m)
INVERSE_ATOL_M = 2e-8  # ECEF -> geodetic against the decimal points, -10 .. 1000 km (measured: 3.8e-9 m; f = 1/3
#                        on float-made points 4.3e-9 m, with and without the Newton step)
FLAT_09_ATOL_M = 1e-7  # the same at flattening 0.9 (measured: 2.1e-8 m alone, 2.3e-8 m with the Newton step)
EVOLUTE_ATOL_M = 1e-8  # round trip just inside the evolute (measured: 1.9e-9 m; 3.9e-7 m without the Newton step)
INTERIOR_ATOL_M = 5e-8  # round trip of points anywhere inside the bodies and their centres (measured: 3.7e-9 m)
PROJ_FORWARD_ATOL_M = 1e-8  # our closed form against PROJ's cart forward, -0.5 .. 1000 km (measured: 0, bit-identical)
ORBIT_DRIFT_ATOL_M = 1e-6  # ten local -> geographic -> local trips at 700 km (measured: 2.1e-8 m)
ANGLE_ATOL_DEG = 1e-12

ELLIPSOIDS = {
    "GRS80": GRS80,
    "sphere": Ellipsoid(6378137.0, 0.0, "sphere"),
    "Mars a, b": Ellipsoid.from_axes(3396190.0, 3376200.0, "Mars (2015)"),
    "f = 1/3": Ellipsoid(6378137.0, 1.0 / 3.0, "strongly flattened"),
    "small, f = 0.1": Ellipsoid(500_000.0, 0.1, "small body"),
}


# ---------------------------------------------------------------- the decimal reference


def _pi() -> Decimal:
    """Pi to the current precision (the ``decimal`` documentation's recipe)."""
    with localcontext() as ctx:
        ctx.prec += 2
        three = Decimal(3)
        last, t, s, n, na, d, da = 0, three, 3, 1, 0, 0, 24
        while s != last:
            last = s
            n, na = n + na, na + 8
            d, da = d + da, da + 32
            t = (t * n) / d
            s += t
    return +s


def _sin_cos(x: Decimal) -> tuple[Decimal, Decimal]:
    """Sine and cosine of ``x`` (|x| <= 4) by their Taylor series, to the current precision."""
    with localcontext() as ctx:
        ctx.prec += 4
        x2 = x * x
        sin, cos, term_s, term_c, i = Decimal(0), Decimal(0), x, Decimal(1), 0
        while True:
            sin, cos = sin + term_s, cos + term_c
            term_s = -term_s * x2 / ((2 * i + 2) * (2 * i + 3))
            term_c = -term_c * x2 / ((2 * i + 1) * (2 * i + 2))
            i += 1
            if abs(term_s) + abs(term_c) < Decimal(10) ** (-ctx.prec):
                break
    return +sin, +cos


def ecef_decimal(lat_deg: float, lon_deg: float, h_m: float, ellipsoid: Ellipsoid) -> tuple[Decimal, Decimal, Decimal]:
    """Geodetic -> ECEF in ``DIGITS``-digit arithmetic, from the float inputs taken as exact."""
    with localcontext() as ctx:
        ctx.prec = DIGITS
        rad = _pi() / 180
        sp, cp = _sin_cos(Decimal(lat_deg) * rad)
        sl, cl = _sin_cos(Decimal(lon_deg) * rad)
        a, f, h = Decimal(ellipsoid.a_m), Decimal(ellipsoid.f), Decimal(h_m)
        e2 = f * (2 - f)
        n = a / (1 - e2 * sp * sp).sqrt()
        return (n + h) * cp * cl, (n + h) * cp * sl, (n * (1 - e2) + h) * sp


def sample(rng: np.random.Generator, n: int, h_m: float | tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` geodetic points: latitudes over the sphere plus the poles and the equator, heights ``h_m`` or a range."""
    lat = np.degrees(np.arcsin(rng.uniform(-1.0, 1.0, n)))
    lat[:6] = [90.0, -90.0, 0.0, 0.0, 89.999999, -1e-9]
    lon = rng.uniform(-180.0, 180.0, n)
    lon[:4] = [0.0, 123.0, 0.0, 180.0]
    h = rng.uniform(*h_m, n) if isinstance(h_m, tuple) else np.full(n, float(h_m))
    return lat, lon, h


def geodetic_error_m(got: tuple, want: tuple, ellipsoid: Ellipsoid) -> np.ndarray:
    """Distances (m) between geodetic coordinates: along the meridian, along the parallel and in height, combined."""
    lat, lon, h = (np.asarray(v, dtype=float) for v in want)
    s = np.sin(np.radians(lat))
    w = np.sqrt(1.0 - ellipsoid.e2 * s * s)
    meridian = ellipsoid.a_m * (1.0 - ellipsoid.e2) / w ** 3
    prime = ellipsoid.a_m / w
    d_lat = np.radians(got[0] - lat) * (meridian + h)
    d_lon = np.radians((got[1] - lon + 180.0) % 360.0 - 180.0) * (prime + h) * np.cos(np.radians(lat))
    return np.sqrt(d_lat ** 2 + d_lon ** 2 + (got[2] - h) ** 2)


# ---------------------------------------------------------------- the measurements (also printed by __main__)


def closed_form_error(ell: Ellipsoid) -> float:
    """Largest difference (m) of the float closed form from the 40-digit one, -10 .. 1000 km."""
    lat, lon, h = sample(np.random.default_rng(1), 24, (-10_000.0, 1_000_000.0))
    reference = np.array([[float(c) for c in ecef_decimal(*g, ell)] for g in zip(lat, lon, h)])
    return float(np.abs(geodetic_to_ecef(lat, lon, h, ell) - reference).max())


def inverse_error(ell: Ellipsoid) -> float:
    """Largest error (m) of ECEF -> geodetic on points made in 40 digits, -10 .. 0 km and at each of HEIGHTS_M."""
    rng, worst = np.random.default_rng(3), 0.0
    for heights in [(-10_000.0, 0.0), *HEIGHTS_M]:
        lat, lon, h = sample(rng, 60, heights)
        ecef = np.array([[float(c) for c in ecef_decimal(*g, ell)] for g in zip(lat, lon, h)])
        worst = max(worst, float(geodetic_error_m(ecef_to_geodetic(ecef, ell), (lat, lon, h), ell).max()))
    return worst


def round_trip_error(ell: Ellipsoid, height: float) -> float:
    """Largest error (m) of the round trips ECEF -> geographic -> ECEF, local -> geographic -> local,
    local -> ECEF -> local, and of local -> geographic against the generating coordinates, at ``height``."""
    lat, lon, h = sample(np.random.default_rng(6), 20000, height)
    ecef = geodetic_to_ecef(lat, lon, h, ell)
    plane = TangentPlane((47.0, 11.0, 0.0), ell)
    local = plane.ecef_to_local(ecef)
    errors = [np.linalg.norm(geodetic_to_ecef(*ecef_to_geodetic(ecef, ell), ell) - ecef, axis=1),
              np.linalg.norm(plane.geodetic_to_local(*plane.local_to_geodetic(local)) - local, axis=1),
              np.linalg.norm(plane.local_to_ecef(local) - ecef, axis=1),
              geodetic_error_m(plane.local_to_geodetic(local), (lat, lon, h), ell)]
    return max(float(e.max()) for e in errors)


def flattened_error(f: float, newton_steps: int) -> float:
    """Largest error (m) of ECEF -> geodetic at flattening ``f``, -10 .. 1000 km, on float-made points."""
    ell = Ellipsoid(6378137.0, f)
    lat, lon, h = sample(np.random.default_rng(4), 20000, (-10_000.0, 1_000_000.0))
    got = ecef_to_geodetic(geodetic_to_ecef(lat, lon, h, ell), ell, newton_steps=newton_steps)
    return float(geodetic_error_m(got, (lat, lon, h), ell).max())


def evolute_error(newton_steps: int) -> float:
    """Largest round trip (m) ECEF -> geodetic -> ECEF on GRS80 just inside the evolute, near the equator."""
    rng = np.random.default_rng(8)
    lat, lon = rng.uniform(-3.0, 3.0, 20000), rng.uniform(-180.0, 180.0, 20000)
    ecef = geodetic_to_ecef(lat, lon, -1.001 * GRS80.b_m ** 2 / GRS80.a_m, GRS80)
    return float(np.abs(geodetic_to_ecef(*ecef_to_geodetic(ecef, GRS80, newton_steps), GRS80) - ecef).max())


def interior_error() -> float:
    """Largest round trip (m) ECEF -> geodetic -> ECEF of points inside the ELLIPSOIDS, their centres included.

    NaN if a coordinate is not finite."""
    rng, worst = np.random.default_rng(5), 0.0
    for ell in ELLIPSOIDS.values():
        pts = rng.uniform(-1.0, 1.0, (2000, 3)) * ell.a_m * rng.uniform(0.0, 1.0, (2000, 1)) ** 3
        pts = np.vstack([pts, [[0.0, 0.0, 0.0], [1e-3, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
        lat, lon, h = ecef_to_geodetic(pts, ell)
        if not np.all(np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)):
            return float("nan")
        worst = max(worst, float(np.abs(geodetic_to_ecef(lat, lon, h, ell) - pts).max()))
    return worst


def proj_forward_error() -> float:
    """Largest difference (m) of the closed form from PROJ's ``cart`` forward on GRS80, -0.5 .. 1000 km."""
    cart = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        f"+step +proj=cart +a={GRS80.a_m!r} +rf={1.0 / GRS80.f!r}")
    lat, lon, h = sample(np.random.default_rng(2), 5000, (-500.0, 1_000_000.0))
    x, y, z = cart.transform(lon, lat, h)
    return float(np.abs(geodetic_to_ecef(lat, lon, h, GRS80) - np.column_stack([x, y, z])).max())


def orbit_drift() -> float:
    """Largest drift (m) of local positions at 700 km after ten local -> geographic -> local trips of a frame."""
    frame = local_frame(FrameSettings("EPSG:4979", origin=(45.0, 7.0, 0.0)))
    rng = np.random.default_rng(7)
    start = np.column_stack([rng.uniform(-300e3, 300e3, (500, 2)), np.full(500, 700e3)])
    xyz = start
    for _ in range(10):
        xyz = frame.geographic_to_local(*frame.local_to_geographic(xyz))
    return float(np.abs(xyz - start).max())


# ---------------------------------------------------------------- geodetic -> ECEF


@pytest.mark.parametrize("name", sorted(ELLIPSOIDS))
def test_closed_form_agrees_with_40_digits(name):
    assert closed_form_error(ELLIPSOIDS[name]) < CLOSED_FORM_ATOL_M


def test_closed_form_known_values():
    """The equator and the poles: ``a + h`` and ``b + h``."""
    for ell in ELLIPSOIDS.values():
        x = geodetic_to_ecef([0.0, 0.0, 90.0, -90.0], [0.0, 90.0, 0.0, 0.0], 1000.0, ell)
        assert np.allclose(x[0], [ell.a_m + 1000.0, 0.0, 0.0], rtol=0, atol=1e-9)
        assert np.allclose(x[1], [0.0, ell.a_m + 1000.0, 0.0], rtol=0, atol=1e-9)
        assert np.allclose(x[2:, 2], [ell.b_m + 1000.0, -ell.b_m - 1000.0], rtol=0, atol=1e-9)


def test_closed_form_agrees_with_proj_forward():
    """PROJ's ``cart`` forward is the same closed form: the aircraft case is unchanged by leaving PROJ."""
    assert proj_forward_error() < PROJ_FORWARD_ATOL_M


# ---------------------------------------------------------------- ECEF -> geodetic


@pytest.mark.parametrize("name", sorted(ELLIPSOIDS))
def test_inverse_recovers_points_generated_in_geodetic_coordinates(name):
    assert inverse_error(ELLIPSOIDS[name]) < INVERSE_ATOL_M


@pytest.mark.parametrize("f, tol", [(1.0 / 3.0, INVERSE_ATOL_M), (0.9, FLAT_09_ATOL_M)])
def test_strong_flattening_closed_form_alone_and_polished(f, tol):
    """At round-off with and without the Newton step: the closed form's cancellation is written out of it."""
    assert flattened_error(f, 0) < tol and flattened_error(f, 1) < tol


def test_the_newton_step_polishes_just_inside_the_evolute():
    """Where the closed form loses digits (next to the evolute) one Newton step makes the point map back."""
    assert evolute_error(1) < EVOLUTE_ATOL_M


def test_poles_and_equator_exactly():
    for ell in ELLIPSOIDS.values():
        ecef = np.array([[0.0, 0.0, ell.b_m + 700_000.0], [0.0, 0.0, -ell.b_m - 10.0],
                         [ell.a_m + 1e6, 0.0, 0.0], [0.0, -ell.a_m, 0.0], [-ell.a_m - 5.0, 0.0, 0.0]])
        lat, lon, h = ecef_to_geodetic(ecef, ell)
        assert np.allclose(lat, [90.0, -90.0, 0.0, 0.0, 0.0], rtol=0, atol=ANGLE_ATOL_DEG)
        assert np.allclose(lon[2:], [0.0, -90.0, 180.0], rtol=0, atol=ANGLE_ATOL_DEG)
        assert np.allclose(h, [700_000.0, 10.0, 1e6, 0.0, 5.0], rtol=0, atol=1e-8)


def test_inside_the_evolute_and_the_centre_map_back():
    """Deep inside the body the inverse gives one valid set of coordinates: they map back to the point."""
    assert interior_error() < INTERIOR_ATOL_M


# ---------------------------------------------------------------- round trips and the tangent plane


@pytest.mark.parametrize("name", sorted(ELLIPSOIDS))
@pytest.mark.parametrize("height", HEIGHTS_M)
def test_round_trips_ecef_geographic_local(name, height):
    err = round_trip_error(ELLIPSOIDS[name], height)
    assert err < ROUND_TRIP_ATOL_M
    assert err < ROUND_TRIP_GUARD * ROUND_TRIP_MEASURED_M[height], err


def test_tangent_plane_is_the_rigid_east_north_up_frame():
    for ell in ELLIPSOIDS.values():
        origin = (-33.0, 151.0, 250.0)
        plane = TangentPlane(origin, ell)
        r = plane.ecef_R_local
        assert np.allclose(r.T @ r, np.eye(3), rtol=0, atol=1e-15) and np.isclose(np.linalg.det(r), 1.0)
        assert np.allclose(r, ecef_R_enu(origin[0], origin[1]))
        assert np.allclose(plane.geodetic_to_local(*origin), 0.0, rtol=0, atol=1e-9)
        up = plane.geodetic_to_local(origin[0], origin[1], origin[2] + 700_000.0)
        assert np.allclose(up, [0.0, 0.0, 700_000.0], rtol=0, atol=1e-8)
        north = plane.geodetic_to_local(origin[0] + 1e-6, origin[1], origin[2])
        assert north[1] > 0.0 and abs(north[0]) < 1e-9
        east = plane.geodetic_to_local(origin[0], origin[1] + 1e-6, origin[2])
        assert east[0] > 0.0 and abs(east[1]) < 1e-6
        pts = np.random.default_rng(9).normal(0.0, 1e6, (50, 3))
        d_local = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        ecef = plane.local_to_ecef(pts)
        assert np.abs(np.linalg.norm(ecef[:, None] - ecef[None], axis=-1) - d_local).max() < 1e-8


def test_a_frame_in_orbit_holds_over_repeated_writes():
    """Local -> geographic -> local ten times at 700 km (every write and read of a block): no drift."""
    assert orbit_drift() < ORBIT_DRIFT_ATOL_M


# ---------------------------------------------------------------- ellipsoids


def test_ellipsoids_as_pyproj_describes_them():
    wgs84 = Ellipsoid.of(pyproj.CRS("EPSG:4979").ellipsoid)
    assert (wgs84.a_m, wgs84.f) == (WGS84.a_m, WGS84.f)
    mars = Ellipsoid.of(pyproj.CRS("IAU_2015:49901").ellipsoid)  # given by a and b
    assert mars.a_m == 3396190.0 and mars.b_m == pytest.approx(3376200.0, abs=1e-9)
    moon = Ellipsoid.of(pyproj.CRS("IAU_2015:30100").ellipsoid)  # a sphere
    assert moon.f == 0.0 and moon.b_m == 1737400.0
    assert Ellipsoid.from_inverse_flattening(1.0, 0.0).f == 0.0


@pytest.mark.parametrize("make, expected", [
    (lambda: Ellipsoid(-1.0, 0.0), "semi-major axis"),
    (lambda: Ellipsoid(1.0, 1.0), "flattening must be in"),
    (lambda: Ellipsoid(1.0, -0.1), "flattening must be in"),
    (lambda: Ellipsoid.from_axes(1.0, 2.0), "semi-minor axis"),
    (lambda: Ellipsoid.from_inverse_flattening(1.0, 0.5), "inverse flattening"),
])
def test_impossible_ellipsoids_are_refused(make, expected):
    with pytest.raises(SettingsError, match=expected):
        make()


def main() -> None:
    """Print the measured maxima the tolerances above record (``python tests/test_geodesy.py``)."""
    print(f"closed form against {DIGITS} digits: {max(closed_form_error(e) for e in ELLIPSOIDS.values()):.2e} m")
    print(f"closed form against PROJ's cart forward: {proj_forward_error():.2e} m")
    for name, ell in ELLIPSOIDS.items():
        print(f"inverse against the decimal points, {name}: {inverse_error(ell):.2e} m")
    for f in (1.0 / 3.0, 0.9):
        print(f"inverse at f = {f:.3g}: closed form alone {flattened_error(f, 0):.2e} m, "
              f"with the Newton step {flattened_error(f, 1):.2e} m")
    print(f"just inside the evolute: closed form alone {evolute_error(0):.2e} m, with the Newton step "
          f"{evolute_error(1):.2e} m")
    print(f"inside the bodies and at their centres: {interior_error():.2e} m")
    for height in HEIGHTS_M:
        print(f"round trips at {height / 1000:g} km: "
              f"{max(round_trip_error(e, height) for e in ELLIPSOIDS.values()):.2e} m")
    print(f"ten round trips of a frame at 700 km: {orbit_drift():.2e} m")


if __name__ == "__main__":
    main()


def test_a_ray_meets_the_ellipsoid_on_its_surface():
    """Rays from 700 km towards points of the ellipsoid meet it there; a line that passes it by is flagged."""
    from ads40tri.geometry.geodesy import ray_meets_ellipsoid

    ell = WGS84
    rng = np.random.default_rng(1)
    lat, lon = rng.uniform(-80, 80, 50), rng.uniform(-180, 180, 50)
    target = geodetic_to_ecef(lat, lon, 0.0, ell)
    origin = geodetic_to_ecef(lat + 2.0, lon + 1.0, 700e3, ell)
    points, hits = ray_meets_ellipsoid(origin, (target - origin) * 3.0, ell.a_m, ell.b_m)
    assert np.all(hits) and np.abs(points - target).max() < 1e-6
    up = origin / np.linalg.norm(origin, axis=1, keepdims=True)
    sideways = np.cross(up, [0.0, 0.0, 1.0])
    _, grazing = ray_meets_ellipsoid(origin + 5e6 * up, sideways, ell.a_m, ell.b_m)
    assert not np.any(grazing)
