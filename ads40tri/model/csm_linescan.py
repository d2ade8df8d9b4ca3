"""The CSM line-scan sensor model of an ISD: line times, the camera, body-fixed poses, ground <-> image.

These are the pieces of ``USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL`` as usgscsm defines them
(``src/UsgsAstroLsSensorModel.cpp``, ``src/Utilities.cpp``), rewritten in vectorised numpy from the
conventions (not the code) and checked against usgscsm's and ISIS's published test values
(``tests/test_csm_isd.py``). :func:`ads40tri.io.csm_isd.read_csm_isd` builds them from a file.

Conventions
-----------
Image coordinates
    CSM ``(line, sample)``: the centre of the first pixel at ``(0.5, 0.5)``. ISIS's ``(sample, line)``
    are CSM + 0.5 on both axes.
Times
    Seconds after the ISD's ``center_ephemeris_time`` (an ephemeris time, TDB seconds past J2000). The line
    scan rate table gives, per segment, a start line, a start time and a line duration:
    ``t(line) = start_time + duration (line - start_line + 0.5)``, in the segment of the last start line at or
    before ``line``.
Frames
    J2000 (inertial) for the ISD's ``instrument_position`` and ``instrument_pointing``; body-fixed (the target's
    frame of ``body_rotation``, e.g. MOON_ME) for everything this module returns. Quaternions are
    ``(w, x, y, z)``, scalar first, Hamilton; ``R(q)`` rotates a vector of the named source frame into the target
    frame (``body_R_sensor @ v_sensor = v_body``).
Sensor frame and look directions
    The frame of ``instrument_pointing`` (a NAIF instrument frame for ALE's ISDs). A pixel's distorted
    focal-plane position ``(x, y)`` (metres) comes from ``focal2pixel`` inverted; the undistorted ``(u, v)``
    from the distortion model; the ray is ``s (u, v, f)`` normalised, with ``s = +1`` when the instrument's
    boresight is ``+z`` (NAIF frames) and ``s = -1`` when it is ``-z`` (usgscsm's synthetic test ISDs). usgscsm
    itself uses ``-(u, v, f)`` for both and lets its ellipsoid intersection pick the nearer point on the whole
    line; the reader tells ``s`` from the data (:func:`boresight_sign`), so that every ray here points at the
    ground.
Interpolation (``scheme``)
    ``"usgscsm"``: as usgscsm builds its model state from an ISD: positions interpolated in J2000 (cubic
    Hermite with the velocities, else cubic Lagrange) onto ``max(n, 25)`` equally spaced times, rotated into the
    body-fixed frame, then 8th-order Lagrange; attitudes composed with the body rotation at the union of the two
    tables' times, slerped onto as many equally spaced times, then 8th-order Lagrange per quaternion component,
    normalised. ``"direct"``: the tables themselves at each time, as ISIS reads them (position by cubic
    Hermite, both rotations by slerp, composed at that time). On the LRO NAC ISDs the two differ by up to about
    0.15 px.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.geometry.geodesy import ray_meets_ellipsoid
from ads40tri.geometry.rotation import matrix_to_quaternion, quaternion_to_matrix, slerp
from ads40tri.model.csm_distortion import MM_PER_M, Distortion

SCHEMES = ("usgscsm", "direct")
MIN_POSITION_NODES = 25          # usgscsm resamples positions onto at least this many equally spaced times
LAGRANGE_ORDER = 8               # usgscsm's order of the uniform Lagrange interpolation
GROUND_TO_IMAGE_TOLERANCE_LINES = 1e-10
GROUND_TO_IMAGE_ITERATIONS = 60
GROUND_TO_IMAGE_COARSE_LINES = 17   # lines over the image on which ground_to_image brackets its solution


# ---------------------------------------------------------------------------------------------------- line times
@dataclass(frozen=True)
class LineScanRate:
    """The ISD's ``line_scan_rate`` table: line times, piecewise linear in the line.

    Parameters
    ----------
    start_lines : numpy.ndarray (k,)
        The line (as written in the ISD) at which each segment starts.
    start_times_s : numpy.ndarray (k,)
        Seconds after the ISD's centre time at which each segment starts.
    line_durations_s : numpy.ndarray (k,)
        Line period of each segment, seconds.
    """

    start_lines: np.ndarray
    start_times_s: np.ndarray
    line_durations_s: np.ndarray

    def _segment_of_line(self, line: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.start_lines, line, side="right") - 1, 0, None)

    def time(self, line: ArrayLike) -> np.ndarray:
        """Seconds after the centre time at which CSM image ``line`` (fractional) was exposed (its middle)."""
        line = np.asarray(line, dtype=float)
        i = self._segment_of_line(line)
        return self.start_times_s[i] + self.line_durations_s[i] * (line - self.start_lines[i] + 0.5)

    def line(self, time_s: ArrayLike) -> np.ndarray:
        """CSM image line exposed at ``time_s`` (seconds after the centre time): the inverse of :meth:`time`."""
        t = np.asarray(time_s, dtype=float)
        segment_start_times = self.start_times_s + 0.5 * self.line_durations_s
        i = np.clip(np.searchsorted(segment_start_times, t, side="right") - 1, 0, None)
        return self.start_lines[i] - 0.5 + (t - self.start_times_s[i]) / self.line_durations_s[i]


# ---------------------------------------------------------------------------------------------------- the camera
@dataclass(frozen=True)
class CsmCamera:
    """The focal plane of a CSM line scanner: pixels <-> focal-plane positions <-> look directions.

    Parameters
    ----------
    focal_length_m : float
    detector_center_line, detector_center_sample : float
        The detector position (detector pixels) of the focal plane's origin (``detector_center``).
    starting_detector_line, starting_detector_sample : float
        The detector position of image line 0 and image sample 0.
    line_summing, sample_summing : float
        Detector pixels per image pixel.
    focal2pixel_lines, focal2pixel_samples : numpy.ndarray (3,)
        ``detector offset = c0 + c1 x + c2 y`` with ``x, y`` in focal-plane millimetres (the ISD's unit):
        pixels and pixels per millimetre.
    distortion : ads40tri.model.csm_distortion.Distortion
    boresight_sign : float
        ``+1`` if a ray is ``+(u, v, f)`` in the sensor frame, ``-1`` if ``-(u, v, f)`` (see the module notes).
    """

    focal_length_m: float
    detector_center_line: float
    detector_center_sample: float
    starting_detector_line: float
    starting_detector_sample: float
    line_summing: float
    sample_summing: float
    focal2pixel_lines: np.ndarray
    focal2pixel_samples: np.ndarray
    distortion: Distortion
    boresight_sign: float = 1.0

    def _focal2pixel(self) -> np.ndarray:
        """The 2 x 2 linear part (pixels per millimetre), rows (line, sample), columns (x, y)."""
        return np.array([self.focal2pixel_lines[1:], self.focal2pixel_samples[1:]])

    def focal_plane(self, sample: ArrayLike, line: ArrayLike = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Distorted focal-plane position (m) of CSM ``sample`` on the detector; ``line`` is the image line
        offset from the detector line (0 for a line scanner's own line)."""
        det_sample = np.asarray(sample, dtype=float) * self.sample_summing + self.starting_detector_sample
        det_line = np.asarray(line, dtype=float) * self.line_summing + self.starting_detector_line
        t_line = det_line - self.detector_center_line - self.focal2pixel_lines[0]
        t_sample = det_sample - self.detector_center_sample - self.focal2pixel_samples[0]
        inverse = np.linalg.inv(self._focal2pixel())
        x = inverse[0, 0] * t_line + inverse[0, 1] * t_sample
        y = inverse[1, 0] * t_line + inverse[1, 1] * t_sample
        return x / MM_PER_M, y / MM_PER_M

    def pixel(self, x_m: ArrayLike, y_m: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``(line offset, sample)`` (CSM image pixels) of a distorted focal-plane position (m)."""
        x, y = np.asarray(x_m, dtype=float) * MM_PER_M, np.asarray(y_m, dtype=float) * MM_PER_M
        det_line = self.focal2pixel_lines[0] + self.focal2pixel_lines[1] * x + self.focal2pixel_lines[2] * y
        det_sample = self.focal2pixel_samples[0] + self.focal2pixel_samples[1] * x + self.focal2pixel_samples[2] * y
        line = (det_line + self.detector_center_line - self.starting_detector_line) / self.line_summing
        sample = (det_sample + self.detector_center_sample - self.starting_detector_sample) / self.sample_summing
        return line, sample

    def look_direction(self, sample: ArrayLike, line: ArrayLike = 0.0) -> np.ndarray:
        """Unit rays (..., 3) in the sensor frame of CSM ``sample`` (and line offset ``line``)."""
        u, v = self.distortion.undistort(*self.focal_plane(sample, line))
        ray = np.stack(np.broadcast_arrays(u, v, self.focal_length_m), axis=-1) * self.boresight_sign
        return ray / np.linalg.norm(ray, axis=-1, keepdims=True)

    def image_position(self, direction: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``(line offset, sample)`` of rays (..., 3) in the sensor frame: the inverse of :meth:`look_direction`.

        The line offset is in image lines from the detector line: 0 for a ray the line itself sees.
        """
        d = np.asarray(direction, dtype=float)
        scale = self.focal_length_m / d[..., 2]
        x, y = self.distortion.distort(d[..., 0] * scale, d[..., 1] * scale)
        return self.pixel(x, y)


# ---------------------------------------------------------------------------------------------------- tables
@dataclass(frozen=True)
class StateTable:
    """Tabulated positions (and velocities), e.g. the ISD's ``instrument_position`` in J2000.

    Parameters
    ----------
    times_s : numpy.ndarray (n,)
        Seconds after the ISD's centre time, increasing.
    positions_m : numpy.ndarray (n, 3)
    velocities_m_s : numpy.ndarray (n, 3) or None
    """

    times_s: np.ndarray
    positions_m: np.ndarray
    velocities_m_s: np.ndarray | None

    def position(self, time_s: ArrayLike) -> np.ndarray:
        """Positions (..., 3), m: cubic Hermite with the velocities, else cubic Lagrange (ALE's "spline")."""
        t = np.asarray(time_s, dtype=float)
        if self.times_s.size == 1:
            v = 0.0 if self.velocities_m_s is None else self.velocities_m_s[0] * (t - self.times_s[0])[..., None]
            return self.positions_m[0] + v
        if self.velocities_m_s is None:
            return _windowed_lagrange(self.times_s, self.positions_m, t, 4)
        i = _interval(self.times_s, t)
        t0, t1 = self.times_s[i], self.times_s[i + 1]
        h = (t1 - t0)[..., None]
        s = ((t - t0) / (t1 - t0))[..., None]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        return (h00 * self.positions_m[i] + h10 * h * self.velocities_m_s[i]
                + h01 * self.positions_m[i + 1] + h11 * h * self.velocities_m_s[i + 1])


@dataclass(frozen=True)
class RotationTable:
    """Tabulated rotations, e.g. the ISD's ``instrument_pointing`` or ``body_rotation``.

    ``frame_R_j2000(t) = constant_rotation @ R(slerp of quaternions at t)``.

    Parameters
    ----------
    times_s : numpy.ndarray (n,)
        Seconds after the ISD's centre time, increasing.
    quaternions : numpy.ndarray (n, 4)
        ``(w, x, y, z)``, rotating J2000 vectors into the time-dependent frame.
    constant_rotation : numpy.ndarray (3, 3)
        From the time-dependent frame to the table's final frame (row-major in the ISD).
    angular_velocities_rad_s : numpy.ndarray (n, 3) or None
        Used only to propagate a one-row table.
    """

    times_s: np.ndarray
    quaternions: np.ndarray
    constant_rotation: np.ndarray
    angular_velocities_rad_s: np.ndarray | None = None
    _nodes: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_nodes", quaternion_to_matrix(self.quaternions))

    def matrix(self, time_s: ArrayLike) -> np.ndarray:
        """``frame_R_j2000`` (..., 3, 3) at ``time_s``, slerped between the bracketing rows (extrapolated beyond)."""
        t = np.asarray(time_s, dtype=float)
        nodes = self._nodes
        if self.times_s.size == 1:
            r = np.broadcast_to(nodes[0], t.shape + (3, 3))
            if self.angular_velocities_rad_s is not None:
                w = self.angular_velocities_rad_s[0]
                r = _axis_angle(w, np.linalg.norm(w) * (t - self.times_s[0])) @ r
            return self.constant_rotation @ r
        i = _interval(self.times_s, t)
        s = (t - self.times_s[i]) / (self.times_s[i + 1] - self.times_s[i])
        return self.constant_rotation @ slerp(nodes[i], nodes[i + 1], s)


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(axis)
    if n == 0.0:
        return np.broadcast_to(np.eye(3), np.shape(angle) + (3, 3))
    k = axis / n
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    a = np.asarray(angle, dtype=float)[..., None, None]
    return np.eye(3) + np.sin(a) * kx + (1.0 - np.cos(a)) * (kx @ kx)


def _interval(times: np.ndarray, t: np.ndarray) -> np.ndarray:
    """ALE's interpolation index: the row at or before ``t``, clamped to ``[0, n - 2]``."""
    return np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)


def _windowed_lagrange(times: np.ndarray, values: np.ndarray, t: np.ndarray, order: int) -> np.ndarray:
    """ALE's Lagrange interpolation: ``order`` nodes (fewer near the ends) around ``t``'s interval."""
    i = _interval(times, t)
    half = np.minimum(np.minimum(i + 1, times.size - i - 1), order // 2)
    out = np.zeros(t.shape + values.shape[1:])
    for h in np.unique(half):
        sel = half == h
        nodes = (i[sel] - h + 1)[:, None] + np.arange(2 * h)
        out[sel] = _lagrange_at(times[nodes], values[nodes], t[sel])
    return out


def _lagrange_at(node_times: np.ndarray, node_values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Lagrange polynomial through ``node_times`` (m, k) and ``node_values`` (m, k, d) at ``t`` (m,)."""
    k = node_times.shape[1]
    weights = np.ones(node_times.shape)
    for j in range(k):
        for m in range(k):
            if m != j:
                weights[:, j] *= (t - node_times[:, m]) / (node_times[:, j] - node_times[:, m])
    return np.einsum("mk,mkd->md", weights, node_values)


def uniform_lagrange(values: np.ndarray, t0_s: float, dt_s: float, time_s: ArrayLike,
                     max_order: int = LAGRANGE_ORDER) -> np.ndarray:
    """usgscsm's Lagrange interpolation of equally spaced samples ``values`` (n, d) at ``time_s``.

    The order is 8 in the interior and drops to 6, 4 and 2 within 3, 2 and 1 intervals of the ends; beyond the
    samples the end interval is extrapolated.
    """
    t = np.asarray(time_s, dtype=float)
    n = values.shape[0]
    f = (t - t0_s) / dt_s
    index = np.clip(np.trunc(f).astype(int), 0, n - 2)
    order = np.where((index >= 3) & (index < n - 4), 8,
                     np.where((index >= 2) & (index < n - 3), 6, np.where((index >= 1) & (index < n - 2), 4, 2)))
    order = np.minimum(order, max_order)
    out = np.zeros(t.shape + values.shape[1:])
    grid = np.arange(n, dtype=float)
    for k in np.unique(order):
        sel = order == k
        nodes = (index[sel] - k // 2 + 1)[:, None] + np.arange(k)
        out[sel] = _lagrange_at(grid[nodes], values[nodes], f[sel])
    return out


# ---------------------------------------------------------------------------------------------------- trajectory
class BodyFixedTrajectory(Protocol):
    """Body-fixed sensor positions and attitudes at any time (seconds after the ISD's centre time)."""

    scheme: str

    def position(self, time_s: ArrayLike) -> np.ndarray:
        """Sensor positions (..., 3), body-fixed, m."""
        ...

    def body_R_sensor(self, time_s: ArrayLike) -> np.ndarray:
        """Rotations (..., 3, 3) from the sensor frame to the body-fixed frame."""
        ...


@dataclass(frozen=True)
class ResampledTrajectory:
    """usgscsm's model state: body-fixed samples on two uniform time grids, read by 8th-order Lagrange.

    Parameters
    ----------
    position_t0_s, position_dt_s : float
        First time and spacing of ``positions_m`` (n, 3), body-fixed, m.
    attitude_t0_s, attitude_dt_s : float
        First time and spacing of ``quaternions`` (m, 4), ``(w, x, y, z)`` of ``body_R_sensor``, sign-continuous.
    """

    position_t0_s: float
    position_dt_s: float
    positions_m: np.ndarray
    attitude_t0_s: float
    attitude_dt_s: float
    quaternions: np.ndarray
    scheme: str = "usgscsm"

    def position(self, time_s: ArrayLike) -> np.ndarray:
        """Sensor positions (..., 3), body-fixed, m."""
        return uniform_lagrange(self.positions_m, self.position_t0_s, self.position_dt_s, time_s)

    def body_R_sensor(self, time_s: ArrayLike) -> np.ndarray:
        """Rotations (..., 3, 3) from the sensor frame to the body-fixed frame."""
        return quaternion_to_matrix(uniform_lagrange(self.quaternions, self.attitude_t0_s, self.attitude_dt_s, time_s))


@dataclass(frozen=True)
class DirectTrajectory:
    """The ISD's J2000 tables composed with the body rotation at each time (ISIS's reading)."""

    instrument_position: StateTable
    instrument_pointing: RotationTable
    body_rotation: RotationTable
    scheme: str = "direct"

    def position(self, time_s: ArrayLike) -> np.ndarray:
        """Sensor positions (..., 3), body-fixed, m."""
        p = self.instrument_position.position(time_s)
        return np.einsum("...ij,...j->...i", self.body_rotation.matrix(time_s), p)

    def body_R_sensor(self, time_s: ArrayLike) -> np.ndarray:
        """Rotations (..., 3, 3) from the sensor frame to the body-fixed frame."""
        return self.body_rotation.matrix(time_s) @ np.swapaxes(self.instrument_pointing.matrix(time_s), -1, -2)


def sign_continuous(quaternions: np.ndarray) -> np.ndarray:
    """Quaternions (n, 4) with signs flipped so that each one is on the same side as the one before."""
    q = np.array(quaternions, dtype=float)
    for k in range(1, q.shape[0]):
        if q[k] @ q[k - 1] < 0.0:
            q[k] = -q[k]
    return q


def resampled_trajectory(instrument_position: StateTable, instrument_pointing: RotationTable,
                         body_rotation: RotationTable) -> ResampledTrajectory:
    """usgscsm's resampling of an ISD's tables into its body-fixed model state (see the module notes)."""
    tp = instrument_position.times_s
    n = max(tp.size, MIN_POSITION_NODES)
    p_times = np.linspace(tp[0], tp[-1], n)
    exact = np.isin(p_times, tp)
    j2000 = instrument_position.position(p_times)
    j2000[exact] = instrument_position.positions_m[np.searchsorted(tp, p_times[exact])]
    positions = np.einsum("nij,nj->ni", body_rotation.matrix(p_times), j2000)

    merged = np.union1d(body_rotation.times_s, instrument_pointing.times_s)
    nodes = DirectTrajectory(instrument_position, instrument_pointing, body_rotation).body_R_sensor(merged)
    a_times = np.linspace(merged[0], merged[-1], merged.size)
    i = _interval(merged, a_times)
    s = (a_times - merged[i]) / (merged[i + 1] - merged[i])
    quaternions = sign_continuous(matrix_to_quaternion(slerp(nodes[i], nodes[i + 1], s)))
    return ResampledTrajectory(float(p_times[0]), float(p_times[1] - p_times[0]), positions,
                               float(a_times[0]), float(a_times[1] - a_times[0]), quaternions)


# ---------------------------------------------------------------------------------------------------- the sensor
@dataclass(frozen=True)
class LinescanModel:
    """A CSM line scanner: line times, camera, body-fixed trajectory and the body's radii.

    Parameters
    ----------
    line_scan_rate : LineScanRate
    camera : CsmCamera
    trajectory : ResampledTrajectory or DirectTrajectory
    semi_major_m, semi_minor_m : float
        The body's radii (the ISD's ``radii``).
    image_lines : int
        The image's number of lines (where :meth:`ground_to_image` looks first).
    """

    line_scan_rate: LineScanRate
    camera: CsmCamera
    trajectory: ResampledTrajectory | DirectTrajectory
    semi_major_m: float
    semi_minor_m: float
    image_lines: int

    def pose(self, line: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Body-fixed sensor position (..., 3), m, and ``body_R_sensor`` (..., 3, 3) of CSM image ``line``."""
        t = self.line_scan_rate.time(line)
        return self.trajectory.position(t), self.trajectory.body_R_sensor(t)

    def ray(self, line: ArrayLike, sample: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Origin (..., 3), m, and unit direction (..., 3) of the rays of CSM pixels, body-fixed."""
        line, sample = np.broadcast_arrays(np.asarray(line, dtype=float), np.asarray(sample, dtype=float))
        position, rotation = self.pose(line)
        return position, np.einsum("...ij,...j->...i", rotation, self.camera.look_direction(sample))

    def image_to_ground(self, line: ArrayLike, sample: ArrayLike, height_m: ArrayLike = 0.0
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Body-fixed points (..., 3), m, where the rays of CSM pixels meet the ellipsoid of radii + ``height_m``.

        As usgscsm: the ellipsoid's axes are the body's radii plus the height (exact at height 0 and on a
        sphere). Returns the points and a mask of the rays that meet it; a ray that misses gets its point
        nearest the scaled ellipsoid, as in usgscsm.
        """
        origin, direction = self.ray(line, sample)
        h = np.asarray(height_m, dtype=float)
        return ray_meets_ellipsoid(origin, direction, self.semi_major_m + h, self.semi_minor_m + h)

    def ground_to_image(self, points_m: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """CSM ``(line, sample)`` of body-fixed points (..., 3), m.

        The line is where the camera of that line sees the point on its own detector line (line offset 0):
        bracketed on :data:`GROUND_TO_IMAGE_COARSE_LINES` lines spread over the image, then found by the
        secant method kept inside the bracket (bisection when a step leaves it), to
        :data:`GROUND_TO_IMAGE_TOLERANCE_LINES`. A point outside the image's lines starts from the nearest
        coarse line and is extrapolated.
        """
        x = np.asarray(points_m, dtype=float)
        shape = x.shape[:-1]
        flat = x.reshape(-1, 3)
        low, high, low_sign, line, offset = self._bracket(flat)
        bracketed = np.isfinite(low) & np.isfinite(high)
        previous_line, previous_offset = line, offset
        step = offset                                       # the first step: where this line's camera sees it
        for _ in range(GROUND_TO_IMAGE_ITERATIONS):
            done = np.abs(offset) <= GROUND_TO_IMAGE_TOLERANCE_LINES
            if np.all(done):
                break
            candidate = line + step
            outside = bracketed & ~((candidate > np.minimum(low, high)) & (candidate < np.maximum(low, high)))
            candidate = np.where(outside, 0.5 * (low + high), candidate)
            candidate = np.where(done, line, candidate)
            previous_line, previous_offset = line, offset
            line = candidate
            offset, _ = self._offset(line, flat)
            moved = line != previous_line
            slope = (offset - previous_offset) / np.where(moved, line - previous_line, 1.0)
            ok = moved & (slope != 0.0) & np.isfinite(slope)
            step = np.where(ok, -offset / np.where(ok, slope, 1.0), offset)
            same = np.sign(offset) == low_sign
            low = np.where(bracketed & same, line, low)
            high = np.where(bracketed & ~same, line, high)
        offset, sample = self._offset(line, flat)
        return (line + offset).reshape(shape), sample.reshape(shape)

    def _bracket(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per point: the two coarse lines around the solution (NaN when not bracketed), the sign of the
        offset at the first, a start line and its offset."""
        n_lines = self.image_lines
        coarse = np.linspace(0.0, n_lines, GROUND_TO_IMAGE_COARSE_LINES)
        offsets = np.stack([self._offset(np.full(points.shape[0], c), points)[0] for c in coarse], axis=1)
        # a sign change across one coarse interval whose offsets add up to about its width (a spurious one, far off
        # the image where the distortion model has no inverse, does not)
        width = np.abs(offsets[:, :-1]) + np.abs(offsets[:, 1:])
        change = (np.sign(offsets[:, :-1]) != np.sign(offsets[:, 1:])) & (width <= 3.0 * (coarse[1] - coarse[0]))
        has = change.any(axis=1)
        k = np.argmax(change, axis=1)
        nearest = np.argmin(np.where(np.isfinite(offsets), np.abs(offsets), np.inf), axis=1)
        rows = np.arange(points.shape[0])
        low = np.where(has, coarse[k], np.nan)
        high = np.where(has, coarse[np.minimum(k + 1, coarse.size - 1)], np.nan)
        start = np.where(has, k + (np.abs(offsets[rows, k + 1]) < np.abs(offsets[rows, k])), nearest)
        return low, high, np.sign(offsets[rows, k]), coarse[start], offsets[rows, start]

    def _offset(self, line: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        position, rotation = self.pose(line)
        d = np.einsum("...ji,...j->...i", rotation, points - position)
        return self.camera.image_position(d)


def boresight_sign(camera: CsmCamera, trajectory: ResampledTrajectory | DirectTrajectory, time_s: float,
                   centre_sample: float) -> float:
    """``+1`` if ``+(u, v, f)`` of ``centre_sample`` at ``time_s`` points towards the body's centre, else ``-1``."""
    ray = np.array(camera.look_direction(centre_sample)) * camera.boresight_sign
    position = trajectory.position(np.array(time_s))
    toward = -position @ (trajectory.body_R_sensor(np.array(time_s)) @ ray)
    return 1.0 if toward > 0.0 else -1.0


__all__ = ["LAGRANGE_ORDER", "MIN_POSITION_NODES", "SCHEMES", "BodyFixedTrajectory", "CsmCamera",
           "DirectTrajectory", "LineScanRate", "LinescanModel", "ResampledTrajectory", "RotationTable", "StateTable",
           "boresight_sign", "resampled_trajectory", "sign_continuous", "uniform_lagrange"]
