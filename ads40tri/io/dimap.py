"""Reader of Pleiades DIMAP metadata: the physical sensor model and the RPC, as numpy arrays.

``read_dimap`` reads the ``DIMAP_PHR`` layout (root ``PHR_Dimap_Document``, profile
``PHR_SYSTEM_RECTIFIED_PRODUCT``; shareloc and OTB call it DIMAP v1), checked on two real Pleiades 1B products
(tests/data/pleiades). Element paths, relative to the root: the sensor model of the system-rectified ("perfect
sensor") image in ``Geometric_Data/Sensor_Model_Characteristics`` (ephemeris, attitude polynomials,
``SENSOR_LINE_PERIOD`` in ms, ``Sensor_Viewing_Model``); tabulated attitude in
``Data_Strip/Satellite_Attitudes/Corrected_Attitudes/WGS84_Attitudes_List``; RPC in
``Geoposition/Rational_Sensor_Model/Global_RFM``. ``read_rpc`` also reads a DIMAP v2 ``RPC_*.XML``
(``Rational_Function_Model/Global_RFM``). The DIMAP v2 sensor model (``Geometric_Data/Refined_Model``, used by
Pleiades and SPOT 6/7 DIM files) is not read yet: no such file was at hand to check it on.

Conventions (the tests check them against the products' own RPC)
----------------------------------------------------------------
* Times: float64 UTC seconds since :attr:`DimapProduct.epoch_utc`, 00:00:00 UTC of the day of the first image
  line, parsed to the timestamps' last digit (0.1 us); no leap second is assumed inside the span.
* Positions: metres, Earth-fixed WGS84 (ECEF). :attr:`Ephemeris.velocities_m_s` are Earth-fixed (``dr/dt``);
  the product's own values (:attr:`Ephemeris.given_velocities_m_s`) are, in the DIMAP_PHR products, the
  inertial velocity in Earth-fixed axes ``dr/dt + omega_E x r`` (to 1 mm/s); the reader tells which from the data.
* Quaternions ``(q0, q1, q2, q3)``, ``q0`` scalar, as given: ``R(q)``
  (:func:`ads40tri.geometry.rotation.quaternion_to_matrix`) turns a line of sight from the satellite viewing
  frame into Earth-fixed axes, ``u = R(q) v``.
* Look angles: ``psi(col) = sum_k c_k (col - reference_col)^k`` radians; line of sight ``v = (psi_y, -psi_x, 1)``
  normalised, in the viewing frame.
* Line dating: ``t(row) = start + (row - 1) * line_period``. Rows and columns are the product's own, the centre
  of the first pixel at 1.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from datetime import date
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import InputError
from ads40tri.model.rpc import TERMS, RationalPolynomialModel

EARTH_ROTATION_RAD_S = 7.292115e-5  # WGS84 angular velocity of the Earth
VELOCITY_TOLERANCE_M_S = 10.0       # rms misfit above which the velocities fit neither convention
UNIT_NORM_TOLERANCE = 1e-6          # |norm(q) - 1| accepted for a tabulated quaternion
ROOT = "/PHR_Dimap_Document"
SENSOR_MODEL = "Geometric_Data/Sensor_Model_Characteristics"  # the DIMAP_PHR sensor model, below the root
ATTITUDE_TABLE = "Data_Strip/Satellite_Attitudes/Corrected_Attitudes/WGS84_Attitudes_List"  # below the root
# absolute element paths, for messages about what the elements say together
TIME_RANGE_ELEMENT = f"{ROOT}/{SENSOR_MODEL}/UTC_Sensor_Model_Range"
EPHEMERIS_ELEMENT = f"{ROOT}/{SENSOR_MODEL}/Sensor_Ephemeris/Point_List"
ATTITUDE_POLYNOMIAL_ELEMENT = f"{ROOT}/{SENSOR_MODEL}/Sensor_Attitudes"
ATTITUDE_TABLE_ELEMENT = f"{ROOT}/{ATTITUDE_TABLE}"
VIEWING_MODEL_ELEMENT = f"{ROOT}/{SENSOR_MODEL}/Sensor_Viewing_Model"
EARTH_FIXED, INERTIAL_IN_EARTH_AXES = "earth-fixed", "inertial, in Earth-fixed axes"


@dataclass(frozen=True)
class Ephemeris:
    """Satellite positions and velocities at ``times_s`` (n,), UTC seconds since the epoch.

    Parameters
    ----------
    times_s : numpy.ndarray (n,)
    positions_m, velocities_m_s, given_velocities_m_s : numpy.ndarray (n, 3)
        Earth-fixed (ECEF) positions (m) and velocities ``d positions / dt`` (m/s); the velocities as written.
    velocity_convention : str
        What the given velocities are: :data:`EARTH_FIXED` or :data:`INERTIAL_IN_EARTH_AXES`.
    frame : str
        The product's name for it: its ``HORIZONTAL_CS_NAME`` (``"WGS84"``; the ephemeris elements name none).
    """

    times_s: np.ndarray
    positions_m: np.ndarray
    velocities_m_s: np.ndarray
    given_velocities_m_s: np.ndarray
    velocity_convention: str
    frame: str


@dataclass(frozen=True)
class QuaternionPolynomial:
    """Attitude polynomials: ``q_i(t) = sum_n coefficients[i, n] tau^n``, ``tau = (t - offset_s) / scale_s``.

    Parameters
    ----------
    coefficients : numpy.ndarray (4, k)
        Rows ``q0..q3``, ascending powers.
    offset_s, scale_s : float
        Time normalisation, seconds (``offset_s`` on the product's epoch: seconds of the day).
    """

    coefficients: np.ndarray
    offset_s: float
    scale_s: float

    def evaluate(self, times_s: ArrayLike) -> np.ndarray:
        """Quaternions (..., 4) at UTC seconds since the epoch (not renormalised)."""
        tau = (np.asarray(times_s, dtype=float) - self.offset_s) / self.scale_s
        return (tau[..., None] ** np.arange(self.coefficients.shape[1])) @ self.coefficients.T


@dataclass(frozen=True)
class Attitude:
    """Satellite attitude: tabulated quaternions and, when given, their polynomial model.

    Parameters
    ----------
    times_s : numpy.ndarray (m,)
        UTC seconds since the epoch.
    quaternions : numpy.ndarray (m, 4)
        ``(q0, q1, q2, q3)`` as given, ``q0`` scalar: satellite viewing frame -> Earth-fixed axes.
    frame : str
        The product's name for the Earth-fixed frame (``"WGS84"``, from ``WGS84_Attitudes_List``).
    polynomial : QuaternionPolynomial or None
        The polynomial attitude (the one the product's sensor model and its RPC use), if given.
    """

    times_s: np.ndarray
    quaternions: np.ndarray
    frame: str
    polynomial: QuaternionPolynomial | None


@dataclass(frozen=True)
class LineDating:
    """Row times: ``t(row) = reference_time_s + (row - reference_row) * line_period_s`` (UTC s since the epoch)."""

    reference_row: float
    reference_time_s: float
    line_period_s: float

    def time(self, row: ArrayLike) -> np.ndarray:
        """UTC seconds since the epoch of (fractional) product rows."""
        return self.reference_time_s + (np.asarray(row, dtype=float) - self.reference_row) * self.line_period_s


@dataclass(frozen=True)
class LookAngles:
    """Look-angle polynomials of one detector line.

    Parameters
    ----------
    detector : str
        The element that describes the line.
    psi_x, psi_y : numpy.ndarray (k,)
        Coefficients (radians) of ascending powers of ``col - reference_col``.
    reference_col : float
        The column the polynomials are expanded about: the first retina column.
    first_col, last_col : int
        The retina columns the polynomials cover.
    """

    detector: str
    psi_x: np.ndarray
    psi_y: np.ndarray
    reference_col: float
    first_col: int
    last_col: int

    def angles(self, col: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``(psi_x, psi_y)``, radians, at (fractional) product columns."""
        u = np.asarray(col, dtype=float) - self.reference_col
        return np.polynomial.polynomial.polyval(u, self.psi_x), np.polynomial.polynomial.polyval(u, self.psi_y)

    def line_of_sight(self, col: ArrayLike) -> np.ndarray:
        """Unit lines of sight (..., 3) in the satellite viewing frame: ``(psi_y, -psi_x, 1)`` normalised."""
        psi_x, psi_y = self.angles(col)
        v = np.stack(np.broadcast_arrays(psi_y, -psi_x, 1.0), axis=-1)
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True)
class DimapProduct:
    """What a DIMAP product says about its geometry.

    Parameters
    ----------
    path, layout, platform : str
        The metadata file; format, version and profile (``"DIMAP_PHR 1.4 PHR_SYSTEM_RECTIFIED_PRODUCT"``);
        platform (``"PHR 1B"``, empty if not stated).
    epoch_utc : str
        The epoch of every ``*_s`` time, e.g. ``"2018-12-26T00:00:00Z"``.
    rows, cols : int
        Image size, pixels.
    time_range_s : tuple of 2 floats
        Start and end of the sensor model, UTC seconds since the epoch.
    ephemeris, attitude, line_dating, look_angles, rpc
        :class:`Ephemeris`, :class:`Attitude`, :class:`LineDating`, a tuple of :class:`LookAngles` (one per
        detector line described), :class:`~ads40tri.model.rpc.RationalPolynomialModel`.
    tai_minus_utc_s : float or None
        TAI - UTC, seconds, if stated.
    """

    path: str
    layout: str
    platform: str
    epoch_utc: str
    rows: int
    cols: int
    time_range_s: tuple[float, float]
    ephemeris: Ephemeris
    attitude: Attitude
    line_dating: LineDating
    look_angles: tuple[LookAngles, ...]
    rpc: RationalPolynomialModel
    tai_minus_utc_s: float | None


# ---------------------------------------------------------------- elements, with one-line errors

class _Node(NamedTuple):
    elem: ET.Element
    path: str  # absolute element path, e.g. /PHR_Dimap_Document/Raster_Dimensions/NROWS
    file: str


def _opt(node: _Node, rel: str) -> _Node | None:
    found = node.elem.find(rel)
    return None if found is None else _Node(found, f"{node.path}/{rel}", node.file)


def _req(node: _Node, rel: str, expected: str = "") -> _Node:
    found = _opt(node, rel)
    if found is None:
        raise InputError(f"missing element {node.path}/{rel}" + (f"; expected {expected}" if expected else ""), node.file)
    return found


def _all(node: _Node, rel: str, minimum: int, what: str) -> list[_Node]:
    found = node.elem.findall(rel)
    if len(found) < minimum:
        raise InputError(f"{len(found)} elements {node.path}/{rel}; expected at least {minimum} {what}", node.file)
    return [_Node(e, f"{node.path}/{rel}[{i + 1}]", node.file) for i, e in enumerate(found)]


def _text(node: _Node) -> str:
    text = (node.elem.text or "").strip()
    if not text:
        raise InputError(f"element {node.path} is empty", node.file)
    return text


def _numbers(node: _Node, count: int | None = None, what: str = "numbers") -> np.ndarray:
    text = _text(node)
    try:
        values = np.array([float(t) for t in text.split()])
    except ValueError:
        raise InputError(f"element {node.path}: {text[:40]!r} is not a list of {what}", node.file) from None
    if count is not None and len(values) != count:
        raise InputError(f"element {node.path}: {len(values)} values, expected {count} {what}", node.file)
    if not np.all(np.isfinite(values)):
        raise InputError(f"element {node.path}: expected finite {what}", node.file)
    return values


def _number(node: _Node, what: str = "a number", positive: bool = False, nonzero: bool = False) -> float:
    value = float(_numbers(node, 1, what)[0])
    if (positive and value <= 0.0) or (nonzero and value == 0.0):
        raise InputError(f"element {node.path}: {value!r}, expected {what}", node.file)
    return value


def _int(node: _Node, minimum: int, what: str) -> int:
    text = _text(node)
    if not re.fullmatch(r"[+-]?\d+", text) or int(text) < minimum:
        raise InputError(f"element {node.path}: {text!r}, expected {what} (an integer >= {minimum})", node.file)
    return int(text)


def _unit(node: _Node, expected: str) -> _Node:
    unit = node.elem.get("unit")
    if unit is not None and unit != expected:
        raise InputError(f"element {node.path}: unit {unit!r}, expected {expected!r}", node.file)
    return node


_TIME = re.compile(r"(\d{4})-(\d{2})-(\d{2})T(\d{2}):(\d{2}):(\d{2})(?:\.(\d+))?(?:Z|[+-]00:00)?")


def _day_and_seconds(node: _Node) -> tuple[date, float]:
    """An ISO UTC timestamp -> its date and its seconds of that day (every digit kept)."""
    text = _text(node)
    m = _TIME.fullmatch(text)
    try:
        if m is None or int(m[4]) > 23 or int(m[5]) > 59 or int(m[6]) > 60:
            raise ValueError
        day = date(int(m[1]), int(m[2]), int(m[3]))
    except ValueError:
        raise InputError(f"element {node.path}: {text!r} is not a UTC time YYYY-MM-DDThh:mm:ss[.f]Z", node.file) from None
    fraction = int(m[7]) / 10 ** len(m[7]) if m[7] else 0.0
    return day, float(int(m[4]) * 3600 + int(m[5]) * 60 + int(m[6])) + fraction


def _times(nodes: list[_Node], tag: str, epoch: date) -> np.ndarray:
    """Increasing times of ``tag`` in each node, UTC seconds since ``epoch`` (midnight)."""
    times = []
    for n in nodes:
        day, seconds = _day_and_seconds(_req(n, tag))
        times.append((day.toordinal() - epoch.toordinal()) * 86400.0 + seconds)
    out = np.array(times)
    if np.any(np.diff(out) <= 0.0):
        i = int(np.argmax(np.diff(out) <= 0.0)) + 1
        raise InputError(f"element {nodes[i].path}/{tag}: times must increase", nodes[i].file)
    return out


# ---------------------------------------------------------------- the file and its sensor model



def _open(path: str | Path) -> tuple[_Node, bool, str]:
    """Parse the file: its root, whether it is DIMAP_PHR (else DIMAP v2) and ``"<format> <version> <profile>"``."""
    file = str(path)
    try:
        elem = ET.parse(file).getroot()
    except FileNotFoundError:
        raise InputError("file not found", file) from None
    except OSError as exc:
        raise InputError(f"cannot read the file ({exc.strerror})", file) from None
    except ET.ParseError as exc:
        raise InputError(f"not well-formed XML: {exc}", file) from None
    root = _Node(elem, f"/{elem.tag}", file)
    fmt = _req(root, "Metadata_Identification/METADATA_FORMAT", "the DIMAP format and its version")
    profile = _opt(root, "Metadata_Identification/METADATA_PROFILE")
    profile_text = "" if profile is None else (profile.elem.text or "").strip()
    phr = elem.tag == "PHR_Dimap_Document" and _text(fmt) == "DIMAP_PHR"
    version = (profile.elem.get("version", "") if profile is not None else "") if phr else fmt.elem.get("version", "")
    if not phr and not (_text(fmt) == "DIMAP" and version.startswith("2.")):
        raise InputError(f"element {fmt.path}: {_text(fmt)!r} version {version!r}, expected DIMAP_PHR "
                         "(root PHR_Dimap_Document) or DIMAP version 2.x", file)
    return root, phr, " ".join(t for t in (_text(fmt), version, profile_text) if t)


def _ephemeris(model: _Node, epoch: date, frame: str) -> Ephemeris:
    points = _all(model, "Sensor_Ephemeris/Point_List/Point", 4, "ephemeris points")
    times = _times(points, "UTC_TIME", epoch)
    positions = np.array([_numbers(_unit(_req(p, "LOCATION_VALUES"), "m"), 3, "ECEF coordinates in metres")
                          for p in points])
    given = np.array([_numbers(_unit(_req(p, "VELOCITY_VALUES"), "m/s"), 3, "velocity components in m/s")
                      for p in points])
    degree = min(len(times) - 1, 8)
    derivative = np.stack([np.polynomial.Polynomial.fit(times, positions[:, k], degree).deriv()(times)
                           for k in range(3)], axis=-1)
    rotation = np.cross([0.0, 0.0, EARTH_ROTATION_RAD_S], positions)
    rms = {k: float(np.sqrt(np.mean(v ** 2)))
           for k, v in ((EARTH_FIXED, given - derivative), (INERTIAL_IN_EARTH_AXES, given - derivative - rotation))}
    convention = min(rms, key=rms.__getitem__)
    if rms[convention] > VELOCITY_TOLERANCE_M_S:
        raise InputError(f"elements {model.path}/Sensor_Ephemeris/Point_List/Point/VELOCITY_VALUES: the velocities "
                         f"are neither the time derivative of the positions (rms misfit {rms[EARTH_FIXED]:.1f} m/s) "
                         f"nor that plus the Earth's rotation ({rms[INERTIAL_IN_EARTH_AXES]:.1f} m/s)", model.file)
    velocities = given if convention == EARTH_FIXED else given - rotation
    return Ephemeris(times, positions, velocities, given, convention, frame)


def _coefficients(node: _Node) -> np.ndarray:
    """``DEGREE`` and ``COEFFICIENTS`` (ascending powers) of a DIMAP_PHR polynomial."""
    degree = _int(_req(node, "DEGREE"), 0, "the polynomial degree")
    return _numbers(_req(node, "COEFFICIENTS"), degree + 1, f"coefficients (DEGREE {degree} + 1)")


def _attitude(root: _Node, model: _Node, epoch: date) -> Attitude:
    lst = _req(root, ATTITUDE_TABLE, "the attitude")
    quats = _all(lst, "WGS84_Attitudes", 2, "tabulated quaternions")
    times = _times(quats, "UTC_TIME", epoch)
    values = np.array([_numbers(_req(q, "Q_VALUES"), 4, "quaternion components q0 q1 q2 q3") for q in quats])
    off = np.abs(np.linalg.norm(values, axis=1) - 1.0)
    if np.any(off > UNIT_NORM_TOLERANCE):
        i = int(np.argmax(off))
        raise InputError(f"element {quats[i].path}/Q_VALUES: |q| = {1 + off[i]:.9g}, expected a unit quaternion",
                         root.file)
    timing = _req(model, "Sensor_Attitudes", "the attitude polynomials")
    polys = _req(timing, "Polynomial_Models")
    rows = [_coefficients(_req(polys, f"Q{i}", "a quaternion component polynomial")) for i in range(4)]
    width = max(len(r) for r in rows)
    polynomial = QuaternionPolynomial(np.array([np.pad(r, (0, width - len(r))) for r in rows]),
                                      _number(_req(timing, "OFFSET"), "seconds of the day"),
                                      _number(_req(timing, "SCALE"), "a positive time scale in seconds", positive=True))
    return Attitude(times, values, "WGS84", polynomial)


def _look_angles(model: _Node) -> LookAngles:
    retina = _req(model, "Sensor_Viewing_Model/Position_In_Retina")
    dirs = _req(model, "Sensor_Viewing_Model/Viewing_Directions", "the look-angle polynomials")
    first = _int(_req(retina, "FIRST_COL"), 1, "the first retina column")
    last = _int(_req(retina, "LAST_COL"), first, "the last retina column")
    return LookAngles("Sensor_Viewing_Model", _coefficients(_req(dirs, "PsiX_Model")),
                      _coefficients(_req(dirs, "PsiY_Model")), float(first), first, last)


def read_dimap(path: str | Path, rpc_path: str | Path | None = None) -> DimapProduct:
    """Read a DIMAP_PHR product's sensor model and RPC into a :class:`DimapProduct`.

    Parameters
    ----------
    path : str or pathlib.Path
        The metadata file (``PHRDIMAP_*.XML``).
    rpc_path : str or pathlib.Path, optional
        Another file to read the RPC from (:func:`read_rpc`); by default the product's own.

    Raises
    ------
    InputError
        A missing file, XML not well formed, a DIMAP v2 file, a missing or malformed element (ephemeris,
        quaternions, line period, look angles, RPC, ...): one line naming the file and the element path.
    """
    root, phr, name = _open(path)
    if not phr:
        raise InputError(f"{name}: the DIMAP v2 sensor model (Geometric_Data/Refined_Model) is not read yet; "
                         "read_rpc reads the RPC of its RPC_*.XML", root.file)
    model = _req(root, SENSOR_MODEL, "the sensor model")
    time_range = _req(model, "UTC_Sensor_Model_Range", "the start and end of the sensor model")
    epoch = _day_and_seconds(_req(time_range, "START"))[0]
    t_start, t_end = (float(_times([time_range], tag, epoch)[0]) for tag in ("START", "END"))
    if t_end <= t_start:
        raise InputError(f"element {time_range.path}/END: expected a time after START", root.file)
    period = _number(_unit(_req(model, "SENSOR_LINE_PERIOD"), "ms"), "a positive line period in ms", positive=True)
    rows = _int(_req(root, "Raster_Dimensions/NROWS"), 1, "the number of image rows")
    cols = _int(_req(root, "Raster_Dimensions/NCOLS"), 1, "the number of image columns")
    crs = _opt(root, "Coordinate_Reference_System/Horizontal_CS/HORIZONTAL_CS_NAME")
    tai = _opt(root, "Data_Strip/Sensor_Configuration/Time_Stamp/TAI_UTC")
    platform = [_opt(root, f"Data_Strip/Data_Strip_Identification/PLATFORM_{t}") for t in ("NAME", "SERIAL_NUMBER")]
    return DimapProduct(
        root.file, name, " ".join((p.elem.text or "").strip() for p in platform if p is not None).strip(),
        f"{epoch.isoformat()}T00:00:00Z", rows, cols, (t_start, t_end),
        _ephemeris(model, epoch, "WGS84" if crs is None else _text(crs)), _attitude(root, model, epoch),
        LineDating(1.0, t_start, period * 1e-3), (_look_angles(model),),
        read_rpc(rpc_path) if rpc_path is not None else _rpc_phr(root),
        None if tai is None else _number(_unit(tai, "s"), "seconds"))


# ---------------------------------------------------------------- RPC

def read_rpc(path: str | Path) -> RationalPolynomialModel:
    """Read the RPC of a DIMAP_PHR product or of a DIMAP v2 ``RPC_*.XML`` (conventions: :mod:`ads40tri.model.rpc`).

    Raises
    ------
    InputError
        A missing or malformed RPC element, named with its path.
    """
    root, phr, _ = _open(path)
    return _rpc_phr(root) if phr else _rpc_v2(root)


def _rpc_phr(root: _Node) -> RationalPolynomialModel:
    rfm = _req(root, "Geoposition/Rational_Sensor_Model/Global_RFM", "the RPC")
    valid = _req(rfm, "RFM_Validity")

    def forty(node: _Node, tag: str) -> np.ndarray:
        return _numbers(_req(node, tag), 2 * TERMS, "numerator then denominator coefficients").reshape(2, TERMS)

    def norm(tag: str) -> list[float]:  # [offset, scale]: B is the offset, A the scale
        return [_number(_req(valid, f"{tag}/B")), _number(_req(valid, f"{tag}/A"), "a non-zero scale", nonzero=True)]

    return _rpc(rfm, valid, ("F_LON", "F_LAT", "F_COL", "F_ROW"), forty,
                norm("Row") + norm("Col") + norm("Lat") + norm("Lon") + norm("Alt"))


def _rpc_v2(root: _Node) -> RationalPolynomialModel:
    rfm = _req(root, "Rational_Function_Model/Global_RFM", "the RPC (an RPC_*.XML file)")
    valid = _req(rfm, "RFM_Validity")

    def twenty(node: _Node, prefix: str) -> np.ndarray:
        return np.array([[_number(_req(node, f"{prefix}_{kind}_COEFF_{i}")) for i in range(1, TERMS + 1)]
                         for kind in ("NUM", "DEN")])

    def norm(tag: str) -> list[float]:
        return [_number(_req(valid, f"{tag}_OFF")),
                _number(_req(valid, f"{tag}_SCALE"), "a non-zero scale", nonzero=True)]

    # the direct model calls longitude SAMP and latitude LINE
    return _rpc(rfm, valid, ("SAMP", "LINE", "SAMP", "LINE"), twenty,
                norm("LINE") + norm("SAMP") + norm("LAT") + norm("LONG") + norm("HEIGHT"))


def _rpc(rfm: _Node, valid: _Node, tags: tuple[str, str, str, str], read: Callable[[_Node, str], np.ndarray],
         norms: list[float]) -> RationalPolynomialModel:
    """The model from ``Direct_Model`` (lon, lat tags), ``Inverse_Model`` (col, row tags) and the validity domains."""
    functions: list[np.ndarray | None] = []
    for direction, pair in (("Direct_Model", tags[:2]), ("Inverse_Model", tags[2:])):
        node = _opt(rfm, direction)
        for tag in pair:
            c = None if node is None else read(node, tag)
            if c is not None and not np.any(c[1]):
                raise InputError(f"element {rfm.path}/{direction}: the {tag} denominator is identically zero", rfm.file)
            functions.append(c)
    if functions[0] is None and functions[2] is None:
        raise InputError(f"missing element {rfm.path}/Direct_Model or {rfm.path}/Inverse_Model; expected at least "
                         "one direction of the RPC", rfm.file)
    domains = []
    for rel, names in (("Direct_Model_Validity_Domain", ("ROW", "COL", "ROW", "COL")),
                       ("Inverse_Model_Validity_Domain", ("LON", "LAT", "LON", "LAT"))):
        node = _opt(valid, rel)
        domains.append(None if node is None else np.array(
            [_number(_req(node, f"{'FIRST' if i < 2 else 'LAST'}_{n}")) for i, n in enumerate(names)]))
    (lon, lat, col, row), (r0, rs, c0, cs, la0, las, lo0, los, h0, hs) = functions, norms
    return RationalPolynomialModel(lon, lat, col, row, r0, rs, c0, cs, la0, las, lo0, los, h0, hs, domains[0], domains[1])


__all__ = ["ATTITUDE_POLYNOMIAL_ELEMENT", "ATTITUDE_TABLE", "ATTITUDE_TABLE_ELEMENT", "EARTH_FIXED", "EARTH_ROTATION_RAD_S",
           "EPHEMERIS_ELEMENT", "INERTIAL_IN_EARTH_AXES", "ROOT", "SENSOR_MODEL", "TIME_RANGE_ELEMENT",
           "VIEWING_MODEL_ELEMENT", "Attitude", "DimapProduct", "Ephemeris", "LineDating", "LookAngles",
           "QuaternionPolynomial", "read_dimap", "read_rpc"]
