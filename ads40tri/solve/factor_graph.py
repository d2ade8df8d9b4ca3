"""The GTSAM factor graph of the model: CustomFactors over the numpy model.

This is the public, extendable form of the adjustment: :func:`build_graph`
returns a ``gtsam.NonlinearFactorGraph`` whose factors evaluate exactly the
functions of :mod:`ads40tri.solve.residuals`, :func:`state_to_values` the matching
``gtsam.Values``. A user may add factors and hand both to any GTSAM
optimizer. (The adjustment itself linearizes the same model in batch, see
:mod:`ads40tri.solve.layout`, because GTSAM's own optimizers copy all values into
Python for every CustomFactor call.)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import gtsam
import numpy as np

from ads40tri.model import addparams
from ads40tri.model import keys as K
from ads40tri.model.selfcal import Corrections
from ads40tri.model.sensor import fix_corrections, pushbroom_residuals
from ads40tri.solve import gauss_markov
from ads40tri.solve.layout import Layout
from ads40tri.solve.linear_graph import ExtraColumns
from ads40tri.solve.problem import Problem, State
from ads40tri.solve.residuals import control_weights, gps_residuals, imu_residuals, problem_cameras


def state_to_values(problem: Problem, state: State, keys: Iterable[int] | None = None) -> gtsam.Values:
    """The variables of ``state`` as ``gtsam.Values`` under the project's keys: all, or those of ``keys``.

    ``keys`` (e.g. the keys of a few added factors) limits the fixes and
    points converted; the calibration variables are always included.
    """
    values = gtsam.Values()
    fixes: Iterable[int] = range(problem.n_fixes)
    points: Iterable[int] = range(problem.block.n_points)
    if keys is not None:
        sym = [gtsam.Symbol(k) for k in keys]
        fixes = sorted({int(x.index()) for x in sym if chr(x.chr()) == K.FIX and x.index() < problem.n_fixes})
        points = sorted({int(x.index()) for x in sym if chr(x.chr()) == K.POINT and x.index() < problem.block.n_points})
    for i in fixes:
        values.insert(K.fix_key(i), gtsam.Pose3(gtsam.Rot3(state.world_R_fix[i]), state.fix_centre_m[i]))
    for i in points:
        values.insert(K.point_key(i), np.asarray(state.points_m[i], float))
    sw = problem.switches
    if sw.use_imu and sw.estimate_misalignment:
        values.insert(K.misalignment_key(), gtsam.Rot3(state.sensor_R_imu))
    if sw.use_gps and sw.estimate_lever_arm:
        values.insert(K.lever_arm_key(), np.asarray(state.lever_arm_m, float))
    ap, ex = problem.params, state.extra
    if ap is not None and ex is not None:
        for c, (start, size) in enumerate(_camera_slices(ap)):
            values.insert(K.camera_key(c), np.asarray(ex.camera[start : start + size], float))
        if ap.datum:
            values.insert(K.datum_key(), gtsam.Similarity3(gtsam.Rot3(ex.datum_R), np.asarray(ex.datum_t, float),
                                                           float(ex.datum_scale)))
        for i in range(len(ap.strip_names) if ap.per_strip else 0):
            values.insert(K.strip_gps_key(i), np.asarray(ex.strip[i], float))
    return values


def values_to_state(problem: Problem, values: gtsam.Values, like: State | None = None) -> State:
    """Read a :class:`State` back from ``gtsam.Values`` (missing calibration from ``like``)."""
    like = like or problem.initial
    poses = [values.atPose3(K.fix_key(i)) for i in range(problem.n_fixes)]
    rot = np.array([p.rotation().matrix() for p in poses])
    centre = np.array([p.translation() for p in poses])
    pts = np.array([values.atPoint3(k) for k in K.point_keys(np.arange(problem.block.n_points))])
    mis = values.atRot3(K.misalignment_key()).matrix() if values.exists(K.misalignment_key()) else like.sensor_R_imu
    lever = values.atPoint3(K.lever_arm_key()) if values.exists(K.lever_arm_key()) else like.lever_arm_m
    extra = like.extra
    if problem.params is not None and extra is not None:
        extra = _extra_values(problem, values, extra)
    return State(rot, centre, pts.reshape(-1, 3), np.array(mis), np.array(lever, float), extra)


def _camera_slices(ap: addparams.AdditionalParameters) -> list[tuple[int, int]]:
    """(start, size) of each camera's self-calibration parameters in the camera vector (none without them)."""
    if not ap.n_camera:
        return []
    return [(int(o), int(n)) for o, n in zip(ap.camera.camera_offsets(), ap.camera.camera_sizes())]


def _pose(values: gtsam.Values, key: int) -> tuple[np.ndarray, np.ndarray]:
    p = values.atPose3(key)
    return p.rotation().matrix()[None], np.asarray(p.translation())[None]


def _extra_values(problem: Problem, values: gtsam.Values, like: addparams.Values | None = None) -> addparams.Values:
    """The additional parameters in ``values``; those absent from it from ``like`` (default: the initial values)."""
    base = like if like is not None else problem.initial.extra
    assert base is not None, "the values of a problem with additional parameters hold them"
    cam = np.array(base.camera, float)
    for c, (start, size) in enumerate(_camera_slices(problem.params) if problem.params is not None else []):
        if values.exists(K.camera_key(c)):
            cam[start : start + size] = values.atVector(K.camera_key(c))
    r, t, s = base.datum_R, base.datum_t, base.datum_scale
    if values.exists(K.datum_key()):
        sim = values.atSimilarity3(K.datum_key())
        r, t, s = sim.rotation().matrix(), np.asarray(sim.translation()), float(sim.scale())
    strip = np.array([values.atVector(K.strip_gps_key(i)) if values.exists(K.strip_gps_key(i)) else base.strip[i]
                      for i in range(base.strip.shape[0])]).reshape(base.strip.shape)
    return addparams.Values(np.array(cam, float), r, t, s, strip)


def _split_extra(extra: ExtraColumns, jac: np.ndarray, cols: np.ndarray, keys: list[int]) -> list[tuple[int, np.ndarray]]:
    """``(position in keys, block)`` of a Jacobian (r, c) on additional-parameter columns ``cols``."""
    out = []
    for block_key, block in extra.terms(jac, cols):
        if block_key in keys:
            out.append((keys.index(block_key), block))
    return out


def pushbroom_factor(problem: Problem, j: int) -> gtsam.CustomFactor:
    """CustomFactor of image observation ``j`` on (point, fix k, fix k+1[, camera]); error in pixels."""
    k = int(problem.obs_k[j])
    keys = [K.point_key(int(problem.block.observations.point[j])), K.fix_key(k), K.fix_key(k + 1)]
    ap = problem.params
    with_camera = ap is not None and ap.n_camera > 0
    strip = int(problem.block.observations.strip[j])
    if with_camera:
        keys.append(K.camera_key(problem.block.strips[strip].camera_index))
    extra = ExtraColumns(Layout.of(problem)) if with_camera else None
    camera = problem.block.strip_camera(strip)
    cameras = problem_cameras(problem)
    pitch = camera.pixel_pitch_m
    f = camera.focal_length_m
    meas = problem.obs_xy_m[j : j + 1]
    line = problem.lines[j : j + 1]
    obs_R, obs_c = problem.obs_R[j : j + 1], problem.obs_centre[j : j + 1]
    c = problem.obs_c[j : j + 1]
    ref_R, ref_c = problem.fix_ref_R[k : k + 2], problem.fix_ref_centre[k : k + 2]
    zero = np.zeros(1, dtype=np.int64)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: gtsam.JacobianVector | None) -> np.ndarray:
        point = np.asarray(values.atPoint3(keys[0]))[None]
        r0, x0 = _pose(values, keys[1])
        r1, x1 = _pose(values, keys[2])
        corr = fix_corrections(np.concatenate([r0, r1]), np.concatenate([x0, x1]), ref_R, ref_c)
        measured: np.ndarray = meas
        focal: float | np.ndarray = f
        cam: Corrections | None = None
        if ap is not None and with_camera:
            measured, focal, cam = addparams.image_terms(ap, _extra_values(problem, values), cameras, line, meas)
        res, jac = pushbroom_residuals(measured, focal, obs_R, obs_c, c, corr, zero, point, jacobians is not None)
        if jacobians is not None:
            assert jac is not None
            jacobians[0] = jac.point[0] / pitch
            jacobians[1] = jac.fix_k[0] / pitch
            jacobians[2] = jac.fix_k1[0] / pitch
            if cam is not None and extra is not None:  # with the camera parameters
                jx = addparams.image_jacobian(cam, res, measured, np.ones(1))[0]
                for i, block in _split_extra(extra, jx, cam.cols[0], keys):
                    jacobians[i] = block / pitch
        return res[0] / pitch

    sigma = float(problem.block.observations.sigma_px[j])
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(2, sigma), keys, error)


def gps_factor(problem: Problem, k: int) -> gtsam.CustomFactor:
    """CustomFactor of the GPS antenna position at fix ``k`` (eq. 17[, 18, strip GPS]); error in metres."""
    sw = problem.switches
    centre = problem.fix_projection_centre is not None and bool(problem.fix_projection_centre[k])
    has_lever = bool(sw.estimate_lever_arm) and not centre  # a projection-centre fix has no lever arm
    keys = [K.fix_key(k)] + ([K.lever_arm_key()] if has_lever else [])
    ap = problem.params
    if ap is not None:
        keys += [K.datum_key()] if ap.datum else []
        keys += [K.strip_gps_key(int(problem.fix_strip[k]))] if ap.per_strip else []
    antenna = problem.gps_antenna_m[k : k + 1]
    zero = np.zeros_like(antenna)
    fixed_lever = np.zeros(3) if centre else problem.initial.lever_arm_m
    strip, time = problem.fix_strip[k : k + 1], problem.fix_time_s[k : k + 1]
    extra = ExtraColumns(Layout.of(problem)) if ap is not None else None

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: gtsam.JacobianVector | None) -> np.ndarray:
        rot, centre = _pose(values, keys[0])
        lever = np.asarray(values.atPoint3(keys[1])) if has_lever else fixed_lever
        r, jf, jl = gps_residuals(rot, centre, lever, antenna if ap is None else zero, jacobians is not None)
        jx: np.ndarray | None = None
        cx: np.ndarray | None = None
        if ap is not None:
            r, jf, jl, jx, cx = addparams.gps_terms(ap, _extra_values(problem, values), r, jf, jl, antenna,
                                                     strip, time, jacobians is not None)
        if jacobians is not None:
            assert jf is not None and jl is not None
            jacobians[0] = jf[0]
            if has_lever:
                jacobians[1] = jl[0]
            if extra is not None and jx is not None and cx is not None:  # with additional parameters
                for i, block in _split_extra(extra, jx[0], cx[0], keys):
                    jacobians[i] = block
        return r[0]

    noise = gtsam.noiseModel.Diagonal.Sigmas(problem.gps_sigma_m()[k])  # the fix's own (per-epoch) sigma
    return gtsam.CustomFactor(noise, keys, error)


def imu_factor(problem: Problem, k: int) -> gtsam.CustomFactor:
    """CustomFactor of the IMU attitude at fix ``k`` (eq. 9[, datum rotation]); error in radians."""
    sw = problem.switches
    centre = problem.fix_projection_centre is not None and bool(problem.fix_projection_centre[k])
    has_mis = bool(sw.estimate_misalignment) and not centre  # a projection-centre fix has no misalignment
    keys = [K.fix_key(k)] + ([K.misalignment_key()] if has_mis else [])
    ap = problem.params
    with_datum = ap is not None and ap.datum
    if with_datum:
        keys.append(K.datum_key())
    extra = ExtraColumns(Layout.of(problem)) if with_datum else None
    imu = problem.imu_R[k : k + 1]
    fixed_mis = np.eye(3) if centre else problem.initial.sensor_R_imu

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: gtsam.JacobianVector | None) -> np.ndarray:
        rot, _ = _pose(values, keys[0])
        mis = values.atRot3(keys[1]).matrix() if has_mis else fixed_mis
        observed = imu if ap is None else addparams.imu_in_ground(_extra_values(problem, values), imu)
        r, jf, jm = imu_residuals(rot, mis, observed, jacobians is not None)
        if jacobians is not None:
            assert jf is not None and jm is not None
            jacobians[0] = jf[0]
            if has_mis:
                jacobians[1] = jm[0]
            if ap is not None and extra is not None:  # with the datum
                jx, cx = addparams.imu_datum_jacobian(ap, jm, rot, mis)
                for i, block in _split_extra(extra, jx[0], cx[0], keys):
                    jacobians[i] = block
        return r[0]

    sig = np.radians(problem.imu_sigma_deg()[k])  # the fix's own (per-epoch) sigma
    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(sig), keys, error)


def control_factor(problem: Problem, j: int) -> gtsam.NonlinearFactor | None:
    """Factor of control point ``j`` on its observed coordinates (None for check points)."""
    ctrl = problem.block.control
    w = control_weights(problem)[j]
    rows = np.nonzero(w > 0)[0]
    if rows.size == 0:
        return None
    key = K.point_key(int(ctrl.point[j]))
    target = ctrl.xyz_m[j]
    if rows.size == 3:
        return gtsam.PriorFactorPoint3(key, target, gtsam.noiseModel.Diagonal.Sigmas(ctrl.effective_sigma_m()[j]))
    sel = np.eye(3)[rows]

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: gtsam.JacobianVector | None) -> np.ndarray:
        if jacobians is not None:
            jacobians[0] = sel.copy()
        return sel @ (np.asarray(values.atPoint3(key)) - target)

    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(ctrl.effective_sigma_m()[j][rows]), [key], error)


def build_graph(problem: Problem) -> gtsam.NonlinearFactorGraph:
    """The whole model as a ``gtsam.NonlinearFactorGraph`` (keys: :mod:`ads40tri.model.keys`).

    With additional parameters (:mod:`ads40tri.model.addparams`) the image
    factors also depend on the camera key, the GPS factors on the datum and
    their strip's GPS key, the IMU factors on the datum, and each parameter
    group has its prior.
    """
    graph = gtsam.NonlinearFactorGraph()
    for j in range(len(problem.block.observations)):
        graph.add(pushbroom_factor(problem, j))
    sw = problem.switches
    sto = problem.block.settings.stochastic
    errs = problem.block.settings.gps_imu_errors
    # per group, its factor of each fix (None: none); GPS/IMU errors correlated in time: ads40tri.solve.gauss_markov
    groups: list[Sequence[gtsam.NonlinearFactor | None]] = []
    for use, make, tau in ((sw.use_gps, gps_factor, errs.gps_tau_s), (sw.use_imu, imu_factor, errs.imu_tau_s)):
        if use:
            white = [make(problem, k) for k in range(problem.n_fixes)]
            factors = gauss_markov.correlated_factors(problem, white, tau) if errs.correlated else white
            groups.append(without_outages(problem, factors, white) if make is gps_factor else factors)
    for k in range(problem.n_fixes):
        for group in groups:
            factor = group[k]
            if factor is not None:
                graph.add(factor)
    for j in range(len(problem.block.control)):
        factor = control_factor(problem, j)
        if factor is not None:
            graph.add(factor)
    if sw.use_gps and sw.estimate_lever_arm:
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sto.lever_arm_sigma_m, float))
        graph.add(gtsam.PriorFactorPoint3(K.lever_arm_key(), problem.prior_lever_arm_m, noise))
    if sw.use_imu and sw.estimate_misalignment:
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.radians(np.asarray(sto.misalignment_sigma_deg, float)))
        graph.add(gtsam.PriorFactorRot3(K.misalignment_key(), gtsam.Rot3(problem.prior_R_imu), noise))
    if problem.params is not None:
        for factor in extra_prior_factors(problem):
            graph.add(factor)
    return graph


def without_outages(problem: Problem, factors: Sequence[gtsam.NonlinearFactor],
                    white: Sequence[gtsam.NonlinearFactor]) -> list[gtsam.NonlinearFactor | None]:
    """The GPS factors of the fixes with a GPS solution: None in an outage, the white factor on the first fix after one.

    The first fix after an outage starts the Gauss-Markov process afresh, as
    :func:`ads40tri.solve.residuals.restart_after_outages` does in the batch
    linearization (``factors`` is ``white`` for the white model).
    """
    outage = problem.gps_outage()
    if not np.any(outage):
        return list(factors)
    restart = gauss_markov.gps_restarts(problem)
    return [None if outage[k] else (white[k] if restart[k] else f) for k, f in enumerate(factors)]


def extra_prior_factors(problem: Problem) -> list[gtsam.NonlinearFactor]:
    """Priors of the additional parameters: zero corrections, the identity datum (``addparams.prior_terms``).

    An empty list for a problem without additional parameters.
    """
    ap = problem.params
    if ap is None:
        return []
    sig = ap.prior_sigmas(problem.block.settings.stochastic)
    out: list[gtsam.NonlinearFactor] = []
    for c, (start, size) in enumerate(_camera_slices(ap)):  # each camera's parameters, with their own prior
        out.append(gtsam.PriorFactorVector(K.camera_key(c), np.zeros(size),
                                           gtsam.noiseModel.Diagonal.Sigmas(sig[start : start + size])))
    if ap.datum:
        o = ap.datum_offset
        key = K.datum_key()

        def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: gtsam.JacobianVector | None) -> np.ndarray:
            sim = values.atSimilarity3(key)
            v = addparams.Values(np.zeros(0), sim.rotation().matrix(), np.asarray(sim.translation()),
                                 float(sim.scale()), np.zeros((0, 0)))
            vec, j = addparams.datum_prior(v, jacobians is not None)
            if jacobians is not None:
                assert j is not None
                jacobians[0] = j
            return vec

        out.append(gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(sig[o : o + 7]), [key], error))
    for i in range(len(ap.strip_names) if ap.per_strip else 0):
        cols = ap.strip_columns(np.array([i]))[0]
        out.append(gtsam.PriorFactorVector(K.strip_gps_key(i), np.zeros(ap.per_strip),
                                           gtsam.noiseModel.Diagonal.Sigmas(sig[cols])))
    return out


__all__ = ["build_graph", "control_factor", "extra_prior_factors", "gps_factor", "imu_factor", "pushbroom_factor",
           "state_to_values", "values_to_state", "without_outages"]
