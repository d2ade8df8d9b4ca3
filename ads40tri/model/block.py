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
FIXED_SIGMA_M = 1e-5  # sigma of the constraint that holds a control coordinate given with sigma 0 (fixed), metres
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
    camera_index : int
        The camera that flew the strip: its position in :attr:`Block.cameras`
        (0 for a block of one camera).
    """

    name: str
    epoch_s: float
    first_line_time_s: float
    line_period_s: float
    n_rows: int
    trajectory: Trajectory
    line_times_s: np.ndarray | None = field(default=None, compare=False)
    first_row: int = 0
    camera_index: int = 0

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

    @classmethod
    def empty(cls) -> ImageObservations:
        """No observations (a block made from a product before any measurement)."""
        n = np.zeros(0, dtype=np.int64)
        return cls(n, n, n, np.zeros(0), np.zeros(0), np.zeros(0), n)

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

    @classmethod
    def empty(cls) -> ControlPoints:
        """No control points."""
        return cls(np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=object))

    def __len__(self) -> int:
        return int(self.point.size)

    def mask(self) -> np.ndarray:
        """Observed coordinates per control point, boolean (C, 3)."""
        return np.array([CONTROL_MASK[k] for k in self.kind], dtype=bool).reshape(-1, 3)

    def fixed(self) -> np.ndarray:
        """Observed coordinates given with sigma 0: held fixed, boolean (C, 3)."""
        return self.mask() & (self.sigma_m == 0)

    def effective_sigma_m(self) -> np.ndarray:
        """The sigmas the adjustment uses, (C, 3): a fixed coordinate (sigma 0) is held by a constraint of
        :data:`FIXED_SIGMA_M`, tight enough that it does not move (a thousandth of a survey's centimetres)."""
        return np.where(self.fixed(), FIXED_SIGMA_M, self.sigma_m)

@dataclass(frozen=True, init=False)
class Block:
    """A whole triangulation block.

    Parameters
    ----------
    name : str
        Block name.
    cameras : tuple of Camera
        The cameras of the block, one or more (a single :class:`Camera` is
        taken as a tuple of one); each strip names its own by
        :attr:`Strip.camera_index`. :attr:`camera` is the camera of a block
        of one camera.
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
    camera_names : tuple of str
        The name of each camera (``cameras`` in ``block.json``); default
        ``("camera",)`` for one camera and ``camera1``, ``camera2``, ... for several.
    camera : Camera, keyword only
        The camera of a block of one camera, in place of ``cameras``
        (``Block(..., camera=cam)`` and ``dataclasses.replace(block, camera=cam)``
        as before there were several).

    Raises
    ------
    InputError
        If a strip names a camera the block does not have, or camera names
        are missing or repeated.
    """

    name: str
    cameras: tuple
    strips: tuple
    calibration: Calibration
    point_ids: np.ndarray
    observations: ImageObservations
    control: ControlPoints
    settings: BlockSettings = field(default_factory=BlockSettings)
    source: str = "block"
    frame: LocalFrame | None = field(default=None, compare=False)
    camera_names: tuple = ()

    def __init__(self, name: str, cameras: Camera | tuple | None = None, strips: tuple = (),
                 calibration: Calibration | None = None, point_ids: np.ndarray | None = None,
                 observations: ImageObservations | None = None, control: ControlPoints | None = None,
                 settings: BlockSettings | None = None, source: str = "block", frame: LocalFrame | None = None,
                 camera_names: tuple = (), *, camera: Camera | None = None) -> None:
        # ``camera=`` is the one camera of a block of one camera (it replaces ``cameras``, as in dataclasses.replace)
        if camera is not None:
            if cameras is not None and not isinstance(cameras, Camera) and len(tuple(cameras)) > 1:
                raise InputError(f"block {name} has {len(tuple(cameras))} cameras; give them as cameras, not camera",
                                 source)
            cameras = camera
        if cameras is None or calibration is None or point_ids is None or observations is None or control is None:
            raise TypeError("Block needs cameras (or camera), strips, calibration, point_ids, observations and control")
        values = dict(name=name, cameras=cameras, strips=tuple(strips), calibration=calibration, point_ids=point_ids,
                      observations=observations, control=control, settings=settings or BlockSettings(),
                      source=source, frame=frame, camera_names=camera_names)
        for key, value in values.items():
            object.__setattr__(self, key, value)
        self._check_cameras()

    def _check_cameras(self) -> None:
        cams = (self.cameras,) if isinstance(self.cameras, Camera) else tuple(self.cameras)
        if not cams:
            raise InputError("a block needs at least one camera", self.source)
        object.__setattr__(self, "cameras", cams)
        names = tuple(self.camera_names) or (("camera",) if len(cams) == 1 else
                                             tuple(f"camera{i + 1}" for i in range(len(cams))))
        if len(names) != len(cams) or len(set(names)) != len(names):
            raise InputError(f"{len(cams)} cameras need as many distinct names, got {list(names)}", self.source)
        object.__setattr__(self, "camera_names", names)
        for st in self.strips:
            if not 0 <= st.camera_index < len(cams):
                raise InputError(f"strip {st.name} flies camera {st.camera_index}; the block has {len(cams)} "
                                 f"({', '.join(names)})", self.source)

    @property
    def camera(self) -> Camera:
        """The camera of a block of one camera.

        Raises
        ------
        InputError
            If the block has several cameras: then each strip has its own
            (:meth:`strip_camera`).
        """
        if len(self.cameras) != 1:
            raise InputError(f"block {self.name} has {len(self.cameras)} cameras ({', '.join(self.camera_names)}); "
                             "ask for a strip's camera (Block.strip_camera) instead of the block's", self.source)
        return self.cameras[0]

    @property
    def n_cameras(self) -> int:
        """Number of cameras."""
        return len(self.cameras)

    def strip_camera(self, strip: int) -> Camera:
        """The camera of strip ``strip`` (its index)."""
        return self.cameras[self.strips[strip].camera_index]

    def strip_cameras(self) -> np.ndarray:
        """Camera index of each strip, (S,) int."""
        return np.array([s.camera_index for s in self.strips], dtype=np.int64)

    def line_offsets(self) -> np.ndarray:
        """Where each camera's lines start in the block's list of all lines (camera after camera), (C,) int."""
        counts = np.array([len(c.lines) for c in self.cameras], dtype=np.int64)
        return np.cumsum(counts) - counts

    def all_line_names(self) -> tuple:
        """``(camera name, line name)`` of every line of every camera, camera after camera."""
        return tuple((cn, ln) for cn, cam in zip(self.camera_names, self.cameras) for ln in cam.line_names)

    def observation_cameras(self) -> np.ndarray:
        """Camera index of every image observation, (N,) int."""
        return self.strip_cameras()[self.observations.strip]

    def observation_lines(self) -> np.ndarray:
        """Every image observation's line in the block's list of all lines (:meth:`all_line_names`), (N,) int."""
        return self.line_offsets()[self.observation_cameras()] + self.observations.line

    def observation_line_names(self) -> np.ndarray:
        """The CCD line name of every image observation (of its strip's camera), (N,) object."""
        names = np.array([ln for _, ln in self.all_line_names()], dtype=object)
        return names[self.observation_lines()]

    def col_to_focal(self, cols: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Focal-plane ``x``, ``y`` (metres) and focal length (metres) of every image observation.

        Each observation is taken through the camera of its strip;
        ``cols`` replaces the observed Level 0 columns.
        """
        obs = self.observations
        col = obs.col if cols is None else np.asarray(cols, dtype=float)
        if len(self.cameras) == 1:
            x, y = self.cameras[0].col_to_focal(obs.line, col)
            return x, y, np.full(col.shape, self.cameras[0].focal_length_m)
        x, y, f = np.empty(col.shape), np.empty(col.shape), np.empty(col.shape)
        which = self.observation_cameras()
        for i, cam in enumerate(self.cameras):
            sel = which == i
            x[sel], y[sel] = cam.col_to_focal(obs.line[sel], col[sel])
            f[sel] = cam.focal_length_m
        return x, y, f

    def pixel_pitches_m(self) -> np.ndarray:
        """Pixel pitch (metres) of every image observation's camera, (N,)."""
        return np.array([c.pixel_pitch_m for c in self.cameras])[self.observation_cameras()]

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


__all__ = ["CONTROL_KINDS", "CONTROL_MASK", "FIXED_SIGMA_M", "Block", "Calibration", "ControlPoints", "ImageObservations",
           "Strip"]
