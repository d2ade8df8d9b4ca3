"""Reading and writing ``trajectory_<strip>.csv``: the GPS/IMU samples of a strip.

Three forms, told apart by their columns:

- Cartesian in the block's world frame: ``time_s, x_m, y_m, z_m``, the IMU
  attitude ``world_R_imu`` as omega-phi-kappa degrees, a quaternion or the
  rotation matrix row by row (``r11 .. r33``), optional antenna velocities
  ``vx, vy, vz`` in m/s;
- Cartesian in ECEF (the datum of the block's mapping CRS, or the
  body-fixed frame of another body): ``time_s, ecef_x_m, ecef_y_m,
  ecef_z_m``, the attitude ``ecef_R_imu`` in any of these forms, optional Earth-fixed velocities ``vx, vy, vz`` in ECEF
  axes; a satellite's orbit and attitude as products give them;
- geographic (latitude, longitude, height, roll, pitch, heading,
  :mod:`ads40tri.io.mapping_files`).

ECEF and geographic files are read into the local frame of the block's
mapping CRS, ECEF by a rigid transform (no geodetic conversion at all), and
written back in their own form. Times are written exactly (float64).

Every form may also carry sigmas per sample and GPS outage flags
(:mod:`ads40tri.io.trajectory_sigmas`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ads40tri.errors import InputError
from ads40tri.geometry.rotation import matrix_to_opk, matrix_to_quaternion, opk_to_matrix, quaternion_to_matrix
from ads40tri.io import mapping_files
from ads40tri.io.problem_log import ProblemLog, increasing_rows, keep_rows, readable_rows, report_rows
from ads40tri.io.tables import FLOAT64, read_header, read_table, write_table
from ads40tri.io.trajectory_sigmas import (
    bad_quality_rows,
    quality_columns,
    quality_from_table,
    quality_wanted,
    read_quality,
)
from ads40tri.model.epoch_quality import EpochQuality
from ads40tri.model.trajectory import Trajectory
from ads40tri.settings import TrajectoryInterpolation

if TYPE_CHECKING:
    from ads40tri.geometry.frames import LocalFrame

TRAJECTORY_COLUMNS = {"time_s": float, "x_m": float, "y_m": float, "z_m": float}
ECEF_COLUMNS = ("ecef_x_m", "ecef_y_m", "ecef_z_m")  # a trajectory in the datum's ECEF, metres
ECEF = "ecef"  # Trajectory.file_frame of a trajectory read from an ECEF file
OPK_COLUMNS = ("omega_deg", "phi_deg", "kappa_deg")
QUATERNION_COLUMNS = ("qw", "qx", "qy", "qz")
VELOCITY_COLUMNS = ("vx", "vy", "vz")  # optional antenna velocity, m/s, world frame
MATRIX_COLUMNS = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))  # the attitude matrix, row by row
ORTHONORMAL_TOLERANCE = 1e-6  # |R^T R - I| accepted for a rotation matrix in a file


def read_trajectory(path: Path, frame: LocalFrame | None = None,
                    interpolation: TrajectoryInterpolation | None = None, log: ProblemLog | None = None) -> Trajectory:
    """Read ``trajectory_<strip>.csv``: time, antenna x, y, z, attitude (opk or quaternion), optional velocity.

    The optional quality columns (sigmas per sample, GPS outages;
    :mod:`ads40tri.io.trajectory_sigmas`) are read with the samples. An
    ECEF file (``ecef_x_m, ecef_y_m, ecef_z_m``) and a geographic file
    (latitude, longitude, roll, pitch, heading) are read into the local
    frame of ``frame``.

    Parameters
    ----------
    path : pathlib.Path
        The trajectory file.
    frame : LocalFrame or None
        The block's mapping frame (for a geographic file).
    interpolation : TrajectoryInterpolation or None
        How the trajectory is interpolated (the strip's ``interpolation``);
        None: linear positions and slerp attitudes.
    log : ProblemLog or None
        With a log, the bad rows of a Cartesian or ECEF file are logged
        (every one) and left out, and the file is noted as read in part.
    """
    tr, quality = _read_samples(path, frame, interpolation, log)
    return tr if quality is None else replace(tr, quality=quality)


def _read_samples(path: Path, frame: LocalFrame | None, interpolation: TrajectoryInterpolation | None,
                  log: ProblemLog | None = None) -> tuple[Trajectory, EpochQuality | None]:
    """The samples of a trajectory file in any of its forms (see :func:`read_trajectory`) and their quality
    columns (None without any), read with the samples in one pass over a Cartesian file."""
    how = interpolation or TrajectoryInterpolation()
    header = read_header(path)
    if mapping_files.is_geographic(header):
        if how.position == "hermite":
            raise InputError("position interpolation 'hermite' needs velocities, and a geographic trajectory "
                             f"carries none; use a Cartesian file with columns {', '.join(VELOCITY_COLUMNS)}, or "
                             "'lagrange'", path)
        return mapping_files.read_geographic_trajectory(path, frame, how, log), read_quality(path, header, log)
    ecef = any(c in header for c in ECEF_COLUMNS)
    if ecef and frame is None:
        raise InputError(f"the trajectory is in ECEF ({', '.join(ECEF_COLUMNS)}), so block.json needs a "
                         f"{mapping_files.SECTION!r} section naming the CRS of its datum, e.g. {{\"crs\": \"EPSG:4978\"}}",
                         path)
    position = {"time_s": float, **dict.fromkeys(ECEF_COLUMNS, float)} if ecef else TRAJECTORY_COLUMNS
    velocity = dict.fromkeys(VELOCITY_COLUMNS, float) if any(c in header for c in VELOCITY_COLUMNS) else {}
    velocity_and_quality = {**velocity, **quality_wanted(header, path)}  # the quality columns read beside the samples
    if all(c in header for c in OPK_COLUMNS):
        cols = _readable(read_table(path, {**position, **dict.fromkeys(OPK_COLUMNS, float), **velocity_and_quality},
                                    log=log), path, log)
        rot = opk_to_matrix(np.column_stack([cols[c] for c in OPK_COLUMNS]))
    elif all(c in header for c in QUATERNION_COLUMNS):
        cols = _readable(read_table(path, {**position, **dict.fromkeys(QUATERNION_COLUMNS, float),
                                           **velocity_and_quality}, log=log), path, log)
        q = np.column_stack([cols[c] for c in QUATERNION_COLUMNS])
        zero = np.linalg.norm(q, axis=1) < 1e-9
        report_rows(log, np.nonzero(zero)[0], lambda i: InputError("the quaternion is zero; expected a rotation",
                                                                   path, int(cols["_row"][i])))
        q[zero] = (1.0, 0.0, 0.0, 0.0)  # with a log: the row is left out below
        rot = quaternion_to_matrix(q)
        cols["_keep"] = ~zero
    elif all(c in header for c in MATRIX_COLUMNS):
        cols = _readable(read_table(path, {**position, **dict.fromkeys(MATRIX_COLUMNS, float), **velocity_and_quality},
                                    log=log), path, log)
        rot, cols["_keep"] = _rotations(np.column_stack([cols[c] for c in MATRIX_COLUMNS]).reshape(-1, 3, 3),
                                        cols["_row"], path, log)
    else:
        raise InputError(f"missing attitude columns; expected {', '.join(OPK_COLUMNS)}, {', '.join(QUATERNION_COLUMNS)} "
                         f"or {', '.join(MATRIX_COLUMNS)}", path)
    if log is not None:
        cols, rot = _collected(cols, rot, path, log)
    if cols["time_s"].size < 2:
        raise InputError(f"a trajectory needs at least two samples, got {cols['time_s'].size}", path)
    check_increasing(cols["time_s"], cols["_row"], path)
    cols.pop("_keep", None)
    pos = np.column_stack([cols[c] for c in (ECEF_COLUMNS if ecef else ("x_m", "y_m", "z_m"))])
    vel = np.column_stack([cols[c] for c in VELOCITY_COLUMNS]) if velocity else None
    quality = quality_from_table(cols, path)
    if not ecef:
        return Trajectory(cols["time_s"], pos, rot, str(path), vel, how), quality
    assert frame is not None  # refused above
    lat, lon, _ = frame.ecef_to_geographic(pos)
    frame.check_area(lat, lon, "the trajectory sample", path, cols["_row"])
    return Trajectory(cols["time_s"], frame.ecef_to_local(pos), frame.ecef_to_local_rotation(rot), str(path),
                      None if vel is None else frame.ecef_to_local_vector(vel), how, ECEF), quality


def _rotations(m: np.ndarray, rows: np.ndarray, path: Path,
               log: ProblemLog | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rotation matrices given row by row, checked to be rotations (1e-6) and made exactly orthonormal; and the
    mask of those that are (with a log, the others are logged and replaced by the identity)."""
    err = np.abs(np.swapaxes(m, -1, -2) @ m - np.eye(3)).max(axis=(1, 2))
    bad = ~(err < ORTHONORMAL_TOLERANCE) | ~(np.linalg.det(m) > 0)
    report_rows(log, np.nonzero(bad)[0], lambda i: InputError(
        f"r11 .. r33 are not a rotation (|R^T R - I| = {err[i]:.1e}, det {np.linalg.det(m[i]):.6f}); "
        f"expected an orthonormal matrix of determinant 1 to {ORTHONORMAL_TOLERANCE:g}", path, int(rows[i])))
    m[bad] = np.eye(3)
    u, _, vt = np.linalg.svd(m)
    return u @ vt, ~bad


def _readable(cols: dict[str, np.ndarray], path: Path, log: ProblemLog | None) -> dict[str, np.ndarray]:
    """The columns without their unreadable rows (with a log; the file is then noted as read in part)."""
    if log is not None and cols.get("_bad", np.zeros(0, bool)).any():
        log.files.add(str(path))
    return readable_rows(cols, log)


def _collected(cols: dict[str, np.ndarray], rot: np.ndarray, path: Path,
               log: ProblemLog) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """With a log: every bad quality value and every time that does not increase logged, and their rows (and
    those of bad attitudes) left out, so that the samples kept make a trajectory."""
    quality_from_table(cols, path, log)
    keep = cols.pop("_keep", np.ones(rot.shape[0], dtype=bool)) & ~bad_quality_rows(cols)
    t, rows = cols["time_s"], cols["_row"]
    check_increasing(t[keep], rows[keep], path, log)
    keep[keep] = increasing_rows(t[keep])
    if not keep.all():
        log.files.add(str(path))
    return keep_rows(cols, keep), rot[keep]


def check_increasing(t: np.ndarray, rows: np.ndarray, path: Path, log: ProblemLog | None = None) -> None:
    """Raise :class:`InputError` at the first time that does not follow its predecessor (with a log: log each)."""
    report_rows(log, np.nonzero(np.diff(t) <= 0)[0] + 1, lambda i: InputError(
        f"times must increase strictly; time {float(t[i])!r} does not follow {float(t[i - 1])!r}", path, int(rows[i])))


def write_ecef_trajectory(path: Path, tr: Trajectory, frame: LocalFrame) -> None:
    """An ECEF trajectory file: times and quaternions exactly (float64), positions to 1 um, velocities to 1 nm/s."""
    pos = frame.local_to_ecef(tr.antenna_m)
    q = matrix_to_quaternion(frame.local_to_ecef_rotation(tr.world_R_imu))
    columns: dict[str, np.ndarray] = {"time_s": tr.time_s, **{c: pos[:, j] for j, c in enumerate(ECEF_COLUMNS)},
                                      **{c: q[:, j] for j, c in enumerate(QUATERNION_COLUMNS)}}
    formats = {"time_s": FLOAT64, **dict.fromkeys(ECEF_COLUMNS, "%.6f"), **dict.fromkeys(QUATERNION_COLUMNS, FLOAT64)}
    if tr.velocity_m_s is not None:
        vel = frame.local_to_ecef_vector(tr.velocity_m_s)
        columns.update({c: vel[:, j] for j, c in enumerate(VELOCITY_COLUMNS)})
        formats.update(dict.fromkeys(VELOCITY_COLUMNS, "%.9f"))
    extra, extra_formats = quality_columns(tr)
    write_table(path, {**columns, **extra}, {**formats, **extra_formats})


def write_trajectory(path: Path, tr: Trajectory) -> None:
    """A Cartesian trajectory file: times exactly (float64), positions to 1 um, angles to 1e-10 degrees."""
    opk = matrix_to_opk(tr.world_R_imu)
    columns: dict[str, np.ndarray] = {"time_s": tr.time_s, "x_m": tr.antenna_m[:, 0], "y_m": tr.antenna_m[:, 1],
                                      "z_m": tr.antenna_m[:, 2], "omega_deg": opk[:, 0], "phi_deg": opk[:, 1],
                                      "kappa_deg": opk[:, 2]}
    formats = {"time_s": FLOAT64, "x_m": "%.6f", "y_m": "%.6f", "z_m": "%.6f",
               "omega_deg": "%.10f", "phi_deg": "%.10f", "kappa_deg": "%.10f"}
    if tr.velocity_m_s is not None:
        for j, c in enumerate(VELOCITY_COLUMNS):
            columns[c] = tr.velocity_m_s[:, j]
            formats[c] = "%.9f"
    extra, extra_formats = quality_columns(tr)
    write_table(path, {**columns, **extra}, {**formats, **extra_formats})


__all__ = ["ECEF", "ECEF_COLUMNS", "MATRIX_COLUMNS", "OPK_COLUMNS", "ORTHONORMAL_TOLERANCE", "QUATERNION_COLUMNS",
           "TRAJECTORY_COLUMNS", "VELOCITY_COLUMNS", "check_increasing", "read_trajectory", "write_ecef_trajectory",
           "write_trajectory"]
