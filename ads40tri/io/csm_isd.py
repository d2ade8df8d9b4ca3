"""Reader of CSM line-scan image support data (ISDs): ``USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL`` JSON.

``read_csm_isd`` reads the ISDs that ALE writes (and that usgscsm, ISIS's ``csminit`` and ASP read): the
instrument's ``instrument_position`` (km, km/s) and ``instrument_pointing`` (quaternions from J2000 to the
sensor frame) in J2000 with the target's ``body_rotation`` (J2000 to body-fixed), the ``line_scan_rate``
table, the camera (``focal_length_model``, ``detector_center``, ``starting_detector_line/sample``,
``detector_line/sample_summing``, ``focal2pixel_lines/samples``, ``optical_distortion``), the body's ``radii``
and, when present, ``naif_keywords`` and ``sun_position``. Everything is converted to SI units (metres,
seconds, radians) with times counted from the ISD's ``center_ephemeris_time``; the conventions are those of
:mod:`ads40tri.model.csm_linescan`.

A file that is not such an ISD, or lacks an element the model needs, raises
:class:`~ads40tri.errors.InputError` naming the file and the element. What the reader had to interpret (a
scalar where usgscsm wants a list, a distortion model it does not know) is kept in :attr:`CsmIsd.notes`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import CRS
from pyproj.exceptions import CRSError

from ads40tri.errors import InputError
from ads40tri.model.csm_distortion import COEFFICIENT_COUNTS, KAGUYA_TERMS, MONOMIALS, Distortion
from ads40tri.model.csm_linescan import (
    SCHEMES,
    CsmCamera,
    DirectTrajectory,
    LinescanModel,
    LineScanRate,
    ResampledTrajectory,
    RotationTable,
    StateTable,
    boresight_sign,
    resampled_trajectory,
)

LINE_SCANNER = "USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL"
UNITS_M = {"m": 1.0, "meters": 1.0, "metres": 1.0, "km": 1000.0, "kilometers": 1000.0, "kilometres": 1000.0}
DEFAULT_POSITION_UNIT = "km"   # ALE writes instrument_position in km unless it says otherwise
ISD_FOCAL_UNIT_M = 1e-3        # focal lengths and focal-plane coordinates of ISDs are millimetres
RADII_MATCH_M = 1.0            # an IAU_2015 CRS is the body's when its axes are within this of the ISD's radii


@dataclass(frozen=True)
class CsmIsd:
    """What a CSM line-scan ISD says, in SI units.

    Parameters
    ----------
    path : str
        The file.
    platform, sensor, image_identifier : str
        ``name_platform``, ``name_sensor``, ``image_identifier`` (empty if absent).
    lines, samples : int
        Image size (``image_lines``, ``image_samples``).
    center_ephemeris_time_s, starting_ephemeris_time_s : float
        Ephemeris times (TDB seconds past J2000); every other time is seconds after the centre time.
    line_scan_rate : ads40tri.model.csm_linescan.LineScanRate
    camera : ads40tri.model.csm_linescan.CsmCamera
        With its ``boresight_sign`` told from the data.
    instrument_position : ads40tri.model.csm_linescan.StateTable
        J2000, m and m/s.
    instrument_pointing, body_rotation : ads40tri.model.csm_linescan.RotationTable
        J2000 -> sensor frame, J2000 -> body-fixed frame.
    semi_major_m, semi_minor_m : float
        The body's radii.
    body_naif_id : int or None
        The body's NAIF id when ``naif_keywords`` names it (``BODY301_RADII`` -> 301).
    height_range_m : tuple of 2 floats
        ``reference_height`` (min, max), m.
    sun_position : ads40tri.model.csm_linescan.StateTable or None
        J2000, m.
    naif_keywords : dict
        As given (instrument and frame constants of the NAIF kernels).
    notes : tuple of str
        What the reader had to interpret.
    """

    path: str
    platform: str
    sensor: str
    image_identifier: str
    lines: int
    samples: int
    center_ephemeris_time_s: float
    starting_ephemeris_time_s: float
    line_scan_rate: LineScanRate
    camera: CsmCamera
    instrument_position: StateTable
    instrument_pointing: RotationTable
    body_rotation: RotationTable
    semi_major_m: float
    semi_minor_m: float
    body_naif_id: int | None
    height_range_m: tuple[float, float]
    sun_position: StateTable | None
    naif_keywords: dict[str, Any]
    notes: tuple[str, ...]

    def geographic_crs(self) -> CRS:
        """The body's geographic CRS: IAU_2015 ``<naif id>00`` when its radii are the ISD's, else one from the radii.

        Raises
        ------
        InputError
            When pyproj cannot make a CRS of these radii.
        """
        if self.body_naif_id is not None:
            try:
                crs = CRS.from_authority("IAU_2015", f"{self.body_naif_id}00")
            except CRSError:
                crs = None
            ellipsoid = None if crs is None else crs.ellipsoid
            if crs is not None and ellipsoid is not None \
                    and abs(ellipsoid.semi_major_metre - self.semi_major_m) <= RADII_MATCH_M \
                    and abs(ellipsoid.semi_minor_metre - self.semi_minor_m) <= RADII_MATCH_M:
                return crs
        try:
            return CRS.from_proj4(f"+proj=longlat +a={self.semi_major_m!r} +b={self.semi_minor_m!r} +no_defs +type=crs")
        except CRSError as e:
            raise InputError(f"no CRS for radii {self.semi_major_m!r}, {self.semi_minor_m!r} m: {e}", self.path) from None

    def trajectory(self, scheme: str = "usgscsm") -> ResampledTrajectory | DirectTrajectory:
        """The body-fixed trajectory read by ``scheme``: ``"usgscsm"`` or ``"direct"`` (see the model's notes)."""
        if scheme == "usgscsm":
            return resampled_trajectory(self.instrument_position, self.instrument_pointing, self.body_rotation)
        if scheme == "direct":
            return DirectTrajectory(self.instrument_position, self.instrument_pointing, self.body_rotation)
        raise InputError(f"unknown interpolation scheme {scheme!r}; valid: {', '.join(SCHEMES)}")

    def model(self, scheme: str = "usgscsm") -> LinescanModel:
        """The sensor model: line times, camera, the trajectory by ``scheme`` and the body's radii."""
        return LinescanModel(self.line_scan_rate, self.camera, self.trajectory(scheme), self.semi_major_m,
                             self.semi_minor_m, self.lines)


class _Reader:
    """Typed access to the ISD's elements with messages naming the file and the element."""

    def __init__(self, path: str, isd: Mapping[str, Any]) -> None:
        self.path, self.isd = path, isd
        self.notes: list[str] = []

    def fail(self, element: str, expected: str) -> InputError:
        return InputError(f"element {element!r}: expected {expected}", self.path)

    def get(self, element: str, default: Any = ...) -> Any:
        node: Any = self.isd
        for part in element.split("."):
            if not isinstance(node, Mapping) or part not in node:
                if default is not ...:
                    return default
                raise self.fail(element, "it to be present")
            node = node[part]
        return node

    def number(self, element: str, default: Any = ...) -> float:
        value = self.get(element, default)
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            raise self.fail(element, f"a number, got {value!r}")
        return float(value)

    def array(self, element: str, shape: tuple[int | None, ...], default: Any = ...) -> np.ndarray:
        value = self.get(element, default)
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(element, f"an array of numbers of shape {_shape(shape)}") from None
        if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)) \
                or a.size == 0 or not np.all(np.isfinite(a)):
            raise self.fail(element, f"an array of finite numbers of shape {_shape(shape)}, got shape {a.shape}")
        return a

    def text(self, element: str, default: str = "") -> str:
        value = self.get(element, default)
        return str(value)


def _shape(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"


def _increasing(r: _Reader, element: str, times: np.ndarray) -> np.ndarray:
    if times.size > 1 and np.any(np.diff(times) <= 0.0):
        raise r.fail(element, "strictly increasing times")
    return times


def _state_table(r: _Reader, element: str, center: float) -> StateTable:
    unit = _length_unit(r, f"{element}.unit")
    times = _increasing(r, f"{element}.ephemeris_times", r.array(f"{element}.ephemeris_times", (None,)) - center)
    positions = r.array(f"{element}.positions", (times.size, 3)) * UNITS_M[unit]
    velocities = None
    if r.get(f"{element}.velocities", None) is not None:
        velocities = r.array(f"{element}.velocities", (times.size, 3)) * UNITS_M[unit]
    return StateTable(times, positions, velocities)


def _length_unit(r: _Reader, element: str) -> str:
    """The unit of a length element (default km); usgscsm ignores it and always reads km, so another is noted."""
    unit = r.text(element, DEFAULT_POSITION_UNIT).lower()
    if unit not in UNITS_M:
        raise r.fail(element, f"one of {', '.join(UNITS_M)}, got {unit!r}")
    if UNITS_M[unit] != UNITS_M[DEFAULT_POSITION_UNIT]:
        r.notes.append(f"{element} is {unit!r}: read so (usgscsm ignores the unit and reads km)")
    return unit


def _rotation_table(r: _Reader, element: str, center: float) -> RotationTable:
    times = _increasing(r, f"{element}.ephemeris_times", r.array(f"{element}.ephemeris_times", (None,)) - center)
    q = r.array(f"{element}.quaternions", (times.size, 4))
    norms = np.linalg.norm(q, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        raise r.fail(f"{element}.quaternions", "unit quaternions (w, x, y, z)")
    constant = r.array(f"{element}.constant_rotation", (9,), np.eye(3).ravel().tolist()).reshape(3, 3)
    if np.abs(constant @ constant.T - np.eye(3)).max() > 1e-6:
        raise r.fail(f"{element}.constant_rotation", "a rotation matrix (9 numbers, row by row)")
    av = None
    if r.get(f"{element}.angular_velocities", None) not in (None, []):
        av = r.array(f"{element}.angular_velocities", (times.size, 3))
    return RotationTable(times, q / norms[:, None], constant, av)


def _line_scan_rate(r: _Reader, center: float) -> LineScanRate:
    table = r.array("line_scan_rate", (None, 3))
    if np.any(np.diff(table[:, 0]) <= 0.0) or np.any(table[:, 2] <= 0.0):
        raise r.fail("line_scan_rate", "rows [start line, start time, line duration] with increasing start lines "
                                       "and positive durations")
    return LineScanRate(table[:, 0], table[:, 1], table[:, 2])


def _distortion(r: _Reader) -> Distortion:
    models = r.get("optical_distortion", {})
    if not isinstance(models, Mapping):
        raise r.fail("optical_distortion", "an object naming one model")
    if not models:
        r.notes.append("no optical_distortion: none applied")
        return Distortion("none", np.zeros(0))
    if len(models) != 1:
        raise r.fail("optical_distortion", f"one model, got {', '.join(models)}")
    (name,) = models
    if name == "transverse":
        x = r.array("optical_distortion.transverse.x", (None,))
        y = r.array("optical_distortion.transverse.y", (None,))
        if x.size > MONOMIALS or y.size > MONOMIALS:
            raise r.fail("optical_distortion.transverse", f"at most {MONOMIALS} coefficients per axis")
        c = np.zeros(2 * MONOMIALS)
        c[:x.size], c[MONOMIALS:MONOMIALS + y.size] = x, y
        return Distortion("transverse", c)
    if name == "kaguyalism":
        return _kaguyalism(r)
    if name not in COEFFICIENT_COUNTS:
        raise r.fail("optical_distortion", f"a known model ({', '.join(m for m in COEFFICIENT_COUNTS if m != 'none')}"
                                           f"), got {name!r}")
    element = f"optical_distortion.{name}.coefficients"
    value = r.get(element)
    if isinstance(value, int | float) and not isinstance(value, bool):
        r.notes.append(f"{element} is a scalar (usgscsm requires a list): read as [{value!r}]")
        value = [value]
    c = _numbers(r, element, value)
    if name == "radial" and c.size < 3:
        r.notes.append(f"{element} has {c.size} of 3 coefficients: the missing ones are 0")
        c = np.concatenate([c, np.zeros(3 - c.size)])
    if c.size != COEFFICIENT_COUNTS[name]:
        raise r.fail(element, f"{COEFFICIENT_COUNTS[name]} coefficient(s) for the {name} model, got {c.size}")
    return Distortion(name, c)


def _kaguyalism(r: _Reader) -> Distortion:
    axes = []
    for axis in ("x", "y"):
        terms = r.array(f"optical_distortion.kaguyalism.{axis}", (None,))
        if terms.size > KAGUYA_TERMS:
            raise r.fail(f"optical_distortion.kaguyalism.{axis}", f"at most {KAGUYA_TERMS} coefficients")
        axes.append(np.r_[r.number(f"optical_distortion.kaguyalism.boresight_{axis}"), terms,
                          np.zeros(KAGUYA_TERMS - terms.size)])
    return Distortion("kaguyalism", np.concatenate(axes))


def _numbers(r: _Reader, element: str, value: Any) -> np.ndarray:
    numbers = isinstance(value, list) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if not numbers or not value or not np.all(np.isfinite(value)):
        raise r.fail(element, "a list of numbers")
    return np.asarray(value, dtype=float)


def _camera(r: _Reader) -> CsmCamera:
    f2l, f2s = r.array("focal2pixel_lines", (3,)), r.array("focal2pixel_samples", (3,))
    if abs(f2l[1] * f2s[2] - f2l[2] * f2s[1]) == 0.0:
        raise r.fail("focal2pixel_lines", "with focal2pixel_samples an invertible transform")
    summing = [r.number(k) for k in ("detector_line_summing", "detector_sample_summing")]
    if min(summing) <= 0.0:
        raise r.fail("detector_line_summing", "positive summing factors")
    focal_length = r.number("focal_length_model.focal_length")
    if focal_length <= 0.0:
        raise r.fail("focal_length_model.focal_length", f"a positive focal length (mm), got {focal_length!r}")
    return CsmCamera(focal_length * ISD_FOCAL_UNIT_M, r.number("detector_center.line"),
                     r.number("detector_center.sample"), r.number("starting_detector_line", 0.0),
                     r.number("starting_detector_sample", 0.0), summing[0], summing[1], f2l, f2s, _distortion(r))


def _radii(r: _Reader) -> tuple[float, float]:
    unit = _length_unit(r, "radii.unit")
    a, b = r.number("radii.semimajor") * UNITS_M[unit], r.number("radii.semiminor", r.number("radii.semimajor")) \
        * UNITS_M[unit]
    if not 0.0 < b <= a:
        raise r.fail("radii", f"0 < semiminor <= semimajor, got {a!r} and {b!r} m")
    return a, b


def _body_naif_id(naif: Mapping[str, Any]) -> int | None:
    for key in naif:
        if key.startswith("BODY") and key.endswith("_RADII") and key[4:-6].isdigit():
            return int(key[4:-6])
    return None


def _height_range(r: _Reader) -> tuple[float, float]:
    unit = r.text("reference_height.unit", "m").lower()
    scale = UNITS_M.get(unit)
    if scale is None:
        raise r.fail("reference_height.unit", f"one of {', '.join(UNITS_M)}, got {unit!r}")
    return (r.number("reference_height.minheight", 0.0) * scale, r.number("reference_height.maxheight", 0.0) * scale)


def parse_csm_isd(isd: Mapping[str, Any], path: str | PathLike[str] = "<isd>") -> CsmIsd:
    """A :class:`CsmIsd` from the parsed JSON object of a line-scan ISD (``path`` names it in messages)."""
    r = _Reader(str(path), isd)
    if not isinstance(isd, Mapping):
        raise InputError("expected a JSON object (a CSM ISD)", str(path))
    name = r.text("name_model")
    if name != LINE_SCANNER:
        raise r.fail("name_model", f"{LINE_SCANNER!r} (a line scanner), got {name!r}")
    center = r.number("center_ephemeris_time")
    camera = _camera(r)
    position = _state_table(r, "instrument_position", center)
    pointing = _rotation_table(r, "instrument_pointing", center)
    body = _rotation_table(r, "body_rotation", center)
    semi_major, semi_minor = _radii(r)
    samples = int(r.number("image_samples"))
    naif = r.get("naif_keywords", {})
    sign = boresight_sign(camera, DirectTrajectory(position, pointing, body), 0.0, samples / 2.0)
    camera = replace(camera, boresight_sign=sign)
    return CsmIsd(str(path), r.text("name_platform"), r.text("name_sensor"), r.text("image_identifier"),
                  int(r.number("image_lines")), samples, center, r.number("starting_ephemeris_time"),
                  _line_scan_rate(r, center), camera, position, pointing, body, semi_major, semi_minor,
                  _body_naif_id(naif) if isinstance(naif, Mapping) else None, _height_range(r),
                  None if r.get("sun_position", None) is None else _state_table(r, "sun_position", center),
                  dict(naif) if isinstance(naif, Mapping) else {}, tuple(r.notes))


def read_csm_isd(path: str | PathLike[str]) -> CsmIsd:
    """Read a CSM line-scan ISD (JSON) into a :class:`CsmIsd`.

    Raises
    ------
    InputError
        The file cannot be read, is not JSON, is not a line-scan ISD, or an element is missing or malformed
        (the message names the file and the element).
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read the ISD: {e}", str(path)) from None
    try:
        isd = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"not JSON (line {e.lineno}, column {e.colno}: {e.msg})", str(path)) from None
    return parse_csm_isd(isd, path)


__all__ = ["LINE_SCANNER", "CsmIsd", "parse_csm_isd", "read_csm_isd"]
