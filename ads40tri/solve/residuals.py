"""Residuals and Jacobians of every observation group, vectorised (numpy only).

Each ``*_residuals`` function returns *unwhitened* residuals in natural units
and, on request, Jacobians in GTSAM's tangent spaces (fix ``[w, v]``, Point3
additive, Rot3 right-multiplied). The GTSAM factors (:mod:`ads40tri.solve.factor_graph`) call them for
one factor at a time and the batch linearizer calls them for all factors at
once, so both paths evaluate the same model.

Observation equations
---------------------
- image (seed eqs. 1-8): :func:`ads40tri.model.sensor.pushbroom_residuals`;
- GPS at fix k (eq. 17): ``X_k + R_k a - antenna_k``, metres, world frame;
- IMU at fix k (eq. 9): ``Log(R_imu_k^T R_k M)``, radians, IMU frame, with
  ``M = sensor_R_imu``;
- control point: ``P - C``, metres, observed coordinates only;
- priors: ``a - a0`` (metres), ``Log(M0^T M)`` (radians).

At the fixes of a strip whose trajectory is the projection centre
(``Problem.fix_projection_centre``) the GPS and IMU observations are of the
projection centre and of ``world_R_sensor``: there ``a = 0`` and ``M = I``,
and those rows do not depend on the lever arm or the misalignment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ads40tri.geometry.rotation import log_so3, right_jacobian_inverse, skew
from ads40tri.model import addparams
from ads40tri.model.camera import Camera
from ads40tri.model.selfcal import Corrections
from ads40tri.model.sensor import BATCH_MIN_OBSERVATIONS, fix_corrections, pushbroom_residuals
from ads40tri.solve import gauss_markov
from ads40tri.solve.problem import Problem, State
from ads40tri.solve.weights import ObservationWeights


def gps_residuals(world_R_fix: np.ndarray, fix_centre: np.ndarray, lever_arm: np.ndarray, antenna: np.ndarray,
                  jacobians: bool = False,
                  centre_only: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """GPS residuals (K, 3) and Jacobians w.r.t. fix (K, 3, 6) and lever arm (K, 3, 3) (None without ``jacobians``).

    ``centre_only`` (K,) marks fixes whose observation is the projection
    centre itself: there the lever arm is zero and its Jacobian too.
    """
    if centre_only is not None:
        return _gps_residuals_masked(world_R_fix, fix_centre, lever_arm, antenna, jacobians, centre_only)
    r = fix_centre + np.einsum("kij,j->ki", world_R_fix, lever_arm) - antenna
    if not jacobians:
        return r, None, None
    j_fix = np.concatenate([-world_R_fix @ skew(lever_arm), world_R_fix], axis=2)
    return r, j_fix, world_R_fix.copy()


def _gps_residuals_masked(world_R_fix: np.ndarray, fix_centre: np.ndarray, lever_arm: np.ndarray, antenna: np.ndarray,
                          jacobians: bool, centre_only: np.ndarray) -> tuple[np.ndarray, np.ndarray | None,
                                                                             np.ndarray | None]:
    """:func:`gps_residuals` with a lever arm per fix: zero where ``centre_only``."""
    lever = np.where(np.asarray(centre_only, bool)[:, None], 0.0, np.asarray(lever_arm, float))
    r = fix_centre + np.einsum("kij,kj->ki", world_R_fix, lever) - antenna
    if not jacobians:
        return r, None, None
    j_fix = np.concatenate([-world_R_fix @ skew(lever), world_R_fix], axis=2)
    return r, j_fix, np.where(np.asarray(centre_only, bool)[:, None, None], 0.0, world_R_fix)


def imu_residuals(world_R_fix: np.ndarray, sensor_R_imu: np.ndarray, imu_R: np.ndarray,
                  jacobians: bool = False) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """IMU residuals (K, 3) and Jacobians w.r.t. fix (K, 3, 6) and misalignment (K, 3, 3) (None without ``jacobians``).

    ``sensor_R_imu`` is one misalignment (3, 3) or one per fix (K, 3, 3).
    """
    r = log_so3(np.swapaxes(imu_R, -1, -2) @ world_R_fix @ sensor_R_imu)
    if not jacobians:
        return r, None, None
    jr_inv = right_jacobian_inverse(r)
    j_rot = jr_inv @ np.swapaxes(sensor_R_imu, -1, -2)
    j_fix = np.concatenate([j_rot, np.zeros_like(j_rot)], axis=2)
    return r, j_fix, jr_inv


def fix_misalignments(sensor_R_imu: np.ndarray, centre_only: np.ndarray | None) -> np.ndarray:
    """The misalignment at each fix: ``sensor_R_imu`` (3, 3), or per fix (K, 3, 3) with the identity where ``centre_only``."""
    if centre_only is None:
        return sensor_R_imu
    return np.where(np.asarray(centre_only, bool)[:, None, None], np.eye(3), sensor_R_imu)


def rotation_prior_residual(rotation: np.ndarray, prior: np.ndarray,
                            jacobians: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """``Log(prior^T R)`` (3,) and its Jacobian (3, 3) (None without ``jacobians``)."""
    r = log_so3(prior.T @ rotation)
    return r, (right_jacobian_inverse(r) if jacobians else None)


@dataclass
class Linearization:
    """Whitened residuals and Jacobian blocks of all model factors.

    Image: ``image_r`` (N, 2), ``image_jk``/``image_jk1`` (N, 2, 6),
    ``image_jp`` (N, 2, 3). GPS: ``gps_r`` (K, 3), ``gps_jfix`` (K, 3, 6),
    ``gps_jlever`` (K, 3, 3). IMU: ``imu_r``, ``imu_jfix``, ``imu_jmis``.
    Control: ``ctrl_r`` (C, 3) with zeros in unobserved coordinates,
    ``ctrl_w`` (C, 3) the inverse sigmas (0 where unobserved). Priors:
    ``lever_r``/``lever_j``, ``mis_r``/``mis_j`` (3,), (3, 3). Groups that
    are switched off are ``None``. Jacobian fields are ``None`` when only
    residuals were asked for.

    Additional parameters (:mod:`ads40tri.model.addparams`), columns relative to
    the start of their group: ``image_jx`` (N, 2, p) on ``image_xcols``
    (N, p), ``gps_jx`` (K, 3, p) on ``gps_xcols``, ``imu_jx`` on
    ``imu_xcols``, and their priors ``x_prior_r`` (q,), ``x_prior_j`` (q, q).

    GPS/IMU errors correlated in time (:mod:`ads40tri.solve.gauss_markov`):
    each GPS and IMU row also touches the previous fix of its strip,
    ``fix_prev`` (K,), with ``gps_jprev``/``imu_jprev`` (K, 3, 6) (zero at
    the start of a strip); ``None`` for the white model.
    """

    image_r: np.ndarray
    image_jk: np.ndarray | None = None
    image_jk1: np.ndarray | None = None
    image_jp: np.ndarray | None = None
    gps_r: np.ndarray | None = None
    gps_jfix: np.ndarray | None = None
    gps_jlever: np.ndarray | None = None
    imu_r: np.ndarray | None = None
    imu_jfix: np.ndarray | None = None
    imu_jmis: np.ndarray | None = None
    ctrl_r: np.ndarray | None = None
    ctrl_w: np.ndarray | None = None
    lever_r: np.ndarray | None = None
    lever_j: np.ndarray | None = None
    mis_r: np.ndarray | None = None
    mis_j: np.ndarray | None = None
    image_jx: np.ndarray | None = None
    image_xcols: np.ndarray | None = None
    gps_jx: np.ndarray | None = None
    gps_xcols: np.ndarray | None = None
    imu_jx: np.ndarray | None = None
    imu_xcols: np.ndarray | None = None
    x_prior_r: np.ndarray | None = None
    x_prior_j: np.ndarray | None = None
    gps_jprev: np.ndarray | None = None
    imu_jprev: np.ndarray | None = None
    fix_prev: np.ndarray | None = None
    robust_cost: float | None = None  # cost under a robust loss, when one is used

    def prior_residuals(self) -> tuple[np.ndarray, ...]:
        """Whitened residuals of all priors (lever arm, misalignment, additional parameters)."""
        return tuple(r for r in (self.lever_r, self.mis_r, self.x_prior_r) if r is not None)

    def cost(self) -> float:
        """GTSAM's error: half the sum of squared whitened residuals."""
        total = 0.0
        for r in (self.image_r, self.gps_r, self.imu_r, self.ctrl_r, self.lever_r, self.mis_r, self.x_prior_r):
            if r is not None:
                total += float(np.sum(r * r))
        return 0.5 * total


def control_weights(problem: Problem) -> np.ndarray:
    """Inverse sigmas (C, 3) of the control points, 0 for unobserved coordinates."""
    ctrl = problem.block.control
    with np.errstate(divide="ignore"):
        return np.where(ctrl.mask(), 1.0 / ctrl.effective_sigma_m(), 0.0)


def evaluate(problem: Problem, state: State, jacobians: bool = False,
             weights: ObservationWeights | None = None) -> Linearization:
    """Whitened residuals (and Jacobians) of every factor of the model.

    Parameters
    ----------
    weights : ObservationWeights, optional
        Multipliers of the whitened factors (0 excludes one).
    """
    lin = _image_part(problem, state, jacobians, image_row_scale(problem, weights))
    _add_fix_rows(problem, state, lin, jacobians, weights)
    return lin


def image_row_scale(problem: Problem, weights: ObservationWeights | None) -> np.ndarray:
    """Multipliers (N,) of the image rows: the whitening (1/metres) times the image weights."""
    row_scale = 1.0 / problem.obs_sigma_m
    if weights is not None and weights.image is not None:
        row_scale = row_scale * weights.image
    return row_scale


def _image_part(problem: Problem, state: State, jacobians: bool, row_scale: np.ndarray,
                rows: np.ndarray | None = None) -> Linearization:
    """The image fields of :func:`evaluate` (``row_scale`` (N,), :func:`image_row_scale`), of all rows or of ``rows``.

    ``rows`` are computed by the same vectorised path as all of them, padded
    to :data:`ads40tri.model.sensor.BATCH_MIN_OBSERVATIONS` rows when fewer,
    so that their numbers are those of the whole block's pass (a block of
    fewer rows, which takes the stacked path, is evaluated whole).
    """
    ap = problem.params
    corr = fix_corrections(state.world_R_fix, state.fix_centre_m, problem.fix_ref_R, problem.fix_ref_centre)
    obs = problem.block.observations
    idx: slice | np.ndarray = slice(None)
    n = len(obs)
    if rows is not None and n < BATCH_MIN_OBSERVATIONS:  # the whole block takes the stacked path: all its rows
        part = _image_part(problem, state, jacobians, row_scale)
        for name in IMAGE_FIELDS + ("image_xcols",):
            value = getattr(part, name)
            if value is not None:
                setattr(part, name, value[rows])
        return part
    if rows is not None:
        n = rows.size
        idx = np.concatenate([rows, np.full(max(BATCH_MIN_OBSERVATIONS - n, 0), rows[0] if n else 0)])
    pts = state.points_m[obs.point[idx]]
    measured: np.ndarray = problem.obs_xy_m[idx]
    focal: float | np.ndarray = problem.obs_focal_m
    if np.ndim(focal):
        focal = np.asarray(focal)[idx]
    scale = row_scale[idx]
    cam: Corrections | None = None
    if ap is not None:
        assert state.extra is not None, "a state of a problem with additional parameters holds their values"
        measured, focal, cam = addparams.image_terms(ap, state.extra, problem_cameras(problem), problem.lines[idx],
                                                     measured)
    r, jac = pushbroom_residuals(
        measured, focal, problem.obs_R[idx], problem.obs_centre[idx],
        problem.obs_c[idx], corr, problem.obs_k[idx], pts, jacobians, row_scale=scale,
    )
    lin = Linearization(image_r=r[:n])
    if jac is not None:
        lin.image_jk, lin.image_jk1, lin.image_jp = jac.fix_k[:n], jac.fix_k1[:n], jac.point[:n]
        if cam is not None:
            lin.image_jx, lin.image_xcols = addparams.image_jacobian(cam, r, measured, scale)[:n], cam.cols[:n]
    return lin


IMAGE_FIELDS = ("image_r", "image_jk", "image_jk1", "image_jp", "image_jx")  # the image rows' values (not columns)


def reweighted(problem: Problem, state: State, lin: Linearization, old: ObservationWeights | None,
               new: ObservationWeights | None, moved: np.ndarray | None = None, in_place: bool = False) -> Linearization:
    """:func:`evaluate` at ``state`` with Jacobians and weights ``new``, from ``lin`` made there with weights ``old``.

    The image rows whose weight changed, and those of the points ``moved``
    ((P,) bool: ``state`` differs from ``lin``'s state in these points'
    coordinates only), are evaluated anew; the others are taken over (the
    same numbers: same state, same multiplier); the GPS, IMU, control and
    prior rows, few, are evaluated anew; when most image rows changed, the
    whole block is. ``in_place`` lets ``lin``'s arrays be written (the
    caller gives it up) instead of copied; use the linearization returned.
    """
    assert lin.image_jp is not None, "a linearization with Jacobians"
    scale_old, scale_new = image_row_scale(problem, old), image_row_scale(problem, new)
    changed = scale_old != scale_new
    if moved is not None:
        changed |= moved[problem.block.observations.point]
    rows = np.flatnonzero(changed)
    if 2 * rows.size > changed.size:  # most rows anew (e.g. weights of variance components): the whole block
        return evaluate(problem, state, True, new)
    out = Linearization(image_r=lin.image_r, image_jk=lin.image_jk, image_jk1=lin.image_jk1, image_jp=lin.image_jp,
                        image_jx=lin.image_jx, image_xcols=lin.image_xcols)
    if rows.size:
        part = _image_part(problem, state, True, scale_new, rows)
        for name in IMAGE_FIELDS:
            arr = getattr(out, name)
            if arr is None:
                continue
            if not in_place:
                arr = arr.copy()
                setattr(out, name, arr)
            arr[rows] = getattr(part, name)
    _add_fix_rows(problem, state, out, True, new)
    if not in_place:
        return out
    for name, value in vars(out).items():
        setattr(lin, name, value)
    return lin


def _add_fix_rows(problem: Problem, state: State, lin: Linearization, jacobians: bool,
                  weights: ObservationWeights | None) -> None:
    """The GPS, IMU, control and prior fields of :func:`evaluate` (and the correlated GPS/IMU rows), into ``lin``."""
    sw = problem.switches
    ap = problem.params
    sto = problem.block.settings.stochastic
    if sw.use_gps:
        wg = problem.gps_weights()  # (K, 3): per fix, 0 in a GPS outage
        antenna = problem.gps_antenna_m if ap is None else np.zeros_like(problem.gps_antenna_m)
        r, jf, jl = gps_residuals(state.world_R_fix, state.fix_centre_m, state.lever_arm_m, antenna, jacobians,
                                  problem.fix_projection_centre)
        if ap is not None:  # the datum and strip terms on top of the antenna positions
            assert state.extra is not None, "a state of a problem with additional parameters holds their values"
            r, jf, jl, jx, cx = addparams.gps_terms(ap, state.extra, r, jf, jl, problem.gps_antenna_m,
                                                     problem.fix_strip, problem.fix_time_s, jacobians)
            if jx is not None and jx.shape[2]:
                lin.gps_jx, lin.gps_xcols = jx * wg[:, :, None], cx
        lin.gps_r = r * wg
        if jacobians:
            assert jf is not None and jl is not None
            lin.gps_jfix, lin.gps_jlever = jf * wg[:, :, None], jl * wg[:, :, None]
    if sw.use_imu:
        wi = problem.imu_weights()  # (K, 3), per fix
        if ap is None:
            imu = problem.imu_R
        else:
            assert state.extra is not None, "a state of a problem with additional parameters holds their values"
            imu = addparams.imu_in_ground(state.extra, problem.imu_R)
        mis = fix_misalignments(state.sensor_R_imu, problem.fix_projection_centre)
        r, jf, jm = imu_residuals(state.world_R_fix, mis, imu, jacobians)
        if ap is not None and jm is not None:  # jm: with Jacobians
            jx, cx = addparams.imu_datum_jacobian(ap, jm, state.world_R_fix, mis)
            if jx.shape[2]:
                lin.imu_jx, lin.imu_xcols = jx * wi[:, :, None], cx
        if jm is not None and problem.fix_projection_centre is not None:  # no misalignment at those fixes
            jm = np.where(problem.fix_projection_centre[:, None, None], 0.0, jm)
        lin.imu_r = r * wi
        if jacobians:
            assert jf is not None and jm is not None
            lin.imu_jfix, lin.imu_jmis = jf * wi[:, :, None], jm * wi[:, :, None]
    ctrl = problem.block.control
    if len(ctrl):
        lin.ctrl_w = control_weights(problem)
        lin.ctrl_r = (state.points_m[ctrl.point] - ctrl.xyz_m) * lin.ctrl_w
    if sw.use_gps and sw.estimate_lever_arm:
        wl = 1.0 / np.asarray(sto.lever_arm_sigma_m)
        lin.lever_r = (state.lever_arm_m - problem.prior_lever_arm_m) * wl
        lin.lever_j = np.diag(wl) if jacobians else None
    if sw.use_imu and sw.estimate_misalignment:
        wm = 1.0 / np.radians(np.asarray(sto.misalignment_sigma_deg))
        r, j = rotation_prior_residual(state.sensor_R_imu, problem.prior_R_imu, jacobians)
        lin.mis_r = r * wm
        lin.mis_j = None if j is None else j * wm[:, None]
    if ap is not None:
        assert state.extra is not None, "a state of a problem with additional parameters holds their values"
        lin.x_prior_r, lin.x_prior_j = addparams.prior_terms(ap, state.extra, sto, jacobians)
    if problem.block.settings.gps_imu_errors.correlated and (sw.use_gps or sw.use_imu):
        outage = problem.gps_outage()
        white = {n: getattr(lin, n) for n in GPS_ROWS} if sw.use_gps and np.any(outage) else None
        gauss_markov.correlate(problem, lin)
        if white is not None:
            restart_after_outages(lin, white, outage, gauss_markov.previous_fix(problem))
    if weights is not None:
        apply_factor_scales(lin, None, weights.gps, weights.imu, weights.control)  # image: in row_scale
        exclude_control_axes(lin, weights.control_axes)


GPS_ROWS = ("gps_r", "gps_jfix", "gps_jlever", "gps_jx")  # the GPS rows' fields of a linearization, white or correlated


def restart_after_outages(lin: Linearization, white: dict[str, np.ndarray | None], outage: np.ndarray,
                          prev: np.ndarray) -> None:
    """The Gauss-Markov GPS rows around GPS outages, in place: none in an outage, a fresh start after one.

    A fix in an outage (``outage`` (K,)) has no GPS row; the first fix after
    one starts the process afresh (the receiver re-acquires and fixes its
    ambiguities anew): its row is its white row ``white`` (the fields of
    :data:`GPS_ROWS` before :func:`ads40tri.solve.gauss_markov.correlate`),
    with nothing on the previous fix. ``prev`` (K,) is the previous fix of
    each fix's strip.
    """
    restart = ~outage & outage[prev]
    for name in GPS_ROWS + ("gps_jprev",):
        arr = getattr(lin, name)
        if arr is None:
            continue
        arr = arr.copy()
        shape = (-1,) + (1,) * (arr.ndim - 1)
        w = white.get(name)
        if w is not None:
            arr = np.where(restart.reshape(shape), w, arr)
        elif name == "gps_jprev":
            arr = np.where(restart.reshape(shape), 0.0, arr)
        setattr(lin, name, np.where(outage.reshape(shape), 0.0, arr))


def problem_cameras(problem: Problem) -> Camera | tuple[Camera, ...]:
    """The camera of a problem's block, or its cameras when it has several (whose lines ``Problem.lines`` indexes)."""
    block = problem.block
    return block.camera if block.n_cameras == 1 else block.cameras


def exclude_control_axes(lin: Linearization, axes: np.ndarray | None) -> None:
    """Zero the control coordinates excluded on their own (``axes`` (C, 3), 0 = excluded), in place."""
    if axes is not None and lin.ctrl_r is not None and lin.ctrl_w is not None:
        lin.ctrl_r = lin.ctrl_r * axes
        lin.ctrl_w = lin.ctrl_w * axes


def image_rows(problem: Problem, state: State, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whitened residuals (n, 2) and Jacobians on the point (n, 2, 3) of the image observations ``rows`` alone.

    The same numbers as the rows of :func:`evaluate` (no weights): the rows
    are computed by the same vectorised path (padded to
    :data:`ads40tri.model.sensor.BATCH_MIN_OBSERVATIONS` rows when fewer),
    so that a few points can be linearized without the whole block.
    """
    rows = np.asarray(rows, dtype=np.int64)
    if not len(problem.block.observations):
        return np.zeros((0, 2)), np.zeros((0, 2, 3))
    part = _image_part(problem, state, True, 1.0 / problem.obs_sigma_m, rows)
    assert part.image_jp is not None, "Jacobians were asked for"
    return part.image_r, part.image_jp


def apply_factor_scales(lin: Linearization, image: np.ndarray | None, gps: np.ndarray | None,
                        imu: np.ndarray | None, control: np.ndarray | None) -> None:
    """Multiply each factor's whitened residual and Jacobian by a scale, in place."""
    for names, s in ((("image_r", "image_jk", "image_jk1", "image_jp", "image_jx"), image),
                     (("gps_r", "gps_jfix", "gps_jlever", "gps_jx", "gps_jprev"), gps),
                     (("imu_r", "imu_jfix", "imu_jmis", "imu_jx", "imu_jprev"), imu),
                     (("ctrl_r", "ctrl_w"), control)):
        for name in names:
            arr = getattr(lin, name)
            if arr is not None and s is not None:
                setattr(lin, name, arr * np.asarray(s).reshape((-1,) + (1,) * (arr.ndim - 1)))


__all__ = ["GPS_ROWS", "IMAGE_FIELDS", "Linearization", "apply_factor_scales", "control_weights", "evaluate",
           "exclude_control_axes", "fix_misalignments", "gps_residuals", "image_row_scale", "image_rows", "imu_residuals",
           "problem_cameras", "restart_after_outages", "reweighted", "rotation_prior_residual"]
