"""Geographic <-> geocentric (ECEF) <-> local tangent plane on an ellipsoid of revolution (numpy only).

The ellipsoidal part of :mod:`ads40tri.geometry.frames`: map projections
stay with pyproj, while the step between geodetic latitude, longitude,
height and Cartesian coordinates, and the east-north-up tangent plane, are
computed here. They hold at orbital heights: PROJ's ``cart`` inverse (one
step of Bowring's iteration) errs by 1e-6 m at 10 km height, 1e-4 m at
100 km and 4e-3 m at 700 km, which a block of satellite or planetary line
scanners would collect on every read and write.

Frames and units
----------------
geodetic (geographic)
    Latitude and longitude in degrees (longitude east of the prime
    meridian), height in metres along the ellipsoid normal.
ECEF
    Body-centred, body-fixed Cartesian coordinates in metres: ``z`` along
    the rotation axis (north), ``x`` through latitude 0, longitude 0, ``y``
    through longitude 90 degrees east.
local (east-north-up tangent plane)
    Cartesian coordinates in metres at an origin ``(lat0, lon0, h0)``:
    ``x`` east, ``y`` north, ``z`` along the ellipsoid normal there; an
    exact rigid transform of ECEF, ``local = ecef_R_enu0^T (X - X0)``.

Accuracy (measured in ``tests/test_geodesy.py`` from -10 km to 1000 km
height at all latitudes, the poles and the equator included, on GRS80, a
sphere, the IAU's Mars and ellipsoids of flattening 0.1 and 1/3):
geodetic -> ECEF agrees with a 40-digit decimal evaluation within 1.9e-9 m
(and is bit-identical to PROJ's ``cart`` forward); ECEF -> geodetic
recovers the decimal points' geodetic coordinates within 3.8e-9 m; round
trips ECEF -> geographic -> ECEF and local -> geographic -> local come back
within 7.5e-9 m. That is the round-off of coordinates of 7e6 m (one unit in
the last place is 9e-10 m).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import SettingsError

NEWTON_STEPS = 1  # Newton steps after Vermeille's closed form (see ecef_to_geodetic)


class EllipsoidLike(Protocol):
    """What pyproj's ``CRS.ellipsoid`` (``pyproj.crs.Ellipsoid``) offers and :meth:`Ellipsoid.of` reads."""

    @property
    def name(self) -> str:
        """The ellipsoid's name."""
        ...

    @property
    def semi_major_metre(self) -> float:
        """Semi-major axis, metres."""
        ...

    @property
    def semi_minor_metre(self) -> float:
        """Semi-minor axis, metres."""
        ...

    @property
    def inverse_flattening(self) -> float:
        """``1 / f``; 0 for a sphere."""
        ...

    @property
    def is_semi_minor_computed(self) -> float:  # a bool; pyproj's stubs declare it a float
        """True if the semi-minor axis is derived from the flattening (the flattening defines the shape)."""
        ...


@dataclass(frozen=True)
class Ellipsoid:
    """An oblate ellipsoid of revolution (or a sphere): semi-major axis and flattening.

    Attributes
    ----------
    a_m : float
        Semi-major (equatorial) axis, metres.
    f : float
        Flattening ``(a - b) / a``, in ``[0, 1)``; 0 for a sphere.
    name : str
        For messages.

    Raises
    ------
    SettingsError
        For an axis that is not a positive finite number or a flattening
        outside ``[0, 1)``.
    """

    a_m: float
    f: float
    name: str = ""

    def __post_init__(self) -> None:
        a, f = float(self.a_m), float(self.f)
        if not (np.isfinite(a) and a > 0.0):
            raise SettingsError(f"ellipsoid {self.name!r}: semi-major axis must be a positive number of metres, "
                                f"got {self.a_m!r}")
        if not (np.isfinite(f) and 0.0 <= f < 1.0):
            raise SettingsError(f"ellipsoid {self.name!r}: flattening must be in [0, 1) (an oblate ellipsoid or a "
                                f"sphere), got {self.f!r}")
        object.__setattr__(self, "a_m", a)
        object.__setattr__(self, "f", f)

    @classmethod
    def from_axes(cls, a_m: float, b_m: float, name: str = "") -> Ellipsoid:
        """The ellipsoid of semi-major axis ``a_m`` and semi-minor axis ``b_m`` (metres, ``0 < b <= a``)."""
        if not (np.isfinite(b_m) and 0.0 < b_m <= a_m):
            raise SettingsError(f"ellipsoid {name!r}: semi-minor axis must be in (0, a], got {b_m!r} (a = {a_m!r})")
        return cls(a_m, (a_m - b_m) / a_m, name)

    @classmethod
    def from_inverse_flattening(cls, a_m: float, rf: float, name: str = "") -> Ellipsoid:
        """The ellipsoid of semi-major axis ``a_m`` (metres) and inverse flattening ``rf`` (0: a sphere)."""
        if rf == 0.0:
            return cls(a_m, 0.0, name)
        if not (np.isfinite(rf) and rf > 1.0):
            raise SettingsError(f"ellipsoid {name!r}: inverse flattening must be above 1 (or 0 for a sphere), got {rf!r}")
        return cls(a_m, 1.0 / rf, name)

    @classmethod
    def of(cls, ellipsoid: EllipsoidLike) -> Ellipsoid:
        """The ellipsoid pyproj describes (``CRS.ellipsoid``), by its defining parameters.

        The inverse flattening when it defines the shape (WGS84, GRS80, ...),
        else the two axes (spheres, and ellipsoids such as the IAU's Mars
        given by ``a`` and ``b``), as PROJ itself takes them.
        """
        a, rf = float(ellipsoid.semi_major_metre), float(ellipsoid.inverse_flattening)
        if ellipsoid.is_semi_minor_computed and rf != 0.0:
            return cls.from_inverse_flattening(a, rf, ellipsoid.name)
        return cls.from_axes(a, float(ellipsoid.semi_minor_metre), ellipsoid.name)

    @property
    def b_m(self) -> float:
        """Semi-minor (polar) axis, metres."""
        return self.a_m * (1.0 - self.f)

    @property
    def e2(self) -> float:
        """First eccentricity squared, ``f (2 - f) = 1 - b^2 / a^2``."""
        return self.f * (2.0 - self.f)


WGS84 = Ellipsoid.from_inverse_flattening(6378137.0, 298.257223563, "WGS 84")
GRS80 = Ellipsoid.from_inverse_flattening(6378137.0, 298.257222101, "GRS 1980")


def geodetic_to_ecef(lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike, ellipsoid: Ellipsoid) -> np.ndarray:
    """ECEF coordinates (..., 3), metres, of geodetic latitude, longitude (degrees) and height (metres).

    The closed form ``X = (N + h) cos(lat) cos(lon)``, ``Y = (N + h)
    cos(lat) sin(lon)``, ``Z = (N (1 - e^2) + h) sin(lat)`` with the prime
    vertical radius ``N = a / sqrt(1 - e^2 sin^2(lat))``; the inputs
    broadcast against each other.
    """
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    h = np.asarray(h_m, dtype=float)
    sp, cp = np.sin(lat), np.cos(lat)
    n = ellipsoid.a_m / np.sqrt(1.0 - ellipsoid.e2 * sp * sp)
    one_minus_e2 = (1.0 - ellipsoid.f) ** 2
    rc = (n + h) * cp
    x, y, z = rc * np.cos(lon), rc * np.sin(lon), (n * one_minus_e2 + h) * sp
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def ecef_to_geodetic(xyz: ArrayLike, ellipsoid: Ellipsoid,
                     newton_steps: int = NEWTON_STEPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic latitude, longitude (degrees) and height (metres) of ECEF coordinates ``xyz`` (..., 3), metres.

    Method: Vermeille's closed form (J. Geod. 85, 105-117, 2011), then
    ``newton_steps`` Newton steps on the condition that the point lies on
    the ellipsoid normal of its latitude.

    Why this one: the closed form is exact in exact arithmetic for any
    flattening (the sphere included) and at any height outside the
    ellipsoid's evolute (every point higher than ``-b^2 / a``: -6335 km on
    the earth), so no iteration count has to be tuned to the ellipsoid or
    the height, as it must be for an iterated Bowring (PROJ's single step
    errs by 4e-3 m at 700 km) on strongly flattened bodies or in high
    orbits. Its one cancellation, ``sqrt(ev) - sqrt(e^4 p q)`` where
    ``e^4 p q`` dominates ``8 r^3`` (up to 3e-6 m at flattening 1/3), is
    computed as ``8 r^3 / (sqrt(ev) + sqrt(e^4 p q))``. Measured, the
    closed form is then at round-off from -10 km to 1000 km (3.8e-9 m on
    GRS80, 4.3e-9 m at flattening 1/3, 2.1e-8 m at 0.9) and the Newton
    step changes nothing measurable there; it is kept because it makes the
    result a root of the normal condition also where the closed form loses
    digits (just inside the evolute: a round trip of 3.9e-7 m becomes
    1.9e-9 m) and costs a few array operations. The step converges
    quadratically; its derivative is exact (see :func:`_newton_step`).
    The height is taken from the polished latitude by
    ``h = rho cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2(lat))``, with
    ``rho = sqrt(x^2 + y^2)``, well
    conditioned at every latitude and insensitive to the latitude's error
    to first order.

    Inside the evolute (deep inside the body, where several normals pass
    through a point) the coordinates returned are one valid set: they map
    back to the point. Longitude is in (-180, 180]; on the axis it is 0
    (or 180).

    Parameters
    ----------
    xyz : array_like, shape (..., 3)
        ECEF coordinates, metres.
    ellipsoid : Ellipsoid
        The ellipsoid of the geodetic coordinates.
    newton_steps : int
        Newton steps after the closed form (0: the closed form alone).
    """
    p3 = np.asarray(xyz, dtype=float)
    x, y, z = p3[..., 0], p3[..., 1], p3[..., 2]
    a, e2 = ellipsoid.a_m, ellipsoid.e2
    e4 = e2 * e2
    rho2 = x * x + y * y
    rho = np.sqrt(rho2)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = rho2 / (a * a)
        q = (1.0 - e2) * z * z / (a * a)
        r = (p + q - e4) / 6.0
        big_e = e4 * p * q
        ev = 8.0 * r ** 3 + big_e  # > 0 outside the evolute
        outside = ev > 0.0
        sq_ev, sq_e = np.sqrt(np.where(outside, ev, 0.0)), np.sqrt(big_e)
        sum_sq = sq_ev + sq_e
        # sq_ev - sq_e without the cancellation where e^4 p q dominates 8 r^3 (strong flattening)
        u_out = r + 0.5 * np.cbrt(sum_sq ** 2) + 0.5 * np.cbrt((8.0 * r ** 3 / sum_sq) ** 2)
        ar = np.abs(r)
        theta = np.arctan2(np.sqrt(big_e * np.where(outside, 0.0, -ev)), big_e - 4.0 * ar ** 3)
        u_in = r + 2.0 * ar * np.cos(theta / 3.0)  # the largest of three real roots, continuous at ev = 0
        u = np.where(outside, u_out, u_in)
        v = np.sqrt(u * u + e4 * q)
        w = e2 * (u + v - q) / (2.0 * v)
        k = (u + v) / (np.sqrt(w * w + u + v) + w)
        d = k * rho / (k + e2)
        lat = 2.0 * np.arctan2(z, d + np.hypot(d, z))
    centre = ~np.isfinite(lat) & np.all(np.isfinite(p3), axis=-1)  # 0 / 0 at the centre; NaN input stays NaN
    lat = np.where(centre, np.pi / 2.0, lat)
    for _ in range(newton_steps):
        lat = _newton_step(lat, rho, z, ellipsoid)
    h = _height(lat, rho, z, ellipsoid)
    lon = np.arctan2(y, x)
    return np.degrees(lat), np.degrees(lon), h


def _height(lat: np.ndarray, rho: np.ndarray, z: np.ndarray, ellipsoid: Ellipsoid) -> np.ndarray:
    """Height above the ellipsoid, metres, of the point ``(rho, z)`` of a meridian plane at latitude ``lat`` (radians)."""
    sp, cp = np.sin(lat), np.cos(lat)
    return rho * cp + z * sp - ellipsoid.a_m * np.sqrt(1.0 - ellipsoid.e2 * sp * sp)


def _newton_step(lat: np.ndarray, rho: np.ndarray, z: np.ndarray, ellipsoid: Ellipsoid) -> np.ndarray:
    """One Newton step on ``g(lat) = 0``: the point's offset from the foot at ``lat`` along the meridian (north).

    ``g = -rho sin(lat) + z cos(lat) + N e^2 sin(lat) cos(lat)``; its
    derivative is exactly ``-(M + h)``, with ``M`` the meridian radius of
    curvature and ``h`` the height at ``lat``.
    """
    a, e2 = ellipsoid.a_m, ellipsoid.e2
    sp, cp = np.sin(lat), np.cos(lat)
    w2 = 1.0 - e2 * sp * sp
    w = np.sqrt(w2)
    g = -rho * sp + z * cp + (a / w) * e2 * sp * cp
    m = a * (1.0 - e2) / (w2 * w)
    h = rho * cp + z * sp - a * w
    with np.errstate(divide="ignore", invalid="ignore"):
        step = g / (m + h)
    return np.where(np.isfinite(step), lat + step, lat)


def ecef_R_enu(lat_deg: ArrayLike, lon_deg: ArrayLike) -> np.ndarray:
    """Rotation (..., 3, 3) whose columns are east, north, up at geodetic ``lat``, ``lon`` (degrees) in ECEF."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    sl, cl, sp, cp = np.sin(lon), np.cos(lon), np.sin(lat), np.cos(lat)
    east = np.stack([-sl, cl, np.zeros_like(sl)], axis=-1)
    north = np.stack([-sp * cl, -sp * sl, cp], axis=-1)
    up = np.stack([cp * cl, cp * sl, sp], axis=-1)
    return np.stack([east, north, up], axis=-1)


@dataclass(frozen=True)
class TangentPlane:
    """The east-north-up tangent plane at a geodetic origin: an exact rigid transform of ECEF.

    Attributes
    ----------
    origin : tuple of float
        ``(lat0_deg, lon0_deg, h0_m)`` of the origin.
    ellipsoid : Ellipsoid
        The ellipsoid of the geodetic coordinates.
    origin_ecef_m : numpy.ndarray, shape (3,)
        ECEF coordinates of the origin, metres (derived).
    ecef_R_local : numpy.ndarray, shape (3, 3)
        Columns east, north, up at the origin in ECEF (derived).
    """

    origin: tuple
    ellipsoid: Ellipsoid
    origin_ecef_m: np.ndarray = field(init=False, repr=False, compare=False)
    ecef_R_local: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lat0, lon0, h0 = (float(v) for v in self.origin)
        object.__setattr__(self, "origin", (lat0, lon0, h0))
        object.__setattr__(self, "origin_ecef_m", geodetic_to_ecef(lat0, lon0, h0, self.ellipsoid))
        object.__setattr__(self, "ecef_R_local", ecef_R_enu(lat0, lon0))

    def ecef_to_local(self, xyz: ArrayLike) -> np.ndarray:
        """ECEF coordinates (..., 3) -> local east, north, up (..., 3), metres."""
        return (np.asarray(xyz, dtype=float) - self.origin_ecef_m) @ self.ecef_R_local

    def local_to_ecef(self, xyz: ArrayLike) -> np.ndarray:
        """Local east, north, up (..., 3) -> ECEF coordinates (..., 3), metres."""
        return np.asarray(xyz, dtype=float) @ self.ecef_R_local.T + self.origin_ecef_m

    def geodetic_to_local(self, lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike) -> np.ndarray:
        """Geodetic latitude, longitude (degrees), height (metres) -> local (..., 3), metres."""
        return self.ecef_to_local(geodetic_to_ecef(lat_deg, lon_deg, h_m, self.ellipsoid))

    def local_to_geodetic(self, xyz: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local (..., 3), metres -> geodetic latitude, longitude (degrees), height (metres)."""
        return ecef_to_geodetic(self.local_to_ecef(xyz), self.ellipsoid)


def ray_meets_ellipsoid(origin: ArrayLike, direction: ArrayLike, a_m: ArrayLike,
                        b_m: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Where rays first meet the ellipsoid of revolution with semi-axes ``a_m`` (equator) and ``b_m`` (pole).

    Parameters
    ----------
    origin, direction : numpy.ndarray, shape (..., 3)
        Ray origins (metres) and directions (any length) in the ellipsoid's Cartesian frame (ECEF).
    a_m, b_m : float or numpy.ndarray, shape (...)
        Semi-axes, metres.

    Returns
    -------
    points, hits
        The nearer intersection of each ray's line along ``direction`` (..., 3), metres (for a ray pointing away
        from the ellipsoid it lies behind the origin), and whether the line meets the ellipsoid (...); a line that
        misses gets its point nearest the ellipsoid in the scaled metric (the discriminant taken as 0).
    """
    o, d = np.asarray(origin, dtype=float), np.asarray(direction, dtype=float)
    k = (np.asarray(a_m, dtype=float) / np.asarray(b_m, dtype=float)) ** 2
    qa = d[..., 0] ** 2 + d[..., 1] ** 2 + k * d[..., 2] ** 2
    qb = 2.0 * (d[..., 0] * o[..., 0] + d[..., 1] * o[..., 1] + k * d[..., 2] * o[..., 2])
    qc = o[..., 0] ** 2 + o[..., 1] ** 2 + k * o[..., 2] ** 2 - np.asarray(a_m, dtype=float) ** 2
    disc = qb * qb - 4.0 * qa * qc
    hits = disc >= 0.0
    scale = (-qb - np.sqrt(np.where(hits, disc, 0.0))) / (2.0 * qa)
    return o + scale[..., None] * d, hits


__all__ = [
    "GRS80",
    "NEWTON_STEPS",
    "WGS84",
    "Ellipsoid",
    "EllipsoidLike",
    "TangentPlane",
    "ecef_R_enu",
    "ecef_to_geodetic",
    "geodetic_to_ecef",
    "ray_meets_ellipsoid",
]
