"""The point tables of a block folder: ``image_points.csv`` and ``control_points.csv``.

Each is read as whole columns (:func:`ads40tri.io.tables.read_table`) and
checked vectorised; an error names the file, the first bad row and what was
expected.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from ads40tri.errors import InputError
from ads40tri.io import mapping_files
from ads40tri.io.tables import read_table
from ads40tri.model.block import CONTROL_KINDS, ControlPoints, ImageObservations, Strip
from ads40tri.model.camera import Camera

if TYPE_CHECKING:
    from ads40tri.geometry.frames import LocalFrame

IMAGE_POINTS = "image_points.csv"
CONTROL_POINTS = "control_points.csv"


def read_observations(folder: Path, cameras: tuple[Camera, ...], strips: tuple[Strip, ...],
                  sigma_px: float) -> tuple[np.ndarray, ImageObservations]:
    path = folder / IMAGE_POINTS
    cols = read_table(path, {"point_id": str, "strip": str, "line": str, "row": float, "col": float}, {"sigma_px": float})
    row = cols["_row"]
    strip_names, strip_code = factorize(cols["strip"])
    strip_lookup = {s.name: i for i, s in enumerate(strips)}
    strip = np.array([strip_lookup.get(n, -1) for n in strip_names], dtype=np.int64)[strip_code]
    if np.any(strip < 0):
        i = int(np.argmax(strip < 0))
        raise InputError(f"unknown strip {cols['strip'][i]!r}; valid: {', '.join(strip_lookup)}", path, int(row[i]))
    line_names, line_code = factorize(cols["line"])
    line = np.zeros(strip.size, dtype=np.int64)
    cameras_used = list(dict.fromkeys(s.camera_index for s in strips))
    for cam_index in cameras_used:  # the lines of each strip's own camera
        line_lookup = {n: i for i, n in enumerate(cameras[cam_index].line_names)}
        sel = slice(None) if len(cameras_used) == 1 else \
            np.nonzero(np.isin(strip, [i for i, s in enumerate(strips) if s.camera_index == cam_index]))[0]
        line[sel] = np.array([line_lookup.get(n, -1) for n in line_names], dtype=np.int64)[line_code[sel]]
        bad = np.flatnonzero(line[sel] < 0)
        if bad.size:
            i = int(np.arange(strip.size)[sel][bad[0]])
            raise InputError(f"unknown CCD line {cols['line'][i]!r}; valid: {', '.join(line_lookup)}", path,
                             int(row[i]))
    first_col = np.zeros((len(strips), max(len(c.lines) for c in cameras)), dtype=np.int64)  # per strip and line
    last_col = np.zeros_like(first_col)
    for i, st in enumerate(strips):
        lines = cameras[st.camera_index].lines
        first_col[i, : len(lines)] = [ln.first_col for ln in lines]
        last_col[i, : len(lines)] = [ln.last_col for ln in lines]
    sig = cols.get("sigma_px", np.full(strip.size, sigma_px))
    if np.any(sig <= 0):
        i = int(np.argmax(sig <= 0))
        raise InputError(f"sigma_px is {sig[i]}; expected a positive number", path, int(row[i]))
    for name, lo, hi in (("row", np.array([s.first_row for s in strips])[strip],
                          np.array([s.last_row for s in strips])[strip]),
                         ("col", first_col[strip, line], last_col[strip, line])):
        v = cols[name]
        bad = (v < lo - 0.5) | (v > hi + 0.5)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise InputError(f"{name} {v[i]} is outside the scene ({lo[i]} .. {hi[i]})", path, int(row[i]))
    ids, point = factorize(cols["point_id"])
    key = np.sort((point * len(strips) + strip) * first_col.shape[1] + line)
    if np.any(key[1:] == key[:-1]):
        _duplicate(cols, path)
    obs = ImageObservations(point, strip, line, cols["row"], cols["col"], sig, cols["_row"])
    return ids, obs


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


def read_control(folder: Path, point_ids: np.ndarray, frame: LocalFrame | None = None) -> ControlPoints:
    path = folder / CONTROL_POINTS
    if not path.exists():
        return ControlPoints(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=object))
    cols = read_table(path, {"point_id": str, "x": float, "y": float, "z": float, "sx": float, "sy": float, "sz": float,
                             "kind": str})
    idx = np.minimum(np.searchsorted(point_ids, cols["point_id"]), max(len(point_ids) - 1, 0))  # ids sorted
    found = point_ids[idx] == cols["point_id"] if len(point_ids) else np.zeros(len(idx), bool)
    row = [int(r) for r in cols["_row"]]
    for i, (pid, kind) in enumerate(zip(cols["point_id"], cols["kind"])):
        if kind not in CONTROL_KINDS:
            raise InputError(f"kind {kind!r} is unknown; valid: {', '.join(CONTROL_KINDS)}", path, row[i])
        if not found[i]:
            raise InputError(f"point {pid} has no image observations in {IMAGE_POINTS}", path, row[i])
    sig = np.column_stack([cols["sx"], cols["sy"], cols["sz"]])
    bad = np.nonzero(np.any(~(sig >= 0), axis=1))[0]  # 0: a fixed coordinate (ads40tri.model.block.FIXED_SIGMA_M)
    if bad.size:
        raise InputError(f"sigmas (sx, sy, sz) {sig[bad[0]].tolist()}; expected positive numbers, or 0 to hold "
                         "a coordinate fixed", path, row[bad[0]])
    _, first, counts = np.unique(cols["point_id"].astype(str), return_index=True, return_counts=True)
    if np.any(counts > 1):
        i = int(first[np.argmax(counts > 1)])
        again = _second(cols["point_id"].astype(str)[:, None], i, row)
        raise InputError(f"point {cols['point_id'][i]} is listed twice (again in row {again})", path, row[i])
    idx = idx.astype(np.int64)
    xyz = np.column_stack([cols["x"], cols["y"], cols["z"]])
    if mapping_files.control_in_mapping(frame):
        xyz = mapping_files.control_to_local(frame, xyz, cols["point_id"], path, cols["_row"])
    return ControlPoints(idx, xyz, sig, cols["kind"])


__all__ = ["CONTROL_POINTS", "IMAGE_POINTS", "factorize", "read_control", "read_observations"]
