"""A simulated block on the real earth (``ads40tri simulate --crs``).

The simulator designs a block in a flat frame (:mod:`ads40tri.simulation.simulate`):
straight strips at a constant height over a terrain ``z(x, y)``, attitudes
relative to that frame. :class:`EarthPlacement` lays the same design onto
the ellipsoid of a mapping CRS: the flat ``(x, y)`` become transverse
Mercator coordinates centred on the block (so the strips are straight
lines of that projection), the flat ``z`` becomes the ellipsoidal height,
and a flat attitude becomes the same attitude against the local level at
each position (heading measured from the projection's grid east). The
aircraft thus flies level over a curved earth at a constant ellipsoidal
height, as a real one does, and every position and attitude is expressed
in the block's local tangent-plane frame (:mod:`ads40tri.geometry.frames`). Over
40 km the ground there drops by about 125 m and the local levels turn by
about 0.36 degrees.

The placement of a strip's flight is tabulated every
:data:`TABLE_STEP_S` seconds and interpolated: the difference between the
placed and the flat pose is smooth, so the interpolation errs by less
than a micrometre and a microradian.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.frames import FrameSettings, LocalFrame, local_frame, mapping_crs
from ads40tri.geometry.rotation import exp_so3, log_so3

if TYPE_CHECKING:  # (imported by placement, which only a simulation on the earth runs)
    import pyproj

TABLE_STEP_S = 0.05  # time step of the tabulated placement of a flight, seconds
DIRECTION_STEP_M = 1.0  # half baseline of the finite differences for the grid directions, metres


class FlatFlight(Protocol):
    """What a flight in the flat frame offers (:class:`ads40tri.simulation.flight.StripFlight`)."""

    def poses(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``world_R_sensor`` (..., 3, 3) and projection centres (..., 3) in the flat frame at times ``t``."""
        ...

    def direction(self) -> np.ndarray:
        """Unit vector of the nominal flight direction in the flat frame."""
        ...


@dataclass(frozen=True)
class EarthPlacement:
    """Where a flat simulated block lies on the earth.

    Attributes
    ----------
    frame : LocalFrame
        The mapping CRS and the block's local frame (origin: the block's
        centre on the ellipsoid).
    flat_centre_m : numpy.ndarray, shape (2,)
        The flat-frame ``(x, y)`` placed at the origin.
    """

    frame: LocalFrame
    flat_centre_m: np.ndarray
    _tmerc: pyproj.Transformer = field(repr=False)

    def geographic(self, flat_xyz: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Latitude, longitude (degrees) and ellipsoidal height (metres) of flat-frame positions (..., 3)."""
        p = np.asarray(flat_xyz, dtype=float)
        lon, lat = self._tmerc.transform(p[..., 0] - self.flat_centre_m[0], p[..., 1] - self.flat_centre_m[1],
                                         direction="INVERSE")
        return np.asarray(lat), np.asarray(lon), p[..., 2]

    def points(self, flat_xyz: ArrayLike, what: str = "a simulated point") -> np.ndarray:
        """Local-frame positions (..., 3) of flat-frame positions.

        Raises
        ------
        SettingsError
            If a position lies outside the CRS's area of use.
        """
        lat, lon, h = self.geographic(flat_xyz)
        try:
            self.frame.check_area(lat.ravel(), lon.ravel(), what, hint="")
        except InputError as exc:
            raise SettingsError(f"the simulated block does not fit: {exc.detail}; choose another "
                                "earth_centre_deg or a smaller block") from None
        return self.frame.geographic_to_local(lat, lon, h)

    def local_R_flat(self, flat_xyz: ArrayLike) -> np.ndarray:
        """Rotations (..., 3, 3) of the flat frame's axes at ``flat_xyz`` into the local frame.

        Columns: grid east and grid north along the surface of constant
        height, and the ellipsoid normal (a right-handed orthonormal frame).
        """
        p = np.asarray(flat_xyz, dtype=float)
        d = DIRECTION_STEP_M
        ex = self._placed(p, (d, 0.0)) - self._placed(p, (-d, 0.0))
        ey = self._placed(p, (0.0, d)) - self._placed(p, (0.0, -d))
        e1 = ex / np.linalg.norm(ex, axis=-1, keepdims=True)
        ey = ey - np.sum(ey * e1, axis=-1, keepdims=True) * e1
        e2 = ey / np.linalg.norm(ey, axis=-1, keepdims=True)
        return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)

    def _placed(self, p: np.ndarray, shift: tuple[float, float]) -> np.ndarray:
        lat, lon, h = self.geographic(p + np.array([shift[0], shift[1], 0.0]))
        return self.frame.geographic_to_local(lat, lon, h)

    def flight(self, flat_flight: FlatFlight, t0_s: float, t1_s: float) -> EarthFlight:
        """The flat strip flight ``flat_flight`` placed on the earth, tabulated over ``t0_s .. t1_s``."""
        t = np.arange(t0_s - 1.0, t1_s + 1.0 + TABLE_STEP_S, TABLE_STEP_S)
        _rot, centre = flat_flight.poses(t)
        placed = self.points(centre, "a simulated flight")
        return EarthFlight(flat_flight, t, placed - centre, log_so3(self.local_R_flat(centre)))


@dataclass(frozen=True)
class EarthFlight:
    """A strip's true sensor trajectory on the earth, in the block's local frame.

    Has the interface of :class:`ads40tri.simulation.flight.StripFlight` that the
    simulator uses: :meth:`poses`, :meth:`direction` and ``start_m``.
    """

    flat: FlatFlight  # the StripFlight in the flat frame
    table_t: np.ndarray  # (T,) times of the table, seconds
    table_offset_m: np.ndarray  # (T, 3) placed minus flat projection centre, metres
    table_rotvec: np.ndarray  # (T, 3) rotation vectors of local_R_flat, radians

    def poses(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``world_R_sensor`` (..., 3, 3) and projection centres (..., 3) in the local frame at times ``t``."""
        t = np.asarray(t, dtype=float)
        rot, centre = self.flat.poses(t)
        offset = np.stack([np.interp(t, self.table_t, self.table_offset_m[:, a]) for a in range(3)], axis=-1)
        rotvec = np.stack([np.interp(t, self.table_t, self.table_rotvec[:, a]) for a in range(3)], axis=-1)
        return exp_so3(rotvec) @ rot, centre + offset

    @property
    def start_m(self) -> np.ndarray:
        """Projection centre at time 0 (nominal), local frame, metres."""
        return self.poses(np.zeros(1))[1][0]

    def direction(self) -> np.ndarray:
        """Unit vector of the nominal flight direction at time 0, local frame."""
        rotvec = np.array([np.interp(0.0, self.table_t, self.table_rotvec[:, a]) for a in range(3)])
        return exp_so3(rotvec) @ self.flat.direction()


def placement(crs: str, heights: str, centre_deg: tuple, flat_centre_m: ArrayLike, where: str = "crs") -> EarthPlacement:
    """An :class:`EarthPlacement` of a flat block with its centre ``flat_centre_m`` at ``centre_deg``.

    Parameters
    ----------
    crs, heights : str
        The mapping CRS and how heights are added to it (see
        :func:`ads40tri.geometry.frames.mapping_crs`).
    centre_deg : tuple
        ``(lat_deg, lon_deg)`` of the block's centre; ``()`` for the middle
        of the CRS's area of use.
    flat_centre_m : array_like, shape (2,)
        The flat-frame ``(x, y)`` of the block's centre, metres.
    where : str
        Name of the CRS setting, for messages.

    Raises
    ------
    SettingsError
        For a CRS that is refused, a centre that is not (lat, lon), or a
        centre outside the CRS's area of use.
    """
    crs3 = mapping_crs(crs, heights, where)
    lat, lon = _centre(crs3, centre_deg, where)
    settings = FrameSettings(crs=crs, heights=heights, origin=(lat, lon, 0.0))
    probe = local_frame(replace(settings, allow_outside_area=True), where=where)
    if probe.outside_area(lat, lon):
        raise SettingsError(f"earth_centre_deg ({lat}, {lon}) is outside the area of use of {probe.label}: "
                            f"{probe.area_text()}; expected a centre inside it")
    frame = local_frame(settings, where=where)
    ell = frame.ellipsoid  # given by a and b, so that a sphere (1/f = 0) is a valid PROJ ellipsoid too
    import pyproj

    tm = pyproj.Transformer.from_pipeline(
        f"+proj=tmerc +lat_0={lat!r} +lon_0={lon!r} +k_0=1 +x_0=0 +y_0=0 +a={ell.a_m!r} +b={ell.b_m!r}")
    return EarthPlacement(frame, np.asarray(flat_centre_m, dtype=float), tm)


def _centre(crs: pyproj.CRS, centre_deg: tuple, where: str) -> tuple[float, float]:
    if centre_deg:
        if len(centre_deg) != 2 or abs(centre_deg[0]) > 85.0 or abs(centre_deg[1]) > 180.0:
            raise SettingsError(f"earth_centre_deg must be (lat, lon) with |lat| <= 85 and |lon| <= 180 degrees, "
                                f"got {list(centre_deg)}")
        return float(centre_deg[0]), float(centre_deg[1])
    area = crs.area_of_use
    if area is None:
        raise SettingsError(f"{where}: the CRS has no area of use to place the block in; set earth_centre_deg")
    east = area.east if area.east >= area.west else area.east + 360.0
    lon = 0.5 * (area.west + east)
    lat = float(np.clip(0.5 * (area.south + area.north), -80.0, 80.0))
    return round(lat, 4), round(((lon + 180.0) % 360.0) - 180.0, 4)


__all__ = ["DIRECTION_STEP_M", "TABLE_STEP_S", "EarthFlight", "EarthPlacement", "FlatFlight", "placement"]
