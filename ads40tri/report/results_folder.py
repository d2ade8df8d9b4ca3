"""A results folder read back: :class:`ResultsData`, the columns of each table, and :func:`read_results_folder`.

The plots (:mod:`ads40tri.report.plots`) and the report
(:mod:`ads40tri.report.document`) draw and tabulate :class:`ResultsData`;
this module only reads the files of a folder written by ``ads40tri adjust``
(the kinds of their columns in :mod:`ads40tri.report.folder_tables`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ads40tri.errors import InputError
from ads40tri.io.tables import BINARY_SUFFIX, read_text
from ads40tri.report.folder_tables import BOOL, INT, NUMBER, TEXT, as_kinds, read_csv, read_results_table

ANGLES = {"omega_deg": NUMBER, "phi_deg": NUMBER, "kappa_deg": NUMBER}  # world_R_sensor
POINTS = {"point_id": TEXT, "x": NUMBER, "y": NUMBER, "z": NUMBER, "sx": NUMBER, "sy": NUMBER, "sz": NUMBER,
          "n_rays": INT, "kind": TEXT}
FIXES = {"strip": TEXT, "index": INT, "time_s": NUMBER, "x": NUMBER, "y": NUMBER, "z": NUMBER, **ANGLES, "dx_m": NUMBER,
         "dy_m": NUMBER, "dz_m": NUMBER, "phi_x_deg": NUMBER, "phi_y_deg": NUMBER, "phi_z_deg": NUMBER}
RESIDUALS = {"point_id": TEXT, "strip": TEXT, "line": TEXT, "row": NUMBER, "col": NUMBER, "vx_px": NUMBER,
             "vy_px": NUMBER, "w_x": NUMBER, "w_y": NUMBER, "mdb_x_px": NUMBER, "mdb_y_px": NUMBER, "flagged": BOOL}
PRECISION = {"point_id": TEXT, "sx": NUMBER, "sy": NUMBER, "sz": NUMBER, "a": NUMBER, "b": NUMBER,
             "theta_deg": NUMBER, "a95": NUMBER, "b95": NUMBER, "sz95": NUMBER}
BLUNDERS = {"kind": TEXT, "point_id": TEXT, "strip": TEXT, "line": TEXT, "row": NUMBER, "col": NUMBER, "fix": TEXT,
            "time_s": NUMBER, "w": NUMBER, "size": NUMBER, "unit": TEXT, "stage": TEXT}
CONTROL = {"point_id": TEXT, "kind": TEXT, "vx": NUMBER, "vy": NUMBER, "vz": NUMBER, "w_x": NUMBER, "w_y": NUMBER,
           "w_z": NUMBER, "flagged": BOOL}
FIX_RESIDUALS = {"sensor": TEXT, "strip": TEXT, "fix": INT, "time_s": NUMBER, "vx": NUMBER, "vy": NUMBER,
                 "vz": NUMBER, "w_x": NUMBER, "w_y": NUMBER, "w_z": NUMBER, "flagged": BOOL}
TRACK = {"time_s": NUMBER, "x": NUMBER, "y": NUMBER, "z": NUMBER, **ANGLES}
TRACK_STEP = 200  # Level 0 rows between track samples taken from a Results object


@dataclass
class ResultsData:
    """The tables of a results folder as numpy columns (dicts of arrays).

    ``summary`` is the content of ``summary.json``; ``points``, ``fixes``,
    ``residuals``, ``precision``, ``blunders`` and ``control`` (None without
    control points) hold the columns of the CSV files of the same names
    (``control`` is ``control_residuals.csv``); ``tracks`` maps each strip
    to ``time_s, x, y, z, omega_deg, phi_deg, kappa_deg`` of its projection
    centres (metres) and attitudes (``world_R_sensor``, degrees), from
    ``orientation_<strip>.csv`` or, without it, from the fixes.
    """

    summary: dict[str, Any]  # parsed JSON
    points: dict[str, np.ndarray]
    fixes: dict[str, np.ndarray]
    residuals: dict[str, np.ndarray]
    precision: dict[str, np.ndarray]
    blunders: dict[str, np.ndarray]
    control: dict[str, np.ndarray] | None = None
    tracks: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    fix_residuals: dict[str, np.ndarray] | None = None  # fix_residuals.csv (None without GPS and IMU)

    @property
    def strips(self) -> list[str]:
        """Strip names in order."""
        return list(dict.fromkeys(self.fixes["strip"]))

    @property
    def lines(self) -> list[str]:
        """CCD line names in order."""
        cams = [self.summary["camera"]] if "camera" in self.summary else list(self.summary.get("cameras", {}).values())
        names = [n for cam in cams for n in cam.get("lines", {})]
        return list(dict.fromkeys(names)) if names else list(dict.fromkeys(self.residuals["line"]))

    def strip_camera(self, strip: str) -> dict[str, Any]:
        """The ``camera`` entry of ``summary.json`` of a strip (of its own camera in a block of several)."""
        if "camera" in self.summary:
            return self.summary["camera"]
        return self.summary["cameras"][self.summary["strip_cameras"][strip]]


def read_summary(folder: str | PathLike[str]) -> dict[str, Any]:
    """The content of ``summary.json`` of a results folder (InputError naming the file if absent or invalid)."""
    path = Path(folder) / "summary.json"
    try:
        summary = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", path, exc.lineno) from None
    for key in ("sigma0", "redundancy", "gsd_m", "camera", "check_points"):
        if key == "camera" and isinstance(summary, dict) and "cameras" in summary:  # a block of several cameras
            continue
        if not isinstance(summary, dict) or key not in summary:
            raise InputError(f"missing field {key!r}; is this an ads40tri results folder?", path)
    return summary


def read_results_folder(folder: str | PathLike[str], progress: Callable[[str], object] | None = None,
                        residuals: bool = True) -> ResultsData:
    """Read a results folder into :class:`ResultsData` (InputError naming a missing or invalid file).

    ``progress(message)``, if given, is called before each file but
    ``summary.json`` is read (``reading residuals.csv``). With ``residuals=False``, ``residuals.csv``
    is not read (``residuals`` holds its columns empty; :func:`read_residuals`
    reads them).
    """
    say = progress or (lambda message: None)
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("results folder not found (expected a folder written by ads40tri adjust)", folder)
    summary = read_summary(folder)  # a folder that is none, or no summary: the error comes before any progress
    points, fixes = _read(folder, "points", POINTS, say), _read(folder, "fixes", FIXES, say)
    image = read_residuals(folder, say) if residuals else as_kinds({c: [] for c in RESIDUALS}, RESIDUALS)
    precision, blunders = _read(folder, "precision", PRECISION, say), _read(folder, "blunders", BLUNDERS, say)
    control = _read(folder, "control_residuals", CONTROL, say) if (folder / "control_residuals.csv").exists() else None
    data = ResultsData(summary, points, fixes, image, precision, blunders, control)
    for name in data.strips:
        stem = f"orientation_{name}"
        found = any((folder / f"{stem}{suffix}").exists() for suffix in (".csv", BINARY_SUFFIX))
        data.tracks[name] = _read(folder, stem, TRACK, say, TRACK_STEP) if found else _fix_track(data.fixes, name)
    fix_res = folder / "fix_residuals.csv"
    data.fix_residuals = _read(folder, "fix_residuals", FIX_RESIDUALS, say) if fix_res.exists() else None
    return data


def read_residuals(folder: str | PathLike[str], progress: Callable[[str], object] | None = None) -> dict[str, np.ndarray]:
    """The image residuals of a results folder (``residuals.csv``, or ``residuals.npz`` where there is no CSV)."""
    return _read(Path(folder), "residuals", RESIDUALS, progress or (lambda message: None), 1)


def _read(folder: Path, stem: str, spec: dict[str, str], say: Callable[[str], object],
          step: int = 0) -> dict[str, np.ndarray]:
    """A CSV table of a results folder; with a ``step``, a table that may be binary (every ``step``-th record
    and the last, :func:`read_results_table`)."""
    binary = step and not (folder / f"{stem}.csv").exists() and (folder / f"{stem}{BINARY_SUFFIX}").exists()
    say(f"reading {stem}{BINARY_SUFFIX if binary else '.csv'}")
    return read_results_table(folder, stem, spec, step) if step else read_csv(folder / f"{stem}.csv", spec)


def _fix_track(fixes: dict[str, np.ndarray], strip: str) -> dict[str, np.ndarray]:
    sel = fixes["strip"] == strip
    return {k: fixes[k][sel] for k in TRACK}


__all__ = ["ANGLES", "BLUNDERS", "CONTROL", "FIXES", "FIX_RESIDUALS", "POINTS", "PRECISION", "RESIDUALS", "TRACK",
           "TRACK_STEP", "ResultsData", "read_residuals", "read_results_folder", "read_summary"]
