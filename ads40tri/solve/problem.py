"""From a block to the arrays of the adjustment: fixes, observations, state.

:func:`build_problem` places the orientation fixes, evaluates the GPS/IMU
trajectory once at every observation and fix time, and makes initial values
(fixes from GPS/IMU, points by forward intersection). Nothing here depends on
GTSAM; the factor graph and the batch linearizer both read a :class:`Problem`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ads40tri.errors import InputError
from ads40tri.geometry.rotation import exp_so3, se3_translation_jacobian, slerp
from ads40tri.model import fixes
from ads40tri.model.addparams import AdditionalParameters, Values
from ads40tri.model.block import Block
from ads40tri.model.epoch_quality import FixQuality, fix_quality
from ads40tri.model.keys import KeyMap
from ads40tri.model.sensor import intersect_rays, ray_directions
from ads40tri.settings import ModelSwitches

if TYPE_CHECKING:
    from ads40tri.solve.normal_equations import CachedStructure


@dataclass(frozen=True)
class State:
    """Values of all variables.

    Attributes
    ----------
    world_R_fix : numpy.ndarray, shape (K, 3, 3)
        Fix attitudes ``world_R_sensor``.
    fix_centre_m : numpy.ndarray, shape (K, 3)
        Fix projection centres, world frame, metres.
    points_m : numpy.ndarray, shape (P, 3)
        Ground points, world frame, metres.
    sensor_R_imu : numpy.ndarray, shape (3, 3)
        Misalignment.
    lever_arm_m : numpy.ndarray, shape (3,)
        Lever arm, sensor frame, metres.
    extra : addparams.Values or None
        Additional parameters (self-calibration, datum, strip GPS); None
        when the block estimates none.
    user : gtsam.Values or None
        Variables of the user's own (keys outside the key alphabet), with
        factors added to the adjustment; None without any. :meth:`retract`
        leaves them as they are (the adjustment moves them on GTSAM's
        manifolds).
    """

    world_R_fix: np.ndarray
    fix_centre_m: np.ndarray
    points_m: np.ndarray
    sensor_R_imu: np.ndarray
    lever_arm_m: np.ndarray
    extra: Values | None = None
    user: Any = None  # gtsam.Values of the user's variables (GTSAM is not imported here)

    def retract(self, d_fix: np.ndarray, d_points: np.ndarray, d_mis: np.ndarray, d_lever: np.ndarray,
                d_extra: np.ndarray | None = None, params: AdditionalParameters | None = None) -> State:
        """Apply tangent steps as ``gtsam.Values.retract`` does.

        ``d_fix`` (K, 6) is ``[w, v]`` per fix (Pose3 Expmap:
        ``R Exp(w)``, ``X + R V(w) v``); points and the lever arm add; the
        misalignment moves as ``M Exp(d_mis)``; ``d_extra`` moves the
        additional parameters described by ``params``
        (:meth:`ads40tri.model.addparams.Values.retract`).

        Raises
        ------
        ValueError
            If ``d_extra`` moves additional parameters but ``params`` is None.
        """
        w, v = d_fix[:, :3], d_fix[:, 3:]
        step = np.einsum("nij,nj->ni", self.world_R_fix @ se3_translation_jacobian(w), v)
        extra = self.extra
        if extra is not None and d_extra is not None and d_extra.size:
            if params is None:
                raise ValueError("a step of the additional parameters needs their description (params)")
            extra = extra.retract(params, d_extra)
        return State(
            self.world_R_fix @ exp_so3(w),
            self.fix_centre_m + step,
            self.points_m + d_points,
            self.sensor_R_imu @ exp_so3(d_mis),
            self.lever_arm_m + d_lever,
            extra,
            self.user,
        )


@dataclass(frozen=True)
class Problem:
    """Everything the adjustment needs, as arrays (see module docstring).

    Fix arrays have length K (all strips, strip after strip); observation
    arrays have length N (one per image observation of the block).
    """

    block: Block
    fix_strip: np.ndarray  # (K,) strip index of each fix
    fix_local: np.ndarray  # (K,) index of the fix within its strip
    fix_time_s: np.ndarray  # (K,) fix time, seconds from the strip epoch
    fix_interval_s: np.ndarray  # (S,) nominal interval per strip
    flying_height_m: np.ndarray  # (S,) mean height above ground per strip
    ground_speed_m_s: np.ndarray  # (S,) mean ground speed per strip
    fix_ref_R: np.ndarray  # (K,3,3) T_obs(t_k) attitude (a priori calibration)
    fix_ref_centre: np.ndarray  # (K,3) T_obs(t_k) centre
    gps_antenna_m: np.ndarray  # (K,3) GPS antenna at the fix times
    imu_R: np.ndarray  # (K,3,3) IMU attitude at the fix times
    obs_time_s: np.ndarray  # (N,)
    obs_k: np.ndarray  # (N,) global index of the earlier fix
    obs_c: np.ndarray  # (N,) interpolation coefficient towards fix k
    obs_R: np.ndarray  # (N,3,3) reference attitude at the line time
    obs_centre: np.ndarray  # (N,3) reference centre at the line time
    obs_xy_m: np.ndarray  # (N,2) measured focal-plane coordinates
    obs_sigma_m: np.ndarray  # (N,) a priori sigma of a focal-plane coordinate, metres
    prior_R_imu: np.ndarray  # (3,3) a priori misalignment
    prior_lever_arm_m: np.ndarray  # (3,)
    initial: State
    keymap: KeyMap
    params: AdditionalParameters | None = None  # additional parameters estimated (None: none)
    obs_line: np.ndarray | None = None  # (N,) line of each observation among all cameras' lines (None: the CCD line)
    obs_focal_m: float | np.ndarray = 0.0  # focal length of each observation's camera (a scalar for one camera)
    # (K,) True where the fix's strip has a projection-centre trajectory (no lever arm, no misalignment);
    # None when no strip has one
    fix_projection_centre: np.ndarray | None = None
    # GPS/IMU sigmas and GPS outages at the fixes from the trajectories' per-sample quality columns
    # (ads40tri.model.epoch_quality); None when no trajectory has any (the block-wide sigmas apply)
    quality: FixQuality | None = None
    # structures derived from the image rows' pattern (ads40tri.solve.normal_equations), kept for the next
    # linearization of the same observations; not part of the problem's value
    structures: list[CachedStructure] = field(default_factory=list, repr=False, compare=False)

    @property
    def n_fixes(self) -> int:
        """Number of orientation fixes."""
        return int(self.fix_time_s.size)

    @property
    def switches(self) -> ModelSwitches:
        """The model switches in effect: the block's, without the lever arm and misalignment when no strip needs them.

        A block whose strips all have projection-centre trajectories has no
        lever arm and no misalignment to estimate (:func:`calibration_note`).
        """
        sw = self.block.settings.switches
        if self.fix_projection_centre is not None and bool(np.all(self.fix_projection_centre)):
            return replace(sw, estimate_lever_arm=False, estimate_misalignment=False)
        return sw

    @property
    def lines(self) -> np.ndarray:
        """Line of each observation among the lines of all cameras (the CCD line for one camera)."""
        return self.block.observations.line if self.obs_line is None else self.obs_line

    def gsd_m(self) -> float:
        """Mean nadir ground sample distance of the block, metres (over the strips and their cameras)."""
        if self.block.n_cameras == 1:
            cam = self.block.camera
            return float(np.mean(self.flying_height_m) * cam.pixel_pitch_m / cam.focal_length_m)
        scale = np.array([self.block.strip_camera(i).pixel_pitch_m / self.block.strip_camera(i).focal_length_m
                          for i in range(len(self.block.strips))])
        return float(np.mean(self.flying_height_m * scale))

    def gps_sigma_m(self) -> np.ndarray:
        """GPS antenna sigma at every fix (K, 3), world x, y, z, metres: the trajectory's, else the block-wide."""
        if self.quality is not None:
            return self.quality.gps_sigma_m
        return np.tile(np.asarray(self.block.settings.stochastic.gps_sigma_m, float), (self.n_fixes, 1))

    def imu_sigma_deg(self) -> np.ndarray:
        """IMU attitude sigma at every fix (K, 3), about the IMU x, y, z axes, degrees."""
        if self.quality is not None:
            return self.quality.imu_sigma_deg
        return np.tile(np.asarray(self.block.settings.stochastic.imu_sigma_deg, float), (self.n_fixes, 1))

    def gps_outage(self) -> np.ndarray:
        """True (K,) at the fixes in a GPS outage: they take no GPS observation."""
        return self.quality.gps_outage if self.quality is not None else np.zeros(self.n_fixes, bool)

    def gps_weights(self) -> np.ndarray:
        """Inverse GPS sigmas (K, 3), 1/m; 0 at the fixes in a GPS outage."""
        return np.where(self.gps_outage()[:, None], 0.0, 1.0 / self.gps_sigma_m())

    def imu_weights(self) -> np.ndarray:
        """Inverse IMU sigmas (K, 3), 1/rad."""
        return 1.0 / np.radians(self.imu_sigma_deg())

    def fixes_of_strip(self, strip: int) -> np.ndarray:
        """Global fix indices of one strip."""
        return np.nonzero(self.fix_strip == strip)[0]


class ProjectionCentreNote(UserWarning):
    """Issued when the lever arm and misalignment asked for are left out: every strip's trajectory is the projection centre."""


def calibration_note(block: Block) -> str | None:
    """Why the lever arm and misalignment are not estimated although the switches ask for them, or None.

    A projection-centre trajectory (:mod:`ads40tri.model.trajectory`) is the
    exterior orientation itself: no lever arm and no misalignment apply to
    it. When every strip has one, the block has neither variable.
    """
    sw = block.settings.switches
    asked = (sw.use_gps and sw.estimate_lever_arm) or (sw.use_imu and sw.estimate_misalignment)
    if not asked or not all(s.trajectory.is_projection_centre for s in block.strips):
        return None
    return ("the lever arm and the misalignment are not estimated: every strip's trajectory is the projection "
            "centre (trajectory_kind projection_centre), to which neither applies")


def _reference_poses(block: Block, t: np.ndarray, strip: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``T_obs(t)`` with the a priori calibration for times of several strips."""
    cal = block.calibration
    r = np.empty(t.shape + (3, 3))
    x = np.empty(t.shape + (3,))
    for i, s in enumerate(block.strips):
        sel = strip == i
        if np.any(sel):
            r[sel], x[sel] = s.trajectory.sensor_poses(t[sel], cal.lever_arm_m, cal.sensor_R_imu, what)
    return r, x


def _check_observation_times(block: Block, t: np.ndarray) -> None:
    obs = block.observations
    for i, s in enumerate(block.strips):
        t0, t1 = s.trajectory.span
        bad = np.nonzero((obs.strip == i) & ((t < t0) | (t > t1)))[0]
        if bad.size:
            j = int(bad[0])
            raise InputError(
                f"observation of point {block.point_ids[obs.point[j]]} on strip {s.name} at row "
                f"{obs.row[j]:.3f} (time {t[j]:.3f} s) lies outside the trajectory span "
                f"{t0:.3f} .. {t1:.3f} s of {s.trajectory.source}",
                f"{block.source}/image_points.csv",
                int(obs.source_row[j]),
            )


def initial_points(block: Block, obs_R: np.ndarray, obs_centre: np.ndarray, obs_xy: np.ndarray,
                   focal_m: float | np.ndarray | None = None) -> np.ndarray:
    """Forward intersection of all image rays through ``T_obs``; control where rays fail.

    ``focal_m`` is the focal length of each observation's camera (default: the block's camera).
    """
    d = ray_directions(obs_R, obs_xy, block.camera.focal_length_m if focal_m is None else focal_m)
    pts, _cond = intersect_rays(block.observations.point, obs_centre, d, block.n_points)
    ctrl = block.control
    full = ctrl.kind == "full"
    bad = ~np.isfinite(pts[:, 0])
    for j in np.nonzero(full)[0]:
        if bad[ctrl.point[j]]:
            pts[ctrl.point[j]] = ctrl.xyz_m[j]
    bad = ~np.isfinite(pts[:, 0])
    if np.any(bad):
        i = int(np.argmax(bad))
        raise InputError(
            f"point {block.point_ids[i]}: its rays do not intersect (parallel or one ray)",
            f"{block.source}/image_points.csv",
        )
    return pts


def _strip_geometry(block: Block, obs_centre: np.ndarray, points: np.ndarray,
                    t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flying height above ground and ground speed per strip."""
    obs = block.observations
    heights, speeds = [], []
    for i, s in enumerate(block.strips):
        sel = obs.strip == i
        if not np.any(sel):
            raise InputError(f"strip {s.name} has no image observations", f"{block.source}/image_points.csv")
        heights.append(float(np.mean(obs_centre[sel, 2] - points[obs.point[sel], 2])))
        tr = s.trajectory
        lo, hi = np.searchsorted(tr.time_s, [t[sel].min(), t[sel].max()])
        lo, hi = max(lo - 1, 0), min(hi + 1, tr.time_s.size - 1)
        dist = np.linalg.norm(tr.antenna_m[hi, :2] - tr.antenna_m[lo, :2])
        speeds.append(float(dist / (tr.time_s[hi] - tr.time_s[lo])))
        if not (heights[-1] > 0 and speeds[-1] > 0):
            raise InputError(
                f"strip {s.name}: flying height above the points {heights[-1]:.1f} m and ground speed "
                f"{speeds[-1]:.2f} m/s; both must be positive (is the trajectory or the camera geometry wrong?)",
                tr.source,
            )
    return np.array(heights), np.array(speeds)


def _place_fixes(block: Block, t: np.ndarray, heights: np.ndarray,
                 speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    obs = block.observations
    sp = block.settings.fix_spacing
    strip_of, local, times, intervals = [], [], [], []
    for i, s in enumerate(block.strips):
        sel = obs.strip == i
        interval = fixes.fix_interval_s(sp, block.strip_camera(i), heights[i], speeds[i])
        if sp.cover == "scan":  # all rows (a row may be measured up to half a line beyond the first and last)
            first = float(min(s.row_to_time(s.first_row - 0.5), t[sel].min()))
            last = float(max(s.row_to_time(s.last_row + 0.5), t[sel].max()))
        else:
            first, last = float(t[sel].min()), float(t[sel].max())
        ft = fixes.fix_times(first, last, interval, s.trajectory.span)
        strip_of.append(np.full(ft.size, i))
        local.append(np.arange(ft.size))
        times.append(ft)
        intervals.append(interval)
    return np.concatenate(strip_of), np.concatenate(local), np.concatenate(times), np.array(intervals)


def _locate_all(block: Block, fix_strip: np.ndarray, fix_time: np.ndarray,
                t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    obs = block.observations
    k = np.empty(t.size, dtype=np.int64)
    c = np.empty(t.size)
    for i in range(len(block.strips)):
        sel = obs.strip == i
        idx = np.nonzero(fix_strip == i)[0]
        kl, c[sel] = fixes.locate(fix_time[idx], t[sel])
        k[sel] = idx[kl]
    return k, c


def build_problem(block: Block) -> Problem:
    """Place the fixes and precompute all arrays of the adjustment.

    Raises
    ------
    InputError
        For observations outside a trajectory's span, strips without
        observations and points whose rays do not intersect.
    """
    block.check_consistency()
    note = calibration_note(block)
    if note is not None:
        warnings.warn(note, ProjectionCentreNote, stacklevel=2)
    obs = block.observations
    several = block.n_cameras > 1
    t = block.observation_times()
    _check_observation_times(block, t)
    x, y, f = block.col_to_focal()
    obs_xy = np.column_stack([x, y])
    focal: float | np.ndarray = f if several else block.camera.focal_length_m
    traj_R, traj_centre = _reference_poses(block, t, obs.strip, "an image observation")
    points = initial_points(block, traj_R, traj_centre, obs_xy, focal)
    heights, speeds = _strip_geometry(block, traj_centre, points, t)
    fix_strip, fix_local, fix_time, intervals = _place_fixes(block, t, heights, speeds)
    ref_R, ref_centre = _reference_poses(block, fix_time, fix_strip, "an orientation fix")
    k, c = _locate_all(block, fix_strip, fix_time, t)
    sw = block.settings.switches
    if sw.interpolate_with_trajectory and (sw.use_gps or sw.use_imu):
        obs_R, obs_centre = traj_R, traj_centre
    else:  # plain interpolation between the reference poses at the fixes (eq. 3, no eq. 5)
        obs_R = slerp(ref_R[k + 1], ref_R[k], c)
        obs_centre = c[:, None] * ref_centre[k] + (1 - c[:, None]) * ref_centre[k + 1]
    gps = np.empty((fix_time.size, 3))
    imu = np.empty((fix_time.size, 3, 3))
    for i, s in enumerate(block.strips):
        sel = fix_strip == i
        gps[sel], imu[sel] = s.trajectory.interpolate(fix_time[sel], "an orientation fix")
    cal = block.calibration
    found = AdditionalParameters.of(block)
    params = found if found.size else None
    initial = State(ref_R.copy(), ref_centre.copy(), points, cal.sensor_R_imu.copy(), np.array(cal.lever_arm_m, float),
                    None if params is None else Values.zero(params))
    keymap = KeyMap(
        tuple(block.strip_names[i] for i in fix_strip), tuple(int(v) for v in fix_local), tuple(block.point_ids),
        tuple(block.strip_names), tuple(block.camera_names) if several else (),
    )
    centre_kind = np.array([s.trajectory.is_projection_centre for s in block.strips])
    trajectories = [s.trajectory for s in block.strips]
    sto = block.settings.stochastic
    quality = None
    if any(tr.quality is not None for tr in trajectories):
        quality = fix_quality(trajectories, fix_strip, fix_time, sto.gps_sigma_m, sto.imu_sigma_deg)
    pitch = block.pixel_pitches_m() if several else block.camera.pixel_pitch_m
    return Problem(
        block=block, fix_strip=fix_strip, fix_local=fix_local, fix_time_s=fix_time,
        fix_interval_s=intervals, flying_height_m=heights, ground_speed_m_s=speeds,
        fix_ref_R=ref_R, fix_ref_centre=ref_centre, gps_antenna_m=gps, imu_R=imu,
        obs_time_s=t, obs_k=k, obs_c=c, obs_R=obs_R, obs_centre=obs_centre, obs_xy_m=obs_xy,
        obs_sigma_m=obs.sigma_px * pitch, prior_R_imu=cal.sensor_R_imu,
        prior_lever_arm_m=np.asarray(cal.lever_arm_m, float), initial=initial, keymap=keymap, params=params,
        obs_line=block.observation_lines() if several else None, obs_focal_m=focal,
        fix_projection_centre=centre_kind[fix_strip] if np.any(centre_kind) else None, quality=quality,
    )


__all__ = ["Problem", "ProjectionCentreNote", "State", "build_problem", "calibration_note", "initial_points"]
