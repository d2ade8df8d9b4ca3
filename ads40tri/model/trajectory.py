"""GPS/IMU trajectories and the sensor trajectory ``T_obs(t)`` (numpy only).

A :class:`Trajectory` holds high-rate samples of one strip: time (seconds
from the strip epoch), GPS antenna position in the world frame (metres) and
IMU attitude ``world_R_imu``, and optionally the antenna velocity. How it
is interpolated between samples is the strip's
:class:`~ads40tri.settings.TrajectoryInterpolation`: positions linearly (the
default), by Lagrange polynomials or by cubic Hermite curves with the
velocities; attitudes geodesically (SO(3) slerp, the default) or by a cubic
curve on SO(3) (:mod:`ads40tri.model.interpolation`).

The sensor pose derived from it, with the a priori lever arm ``a`` (sensor
frame, metres) and misalignment ``M = sensor_R_imu``, is::

    world_R_sensor(t) = world_R_imu(t) @ M.T
    X_sensor(t)       = antenna(t) - world_R_sensor(t) @ a

which inverts the observation equations of the GPS (seed eq. 17) and of the
IMU (seed eq. 9) at every sample.

A trajectory of kind ``"projection_centre"`` holds the exterior orientation
itself: its positions are the projection centre and its attitudes
``world_R_sensor`` (as a satellite product or an external orientation
gives them), so that ``X_sensor(t) = position(t)`` and ``world_R_sensor(t) =
attitude(t)``; the lever arm and the misalignment do not apply to it. The
sample arrays keep their names (``antenna_m``, ``world_R_imu``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import InputError, TimeSpanError
from ads40tri.geometry.rotation import exp_so3, log_so3
from ads40tri.model import interpolation
from ads40tri.model.epoch_quality import EpochQuality
from ads40tri.settings import TrajectoryInterpolation

TIME_TOLERANCE_S = 1e-9  # a time this close outside the span is clamped
GPS_IMU = "gps_imu"  # samples of the GPS antenna and the IMU attitude (the lever arm and misalignment apply)
PROJECTION_CENTRE = "projection_centre"  # samples of the projection centre and world_R_sensor themselves
TRAJECTORY_KINDS = (GPS_IMU, PROJECTION_CENTRE)


@dataclass(frozen=True)
class Trajectory:
    """High-rate GPS/IMU samples of one strip.

    Parameters
    ----------
    time_s : numpy.ndarray, shape (S,)
        Strictly increasing sample times, seconds from the strip epoch.
    antenna_m : numpy.ndarray, shape (S, 3)
        GPS antenna positions in the world frame, metres.
    world_R_imu : numpy.ndarray, shape (S, 3, 3)
        IMU attitudes.
    source : str
        Where the samples came from (a file name), used in messages.
    velocity_m_s : numpy.ndarray, shape (S, 3), or None
        Antenna velocities in the world frame, metres per second (needed by
        ``interpolation.position = "hermite"``).
    interpolation : TrajectoryInterpolation
        How positions and attitudes are interpolated between samples.
    file_frame : str
        The frame of the file the samples came from, kept so that a block
        written again keeps it: ``"ecef"`` for a file in the datum's ECEF,
        ``""`` for the others (local Cartesian or geographic).
    kind : str
        What the samples are: ``"gps_imu"`` (the GPS antenna and the IMU
        attitude ``world_R_imu``) or ``"projection_centre"`` (the projection
        centre and ``world_R_sensor``; see the module docstring).
    quality : EpochQuality or None
        Per-sample GPS/IMU sigmas and GPS outage flags
        (:mod:`ads40tri.model.epoch_quality`); None: the block-wide sigmas
        apply everywhere and the GPS has no outage.
    """

    time_s: np.ndarray
    antenna_m: np.ndarray
    world_R_imu: np.ndarray
    source: str = "trajectory"
    velocity_m_s: np.ndarray | None = field(default=None, compare=False)
    interpolation: TrajectoryInterpolation = field(default_factory=TrajectoryInterpolation)
    file_frame: str = field(default="", compare=False)
    kind: str = GPS_IMU
    quality: EpochQuality | None = field(default=None, compare=False)
    _rel_rotvec: np.ndarray = field(init=False, repr=False, compare=False)  # (S-1, 3) Log of neighbours' relative rotation
    # (S-1, 3) each: end tangents of the cubic attitude curves (attitude "cubic" only, else empty)
    _tangents: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)
    # (S - order + 1, order): the Lagrange windows' denominators (position "lagrange" only, else empty)
    _denominators: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = self.time_s
        if t.ndim != 1 or t.size < 2:
            raise InputError("a trajectory needs at least two samples", self.source)
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if bad.size:
            raise InputError(
                f"times must increase strictly; time {t[bad[0] + 1]!r} does not follow {t[bad[0]]!r}",
                self.source,
                int(bad[0]) + 2,
            )
        if self.kind not in TRAJECTORY_KINDS:
            raise InputError(f"trajectory kind {self.kind!r} is unknown; valid: {', '.join(TRAJECTORY_KINDS)}",
                             self.source)
        self._check_interpolation()
        if self.quality is not None:
            self.quality.check(t.size, self.source)
        # relative rotation between neighbouring samples, computed once
        rel = log_so3(np.swapaxes(self.world_R_imu[:-1], -1, -2) @ self.world_R_imu[1:])
        object.__setattr__(self, "_rel_rotvec", rel)
        tangents = (np.zeros((0, 3)), np.zeros((0, 3)))
        if self.interpolation.attitude == "cubic":
            tangents = interpolation.cubic_rotation_tangents(t, self.world_R_imu, rel)
        object.__setattr__(self, "_tangents", tangents)
        how = self.interpolation
        denominators = np.zeros((0, 0))
        if how.position == "lagrange" and how.order is not None:
            denominators = interpolation.lagrange_denominators(t, how.order)
        object.__setattr__(self, "_denominators", denominators)

    @property
    def is_projection_centre(self) -> bool:
        """True if the samples are the projection centre and ``world_R_sensor`` (no lever arm, no misalignment)."""
        return self.kind == PROJECTION_CENTRE

    def _check_interpolation(self) -> None:
        """Refuse an interpolation the samples cannot support."""
        how, n = self.interpolation, self.time_s.size
        v = self.velocity_m_s
        if v is not None:
            v = np.asarray(v, dtype=float)
            object.__setattr__(self, "velocity_m_s", v)
        if v is not None and (np.shape(v) != (n, 3) or not np.all(np.isfinite(v))):
            raise InputError(f"the velocities must be {n} finite 3-vectors (one per sample), got shape "
                             f"{np.shape(v)}", self.source)
        if how.position == "hermite" and v is None:
            raise InputError("position interpolation 'hermite' needs the antenna velocities (columns vx, vy, vz, "
                             "m/s); the trajectory has none", self.source)
        if how.position == "lagrange" and how.order is not None and n < how.order:
            raise InputError(f"position interpolation 'lagrange' of order {how.order} needs at least {how.order} "
                             f"samples; the trajectory has {n}", self.source)

    @property
    def span(self) -> tuple[float, float]:
        """First and last sample time, seconds."""
        return float(self.time_s[0]), float(self.time_s[-1])

    def _locate(self, t: ArrayLike, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times clipped to the span (inside the tolerance), their intervals ``i`` and fractions ``s``."""
        times = np.asarray(t, dtype=float)
        t0, t1 = self.span
        outside = (times < t0 - TIME_TOLERANCE_S) | (times > t1 + TIME_TOLERANCE_S) | ~np.isfinite(times)
        if np.any(outside):
            first = times.ravel()[np.argmax(outside.ravel())]
            raise TimeSpanError(
                f"{what} at time {first:.6f} s is outside the recorded span "
                f"{t0:.6f} .. {t1:.6f} s",
                self.source,
            )
        clipped = np.clip(times, t0, t1)
        i = np.clip(np.searchsorted(self.time_s, clipped, side="right") - 1, 0, self.time_s.size - 2)
        s = (clipped - self.time_s[i]) / (self.time_s[i + 1] - self.time_s[i])
        return clipped, i, s

    def interpolate(self, t: ArrayLike, what: str = "a time") -> tuple[np.ndarray, np.ndarray]:
        """Antenna positions (..., 3) and IMU attitudes (..., 3, 3) at times ``t``.

        The scheme is :attr:`interpolation`; at a sample's time every scheme
        returns the sample itself.

        Raises
        ------
        TimeSpanError
            If a time lies outside the recorded span.
        """
        t, i, s = self._locate(t, what)
        pos, rot = self._interpolate_flat(t.ravel(), i.ravel(), s.ravel())
        pos, rot = pos.reshape(i.shape + (3,)), rot.reshape(i.shape + (3, 3))
        last = s == 1.0  # the last sample itself, not the end of the last interval
        if np.any(last):
            pos = np.where(last[..., None], self.antenna_m[-1], pos)
            rot = np.where(last[..., None, None], self.world_R_imu[-1], rot)
        return pos, rot

    def _interpolate_flat(self, t: np.ndarray, i: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 3) and attitudes (N, 3, 3) at times ``t`` (N,) in intervals ``i`` at fractions ``s``."""
        how = self.interpolation
        if how.position == "lagrange":
            assert how.order is not None  # TrajectoryInterpolation gives lagrange an order
            pos = interpolation.lagrange(self.time_s, self.antenna_m, t, i, s, how.order, self._denominators)
        elif how.position == "hermite":
            assert self.velocity_m_s is not None  # checked when the trajectory was made
            pos = interpolation.hermite(self.time_s, self.antenna_m, self.velocity_m_s, i, s)
        else:
            pos = self.antenna_m[i] + s[:, None] * (self.antenna_m[i + 1] - self.antenna_m[i])
        if how.attitude == "cubic":
            rot = interpolation.cubic_rotations(self.world_R_imu, self._rel_rotvec, *self._tangents, i, s)
        else:
            rot = self.world_R_imu[i] @ exp_so3(s[:, None] * self._rel_rotvec[i])
        return pos, rot

    def sensor_poses(
        self,
        t: ArrayLike,
        lever_arm_m: ArrayLike,
        sensor_R_imu: ArrayLike,
        what: str = "a time",
    ) -> tuple[np.ndarray, np.ndarray]:
        """Sensor poses ``T_obs(t)``: (``world_R_sensor`` (..., 3, 3), centre (..., 3)).

        Parameters
        ----------
        t : numpy.ndarray
            Times, seconds from the strip epoch.
        lever_arm_m : numpy.ndarray, shape (3,)
            A priori GPS lever arm in the sensor frame, metres.
        sensor_R_imu : numpy.ndarray, shape (3, 3)
            A priori misalignment (boresight).

        A projection-centre trajectory returns its samples' interpolation
        as they are (``lever_arm_m`` and ``sensor_R_imu`` do not apply).
        """
        pos, rot_imu = self.interpolate(t, what)
        if self.is_projection_centre:
            return rot_imu, pos
        r_sensor = rot_imu @ np.asarray(sensor_R_imu).T
        centre = pos - r_sensor @ np.asarray(lever_arm_m, dtype=float)
        return r_sensor, centre


__all__ = ["GPS_IMU", "PROJECTION_CENTRE", "TIME_TOLERANCE_S", "TRAJECTORY_KINDS", "Trajectory"]
