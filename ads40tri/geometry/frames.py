"""The block's mapping CRS and its local Cartesian frame.

The adjustment works in a local Cartesian frame; real blocks come in a
mapping CRS with a GPS/IMU solution in geographic coordinates. This module
owns every conversion between them (seed, sections 1.2 and 3.4).

Frames
------
mapping CRS
    The block's CRS, an EPSG code or WKT: projected or geographic, with
    ellipsoidal heights, or geocentric. Coordinates are ``(x, y, z)`` in the
    order easting/longitude, northing/latitude, height (always this order,
    whatever the CRS's own axis order), in the CRS's units; in a geocentric
    CRS (e.g. EPSG:4978, WGS 84 ECEF, or the body-fixed frame of another
    body) they are its Cartesian ``X, Y, Z`` in metres.
geographic
    Latitude and longitude (degrees) and ellipsoidal height (metres) on the
    ellipsoid of the mapping CRS's datum.
ECEF
    Earth-centred, earth-fixed Cartesian coordinates of that datum, metres.
local (the block's world frame)
    The east-north-up tangent plane at the origin ``(lat0, lon0, h0)``:
    ``x`` east, ``y`` north, ``z`` along the ellipsoid normal, metres.
local level at a point
    The east-north-up frame of the tangent plane at that point (``ENU``),
    or north-east-down (``NED``). Over 50 km its axes turn by about 0.45
    degrees against the local frame's.

Conversions: mapping CRS -> geographic (pyproj, a conversion on one datum,
never a datum transformation; a geocentric CRS is its datum's ECEF and goes
to the local frame directly) -> ECEF -> local (:mod:`ads40tri.geometry.geodesy`
on the datum's ellipsoid: the closed form, Vermeille's inverse with a Newton
step, and the tangent plane as a rigid transform of ECEF; within 1e-8 m from
-10 km to 1000 km height), and back. Attitudes are rotated from each
sample's own local-level frame into the local frame by
``local_R_level(lat, lon) = ecef_R_enu(lat0, lon0)^T ecef_R_enu(lat, lon)``.

Attitude angles in files (degrees; ``body`` has the axes of the sensor and
the IMU: x forward, y left, z up)
------------------------------------------------------------------------
``NED``
    ``ned_R_frd = Rz(heading) Ry(pitch) Rx(roll)`` of the forward-right-down
    body (``frd_R_body = diag(1, -1, -1)``): heading clockwise from north,
    pitch positive nose up, roll positive right wing down (the aerospace
    convention of most GPS/IMU post-processing).
``ENU``
    ``enu_R_body = Rz(heading) Ry(pitch) Rx(roll)``: heading (a yaw)
    counter-clockwise from east, pitch positive nose down, roll positive
    right wing down (the convention of the simulator's flight).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.geodesy import Ellipsoid, TangentPlane, ecef_R_enu, ecef_to_geodetic, geodetic_to_ecef
from ads40tri.geometry.rotation import axis_rotation
from ads40tri.settings import HEIGHT_CHOICES

if TYPE_CHECKING:  # (pyproj is imported by what makes a CRS: a block without a mapping CRS never needs it)
    import pyproj
    from pyproj.crs import Ellipsoid as ProjEllipsoid

LOCAL_LEVEL_CHOICES = ("NED", "ENU")  # frames of roll, pitch and heading
CONTROL_FRAME_CHOICES = ("mapping", "local")  # frames of control_points.csv
CRS_EXAMPLES = ("EPSG:25832 (ETRS89 / UTM zone 32N, with heights 'ellipsoidal')",
                "EPSG:4937 (ETRS89, geographic 3D)", "EPSG:4979 (WGS 84, geographic 3D)",
                "EPSG:4978 (WGS 84, geocentric)")
ENU_R_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # axes of NED in ENU
FRD_R_BODY = np.diag([1.0, -1.0, -1.0])  # forward-left-up body axes in forward-right-down


@dataclass(frozen=True)
class FrameSettings:
    """What a block states about its mapping CRS and local frame (``mapping`` in ``block.json``)."""

    crs: str  # mapping CRS: "EPSG:<code>" (any AUTHORITY:CODE) or WKT
    heights: str = ""  # "" (the CRS is 3D) or "ellipsoidal" (heights above the datum's ellipsoid, for a 2D CRS)
    origin: tuple = ()  # (lat_deg, lon_deg, h_m) of the local frame's origin; (): the block's centre
    local_level: str = "NED"  # frame of roll, pitch, heading in geographic trajectories: NED | ENU
    control: str = "mapping"  # coordinates of control_points.csv: mapping (the CRS) | local
    local_level_rotation: bool = True  # DIAGNOSTIC: false takes each sample's level frame for the local frame (wrong)
    allow_outside_area: bool = False  # accept positions outside the CRS's area of use

    def __post_init__(self) -> None:
        if not isinstance(self.crs, str) or not self.crs.strip():
            raise SettingsError(f"crs must name a CRS, e.g. {CRS_EXAMPLES[0]}, got {self.crs!r}")
        _choice("heights", self.heights, ("",) + HEIGHT_CHOICES)
        _choice("local_level", self.local_level, LOCAL_LEVEL_CHOICES)
        _choice("control", self.control, CONTROL_FRAME_CHOICES)
        origin = tuple(self.origin)
        if origin and not _valid_origin(origin):
            raise SettingsError(f"origin must be (lat_deg, lon_deg, h_m) with |lat| <= 90 and |lon| <= 180, "
                                f"got {list(origin)}")
        object.__setattr__(self, "origin", tuple(float(v) for v in origin))


def _choice(name: str, value: object, valid: tuple) -> None:
    if value not in valid:
        shown = ", ".join(repr(v) if v == "" else v for v in valid)
        raise SettingsError(f"{name} {value!r} is unknown; valid: {shown}")


def _valid_origin(origin: tuple) -> bool:
    if len(origin) != 3 or not all(isinstance(v, (int, float)) and np.isfinite(v) for v in origin):
        return False
    return abs(origin[0]) <= 90.0 and abs(origin[1]) <= 180.0


# ---------------------------------------------------------------- the CRS


def mapping_crs(text: str, heights: str = "", where: str = "crs") -> pyproj.CRS:
    """The mapping CRS named by ``text``, 3D with ellipsoidal heights.

    Parameters
    ----------
    text : str
        ``"EPSG:<code>"`` (or another ``AUTHORITY:CODE``) or WKT.
    heights : str
        ``""`` if the CRS must be 3D itself, or ``"ellipsoidal"`` to add
        heights above the ellipsoid of its datum to a 2D CRS.
    where : str
        Name of the setting, for messages (``"mapping.crs"``, ``"--crs"``).

    Raises
    ------
    SettingsError
        For an unknown code, a CRS that is not projected, geographic or
        geocentric, a 2D CRS without ``heights``, or gravity-related heights.
    """
    crs = _parse_crs(text, where)
    label = describe_crs(text, crs)
    if crs.is_bound and crs.source_crs is not None:
        crs = crs.source_crs
    if crs.is_compound:
        vertical = crs.sub_crs_list[-1]
        raise SettingsError(
            f"{where} {label}: its heights are {vertical.name} (gravity-related); ads40tri needs ellipsoidal "
            "heights (no geoid model is applied): give heights above the ellipsoid and name the horizontal CRS "
            f"with heights 'ellipsoidal', or a 3D CRS such as {CRS_EXAMPLES[1]}")
    if crs.is_geocentric:
        _check_geocentric(crs, where, label)
        return crs
    if not (crs.is_projected or crs.is_geographic):
        kind = crs.type_name
        raise SettingsError(f"{where} {label} is a {kind}; expected a projected, geographic or geocentric CRS, "
                            "e.g. " + ", ".join(CRS_EXAMPLES))
    ellipsoid = _check_geodetic(crs, where, label)
    if len(crs.axis_info) == 3:
        return crs
    if heights != "ellipsoidal":
        raise SettingsError(
            f"{where} {label} is 2D: it has no vertical component, and control points and trajectories need "
            f"heights; give heights 'ellipsoidal' (heights above the {ellipsoid.name} ellipsoid: mapping.heights "
            f"in block.json, --heights on the command line) or name a 3D CRS such as {CRS_EXAMPLES[1]}")
    return crs.to_3d()


def _parse_crs(text: str, where: str) -> pyproj.CRS:
    import pyproj
    from pyproj.exceptions import CRSError

    text = text.strip() if isinstance(text, str) else ""
    is_code = ":" in text and "[" not in text
    if not (is_code or "[" in text):
        raise SettingsError(f"{where} {text!r}: expected an EPSG code (EPSG:<code>) or WKT, e.g. "
                            + ", ".join(CRS_EXAMPLES))
    try:
        return pyproj.CRS.from_user_input(text)
    except CRSError:
        if is_code:
            raise SettingsError(f"{where} {text!r} is not a CRS in the EPSG database of PROJ {pyproj.proj_version_str}; "
                                "expected the code of a projected, geographic or geocentric CRS, e.g. "
                                + ", ".join(CRS_EXAMPLES)) from None
        raise SettingsError(f"{where}: the WKT is not a valid CRS definition; expected WKT of a projected or "
                            "geographic CRS, or an EPSG code such as " + ", ".join(CRS_EXAMPLES)) from None


def _check_geodetic(crs: pyproj.CRS, where: str, label: str) -> ProjEllipsoid:
    """Refuse what the conversions here do not handle.

    A prime meridian off Greenwich (or the body's reference meridian),
    angles not in degrees, latitudes that are not geodetic (planetocentric
    latitudes on an ellipsoid: a spherical coordinate system) and
    longitudes positive west (planetographic CRSs of some bodies): the
    geodesy takes geodetic latitude and east longitude. Returns the CRS's
    ellipsoid.
    """
    geo, ellipsoid, meridian = crs.geodetic_crs, crs.ellipsoid, crs.prime_meridian
    if geo is None or ellipsoid is None:
        raise SettingsError(f"{where} {label} has no ellipsoid; expected a projected or geographic CRS")
    if meridian is not None and abs(meridian.longitude) > 0.0:
        raise SettingsError(f"{where} {label}: its prime meridian is {meridian.name}; expected "
                            "Greenwich")
    if geo.axis_info[0].unit_name != "degree":
        raise SettingsError(f"{where} {label}: its angles are in {geo.axis_info[0].unit_name}; expected degrees")
    if not geo.is_geographic:
        raise SettingsError(f"{where} {label}: its latitudes are planetocentric ({geo.name}); expected a CRS of "
                            "geodetic latitude and longitude on an ellipsoid, e.g. " + ", ".join(CRS_EXAMPLES))
    if any(a.direction.lower() == "west" for a in geo.axis_info):
        raise SettingsError(f"{where} {label}: its longitudes are positive west ({geo.name}); expected longitudes "
                            "positive east, e.g. " + ", ".join(CRS_EXAMPLES))
    return ellipsoid


def _check_geocentric(crs: pyproj.CRS, where: str, label: str) -> None:
    """Refuse a geocentric CRS without an ellipsoid, with axes other than X, Y, Z in metres, or off Greenwich."""
    meridian = crs.prime_meridian
    if crs.ellipsoid is None:
        raise SettingsError(f"{where} {label} has no ellipsoid; expected a geocentric CRS of a datum")
    if meridian is not None and abs(meridian.longitude) > 0.0:
        raise SettingsError(f"{where} {label}: its prime meridian is {meridian.name}; expected Greenwich (or the "
                            "body's reference meridian)")
    axes = [(a.direction.lower(), a.unit_name) for a in crs.axis_info]
    if axes != [("geocentricx", "metre"), ("geocentricy", "metre"), ("geocentricz", "metre")]:
        raise SettingsError(f"{where} {label}: its axes are {axes}; expected geocentric X, Y, Z in metres")


def describe_crs(text: str, crs: pyproj.CRS | None = None) -> str:
    """``"EPSG:25832 (ETRS89 / UTM zone 32N)"`` for messages (a WKT is shown by its name only)."""
    name = crs.name if crs is not None else ""
    if "[" in text:
        return f"({name})" if name else "(WKT)"
    return f"{text.strip()} ({name})" if name else text.strip()


# ---------------------------------------------------------------- rotations


def level_R_body(roll_deg: ArrayLike, pitch_deg: ArrayLike, heading_deg: ArrayLike, local_level: str) -> np.ndarray:
    """Attitudes (..., 3, 3) of the body (x forward, y left, z up) in the local-level ENU frame.

    ``roll``, ``pitch``, ``heading`` in degrees, in the convention of
    ``local_level`` (``NED`` or ``ENU``, see the module docstring).
    """
    r, p, h = (np.radians(np.asarray(a, dtype=float)) for a in (roll_deg, pitch_deg, heading_deg))
    zyx = axis_rotation(h, 2) @ axis_rotation(p, 1) @ axis_rotation(r, 0)
    if local_level == "NED":
        return ENU_R_NED @ zyx @ FRD_R_BODY
    _choice("local_level", local_level, LOCAL_LEVEL_CHOICES)
    return zyx


def body_angles(level_R: np.ndarray, local_level: str) -> np.ndarray:
    """Roll, pitch, heading in degrees (..., 3) of attitudes ``level_R_body`` (inverse of :func:`level_R_body`).

    Pitch in (-90, 90); heading in [0, 360) for ``NED``, (-180, 180] for ``ENU``.
    """
    r = np.asarray(level_R, dtype=float)
    if local_level == "NED":
        r = ENU_R_NED.T @ r @ FRD_R_BODY.T
    else:
        _choice("local_level", local_level, LOCAL_LEVEL_CHOICES)
    pitch = np.arcsin(np.clip(-r[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    heading = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    out = np.degrees(np.stack([roll, pitch, heading], axis=-1))
    if local_level == "NED":
        out[..., 2] = np.mod(out[..., 2], 360.0)
    return out


# ---------------------------------------------------------------- the frame


@dataclass(frozen=True)
class LocalFrame:
    """The mapping CRS and the block's local tangent-plane frame, resolved.

    Make one with :func:`local_frame`. All arrays are vectorised over
    leading axes; positions are ``(..., 3)``.

    Attributes
    ----------
    settings : FrameSettings
        What the block states (``origin`` always filled in).
    crs : pyproj.CRS
        The mapping CRS, 3D.
    origin : tuple of float
        ``(lat_deg, lon_deg, h_m)`` of the local frame's origin.
    ellipsoid : ads40tri.geometry.geodesy.Ellipsoid
        The ellipsoid of the CRS's datum (geographic <-> ECEF).
    plane : ads40tri.geometry.geodesy.TangentPlane
        The local frame as a rigid transform of ECEF.
    """

    settings: FrameSettings
    crs: pyproj.CRS = field(repr=False)
    origin: tuple
    ellipsoid: Ellipsoid = field(repr=False, compare=False)
    plane: TangentPlane = field(repr=False, compare=False)
    _to_geographic: pyproj.Transformer | None = field(repr=False, compare=False)  # None: a geocentric CRS

    @property
    def is_geocentric(self) -> bool:
        """True if the mapping CRS is geocentric: its coordinates are the datum's ECEF, metres."""
        return self._to_geographic is None

    @property
    def label(self) -> str:
        """The CRS as the block names it, with its name (for messages and files)."""
        return describe_crs(self.settings.crs, self.crs)

    def mapping_to_geographic(self, xyz: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mapping-CRS coordinates (..., 3) -> latitude, longitude (degrees), ellipsoidal height (metres)."""
        xyz = np.asarray(xyz, dtype=float)
        if self._to_geographic is None:
            return ecef_to_geodetic(xyz, self.ellipsoid)
        lon, lat, h = self._to_geographic.transform(xyz[..., 0], xyz[..., 1], xyz[..., 2])
        return np.asarray(lat), np.asarray(lon), np.asarray(h)

    def geographic_to_mapping(self, lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike) -> np.ndarray:
        """Latitude, longitude (degrees), ellipsoidal height (metres) -> mapping-CRS coordinates (..., 3)."""
        if self._to_geographic is None:
            return geodetic_to_ecef(lat_deg, lon_deg, h_m, self.ellipsoid)
        x, y, z = self._to_geographic.transform(lon_deg, lat_deg, h_m, direction="INVERSE")
        return np.stack(np.broadcast_arrays(x, y, z), axis=-1).astype(float)

    def geographic_to_ecef(self, lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike) -> np.ndarray:
        """Geographic coordinates -> ECEF (..., 3), metres (the closed form)."""
        return geodetic_to_ecef(lat_deg, lon_deg, h_m, self.ellipsoid)

    def ecef_to_geographic(self, xyz: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ECEF (..., 3), metres -> latitude, longitude (degrees), ellipsoidal height (metres)."""
        return ecef_to_geodetic(xyz, self.ellipsoid)

    def ecef_to_local(self, xyz: ArrayLike) -> np.ndarray:
        """ECEF (..., 3) -> local frame (..., 3), metres (a rigid transform)."""
        return self.plane.ecef_to_local(xyz)

    def local_to_ecef(self, xyz: ArrayLike) -> np.ndarray:
        """Local frame (..., 3) -> ECEF (..., 3), metres (a rigid transform)."""
        return self.plane.local_to_ecef(xyz)

    def ecef_to_local_rotation(self, ecef_R: np.ndarray) -> np.ndarray:
        """``local_R_body`` (..., 3, 3) of attitudes ``ecef_R_body`` (ECEF axes)."""
        return self.plane.ecef_R_local.T @ np.asarray(ecef_R, dtype=float)

    def local_to_ecef_rotation(self, local_R: np.ndarray) -> np.ndarray:
        """``ecef_R_body`` (..., 3, 3) of attitudes ``local_R_body``."""
        return self.plane.ecef_R_local @ np.asarray(local_R, dtype=float)

    def ecef_to_local_vector(self, v: ArrayLike) -> np.ndarray:
        """Vectors (..., 3) in ECEF axes (e.g. velocities) -> the local frame's axes."""
        return np.asarray(v, dtype=float) @ self.plane.ecef_R_local

    def local_to_ecef_vector(self, v: ArrayLike) -> np.ndarray:
        """Vectors (..., 3) in the local frame's axes -> ECEF axes."""
        return np.asarray(v, dtype=float) @ self.plane.ecef_R_local.T

    def geographic_to_local(self, lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike) -> np.ndarray:
        """Geographic coordinates -> local frame (..., 3), metres (via ECEF)."""
        return self.plane.geodetic_to_local(lat_deg, lon_deg, h_m)

    def local_to_geographic(self, xyz: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local-frame coordinates (..., 3) -> latitude, longitude (degrees), ellipsoidal height (metres)."""
        return self.plane.local_to_geodetic(xyz)

    def mapping_to_local(self, xyz: ArrayLike) -> np.ndarray:
        """Mapping-CRS coordinates (..., 3) -> local frame (..., 3), metres."""
        if self._to_geographic is None:
            return self.plane.ecef_to_local(xyz)
        return self.geographic_to_local(*self.mapping_to_geographic(xyz))

    def local_to_mapping(self, xyz: ArrayLike) -> np.ndarray:
        """Local-frame coordinates (..., 3), metres -> mapping-CRS coordinates (..., 3)."""
        if self._to_geographic is None:
            return self.plane.local_to_ecef(xyz)
        return self.geographic_to_mapping(*self.local_to_geographic(xyz))

    def local_R_level(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> np.ndarray:
        """Rotations (..., 3, 3) of the local-level ENU frames at ``lat``, ``lon`` into the local frame.

        With the diagnostic ``local_level_rotation = False``: identities (each
        sample's level frame taken for the local frame; wrong on purpose).
        """
        if not self.settings.local_level_rotation:
            shape = np.broadcast(np.asarray(lat_deg), np.asarray(lon_deg)).shape
            return np.broadcast_to(np.eye(3), shape + (3, 3)).copy()
        return self.plane.ecef_R_local.T @ ecef_R_enu(lat_deg, lon_deg)

    def level_to_local_attitude(self, lat_deg: ArrayLike, lon_deg: ArrayLike, level_R: np.ndarray) -> np.ndarray:
        """``local_R_body`` (..., 3, 3) of attitudes ``level_R_body`` given in the level frames at ``lat``, ``lon``."""
        return self.local_R_level(lat_deg, lon_deg) @ level_R

    def local_to_level_attitude(self, xyz: ArrayLike, local_R: np.ndarray) -> np.ndarray:
        """``level_R_body`` (..., 3, 3) at local-frame positions ``xyz`` of attitudes ``local_R_body``."""
        lat, lon, _ = self.local_to_geographic(xyz)
        return np.swapaxes(self.local_R_level(lat, lon), -1, -2) @ local_R

    def outside_area(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> np.ndarray:
        """Boolean mask of positions outside the CRS's area of use (all False if it has none)."""
        lat = np.asarray(lat_deg, dtype=float)
        lon = np.asarray(lon_deg, dtype=float)
        area = self.crs.area_of_use
        if area is None:
            return np.zeros(np.broadcast(lat, lon).shape, dtype=bool)
        if area.west <= area.east:
            in_lon = (lon >= area.west) & (lon <= area.east)
        else:  # the area crosses the antimeridian
            in_lon = (lon >= area.west) | (lon <= area.east)
        return ~(in_lon & (lat >= area.south) & (lat <= area.north))

    def area_text(self) -> str:
        """The CRS's area of use as text for messages."""
        a = self.crs.area_of_use
        if a is None:
            return "no area of use"
        return (f"longitude {a.west:.2f} .. {a.east:.2f}, latitude {a.south:.2f} .. {a.north:.2f} degrees "
                f"({a.name.rstrip('.')})")

    def check_area(self, lat_deg: ArrayLike, lon_deg: ArrayLike, what: str, path: str | os.PathLike[str] | None = None,
                   rows: ArrayLike | None = None, hint: str = " (or mapping.allow_outside_area true)") -> None:
        """Raise :class:`InputError` at the first position outside the area of use (unless allowed).

        Parameters
        ----------
        lat_deg, lon_deg : numpy.ndarray
            Positions, degrees.
        what : str
            What the positions are, for the message ("control point C3").
        path : str or os.PathLike, optional
            The file they came from.
        rows : numpy.ndarray, optional
            The file row of each position.
        hint : str
            Appended to the expectation in the message.
        """
        if self.settings.allow_outside_area:
            return
        out = np.atleast_1d(self.outside_area(lat_deg, lon_deg))
        if not np.any(out):
            return
        i = int(np.argmax(out))
        lat, lon = np.atleast_1d(lat_deg)[i], np.atleast_1d(lon_deg)[i]
        raise InputError(f"{what} at latitude {lat:.6f}, longitude {lon:.6f} degrees is outside the area of use "
                         f"of {self.label}: {self.area_text()}; expected a position inside it{hint}", path,
                         None if rows is None else int(np.atleast_1d(rows)[i]))


def local_frame(settings: FrameSettings, centre: tuple | None = None, where: str = "mapping") -> LocalFrame:
    """Resolve a block's :class:`FrameSettings` into a :class:`LocalFrame`.

    Parameters
    ----------
    settings : FrameSettings
        The CRS, heights, origin and conventions.
    centre : tuple, optional
        ``(lat_deg, lon_deg, h_m)`` of the block's centre, the origin when
        the settings give none.
    where : str
        Prefix of the settings' names in messages.

    Raises
    ------
    SettingsError
        For a CRS :func:`mapping_crs` refuses, or no origin at all.
    """
    crs = mapping_crs(settings.crs, settings.heights, f"{where}.crs")
    origin = settings.origin or (tuple(float(v) for v in centre) if centre is not None else ())
    if not origin:
        raise SettingsError(f"{where}.origin is needed: the block's centre is known only from geographic or ECEF "
                            "trajectories; give origin [lat_deg, lon_deg, h_m]")
    settings = replace(settings, origin=origin)
    ell, geo = crs.ellipsoid, crs.geodetic_crs
    if ell is None or geo is None:  # mapping_crs refuses such a CRS already
        raise SettingsError(f"{where}.crs {describe_crs(settings.crs, crs)} has no ellipsoid")
    ellipsoid = Ellipsoid.of(ell)
    to_geo = None
    if not crs.is_geocentric:
        import pyproj
        from pyproj.exceptions import CRSError, ProjError

        try:
            to_geo = pyproj.Transformer.from_crs(crs, geo.to_3d(), always_xy=True)
        except (CRSError, ProjError) as exc:
            raise SettingsError(f"{where}.crs {describe_crs(settings.crs, crs)}: PROJ cannot convert it: "
                                f"{exc}") from None
    frame = LocalFrame(settings, crs, settings.origin, ellipsoid, TangentPlane(settings.origin, ellipsoid), to_geo)
    frame.check_area(settings.origin[0], settings.origin[1], f"{where}.origin")
    return frame


def frame_ellipsoid(settings: FrameSettings, where: str = "mapping") -> Ellipsoid:
    """The ellipsoid of the datum of the CRS ``settings`` names.

    Raises
    ------
    SettingsError
        For a CRS :func:`mapping_crs` refuses.
    """
    crs = mapping_crs(settings.crs, settings.heights, f"{where}.crs")
    if crs.ellipsoid is None:  # mapping_crs refuses such a CRS already
        raise SettingsError(f"{where}.crs {describe_crs(settings.crs, crs)} has no ellipsoid")
    return Ellipsoid.of(crs.ellipsoid)


def block_centre(lat_deg: ArrayLike, lon_deg: ArrayLike) -> tuple[float, float, float]:
    """``(lat_deg, lon_deg, 0.0)``: the middle of the positions' latitude and longitude ranges, on the ellipsoid."""
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    return (float(0.5 * (lat.min() + lat.max())), float(0.5 * (lon.min() + lon.max())), 0.0)


__all__ = [
    "LOCAL_LEVEL_CHOICES",
    "FrameSettings",
    "LocalFrame",
    "block_centre",
    "body_angles",
    "ecef_R_enu",
    "frame_ellipsoid",
    "level_R_body",
    "local_frame",
    "mapping_crs",
]
