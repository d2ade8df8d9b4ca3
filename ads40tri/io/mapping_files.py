"""Files in the mapping CRS and in geographic terms (the ``mapping`` section of ``block.json``).

A block that names a mapping CRS (see :mod:`ads40tri.geometry.frames`) may give

- trajectories as ``time_s, lat_deg, lon_deg, h_m, roll_deg, pitch_deg,
  heading_deg``: GPS antenna latitude, longitude (degrees) and ellipsoidal
  height (metres) on the CRS's datum, IMU roll, pitch and heading (degrees)
  in the local-level frame of each sample (``NED`` or ``ENU``, stated in
  ``mapping.local_level``);
- control points in the mapping CRS (``mapping.control = "mapping"``):
  ``x, y, z`` easting/longitude, northing/latitude and ellipsoidal height in
  the CRS's units; the sigmas ``sx, sy, sz`` stay metres, east, north, up.

Everything is converted to the block's local frame on reading, and back on
writing. A results folder of such a block also holds ``mapping.json`` (the
CRS and origin), ``points_mapping.csv`` (the adjusted points in the mapping
CRS) and ``geographic_orientation_<strip>.csv`` (every line's projection
centre in latitude, longitude, height and its attitude in roll, pitch,
heading against the line's local-level frame).

Horizontal and vertical control points are converted with all three given
coordinates: over 50 km the earth's curvature couples them by about 8 mm
per metre of error in the coordinates they do not observe.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeGuard

import numpy as np

from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.frames import (
    FrameSettings,
    LocalFrame,
    block_centre,
    body_angles,
    frame_ellipsoid,
    level_R_body,
    local_frame,
)
from ads40tri.geometry.geodesy import Ellipsoid, ecef_to_geodetic
from ads40tri.io.problem_log import ProblemLog, increasing_rows, keep_rows, readable_rows, report_rows
from ads40tri.io.tables import FLOAT64, read_header, read_table, write_table
from ads40tri.io.trajectory_sigmas import quality_columns
from ads40tri.model.trajectory import Trajectory
from ads40tri.settings import TrajectoryInterpolation

if TYPE_CHECKING:
    from ads40tri.model.block import Block
    from ads40tri.report.results import Results

SECTION = "mapping"  # the key of block.json
GEOGRAPHIC_COLUMNS = ("time_s", "lat_deg", "lon_deg", "h_m", "roll_deg", "pitch_deg", "heading_deg")
ANGLE_FORMAT = "%.10f"  # degrees: about 2e-12 rad
LATLON_FORMAT = "%.11f"  # degrees: about 1 micrometre
METRE_FORMAT = "%.6f"  # metres: 1 micrometre
MAPPING_FILE = "mapping.json"
POINTS_FILE = "points_mapping.csv"
ORIENTATION_PREFIX = "geographic_orientation_"
ECEF_POSITION = ("ecef_x_m", "ecef_y_m", "ecef_z_m")  # the position columns of an ECEF trajectory file


# ---------------------------------------------------------------- block.json


def frame_settings_from_json(section: object, path: Path) -> FrameSettings:
    """:class:`FrameSettings` from the ``mapping`` section of ``block.json``.

    Raises
    ------
    SettingsError
        Naming the key, what it holds and what was expected.
    """
    if not isinstance(section, dict):
        raise SettingsError(f"{SECTION} must be an object, got {section!r}", path)
    kinds: dict[str, type | str] = {"crs": str, "heights": str, "origin": "origin", "local_level": str, "control": str,
                                    "local_level_rotation": bool, "allow_outside_area": bool}
    unknown = sorted(set(section) - set(kinds))
    if unknown:
        raise SettingsError(f"{SECTION}: unknown key {unknown[0]!r}; valid: {', '.join(kinds)}", path)
    if "crs" not in section:
        raise SettingsError(f"{SECTION}: missing key 'crs' (an EPSG code such as EPSG:4937, or WKT)", path)
    values = {k: _checked(section[k], kind, f"{SECTION}.{k}", path) for k, kind in kinds.items() if k in section}
    try:
        return FrameSettings(**values)
    except SettingsError as exc:
        raise SettingsError(f"{SECTION}.{exc.detail}", path) from None


def _checked(value: Any, kind: type | str, name: str, path: Path) -> Any:
    """A JSON ``value`` of the setting ``name``, checked to be of ``kind`` (a type, or ``"origin"``)."""
    if kind == "origin":
        if value == "centre":
            return ()
        ok = isinstance(value, list) and len(value) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok:
            raise SettingsError(f"{name} must be \"centre\" or [lat_deg, lon_deg, h_m], got {value!r}", path)
        return tuple(value)
    assert isinstance(kind, type)  # every other kind is a type
    if not isinstance(value, kind) or (kind is str and isinstance(value, bool)):
        need = {str: "a string", bool: "true or false"}[kind]
        raise SettingsError(f"{name} must be {need}, got {value!r}", path)
    return value


def read_frame(data: dict, path: Path, trajectory_files: Callable[[], list[Path]]) -> LocalFrame | None:
    """The local frame a ``block.json`` names (None for a block in a local Cartesian frame).

    Parameters
    ----------
    data : dict
        The parsed ``block.json``.
    path : pathlib.Path
        ``block.json`` itself, for messages.
    trajectory_files : callable
        ``() -> list of pathlib.Path``: the strips' trajectory files, read
        for the block's centre when the section gives no origin.
    """
    if not isinstance(data, dict) or SECTION not in data:
        return None
    settings = frame_settings_from_json(data[SECTION], path)
    centre = None if settings.origin else _centre_of(trajectory_files(), frame_ellipsoid(settings, SECTION))
    try:
        return local_frame(settings, centre, SECTION)
    except InputError as exc:
        raise type(exc)(exc.detail, path if exc.path is None else exc.path, exc.row) from None


def _centre_of(files: Iterable[Path], ellipsoid: Ellipsoid) -> tuple[float, float, float] | None:
    """The block's centre from the geographic and ECEF trajectories among ``files`` (None if there are none)."""
    lat, lon = [], []
    for f in files:
        header = read_header(f) if f.is_file() else []
        if "lat_deg" in header:
            cols = read_table(f, {"lat_deg": float, "lon_deg": float})
            lat.append(cols["lat_deg"])
            lon.append(cols["lon_deg"])
        elif all(c in header for c in ECEF_POSITION):
            cols = read_table(f, dict.fromkeys(ECEF_POSITION, float))
            la, lo, _ = ecef_to_geodetic(np.column_stack([cols[c] for c in ECEF_POSITION]), ellipsoid)
            lat.append(la)
            lon.append(lo)
    if not lat:
        return None
    return block_centre(np.concatenate(lat), np.concatenate(lon))


def frame_to_json(frame: LocalFrame) -> dict:
    """The ``mapping`` section of ``block.json`` (the origin always written out)."""
    out = asdict(frame.settings)
    out["origin"] = [float(v) for v in frame.origin]
    return out


# ---------------------------------------------------------------- trajectories


def is_geographic(header: list) -> bool:
    """True if a trajectory file's header has the geographic columns' marker (``lat_deg``)."""
    return "lat_deg" in header


def read_geographic_trajectory(path: Path, frame: LocalFrame | None, interpolation: TrajectoryInterpolation | None = None,
                               log: ProblemLog | None = None) -> Trajectory:
    """Read a geographic trajectory file into the block's local frame, interpolated by ``interpolation``.

    With a log, the rows with a value that is not a number and the times
    that do not increase are logged (every one) and left out, and the file
    is noted as read in part.

    Raises
    ------
    InputError
        No ``mapping`` section, a missing column, a value that is not a
        number, a latitude beyond 90 degrees, a sample outside the CRS's area
        of use, or times that do not increase.
    """
    if frame is None:
        raise InputError(f"the trajectory is geographic ({', '.join(GEOGRAPHIC_COLUMNS[1:4])}), so block.json needs "
                         f"a {SECTION!r} section naming the CRS, e.g. {{\"crs\": \"EPSG:4937\"}}", path)
    cols = read_table(path, dict.fromkeys(GEOGRAPHIC_COLUMNS, float), log=log)
    if log is not None:
        cols = _readable_samples(cols, path, log)
    rows = cols["_row"]
    lat, lon, h = cols["lat_deg"], cols["lon_deg"], cols["h_m"]
    _check_latitudes(lat, lon, path, rows)
    _check_swapped(frame, lat, lon, path, rows)
    frame.check_area(lat, lon, "the trajectory sample", path, rows)
    t = cols["time_s"]
    if t.size < 2:
        raise InputError(f"a trajectory needs at least two samples, got {t.size}", path)
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(f"times must increase strictly; time {float(t[i])!r} does not follow {float(t[i - 1])!r}",
                         path, int(rows[i]))
    antenna = frame.geographic_to_local(lat, lon, h)
    _check_finite(antenna, path, rows, "latitude, longitude, height")
    level = level_R_body(cols["roll_deg"], cols["pitch_deg"], cols["heading_deg"], frame.settings.local_level)
    return Trajectory(t, antenna, frame.level_to_local_attitude(lat, lon, level), str(path), None,
                      interpolation or TrajectoryInterpolation())


def _readable_samples(cols: dict[str, np.ndarray], path: Path, log: ProblemLog) -> dict[str, np.ndarray]:
    """The samples of a geographic file without the rows that could not be read and those whose time does not
    increase (each logged)."""
    read = readable_rows(dict(cols), log)
    t, rows = read["time_s"], read["_row"]
    report_rows(log, np.nonzero(np.diff(t) <= 0)[0] + 1, lambda i: InputError(
        f"times must increase strictly; time {float(t[i])!r} does not follow {float(t[i - 1])!r}", path, int(rows[i])))
    keep = increasing_rows(t)
    if read["_row"].size < cols["_row"].size or not keep.all():
        log.files.add(str(path))
    return keep_rows(read, keep)


def _check_swapped(frame: LocalFrame, lat: np.ndarray, lon: np.ndarray, path: Path, rows: np.ndarray) -> None:
    """Refuse latitudes and longitudes that lie outside the CRS's area of use and inside it exchanged."""
    outside = frame.outside_area(lat, lon)
    if not outside.any() or frame.settings.allow_outside_area or np.any(np.abs(lon) > 90.0):
        return
    if not frame.outside_area(lon, lat).any():
        i = int(np.argmax(outside))
        raise InputError(f"latitude {lat[i]!r}, longitude {lon[i]!r} lie outside the area of use of the CRS "
                         f"({frame.area_text()}) and inside it with latitude and longitude exchanged: lat_deg and "
                         "lon_deg are probably swapped; expected lat_deg, then lon_deg", path, int(rows[i]))


def _check_latitudes(lat: np.ndarray, lon: np.ndarray, path: Path, rows: np.ndarray) -> None:
    bad = np.nonzero((np.abs(lat) > 90.0) | (np.abs(lon) > 360.0))[0]
    if bad.size:
        i = int(bad[0])
        raise InputError(f"latitude {lat[i]!r}, longitude {lon[i]!r}: expected |latitude| <= 90 and "
                         "|longitude| <= 360 degrees", path, int(rows[i]))


def _check_finite(xyz: np.ndarray, path: Path, rows: np.ndarray, what: str) -> None:
    bad = np.nonzero(~np.all(np.isfinite(xyz), axis=-1))[0]
    if bad.size:
        raise InputError(f"the {what} cannot be converted to the local frame; expected coordinates valid in "
                         "the CRS", path, int(rows[bad[0]]))


def write_geographic_trajectory(path: Path, trajectory: Trajectory, frame: LocalFrame) -> None:
    """Write a trajectory in geographic terms (the inverse of :func:`read_geographic_trajectory`)."""
    lat, lon, h = frame.local_to_geographic(trajectory.antenna_m)
    level = frame.local_to_level_attitude(trajectory.antenna_m, trajectory.world_R_imu)
    rph = body_angles(level, frame.settings.local_level)
    extra, extra_formats = quality_columns(trajectory)  # sigmas per sample, GPS outages
    write_table(path, {"time_s": trajectory.time_s, "lat_deg": lat, "lon_deg": lon, "h_m": h,
                       "roll_deg": rph[:, 0], "pitch_deg": rph[:, 1], "heading_deg": rph[:, 2], **extra},
                {"time_s": FLOAT64, "lat_deg": LATLON_FORMAT, "lon_deg": LATLON_FORMAT, "h_m": METRE_FORMAT,
                 "roll_deg": ANGLE_FORMAT, "pitch_deg": ANGLE_FORMAT, "heading_deg": ANGLE_FORMAT, **extra_formats})


# ---------------------------------------------------------------- control points


def control_in_mapping(frame: LocalFrame | None) -> TypeGuard[LocalFrame]:
    """True if ``control_points.csv`` holds mapping-CRS coordinates."""
    return frame is not None and frame.settings.control == "mapping"


def control_to_local(frame: LocalFrame, xyz: np.ndarray, point_ids: np.ndarray, path: Path,
                     rows: np.ndarray) -> np.ndarray:
    """Control coordinates in the mapping CRS (C, 3) -> local frame (C, 3), metres.

    Raises
    ------
    InputError
        Naming the row of a point that cannot be converted or lies outside
        the CRS's area of use.
    """
    lat, lon, h = frame.mapping_to_geographic(xyz)
    bad = np.nonzero(~(np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)))[0]
    if bad.size:
        i = int(bad[0])
        raise InputError(f"point {point_ids[i]}: x, y, z {list(map(float, xyz[i]))} cannot be converted from "
                         f"{frame.label}; expected {axes_text(frame)}", path, int(rows[i]))
    outside = np.nonzero(frame.outside_area(lat, lon))[0]
    if outside.size:
        first = slice(outside[0], outside[0] + 1)
        frame.check_area(lat[first], lon[first], f"point {point_ids[outside[0]]}", path, rows[first])
    local = frame.geographic_to_local(lat, lon, h)
    _check_finite(local, path, rows, "point")
    return local


def control_to_mapping(frame: LocalFrame, xyz: np.ndarray) -> np.ndarray:
    """Local-frame coordinates (C, 3) -> the mapping CRS (C, 3)."""
    return frame.local_to_mapping(xyz)


def axes_text(frame: LocalFrame) -> str:
    """What ``x, y, z`` mean in the mapping CRS, for messages and files."""
    unit = frame.crs.axis_info[0].unit_name
    if frame.is_geocentric:
        return "x, y, z geocentric (ECEF) X, Y, Z (metres)"
    if frame.crs.is_geographic:
        return "x longitude, y latitude (degrees), z ellipsoidal height (metres)"
    return f"x easting, y northing ({unit}), z ellipsoidal height ({frame.crs.axis_info[2].unit_name})"


def mapping_format(frame: LocalFrame) -> str:
    """The number format of mapping-CRS x and y (degrees need more digits)."""
    return LATLON_FORMAT if frame.crs.is_geographic else "%.4f"


# ---------------------------------------------------------------- results


def write_mapping_results(results: Results, folder: Path, orientation_step: int = 1) -> None:
    """Write ``mapping.json``, ``points_mapping.csv`` and ``geographic_orientation_<strip>.csv``.

    Parameters
    ----------
    results : ads40tri.report.results.Results
        An adjusted block that names a mapping CRS.
    folder : pathlib.Path
        The (temporary) results folder being written.
    orientation_step : int
        Every n-th Level 0 line, as for ``orientation_<strip>.csv``.

    Raises
    ------
    ValueError
        If the block names no mapping CRS.
    """
    prob, state = results.problem, results.solution.state
    block, frame = prob.block, prob.block.frame
    if frame is None:
        raise ValueError("the block names no mapping CRS; there are no mapping results to write")
    (folder / MAPPING_FILE).write_text(json.dumps(_mapping_json(frame), indent=2) + "\n", encoding="utf-8")
    xyz = frame.local_to_mapping(state.points_m)
    sig = results.point_sigmas()
    fmt = mapping_format(frame)
    write_table(folder / POINTS_FILE,
                {"point_id": block.point_ids, "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                 "sx": sig[:, 0], "sy": sig[:, 1], "sz": sig[:, 2], "kind": results.point_kinds()},
                {"x": fmt, "y": fmt, "z": "%.4f", "sx": METRE_FORMAT, "sy": METRE_FORMAT, "sz": METRE_FORMAT})
    for i, st in enumerate(block.strips):
        rows, t, rot, centre, extra = results.line_orientation(i, orientation_step)
        write_table(folder / f"{ORIENTATION_PREFIX}{st.name}.csv",
                    {"strip": np.full(rows.size, st.name, dtype=object), "row": rows, "time_s": t,
                     **_geographic_pose(frame, centre, rot), "extrapolated": np.where(extra, "true", "false")},
                    {"time_s": FLOAT64, "lat_deg": LATLON_FORMAT, "lon_deg": LATLON_FORMAT, "h_m": "%.4f",
                     "roll_deg": "%.8f", "pitch_deg": "%.8f", "heading_deg": "%.8f"})


def _geographic_pose(frame: LocalFrame, centre: np.ndarray, local_R_sensor: np.ndarray) -> dict:
    lat, lon, h = frame.local_to_geographic(centre)
    rph = body_angles(frame.local_to_level_attitude(centre, local_R_sensor), frame.settings.local_level)
    return {"lat_deg": lat, "lon_deg": lon, "h_m": h, "roll_deg": rph[:, 0], "pitch_deg": rph[:, 1],
            "heading_deg": rph[:, 2]}


def _mapping_json(frame: LocalFrame) -> dict:
    return {"crs": frame.settings.crs, "crs_name": frame.crs.name, "wkt": frame.crs.to_wkt(),
            "origin_lat_lon_h": [float(v) for v in frame.origin], "local_level": frame.settings.local_level,
            "local_level_rotation": frame.settings.local_level_rotation,
            POINTS_FILE: axes_text(frame) + "; sx, sy, sz metres (local east, north, up)",
            f"{ORIENTATION_PREFIX}<strip>.csv": "projection centre lat_deg, lon_deg, h_m (ellipsoidal); sensor "
                                                 f"roll, pitch, heading in degrees against the {frame.settings.local_level} "
                                                 "local-level frame of each line"}


def with_frame_settings(frame: LocalFrame, **changes: Any) -> LocalFrame:
    """The same frame with some :class:`FrameSettings` replaced (e.g. a diagnostic switch)."""
    return local_frame(replace(frame.settings, **changes))


def ignore_local_level_rotation(block: Block) -> Block:
    """DIAGNOSTIC: the block as read with ``mapping.local_level_rotation = false``.

    Every IMU attitude is taken as given against the local frame instead of
    its sample's own local-level frame: the classic error this module
    exists to avoid (about 0.45 degrees at 50 km from the origin). Use it
    only to show what the rotation is worth.

    Raises
    ------
    ValueError
        If the block names no mapping CRS (it has no local-level frames).
    """
    frame = block.frame
    if frame is None:
        raise ValueError("the block names no mapping CRS, so it has no local-level rotation to ignore")
    off = with_frame_settings(frame, local_level_rotation=False)
    strips = []
    for st in block.strips:
        tr = st.trajectory
        level = frame.local_to_level_attitude(tr.antenna_m, tr.world_R_imu)
        strips.append(replace(st, trajectory=replace(tr, world_R_imu=level)))  # keeps velocities and interpolation
    return replace(block, strips=tuple(strips), frame=off)


__all__ = ["ANGLE_FORMAT", "GEOGRAPHIC_COLUMNS", "LATLON_FORMAT", "MAPPING_FILE", "METRE_FORMAT",
           "ORIENTATION_PREFIX", "POINTS_FILE", "SECTION", "axes_text", "control_in_mapping", "control_to_local",
           "control_to_mapping", "frame_settings_from_json", "frame_to_json", "ignore_local_level_rotation",
           "is_geographic", "mapping_format", "read_frame", "read_geographic_trajectory", "with_frame_settings",
           "write_geographic_trajectory", "write_mapping_results"]
