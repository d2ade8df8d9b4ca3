"""The point tables of a block folder: ``image_points.csv`` and ``control_points.csv``.

Each is read as whole columns (:func:`ads40tri.io.tables.read_table`) and
checked vectorised; an error names the file, the first bad row and what was
expected (with a :class:`~ads40tri.io.problem_log.ProblemLog`, every bad row).
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from ads40tri.errors import InputError
from ads40tri.io import mapping_files
from ads40tri.io.problem_log import ProblemLog, attempt, keep_rows, note_rows, readable_rows, report, report_rows
from ads40tri.io.tables import read_table
from ads40tri.model.block import CONTROL_KINDS, ControlPoints, ImageObservations, Strip
from ads40tri.model.camera import Camera

if TYPE_CHECKING:
    from ads40tri.geometry.frames import LocalFrame

IMAGE_POINTS = "image_points.csv"
CONTROL_POINTS = "control_points.csv"
IMAGE_COLUMNS = {"point_id": str, "strip": str, "line": str, "row": float, "col": float}  # and sigma_px, optional
CONTROL_COLUMNS = {"point_id": str, "x": float, "y": float, "z": float, "sx": float, "sy": float, "sz": float,
                   "kind": str}


def read_observations(folder: Path, cameras: tuple[Camera, ...], strips: tuple[Strip, ...], sigma_px: float,
                      log: ProblemLog | None = None) -> tuple[np.ndarray, ImageObservations]:
    """The image observations of ``image_points.csv``: the point ids (sorted) and the observations.

    With a log, every bad row is logged and left out (rows on the strips the
    log names as unread too), and the log notes their points and strips.
    """
    path = folder / IMAGE_POINTS
    cols = read_table(path, IMAGE_COLUMNS, {"sigma_px": float}, log=log)
    cols = readable_rows(cols, log, ("point_id", "strip"))
    if log is not None and log.lost_strips:
        unread = np.isin(cols["strip"].astype(str), sorted(log.lost_strips))
        cols = _leave_out(cols, unread, log)
    strip_names, strip_code = factorize(cols["strip"])
    strip_lookup = {s.name: i for i, s in enumerate(strips)}
    strip = np.array([strip_lookup.get(n, -1) for n in strip_names], dtype=np.int64)[strip_code]
    report_rows(log, np.flatnonzero(strip < 0), lambda i: InputError(
        f"unknown strip {cols['strip'][i]!r}; valid: {', '.join(strip_lookup)}", path, int(cols["_row"][i])))
    if log is not None and np.any(strip < 0):
        cols, strip = _leave_out(cols, strip < 0, log), strip[strip >= 0]
    line = _line_indices(cols, strip, cameras, strips, path, log)
    if log is not None and np.any(line < 0):
        cols, strip, line = _leave_out(cols, line < 0, log), strip[line >= 0], line[line >= 0]
    row = cols["_row"]
    first_col = np.zeros((len(strips), max(len(c.lines) for c in cameras)), dtype=np.int64)  # per strip and line
    last_col = np.zeros_like(first_col)
    for i, st in enumerate(strips):
        lines = cameras[st.camera_index].lines
        first_col[i, : len(lines)] = [ln.first_col for ln in lines]
        last_col[i, : len(lines)] = [ln.last_col for ln in lines]
    sig = cols.get("sigma_px", np.full(strip.size, sigma_px))
    report_rows(log, np.flatnonzero(sig <= 0), lambda i: InputError(
        f"sigma_px is {sig[i]}; expected a positive number", path, int(row[i])))
    for name, lo, hi in (("row", np.array([s.first_row for s in strips])[strip],
                          np.array([s.last_row for s in strips])[strip]),
                         ("col", first_col[strip, line], last_col[strip, line])):
        v = cols[name]
        report_rows(log, np.flatnonzero((v < lo - 0.5) | (v > hi + 0.5)), partial(_outside, name, v, lo, hi, path, row))
    ids, point = factorize(cols["point_id"])
    key = np.sort((point * len(strips) + strip) * first_col.shape[1] + line)
    if np.any(key[1:] == key[:-1]):
        attempt(log, _duplicate, cols, path)
    obs = ImageObservations(point, strip, line, cols["row"], cols["col"], sig, cols["_row"])
    return ids, obs


def _line_indices(cols: dict[str, np.ndarray], strip: np.ndarray, cameras: tuple[Camera, ...],
                  strips: tuple[Strip, ...], path: Path, log: ProblemLog | None) -> np.ndarray:
    """The CCD line of each observation among its strip's camera's lines (-1 for an unknown one, with a log)."""
    line_names, line_code = factorize(cols["line"])
    line = np.zeros(strip.size, dtype=np.int64)
    cameras_used = list(dict.fromkeys(s.camera_index for s in strips))
    for cam_index in cameras_used:  # the lines of each strip's own camera
        line_lookup = {n: i for i, n in enumerate(cameras[cam_index].line_names)}
        sel = slice(None) if len(cameras_used) == 1 else \
            np.nonzero(np.isin(strip, [i for i, s in enumerate(strips) if s.camera_index == cam_index]))[0]
        line[sel] = np.array([line_lookup.get(n, -1) for n in line_names], dtype=np.int64)[line_code[sel]]
        bad = np.arange(strip.size)[sel][np.flatnonzero(line[sel] < 0)]
        report_rows(log, bad, partial(_unknown_line, cols, ", ".join(line_lookup), path))
    return line


def _outside(name: str, v: np.ndarray, lo: np.ndarray, hi: np.ndarray, path: Path, row: np.ndarray,
             i: int) -> InputError:
    return InputError(f"{name} {v[i]} is outside the scene ({lo[i]} .. {hi[i]})", path, int(row[i]))


def _unknown_line(cols: dict[str, np.ndarray], valid: str, path: Path, i: int) -> InputError:
    return InputError(f"unknown CCD line {cols['line'][i]!r}; valid: {valid}", path, int(cols["_row"][i]))


def _leave_out(cols: dict[str, np.ndarray], rows: np.ndarray, log: ProblemLog) -> dict[str, np.ndarray]:
    """The columns without the rows ``rows`` (a mask), whose points and strips are noted as not read in full."""
    note_rows(cols, rows, log, ("point_id", "strip"))
    return keep_rows(cols, ~rows)


def point_tables(folder: Path, log: ProblemLog | None, image: bool = True) -> None:
    """With a log, the point tables (``image``: the image points too) read for the problems of their own values
    only, when the block they belong to could not be read."""
    if log is None:
        return
    if image:
        log.attempt(read_table, folder / IMAGE_POINTS, IMAGE_COLUMNS, {"sigma_px": float}, log)
    if (folder / CONTROL_POINTS).exists():
        log.attempt(read_table, folder / CONTROL_POINTS, CONTROL_COLUMNS, None, log)


def factorize(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sorted distinct values of a column of names (object array) and the index of each value among them.

    Sorted in Python's order of ``str``; the distinct names are found and
    the values looked up by dictionaries driven from C (``dict.fromkeys``,
    ``map``), with no Python code run per value. A column of runs of equal
    names (the observations of a point, of a strip, written together) is
    looked up once per run.
    """
    starts = _run_starts(values)
    heads = values.tolist() if starts is None else values[starts].tolist()
    names = sorted(dict.fromkeys(heads))
    rank = dict(zip(names, range(len(names))))
    index = np.fromiter(map(rank.__getitem__, heads), np.int64, len(heads))
    if starts is not None:
        index = np.repeat(index, np.diff(starts, append=values.size))
    return np.array(names, dtype=object), index


def _run_starts(values: np.ndarray) -> np.ndarray | None:
    """Where each run of equal values starts, or None if there are more than half as many runs as values."""
    if values.size < 2:
        return None
    change = np.empty(values.size, dtype=bool)
    change[0] = True
    np.not_equal(values[1:], values[:-1], out=change[1:])
    starts = np.flatnonzero(change)
    return starts if 2 * starts.size <= values.size else None


def _duplicate(cols: dict[str, np.ndarray], path: Path) -> NoReturn:
    """Raise the error of the first observation (in point, strip, line order) that is given twice."""
    row = [int(r) for r in cols["_row"]]
    key = np.stack([cols["point_id"], cols["strip"], cols["line"]], axis=1).astype(str)
    _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    i = int(first[np.nonzero(counts > 1)[0][0]])
    raise InputError(f"point {cols['point_id'][i]} is observed twice on strip {cols['strip'][i]}, "
                     f"line {cols['line'][i]} (again in row {_second(key, i, row)})", path, row[i])


def _second(keys: np.ndarray, first: int, row: list) -> int:
    """Row of the second occurrence of ``keys[first]`` (rows of a 2-d key array)."""
    same = np.nonzero(np.all(keys == keys[first], axis=1))[0]
    return row[int(same[1])]


def read_control(folder: Path, point_ids: np.ndarray, frame: LocalFrame | None = None,
                 log: ProblemLog | None = None) -> ControlPoints:
    """The control points of ``control_points.csv`` (none without the file).

    With a log, every bad row is logged and left out (its point noted in the
    log), and a point whose observations the log names as unread is not
    said to have none.
    """
    path = folder / CONTROL_POINTS
    if not path.exists():
        return ControlPoints(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=object))
    cols = read_table(path, CONTROL_COLUMNS, log=log)
    cols = readable_rows(cols, log, ("point_id",))
    idx = np.minimum(np.searchsorted(point_ids, cols["point_id"]), max(len(point_ids) - 1, 0))  # ids sorted
    found = point_ids[idx] == cols["point_id"] if len(point_ids) else np.zeros(len(idx), bool)
    row = [int(r) for r in cols["_row"]]
    if log is None:
        for i, (pid, kind) in enumerate(zip(cols["point_id"], cols["kind"])):
            if kind not in CONTROL_KINDS:
                raise InputError(f"kind {kind!r} is unknown; valid: {', '.join(CONTROL_KINDS)}", path, row[i])
            if not found[i]:
                raise InputError(f"point {pid} has no image observations in {IMAGE_POINTS}", path, row[i])
    else:
        cols, idx = _checked_rows(cols, idx, found, path, log)
        row = [int(r) for r in cols["_row"]]
    sig = np.column_stack([cols["sx"], cols["sy"], cols["sz"]])
    # 0: a fixed coordinate (ads40tri.model.block.FIXED_SIGMA_M)
    report_rows(log, np.nonzero(np.any(~(sig >= 0), axis=1))[0], lambda i: InputError(
        f"sigmas (sx, sy, sz) {sig[i].tolist()}; expected positive numbers, or 0 to hold a coordinate fixed", path,
        row[i]))
    _, first, counts = np.unique(cols["point_id"].astype(str), return_index=True, return_counts=True)
    if np.any(counts > 1):
        i = int(first[np.argmax(counts > 1)])
        again = _second(cols["point_id"].astype(str)[:, None], i, row)
        report(log, InputError(f"point {cols['point_id'][i]} is listed twice (again in row {again})", path, row[i]))
        once = np.zeros(len(row), dtype=bool)
        once[first] = True
        cols, idx, sig = keep_rows(cols, once), idx[once], sig[once]
    idx = idx.astype(np.int64)
    xyz = np.column_stack([cols["x"], cols["y"], cols["z"]])
    if mapping_files.control_in_mapping(frame):
        xyz = mapping_files.control_to_local(frame, xyz, cols["point_id"], path, cols["_row"])
    return ControlPoints(idx, xyz, sig, cols["kind"])


def _checked_rows(cols: dict[str, np.ndarray], idx: np.ndarray, found: np.ndarray, path: Path,
                  log: ProblemLog) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """With a log: every unknown kind and every point without observations logged (not those whose observations
    were not read), and their rows left out."""
    row = cols["_row"]
    unknown = ~np.isin(cols["kind"].astype(str), CONTROL_KINDS)
    report_rows(log, np.flatnonzero(unknown), lambda i: InputError(
        f"kind {cols['kind'][i]!r} is unknown; valid: {', '.join(CONTROL_KINDS)}", path, int(row[i])))
    unseen = ~found & ~np.isin(cols["point_id"].astype(str), sorted(log.points))
    report_rows(log, np.flatnonzero(unseen), lambda i: InputError(
        f"point {cols['point_id'][i]} has no image observations in {IMAGE_POINTS}", path, int(row[i])))
    drop = unknown | ~found
    note_rows(cols, drop, log, ("point_id",))
    return keep_rows(cols, ~drop), idx[~drop]


__all__ = ["CONTROL_COLUMNS", "CONTROL_POINTS", "IMAGE_COLUMNS", "IMAGE_POINTS", "factorize", "point_tables",
           "read_control", "read_observations"]
