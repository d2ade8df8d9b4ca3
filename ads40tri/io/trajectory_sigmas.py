"""The optional quality columns of ``trajectory_<strip>.csv``: sigmas per sample and GPS outages.

Every form of trajectory file (world frame, ECEF, geographic) may carry

- ``sigma_x_m, sigma_y_m, sigma_z_m``: the GPS antenna position's standard
  deviation along the block's world x, y, z axes (east, north, up of the
  local frame for a block with a mapping CRS), metres, as the block-wide
  ``stochastic.gps_sigma_m``;
- ``sigma_omega_deg, sigma_phi_deg, sigma_kappa_deg``: the IMU attitude's
  standard deviation about the IMU x, y, z axes, degrees, as
  ``stochastic.imu_sigma_deg``;
- ``gps_outage``: 1 where the GPS had no solution (the position is the
  inertial navigation's and takes no GPS observation), 0 elsewhere.

Each triple is given whole or not at all; sigmas must be positive and
finite. They are read into an :class:`~ads40tri.model.epoch_quality.EpochQuality`.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np

from ads40tri.errors import InputError
from ads40tri.io.problem_log import ProblemLog, readable_rows, report_rows
from ads40tri.io.tables import read_header, read_table
from ads40tri.model.epoch_quality import EpochQuality
from ads40tri.model.trajectory import Trajectory

POSITION_SIGMA_COLUMNS = ("sigma_x_m", "sigma_y_m", "sigma_z_m")  # GPS antenna sigma, world x, y, z, metres
ATTITUDE_SIGMA_COLUMNS = ("sigma_omega_deg", "sigma_phi_deg", "sigma_kappa_deg")  # IMU sigma about IMU x, y, z, deg
OUTAGE_COLUMN = "gps_outage"  # 1 where the GPS had no solution, else 0
SIGMA_FORMAT = "%.6g"  # sigmas are written to six significant digits


def quality_wanted(header: list[str], path: Path) -> dict[str, type | str]:
    """The quality columns of a file with column names ``header``, with their types for :func:`read_table`.

    Raises
    ------
    InputError
        A triple given in part.
    """
    wanted: dict[str, type | str] = {}
    for triple in (POSITION_SIGMA_COLUMNS, ATTITUDE_SIGMA_COLUMNS):
        present = [c for c in triple if c in header]
        if present and len(present) < 3:
            missing = [c for c in triple if c not in header]
            raise InputError(f"column {present[0]!r} needs {', '.join(missing)} too; expected all of "
                             f"{', '.join(triple)} or none", path)
        wanted.update(dict.fromkeys(present, float))
    if OUTAGE_COLUMN in header:
        wanted[OUTAGE_COLUMN] = int
    return wanted


def quality_from_table(cols: dict[str, np.ndarray], path: Path, log: ProblemLog | None = None) -> EpochQuality | None:
    """The quality of the samples from columns :func:`read_table` read (None when they hold none).

    With a log, every bad value is logged (see :func:`bad_quality_rows`
    for the rows to leave out) and the quality returned holds them as read.

    Raises
    ------
    InputError
        A sigma that is not positive and finite, or an outage flag other
        than 0 and 1; the message names the row (without a log: the first).
    """
    rows = cols["_row"]
    position = _sigmas(cols, POSITION_SIGMA_COLUMNS, rows, path, log)
    attitude = _sigmas(cols, ATTITUDE_SIGMA_COLUMNS, rows, path, log)
    outage = None
    if OUTAGE_COLUMN in cols:
        flags = cols[OUTAGE_COLUMN]
        report_rows(log, np.nonzero((flags != 0) & (flags != 1))[0], lambda i: InputError(
            f"{OUTAGE_COLUMN} is {int(flags[i])}; expected 1 (no GPS solution) or 0", path, int(rows[i])))
        outage = flags == 1
    if position is None and attitude is None and outage is None:
        return None
    return EpochQuality(position, attitude, outage)


def read_quality(path: Path, header: list[str] | None = None, log: ProblemLog | None = None) -> EpochQuality | None:
    """The quality columns of a trajectory file (None when it has none); ``header``: its column names, if read.

    Raises
    ------
    InputError
        As :func:`quality_wanted` and :func:`quality_from_table`.
    """
    wanted = quality_wanted(read_header(path) if header is None else header, path)
    if not wanted:
        return None
    cols = read_table(path, wanted, log=log)
    if log is None:
        return quality_from_table(cols, path)
    quality_from_table(readable_rows(cols, log), path, log)  # every bad value logged; the quality is not needed
    return None


def bad_quality_rows(cols: dict[str, np.ndarray]) -> np.ndarray:
    """The rows of a trajectory's columns with a sigma that is not positive and finite, or an outage flag
    other than 0 and 1 (a mask)."""
    bad = np.zeros(cols["_row"].size, dtype=bool)
    for name in (*POSITION_SIGMA_COLUMNS, *ATTITUDE_SIGMA_COLUMNS):
        if name in cols:
            bad |= ~(np.isfinite(cols[name]) & (cols[name] > 0))
    if OUTAGE_COLUMN in cols:
        bad |= (cols[OUTAGE_COLUMN] != 0) & (cols[OUTAGE_COLUMN] != 1)
    return bad


def _sigmas(cols: dict[str, np.ndarray], names: tuple[str, ...], rows: np.ndarray, path: Path,
            log: ProblemLog | None = None) -> np.ndarray | None:
    """One triple of sigma columns as (S, 3), checked positive and finite (with a log: every bad one logged,
    column by column)."""
    if names[0] not in cols:
        return None
    v = np.column_stack([cols[c] for c in names])
    bad = ~(np.isfinite(v) & (v > 0))
    def error(j: int, i: int) -> InputError:
        return InputError(f"{names[j]} is {float(v[i, j])!r}; expected a positive finite sigma", path, int(rows[i]))

    if np.any(bad) and log is None:
        i, j = np.argwhere(bad)[0]
        raise error(int(j), int(i))
    for j in range(len(names)):
        report_rows(log, np.flatnonzero(bad[:, j]), partial(error, j))
    return v


def quality_columns(tr: Trajectory) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The quality columns of a trajectory and their formats, to write beside its samples (empty without any)."""
    q = tr.quality
    columns: dict[str, np.ndarray] = {}
    formats: dict[str, str] = {}
    if q is None:
        return columns, formats
    for names, v in ((POSITION_SIGMA_COLUMNS, q.position_sigma_m), (ATTITUDE_SIGMA_COLUMNS, q.attitude_sigma_deg)):
        if v is not None:
            columns.update({c: v[:, j] for j, c in enumerate(names)})
            formats.update(dict.fromkeys(names, SIGMA_FORMAT))
    if q.gps_outage is not None:
        columns[OUTAGE_COLUMN] = q.gps_outage.astype(np.int64)
    return columns, formats


__all__ = ["ATTITUDE_SIGMA_COLUMNS", "OUTAGE_COLUMN", "POSITION_SIGMA_COLUMNS", "SIGMA_FORMAT", "bad_quality_rows",
           "quality_columns", "quality_from_table", "quality_wanted", "read_quality"]
