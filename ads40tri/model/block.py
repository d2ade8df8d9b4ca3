"""The block: camera, strips, observations and settings as numpy arrays.

A :class:`Block` holds no per-observation Python objects: image observations
and control points are columns of arrays indexed by observation. Points are
numbered ``0 .. n_points - 1`` in the order of :attr:`Block.point_ids`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import InputError
from ads40tri.geometry.frames import LocalFrame
from ads40tri.geometry.rotation import opk_to_matrix
from ads40tri.model.camera import Camera
from ads40tri.model.trajectory import Trajectory
from ads40tri.settings import BlockSettings

CONTROL_KINDS = ("full", "horizontal", "vertical", "check")
# which coordinates each kind of control point observes (x, y, z)
CONTROL_MASK = {
    "full": (True, True, True),
    "horizontal": (True, True, False),
    "vertical": (False, False, True),
    "check": (False, False, False),
}


@dataclass(frozen=True)
class Strip:
    """One flight strip (one scene per CCD line).

    Parameters
    ----------
    name : str
        Strip name used in ``image_points.csv`` and file names.
    epoch_s : float
        Absolute time (e.g. GPS seconds of week) of the strip's time origin;
        every other time of the strip is relative to it.
    first_line_time_s : float
        Time of the first Level 0 row (row ``first_row``), seconds from the epoch.
    line_period_s : float
        Time between consecutive rows, seconds.
    n_rows : int
        Number of Level 0 rows.
    trajectory : Trajectory
        GPS/IMU samples.
    line_times_s : numpy.ndarray or None
        Optional per-row time table (length ``n_rows``, rows ``first_row``
        onwards) that replaces ``first_line_time_s + (row - first_row) * line_period_s``.
    first_row : int
        The number of the first row: rows are ``first_row .. first_row +
        n_rows - 1``, each the centre of its pixel (0 by default; 1 for a
        product that counts rows from 1, as DIMAP and ISIS do).
    """

    name: str
    epoch_s: float
    first_line_time_s: float
    line_period_s: float
    n_rows: int
    trajectory: Trajectory
    line_times_s: np.ndarray | None = field(default=None, compare=False)
    first_row: int = 0

    @property
    def last_row(self) -> int:
        """The number of the last row, ``first_row + n_rows - 1``."""
        return self.first_row + self.n_rows - 1

    def rows(self, step: int = 1) -> np.ndarray:
        """Every ``step``-th row from the first (integers)."""
        return np.arange(self.first_row, self.last_row + 1, max(1, int(step)))

    def row_to_time(self, row: ArrayLike) -> np.ndarray:
        """Level 0 rows (float) -> times, seconds from the epoch."""
        row = np.asarray(row, dtype=float) - self.first_row
        if self.line_times_s is None:
            return self.first_line_time_s + row * self.line_period_s
        return np.interp(row, np.arange(self.line_times_s.size), self.line_times_s)

    def mid_scan_time_s(self) -> float:
        """The middle of the scan (the first and the last row), seconds from the epoch: a strip GPS drift's zero."""
        return 0.5 * float(self.row_to_time(self.first_row) + self.row_to_time(self.last_row))

    def time_to_row(self, time_s: ArrayLike) -> np.ndarray:
        """Times (seconds from the epoch) -> Level 0 rows (float)."""
        time_s = np.asarray(time_s, dtype=float)
        if self.line_times_s is None:
            return self.first_row + (time_s - self.first_line_time_s) / self.line_period_s
        return self.first_row + np.interp(time_s, self.line_times_s, np.arange(self.line_times_s.size))


@dataclass(frozen=True)
class Calibration:
    """GPS/IMU calibration: lever arm and misalignment (a priori or adjusted).

    Parameters
    ----------
    lever_arm_m : numpy.ndarray, shape (3,)
        GPS antenna offset from the projection centre in the sensor frame, metres.
    misalignment_deg : numpy.ndarray, shape (3,)
        Omega, phi, kappa (degrees) of ``sensor_R_imu``: the IMU attitude is
        ``world_R_imu = world_R_sensor @ sensor_R_imu`` (seed eq. 9).
    """

    lever_arm_m: np.ndarray
    misalignment_deg: np.ndarray

    @property
    def sensor_R_imu(self) -> np.ndarray:
        """The misalignment as a rotation matrix."""
        return opk_to_matrix(self.misalignment_deg)


@dataclass(frozen=True)
class ImageObservations:
    """Level 0 image observations, one entry per (point, strip, CCD line).

    Attributes are arrays of equal length N: ``point`` (point index),
    ``strip`` (strip index), ``line`` (CCD line index), ``row``, ``col``
    (Level 0, pixels), ``sigma_px`` (a priori sigma, pixels) and
    ``source_row`` (1-based row in the file they came from, for messages).
    """

    point: np.ndarray
    strip: np.ndarray
    line: np.ndarray
    row: np.ndarray
    col: np.ndarray
    sigma_px: np.ndarray
    source_row: np.ndarray

    def __len__(self) -> int:
        return int(self.point.size)


@dataclass(frozen=True)
class ControlPoints:
    """Ground control and check points.

    Attributes: ``point`` (point index), ``xyz_m`` (C, 3) world coordinates,
    ``sigma_m`` (C, 3), ``kind`` (C,) one of :data:`CONTROL_KINDS`.
    """

    point: np.ndarray
    xyz_m: np.ndarray
    sigma_m: np.ndarray
    kind: np.ndarray

    def __len__(self) -> int:
        return int(self.point.size)

    def mask(self) -> np.ndarray:
        """Observed coordinates per control point, boolean (C, 3)."""
        return np.array([CONTROL_MASK[k] for k in self.kind], dtype=bool).reshape(-1, 3)

@dataclass(frozen=True)
class Block:
    """A whole triangulation block.

    Parameters
    ----------
    name : str
        Block name.
    camera : Camera
        The focal plane.
    strips : tuple of Strip
        Flight strips.
    calibration : Calibration
        A priori lever arm and misalignment.
    point_ids : numpy.ndarray of str
        User id of each point.
    observations : ImageObservations
        Image observations.
    control : ControlPoints
        Control and check points.
    settings : BlockSettings
        Stochastic model, fix spacing, switches and LM settings.
    source : str
        Folder or file the block came from.
    frame : LocalFrame or None
        The mapping CRS and the local frame of the block's coordinates
        (:mod:`ads40tri.geometry.frames`); None for a block in a local Cartesian frame only.
    """

    name: str
    camera: Camera
    strips: tuple
    calibration: Calibration
    point_ids: np.ndarray
    observations: ImageObservations
    control: ControlPoints
    settings: BlockSettings = field(default_factory=BlockSettings)
    source: str = "block"
    frame: LocalFrame | None = field(default=None, compare=False)

    @property
    def strip_names(self) -> tuple:
        """Names of the strips in order."""
        return tuple(s.name for s in self.strips)

    @property
    def n_points(self) -> int:
        """Number of points."""
        return int(self.point_ids.size)

    def observation_times(self) -> np.ndarray:
        """Time of every image observation, seconds from its strip's epoch."""
        t = np.empty(len(self.observations))
        for i, strip in enumerate(self.strips):
            sel = self.observations.strip == i
            t[sel] = strip.row_to_time(self.observations.row[sel])
        return t

    def rays_per_point(self) -> np.ndarray:
        """Number of image observations of each point."""
        return np.bincount(self.observations.point, minlength=self.n_points)

    def check_consistency(self) -> None:
        """Raise :class:`InputError` for structural problems of the observations."""
        rays = self.rays_per_point()
        full = np.zeros(self.n_points, dtype=bool)
        full[self.control.point[self.control.kind == "full"]] = True
        weak = np.nonzero((rays < 2) & ~full)[0]
        if weak.size:
            i = int(weak[0])
            rows = self.observations.source_row[self.observations.point == i]
            raise InputError(
                f"point {self.point_ids[i]} has {int(rays[i])} ray{'s' if rays[i] != 1 else ''}; "
                "a tie or check point needs at least 2",
                f"{self.source}/image_points.csv",
                int(rows[0]) if rows.size else None,
            )


__all__ = ["CONTROL_KINDS", "CONTROL_MASK", "Block", "Calibration", "ControlPoints", "ImageObservations", "Strip"]
