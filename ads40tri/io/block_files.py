"""Reading and writing block folders (format version 1).

A block folder holds ``block.json``, ``trajectory_<strip>.csv`` per strip,
``image_points.csv`` and ``control_points.csv`` (optional), and, for a
simulated block, a ``truth/`` folder that the adjustment never reads.
``docs/file-formats.md`` documents every field; :data:`FORMAT_VERSION` is
written to and checked in ``block.json``.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import MISSING, asdict, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ads40tri.errors import InputError, SettingsError
from ads40tri.io import block_cameras, mapping_files
from ads40tri.io.block_points import CONTROL_POINTS, IMAGE_POINTS, point_tables, read_control, read_observations
from ads40tri.io.problem_log import ProblemLog, attempt
from ads40tri.io.tables import FLOAT64, read_header, read_table, read_text, write_table
from ads40tri.io.trajectory_files import ECEF, check_increasing, read_trajectory, write_ecef_trajectory, write_trajectory
from ads40tri.model.block import Block, Calibration, Strip
from ads40tri.model.camera import Camera, CcdLine
from ads40tri.settings import (
    AdjustmentSettings,
    BlockSettings,
    FixSpacing,
    GpsImuErrors,
    ModelSwitches,
    QualitySettings,
    StochasticModel,
    TrajectoryInterpolation,
    settings_from_dict,
)

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

    from ads40tri.geometry.frames import LocalFrame

SAFE_NAME = re.compile(r"[A-Za-z0-9_.-]+")  # strip names become parts of file names
FORMAT_VERSION = 1
BLOCK_FILE = "block.json"
CALIBRATION_TABLE = "camera_table.csv"
LOOK_COLUMNS = ("dx", "dy", "dz")  # look directions in the sensor frame, read instead of x_m, y_m
MAX_WHOLE_NUMBER = 2**53  # larger whole numbers in block.json are refused (they do not fit a float exactly)
SETTING_SECTIONS = (("stochastic", StochasticModel), ("fix_spacing", FixSpacing), ("switches", ModelSwitches),
                    ("adjustment", AdjustmentSettings), ("quality", QualitySettings), ("gps_imu_errors", GpsImuErrors))


def _is_number(value: object) -> bool:
    """True for a finite JSON number (not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        return False


def _get(data: object, key: str, where: str, path: Path, kind: type | None = None) -> Any:
    if not isinstance(data, dict):
        raise InputError(f"{where} must be an object, got {data!r}", path)
    if key not in data:
        raise InputError(f"{where}: missing key {key!r}", path)
    value = data[key]
    if kind is float:
        if not _is_number(value):
            raise InputError(f"{where}.{key} must be a finite number, got {value!r}", path)
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where}.{key} must be a whole number, got {value!r}", path)
        if abs(value) > MAX_WHOLE_NUMBER:
            raise InputError(f"{where}.{key} is too large (more than {MAX_WHOLE_NUMBER})", path)
        return value
    if kind is str and not (isinstance(value, str) and value):
        raise InputError(f"{where}.{key} must be a non-empty string, got {value!r}", path)
    if kind is list and not isinstance(value, list):
        raise InputError(f"{where}.{key} must be a list, got {value!r}", path)
    return value


def _optional(data: object, key: str, where: str, path: Path, kind: type | None, default: Any) -> Any:
    """Like :func:`_get`, but ``default`` where the key is absent."""
    return _get(data, key, where, path, kind) if isinstance(data, dict) and key in data else default


def _vector3(data: object, key: str, where: str, path: Path) -> np.ndarray:
    value = _get(data, key, where, path)
    if not (isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value)):
        raise InputError(f"{where}.{key} must be a list of 3 finite numbers, got {value!r}", path)
    return np.array(value, dtype=float)


def read_camera(data: dict, folder: Path, path: Path) -> Camera:
    """The camera of a block file's content ``data``: inline, or a camera file of its own.

    Parameters
    ----------
    data : dict
        The parsed ``block.json`` (or camera file); its ``"camera"`` is a
        camera description or the name of a camera file beside it.
    folder : pathlib.Path
        The folder that names in ``data`` are relative to.
    path : pathlib.Path
        The file ``data`` came from (named in errors).
    """
    if isinstance(data.get("camera"), str):  # a camera file of its own (e.g. an adjusted camera)
        cam_path = folder / data["camera"]
        if not cam_path.is_file():
            raise InputError(f"camera file {data['camera']!r} does not exist (block.json names it as the camera)", path)
        try:
            inner = json.loads(cam_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"not valid JSON: {exc}", cam_path) from None
        if not isinstance(inner, dict) or not isinstance(inner.get("camera"), dict):
            raise InputError('expected an object with a "camera" section', cam_path)
        return read_camera(inner, cam_path.parent, cam_path)
    cam = _get(data, "camera", "block", path)
    f = _get(cam, "focal_length_m", "camera", path, float)
    pitch = _get(cam, "pixel_pitch_m", "camera", path, float)
    if f <= 0 or pitch <= 0:
        raise InputError("camera.focal_length_m and camera.pixel_pitch_m must be positive", path)
    tables = {}
    if "calibration_table" in cam:
        tables = _calibration_table(folder / _get(cam, "calibration_table", "camera", path, str), f)
    lines = []
    for i, ln in enumerate(_get(cam, "lines", "camera", path, list)):
        where = f"camera.lines[{i}]"
        name = _get(ln, "name", where, path, str)
        pixels = _get(ln, "pixels", where, path, int)
        if pixels < 2:
            raise InputError(f"{where}.pixels must be at least 2", path)
        if "x_m" in ln:
            x = _get(ln, "x_m", where, path, float)
        else:
            x = f * math.tan(math.radians(_get(ln, "view_angle_deg", where, path, float)))
        first_col = _optional(ln, "first_col", where, path, int, 0)
        pc = _optional(ln, "principal_col", where, path, float, first_col + (pixels - 1) / 2.0)
        stagger = _optional(ln, "stagger_px", where, path, float, 0.0)
        tc, tx, ty = tables.get(name, (None, None, None))
        lines.append(CcdLine(name, x, pixels, pc, stagger, tc, tx, ty, first_col))
    if not lines:  # one line is a camera (a single-line scanner); none is not
        raise InputError("camera.lines is empty: a camera needs at least one CCD line", path)
    unknown = sorted(set(tables) - {ln.name for ln in lines})
    if unknown:
        raise InputError(f"calibration table names CCD line {unknown[0]!r}, which the camera does not have", path)
    try:
        return Camera(f, pitch, tuple(lines))
    except InputError as exc:
        raise InputError(exc.detail, path) from None


def _calibration_table(path: Path, focal_length_m: float) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per-line tables ``(cols, x_m, y_m)`` of a ``camera_table.csv``: focal-plane positions or look directions.

    Look directions ``dx, dy, dz`` (sensor frame, any length, ``dz < 0``:
    the lens looks down ``-z``) are taken to the focal plane of the focal
    length, ``x = -f dx / dz``, ``y = -f dy / dz``: the same rays, and
    linear interpolation between columns is then linear in the tangents of
    the look angles.
    """
    header = read_header(path)
    looks = all(c in header for c in LOOK_COLUMNS)
    if looks:
        cols = read_table(path, {"line": str, "col": float, **dict.fromkeys(LOOK_COLUMNS, float)})
        d = np.column_stack([cols[c] for c in LOOK_COLUMNS])
        bad = np.nonzero(~(d[:, 2] < -1e-6 * np.linalg.norm(d, axis=1)))[0]
        if bad.size:
            raise InputError(f"look direction {list(map(float, d[bad[0]]))} does not look down the lens axis; "
                             "expected dz < 0 (sensor frame: x forward, y left, z up)", path, int(cols["_row"][bad[0]]))
        cols["x_m"], cols["y_m"] = -focal_length_m * d[:, 0] / d[:, 2], -focal_length_m * d[:, 1] / d[:, 2]
    else:
        cols = read_table(path, {"line": str, "col": float, "x_m": float, "y_m": float})
    out = {}
    for name in dict.fromkeys(cols["line"]):
        sel = cols["line"] == name
        order = np.argsort(cols["col"][sel])
        c = cols["col"][sel][order]
        if c.size < 2 or np.any(np.diff(c) <= 0):
            raise InputError(f"CCD line {name!r} needs at least two distinct columns", path)
        out[name] = (c, cols["x_m"][sel][order], cols["y_m"][sel][order])
    return out


def _trajectory_files(data: dict, folder: Path, path: Path) -> list[Path]:
    """The trajectory file of every strip in ``block.json``."""
    strips = _get(data, "strips", "block", path, list)
    return [folder / _optional(st, "trajectory", f"strips[{i}]", path, str,
                               f"trajectory_{_get(st, 'name', f'strips[{i}]', path, str)}.csv")
            for i, st in enumerate(strips)]


def _strips(data: dict, folder: Path, path: Path, frame: LocalFrame | None = None,
            cameras: tuple = ("camera",), log: ProblemLog | None = None) -> tuple[Strip, ...] | None:
    """The strips of ``block.json`` with their trajectories; with a log, every strip is read even after one
    failed, and None comes back if one could not be read (its name, if known, noted in the log)."""
    entries = _get(data, "strips", "block", path, list)
    strips, complete = [], True
    for i, st in enumerate(entries):
        strip = attempt(log, _strip, st, f"strips[{i}]", folder, path, frame, cameras, log)
        if strip is not None:
            strips.append(strip)
        elif log is not None and isinstance(st, dict) and isinstance(st.get("name"), str):
            log.strips.add(st["name"])  # the block is read without it, and without its observations
            log.lost_strips.add(st["name"])
        else:
            complete = False
    if not entries:
        raise InputError("block.strips is empty", path)
    if not (complete and strips):
        return None
    names = [s.name for s in strips]
    if len(set(names)) != len(names):
        raise InputError(f"strip names must be unique, got {names}", path)
    return tuple(strips)


def _strip(st: dict, where: str, folder: Path, path: Path, frame: LocalFrame | None, cameras: tuple,
           log: ProblemLog | None) -> Strip | None:
    """One strip entry and its files (with a log: all of them read, None if one could not be)."""
    name = _get(st, "name", where, path, str)
    if not SAFE_NAME.fullmatch(name):
        raise InputError(f"{where}.name {name!r}: a strip name names files too; use letters, digits, "
                         "'_', '-' and '.'", path)
    head = attempt(log, _strip_timing, st, where, path)
    traj = attempt(log, read_trajectory, folder / _optional(st, "trajectory", where, path, str, f"trajectory_{name}.csv"),
                   frame, None if head is None else head.interpolation, log)
    line_times = None
    if "line_times" in st and head is not None:
        line_times = attempt(log, _line_times, folder / _get(st, "line_times", where, path, str), head.n_rows,
                             head.first_row, log)
    kind = attempt(log, block_cameras.trajectory_kind, st, where, path)
    camera = attempt(log, block_cameras.strip_camera_index, st, where, path, cameras)
    if head is None or traj is None or kind is None or camera is None or ("line_times" in st and line_times is None):
        return None
    if kind != traj.kind:  # the samples are the projection centre itself
        traj = replace(traj, kind=kind)
    return Strip(name, head.epoch_s, head.first_line_time_s, head.line_period_s, head.n_rows, traj, line_times,
                 head.first_row, camera_index=camera)


class _Timing(NamedTuple):
    """The timing entries of a strip in ``block.json`` (see :class:`ads40tri.model.block.Strip`)."""

    line_period_s: float
    n_rows: int
    first_row: int
    epoch_s: float
    first_line_time_s: float
    interpolation: TrajectoryInterpolation


def _strip_timing(st: dict, where: str, path: Path) -> _Timing:
    """The line period, rows, times and interpolation of a strip entry."""
    period = _get(st, "line_period_s", where, path, float)
    n_rows = _get(st, "n_rows", where, path, int)
    if period <= 0 or n_rows < 1:
        raise InputError(f"{where}: line_period_s must be positive and n_rows at least 1", path)
    epoch = _optional(st, "epoch_s", where, path, float, 0.0)
    first = _optional(st, "first_line_time_s", where, path, float, 0.0)
    first_row = _optional(st, "first_row", where, path, int, 0)
    return _Timing(period, n_rows, first_row, epoch, first, _interpolation(st, where, path))


def _interpolation(strip: dict, where: str, path: Path) -> TrajectoryInterpolation:
    """The ``interpolation`` entry of a strip (absent: linear positions, slerp attitudes)."""
    data = strip.get("interpolation")
    if data is None:
        return TrajectoryInterpolation()
    name = f"{where}.interpolation"
    if not isinstance(data, dict):
        raise SettingsError(f"{name} must be an object such as {{\"position\": \"lagrange\", \"order\": 8, "
                            f"\"attitude\": \"cubic\"}}, got {data!r}", path)
    for key in ("position", "attitude"):
        if key in data and not isinstance(data[key], str):
            raise SettingsError(f"{name}.{key} must be a string, got {data[key]!r}", path)
    try:
        return settings_from_dict(TrajectoryInterpolation, data, name)
    except SettingsError as exc:
        raise SettingsError(exc.detail if exc.detail.startswith(name) else f"{name}: {exc.detail}", path) from None


def _line_times(path: Path, n_rows: int, first_row: int = 0, log: ProblemLog | None = None) -> np.ndarray | None:
    """The per-row time table of a strip: rows ``first_row .. first_row + n_rows - 1`` in order, increasing times
    (with a log: every bad value logged, and None if there is one)."""
    cols = read_table(path, {"row": int, "time_s": float}, log=log)
    if log is not None and cols.pop("_bad", np.zeros(0, dtype=bool)).any():
        return None  # the rows are not checked: those left out would make gaps
    rows, t, where = cols["row"], cols["time_s"], cols["_row"]
    last = first_row + n_rows - 1
    wrong = np.nonzero(rows != first_row + np.arange(rows.size))[0]
    if wrong.size:
        i = int(wrong[0])
        raise InputError(f"row {int(rows[i])} where row {first_row + i} was expected; rows must be {first_row} .. "
                         f"{last} in order", path, int(where[i]))
    if rows.size != n_rows:
        raise InputError(f"{rows.size} rows, expected {n_rows} (rows {first_row} .. {last}, the strip's n_rows)",
                         path)
    errors = len(log.errors) if log is not None else 0
    check_increasing(t, where, path, log)
    return t if log is None or len(log.errors) == errors else None


def _settings(data: dict, path: Path) -> BlockSettings:
    parts: dict[str, Any] = {}  # section name -> its settings (a different class each)
    for key, cls in SETTING_SECTIONS:
        section = data.get(key)
        if key == "gps_imu_errors" and isinstance(section, str):  # "gps_imu_errors": "gauss-markov", default taus
            section = {"model": section}
        _check_section(cls, section, key, path)
        try:
            parts[key] = settings_from_dict(cls, section, key)
        except (SettingsError, TypeError, ValueError) as exc:
            detail = exc.detail if isinstance(exc, InputError) else str(exc)
            raise SettingsError(detail if detail.startswith(key) else f"{key}: {detail}", path) from None
    return BlockSettings(**parts)


def _check_section(cls: type[DataclassInstance], section: object, where: str, path: Path) -> None:
    """Types of the known keys of a settings section (and positive sigmas in ``stochastic``)."""
    if section is None:
        return
    if not isinstance(section, dict):
        raise SettingsError(f"{where} must be an object, got {section!r}", path)
    for f in fields(cls):
        if f.name in section:
            if f.default is not MISSING:
                default = f.default
            else:
                assert f.default_factory is not MISSING  # every setting has a default
                default = f.default_factory()
            _check_setting(section[f.name], default, f"{where}.{f.name}", path, cls is StochasticModel)


def _check_setting(value: Any, default: object, name: str, path: Path, positive: bool) -> None:
    """One setting against the type of its default value."""
    if isinstance(default, bool):
        ok, need = isinstance(value, bool), "true or false"
    elif isinstance(default, tuple) and not default:  # a list of names, or one string of them ("a,b", "all")
        ok = isinstance(value, str) or (isinstance(value, list) and all(isinstance(v, str) for v in value))
        need = "a list of names"
    elif isinstance(default, tuple):
        ok = isinstance(value, list) and len(value) == len(default) and all(_is_number(v) for v in value)
        need = f"a list of {len(default)} finite numbers"
    elif isinstance(default, str):
        ok, need = isinstance(value, str), "a string"
    else:  # a number, or None for an optional number
        ok, need = _is_number(value) or (default is None and value is None), "a finite number"
    if ok and positive:
        ok, need = all(v > 0 for v in (value if isinstance(value, list) else [value])), "positive"
    if not ok:
        raise SettingsError(f"{name} must be {need}, got {value!r}", path)


def read_block(folder: str | os.PathLike[str]) -> Block:
    """Read a block folder.

    Raises
    ------
    InputError
        With the file, the row and what was expected, for the first problem
        (:func:`collect_block` finds them all).
    """
    block = _read(Path(folder), None)
    assert block is not None  # without a log, what cannot be read raises
    return block


def collect_block(folder: str | os.PathLike[str]) -> tuple[Block | None, ProblemLog]:
    """Read a block folder, every file even after another failed, and log every problem instead of raising.

    What needs a part that could not be read is not read: without the frame
    (the ``crs`` or ``mapping`` section) no trajectory or line-time file; a
    strip entry whose ``trajectory`` or ``line_times`` field is unreadable
    is left out, its camera entries not checked. Duplicate observations and
    control points are named at the first duplicate.

    Returns
    -------
    block : Block or None
        The block without the rows that could not be read, or None if a
        part it needs (``block.json``, a camera, a strip or its trajectory,
        the point tables) could not be read at all.
    log : ProblemLog
        Every problem in the order of reading, and what was left unread.
    """
    log = ProblemLog()
    return log.attempt(_read, Path(folder), log), log


def _read(folder: Path, log: ProblemLog | None) -> Block | None:
    """A block folder (see :func:`read_block`); with a log, None if a part of it could not be read."""
    path = folder / BLOCK_FILE
    data = attempt(log, _block_data, path)
    if data is None:
        if path.is_file():  # a block folder with a bad block.json: its point tables are read on their own
            point_tables(folder, log)
        return None
    errors = len(log.errors) if log is not None else 0
    frame = attempt(log, mapping_files.read_frame, data, path, lambda: _trajectory_files(data, folder, path))
    frame_read = log is None or len(log.errors) == errors
    found = attempt(log, block_cameras.read_cameras, data, folder, path, read_camera)
    cameras, camera_names = found if found is not None else ((), _camera_names(data))
    strips = attempt(log, _strips, data, folder, path, frame, camera_names, log) if frame_read else None
    cal = attempt(log, _calibration, data, path) or Calibration(np.zeros(3), np.zeros(3))
    settings = attempt(log, _settings, data, path) or BlockSettings()
    if not (cameras and strips):
        point_tables(folder, log)
        return None
    read = attempt(log, read_observations, folder, cameras, strips, settings.stochastic.image_sigma_px, log)
    if read is None:
        point_tables(folder, log, image=False)
        return None
    point_ids, obs = read
    control = attempt(log, read_control, folder, point_ids, frame, log)
    if control is None:
        return None
    return Block(str(data.get("name", folder.name)), cameras, strips, cal, point_ids, obs, control, settings,
                 str(folder), frame, camera_names)  # points with too few rays: listed by model.checks


def _block_data(path: Path) -> dict:
    """The content of ``block.json``, of the format version this reads."""
    if not path.is_file():
        raise InputError("file not found (is this a block folder?)", path)
    try:
        data = json.loads(read_text(path))
    except ValueError as exc:  # json.JSONDecodeError, or an integer with too many digits
        raise InputError(f"not valid JSON: {exc}", path) from None
    version = data.get("format_version") if isinstance(data, dict) else None
    if version != FORMAT_VERSION:
        raise InputError(f"format_version is {version!r}; this version of ads40tri reads {FORMAT_VERSION}", path)
    return data


def _camera_names(data: dict) -> tuple:
    """The camera names of ``block.json`` when its cameras could not be read."""
    cams = data.get("cameras")
    return tuple(cams) if isinstance(cams, dict) and cams else ("camera",)


def _calibration(data: dict, path: Path) -> Calibration:
    cal = _get(data, "calibration", "block", path)
    return Calibration(_vector3(cal, "lever_arm_m", "calibration", path),
                       _vector3(cal, "misalignment_deg", "calibration", path))


def _strip_json(st: Strip, block: Block) -> dict:
    out = {"name": st.name, "epoch_s": st.epoch_s, "first_line_time_s": st.first_line_time_s,
           "line_period_s": st.line_period_s, "n_rows": st.n_rows, "trajectory": f"trajectory_{st.name}.csv"}
    if st.first_row:
        out["first_row"] = st.first_row
    if st.line_times_s is not None:
        out["line_times"] = f"line_times_{st.name}.csv"
    if not st.trajectory.interpolation.is_default:
        out["interpolation"] = st.trajectory.interpolation.to_json()
    out.update(block_cameras.strip_json(block, st))
    return out


def camera_to_json(cam: Camera, table: str = CALIBRATION_TABLE) -> dict:
    """The ``camera`` section of ``block.json`` (``table``: the file name of its per-pixel table, if it has one)."""
    camera = {
        "focal_length_m": cam.focal_length_m,
        "pixel_pitch_m": cam.pixel_pitch_m,
        "lines": [{"name": ln.name, "x_m": ln.x_m, "pixels": ln.pixels, "principal_col": ln.principal_col,
                   "stagger_px": ln.stagger_px, **({"first_col": ln.first_col} if ln.first_col else {})}
                  for ln in cam.lines],
    }
    if any(ln.has_table for ln in cam.lines):
        camera["calibration_table"] = table
    return camera


ADJUSTED_CAMERA = "adjusted_camera.json"


def write_camera_file(cam: Camera, path: str | os.PathLike[str]) -> None:
    """A camera file ``{"camera": ...}`` and its table beside it (``<stem>_table.csv``).

    A block reads it when ``block.json`` gives ``"camera": "<file name>"``.
    """
    path = Path(path)
    table = f"{path.stem}_table.csv"
    text = json.dumps({"format_version": FORMAT_VERSION, "camera": camera_to_json(cam, table)}, indent=2)
    path.write_text(text + "\n", encoding="utf-8")
    _write_calibration_table(cam, path.parent, table)


def block_to_json(block: Block) -> dict:
    """The ``block.json`` content of a block."""
    s = block.settings
    cameras = {"camera": camera_to_json(block.camera)} if block.n_cameras == 1 else \
        block_cameras.cameras_json(block, camera_to_json)
    out = {
        "format_version": FORMAT_VERSION,
        "name": block.name,
        "frame": "local Cartesian (east, north, up), metres",
        "angles": "degrees; omega, phi, kappa of world_R_body = Rx(omega) Ry(phi) Rz(kappa)",
        **cameras,
        "strips": [_strip_json(st, block) for st in block.strips],
        "calibration": {"lever_arm_m": [float(v) for v in block.calibration.lever_arm_m],
                        "misalignment_deg": [float(v) for v in block.calibration.misalignment_deg]},
        "stochastic": asdict(s.stochastic),
        "fix_spacing": asdict(s.fix_spacing),
        "switches": asdict(s.switches),
        "adjustment": asdict(s.adjustment),
        "quality": asdict(s.quality),
    }
    if s.gps_imu_errors != GpsImuErrors():  # written when set, so blocks of the white model keep their files
        out["gps_imu_errors"] = asdict(s.gps_imu_errors)
    if block.frame is not None:
        out[mapping_files.SECTION] = mapping_files.frame_to_json(block.frame)
    return out


def write_block(block: Block, folder: str | os.PathLike[str]) -> None:
    """Write a block into an existing, empty folder (see :func:`ads40tri.io.atomic.atomic_folder`).

    Raises
    ------
    SettingsError
        If a strip of a block in a mapping CRS whose trajectory is written
        geographic (not read from an ECEF file) is interpolated by
        ``hermite``: geographic trajectory files carry no velocities
        (checked before anything is written).
    """
    folder = Path(folder)
    if block.frame is not None:
        for st in block.strips:
            if st.trajectory.interpolation.position == "hermite" and st.trajectory.file_frame != ECEF:
                raise SettingsError(f"strip {st.name}: 'hermite' interpolation needs velocities, which the geographic "
                                    "trajectory files of a block in a mapping CRS do not carry; use 'lagrange' or "
                                    "'linear'")
    (folder / BLOCK_FILE).write_text(json.dumps(block_to_json(block), indent=2) + "\n", encoding="utf-8")
    for st in block.strips:
        tr = st.trajectory
        if block.frame is not None and tr.file_frame == ECEF:
            write_ecef_trajectory(folder / f"trajectory_{st.name}.csv", tr, block.frame)
        elif block.frame is not None:  # latitude, longitude, height, roll, pitch, heading
            mapping_files.write_geographic_trajectory(folder / f"trajectory_{st.name}.csv", tr, block.frame)
        else:
            write_trajectory(folder / f"trajectory_{st.name}.csv", tr)
        if st.line_times_s is not None:
            write_table(folder / f"line_times_{st.name}.csv",
                        {"row": st.rows(), "time_s": st.line_times_s}, {"time_s": FLOAT64})
    if block.n_cameras == 1:
        _write_calibration_table(block.camera, folder)
    for name, cam in zip(block.camera_names if block.n_cameras > 1 else (), block.cameras):
        _write_calibration_table(cam, folder, block_cameras.CAMERA_TABLE_PATTERN.format(name))
    obs = block.observations
    write_table(folder / IMAGE_POINTS,
                {"point_id": block.point_ids[obs.point], "strip": np.array(block.strip_names, dtype=object)[obs.strip],
                 "line": block.observation_line_names(), "row": obs.row, "col": obs.col,
                 "sigma_px": obs.sigma_px},
                {"row": "%.7f", "col": "%.7f", "sigma_px": "%.4f"})
    ctrl = block.control
    if len(ctrl):
        xyz, formats = ctrl.xyz_m, dict.fromkeys(("x", "y", "z", "sx", "sy", "sz"), "%.4f")
        if mapping_files.control_in_mapping(block.frame):  # in the mapping CRS
            xyz = mapping_files.control_to_mapping(block.frame, xyz)
            formats.update(x=mapping_files.mapping_format(block.frame), y=mapping_files.mapping_format(block.frame))
        write_table(folder / CONTROL_POINTS,
                    {"point_id": block.point_ids[ctrl.point], "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                     "sx": ctrl.sigma_m[:, 0], "sy": ctrl.sigma_m[:, 1], "sz": ctrl.sigma_m[:, 2], "kind": ctrl.kind},
                    formats)


def _write_calibration_table(camera: Camera, folder: Path, name: str = CALIBRATION_TABLE) -> None:
    """Per-pixel tables of the lines that have one (nominal lines get a table too)."""
    if not any(ln.has_table for ln in camera.lines):
        return
    names, cols, xs, ys = [], [], [], []
    for i, ln in enumerate(camera.lines):
        c = ln.table_cols if ln.has_table else np.array([ln.first_col, ln.last_col], dtype=float)
        x, y = camera.col_to_focal(np.full(c.size, i), c)
        names.append(np.full(c.size, ln.name, dtype=object))
        cols.append(c)
        xs.append(x)
        ys.append(y)
    write_table(folder / name,
                {"line": np.concatenate(names), "col": np.concatenate(cols), "x_m": np.concatenate(xs),
                 "y_m": np.concatenate(ys)}, {"col": "%.4f", "x_m": "%.10e", "y_m": "%.10e"})


__all__ = ["FORMAT_VERSION", "block_to_json", "collect_block", "read_block", "write_block"]
