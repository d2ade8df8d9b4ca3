"""The pushbroom sensor model, vectorised over observations (numpy only).

The fix model on the manifold (seed eqs. 3-5)
---------------------------------------------
For a line at time ``t`` between fixes ``k`` and ``k+1`` with
``c = (t_{k+1} - t) / (t_{k+1} - t_k)`` (eq. 4), and ``T_obs`` the sensor
trajectory from GPS/IMU::

    phi_k = Log(R_obs(t_k)^T R_k)             # attitude correction at fix k
    d_k   = X_k - X_obs(t_k)                  # position correction at fix k
    R(t)  = R_obs(t) Exp(c phi_k + (1 - c) phi_{k+1})
    X(t)  = X_obs(t) + c d_k + (1 - c) d_{k+1}

The position is exactly eq. 3 with the correction terms of eq. 5; the
attitude is its counterpart on SO(3) (no Euler-angle arithmetic).

Collinearity (eqs. 6-8)
-----------------------
``p = R^T (P - X)``, ``x = -f p_x / p_z``, ``y = -f p_y / p_z``.

Jacobians are with respect to GTSAM's tangent spaces: a fix ``(R_k, X_k)``
moves as ``R_k Exp(w)``, ``X_k + R_k v`` with tangent ``[w, v]`` (rotation
first, as ``gtsam.Pose3``); a point moves as ``P + dP``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ads40tri.geometry.rotation import SMALL_ANGLE_RAD, exp_so3, log_so3, right_jacobian, right_jacobian_inverse, skew
from ads40tri.model.parallel import chunk_slices, run_jobs


@dataclass(frozen=True)
class FixCorrections:
    """Corrections of all fixes against the GPS/IMU trajectory at the fix times.

    Attributes
    ----------
    phi : numpy.ndarray, shape (K, 3)
        Attitude corrections ``Log(R_obs(t_k)^T R_k)``, radians.
    jr_inv : numpy.ndarray, shape (K, 3, 3)
        ``Jr^-1(phi_k)``, for the Jacobians.
    d : numpy.ndarray, shape (K, 3)
        Position corrections ``X_k - X_obs(t_k)``, metres, world frame.
    world_R_fix : numpy.ndarray, shape (K, 3, 3)
        The fix attitudes ``R_k``.
    """

    phi: np.ndarray
    jr_inv: np.ndarray
    d: np.ndarray
    world_R_fix: np.ndarray


def fix_corrections(
    world_R_fix: np.ndarray, fix_centre: np.ndarray, ref_R: np.ndarray, ref_centre: np.ndarray
) -> FixCorrections:
    """Corrections of fixes ``(R_k, X_k)`` against reference poses ``T_obs(t_k)``."""
    phi = log_so3(np.swapaxes(ref_R, -1, -2) @ world_R_fix)
    return FixCorrections(phi, right_jacobian_inverse(phi), fix_centre - ref_centre, world_R_fix)


def interpolate_pose(
    obs_R: np.ndarray,
    obs_centre: np.ndarray,
    c: np.ndarray,
    corr: FixCorrections,
    k: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Adjusted line poses ``T(t)`` (eq. 3 on the manifold).

    Parameters
    ----------
    obs_R, obs_centre : numpy.ndarray, shapes (N, 3, 3), (N, 3)
        ``T_obs(t)`` at the line times.
    c : numpy.ndarray, shape (N,)
        Interpolation coefficients (eq. 4) towards fix ``k``.
    corr : FixCorrections
        Corrections of all fixes.
    k : numpy.ndarray of int, shape (N,)
        Index of the earlier neighbouring fix; the later one is ``k + 1``.

    Returns
    -------
    world_R_sensor, centre, phi
        Line attitudes (N, 3, 3), centres (N, 3) in metres and the
        interpolated attitude corrections (N, 3) in radians.
    """
    cc = c[:, None]
    phi = cc * corr.phi[k] + (1.0 - cc) * corr.phi[k + 1]
    rot = obs_R @ exp_so3(phi)
    centre = obs_centre + cc * corr.d[k] + (1.0 - cc) * corr.d[k + 1]
    return rot, centre, phi


def camera_coordinates(world_R_sensor: np.ndarray, centre: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``p = R^T (P - X)``: points in the sensor frame, metres, (N, 3)."""
    return np.einsum("nji,nj->ni", world_R_sensor, point - centre)


def collinearity(p: np.ndarray, focal_length_m: float | np.ndarray) -> np.ndarray:
    """Focal-plane coordinates ``(x, y)`` in metres of sensor-frame points (eqs. 7-8)."""
    f = np.asarray(focal_length_m, dtype=float)
    return -f[..., None] * p[:, :2] / p[:, 2:3] if f.ndim else -f * p[:, :2] / p[:, 2:3]


def collinearity_jacobian(p: np.ndarray, focal_length_m: float | np.ndarray) -> np.ndarray:
    """``d(x, y) / dp`` of :func:`collinearity`, shape (N, 2, 3)."""
    f = np.broadcast_to(np.asarray(focal_length_m, dtype=float), p.shape[:1])
    inv_z = 1.0 / p[:, 2]
    a = np.zeros((p.shape[0], 2, 3))
    a[:, 0, 0] = -f * inv_z
    a[:, 1, 1] = -f * inv_z
    a[:, 0, 2] = f * p[:, 0] * inv_z**2
    a[:, 1, 2] = f * p[:, 1] * inv_z**2
    return a


@dataclass(frozen=True)
class ProjectionJacobians:
    """Jacobians of the focal-plane residual (N, 2, .) of the pushbroom projection."""

    fix_k: np.ndarray  # (N, 2, 6) w.r.t. fix k, tangent [w, v]
    fix_k1: np.ndarray  # (N, 2, 6) w.r.t. fix k+1
    point: np.ndarray  # (N, 2, 3) w.r.t. the ground point


BATCH_MIN_OBSERVATIONS = 64  # from this many observations the component-wise path is used
BATCH_CHUNK = 16384  # observations per component-wise pass


def pushbroom_residuals(
    measured_xy: np.ndarray,
    focal_length_m: float | np.ndarray,
    obs_R: np.ndarray,
    obs_centre: np.ndarray,
    c: np.ndarray,
    corr: FixCorrections,
    k: np.ndarray,
    point: np.ndarray,
    jacobians: bool = False,
    row_scale: np.ndarray | None = None,
) -> tuple[np.ndarray, ProjectionJacobians | None]:
    """Residuals ``projected - measured`` in focal-plane metres, (N, 2).

    Parameters
    ----------
    measured_xy : numpy.ndarray, shape (N, 2)
        Measured focal-plane coordinates (from the Level 0 column), metres.
    focal_length_m : float or numpy.ndarray
        Focal length, metres (a scalar or one per observation).
    obs_R, obs_centre, c, corr, k
        As in :func:`interpolate_pose`.
    point : numpy.ndarray, shape (N, 3)
        Ground points in the world frame, metres.
    jacobians : bool
        Also return the analytic Jacobians.
    row_scale : numpy.ndarray, shape (N,), optional
        Multiplier of each observation's residual and Jacobians (a whitening
        weight, 1/metres), applied in the same pass.

    Notes
    -----
    Two implementations of the same formulas: stacked small matrices for a
    few observations (one factor of the graph) and, from
    :data:`BATCH_MIN_OBSERVATIONS` on, component-wise arithmetic on
    contiguous arrays of all observations (several times faster for a block;
    a test checks that they agree).
    """
    n = measured_xy.shape[0]
    if n >= BATCH_MIN_OBSERVATIONS:
        return _pushbroom_chunks(measured_xy, focal_length_m, obs_R, obs_centre, c, corr, k, point, jacobians, row_scale)
    rot, centre, phi = interpolate_pose(obs_R, obs_centre, c, corr, k)
    p = camera_coordinates(rot, centre, point)
    residual = collinearity(p, focal_length_m) - measured_xy
    if row_scale is not None:
        residual = residual * row_scale[:, None]
    if not jacobians:
        return residual, None
    a = collinearity_jacobian(p, focal_length_m)
    if row_scale is not None:
        a = a * row_scale[:, None, None]
    j_phi = a @ skew(p) @ right_jacobian(phi)  # d r / d phi
    j_centre = -a @ np.swapaxes(rot, -1, -2)  # d r / d X
    cc = c[:, None, None]
    jk = np.concatenate([cc * (j_phi @ corr.jr_inv[k]), cc * (j_centre @ corr.world_R_fix[k])], axis=2)
    c1 = 1.0 - cc
    jk1 = np.concatenate(
        [c1 * (j_phi @ corr.jr_inv[k + 1]), c1 * (j_centre @ corr.world_R_fix[k + 1])], axis=2
    )
    return residual, ProjectionJacobians(jk, jk1, -j_centre)


def _pushbroom_chunks(measured_xy: np.ndarray, focal_length_m: float | np.ndarray, obs_R: np.ndarray,
                      obs_centre: np.ndarray, c: np.ndarray, corr: FixCorrections, k: np.ndarray, point: np.ndarray,
                      jacobians: bool, row_scale: np.ndarray | None) -> tuple[np.ndarray, ProjectionJacobians | None]:
    """:func:`_pushbroom_batch` over chunks of observations (temporaries stay in cache), on a few threads.

    Each chunk writes its own rows of the outputs (:func:`~ads40tri.model.parallel.run_jobs`).
    """
    n = measured_xy.shape[0]
    residual = np.empty((n, 2))
    jk = np.empty((n, 2, 12)) if jacobians else None
    jp = np.empty((n, 2, 3)) if jacobians else None
    f = np.asarray(focal_length_m, dtype=float)

    def chunk(sl: slice) -> Callable[[], None]:
        fs = f[sl] if f.ndim else f
        rs = None if row_scale is None else row_scale[sl]
        return lambda: _pushbroom_batch(measured_xy[sl], fs, obs_R[sl], obs_centre[sl], c[sl], corr, k[sl], point[sl],
                                        rs, residual[sl], None if jk is None else jk[sl], None if jp is None else jp[sl])

    run_jobs([chunk(sl) for sl in chunk_slices(n, BATCH_CHUNK)])
    if jk is None or jp is None:
        return residual, None
    return residual, ProjectionJacobians(jk[:, :, :6], jk[:, :, 6:], jp)


def _cross(a: Sequence[np.ndarray] | np.ndarray,
           b: Sequence[np.ndarray] | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cross products of component-first vectors ``a``, ``b`` (3, N)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _so3_coefficients(th2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sin t / t``, ``(1 - cos t) / t^2``, ``(t - sin t) / t^3`` of squared angles (N,)."""
    small = th2 < SMALL_ANGLE_RAD**2
    ths = np.sqrt(np.where(small, 1.0, th2))
    s, co = np.sin(ths), np.cos(ths)
    a = np.where(small, 1.0 - th2 / 6.0, s / ths)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - co) / (ths * ths))
    c = np.where(small, 1.0 / 6.0 - th2 / 120.0, (ths - s) / (ths * ths * ths))
    return a, b, c


def _row_times(row: Sequence[np.ndarray], m: np.ndarray) -> list[np.ndarray]:
    """Row vectors (3, N) times matrices (3, 3, N): (3, N)."""
    return [row[0] * m[0, j] + row[1] * m[1, j] + row[2] * m[2, j] for j in range(3)]


def _pushbroom_batch(measured_xy: np.ndarray, focal_length_m: float | np.ndarray, obs_R: np.ndarray,
                     obs_centre: np.ndarray, c: np.ndarray, corr: FixCorrections, k: np.ndarray, point: np.ndarray,
                     row_scale: np.ndarray | None, residual: np.ndarray, jk: np.ndarray | None,
                     jp: np.ndarray | None) -> None:
    """:func:`pushbroom_residuals` component-wise on (component, observation) arrays.

    With ``E = Exp(phi)``, ``q = R_obs^T (P - X)`` the camera coordinates are
    ``p = E^T q = q - a phi x q + b phi x (phi x q)``; a row vector ``u``
    times ``[phi]x`` is ``u x phi``; ``R = R_obs E`` is never formed.
    Writes ``residual`` (n, 2) and, if given, ``jk`` (n, 2, 12) and ``jp``
    (n, 2, 3) in place.
    """
    f = np.asarray(focal_length_m, dtype=float)
    rs = np.moveaxis(obs_R, 0, -1)  # (3, 3, N) view
    cw = c
    c1 = 1.0 - c
    phi_k, phi_k1 = corr.phi[k].T, corr.phi[k + 1].T
    phi = cw * phi_k + c1 * phi_k1  # (3, N)
    d = cw * corr.d[k].T + c1 * corr.d[k + 1].T
    v = (point - obs_centre).T - d  # P - X, (3, N)
    q = [rs[0, i] * v[0] + rs[1, i] * v[1] + rs[2, i] * v[2] for i in range(3)]
    a, b, cc = _so3_coefficients(phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2)
    pq = _cross(phi, q)
    ppq = _cross(phi, pq)
    p = [q[i] - a * pq[i] + b * ppq[i] for i in range(3)]
    inv_z = 1.0 / p[2]
    fz = f * inv_z if row_scale is None else f * inv_z * row_scale
    residual[:, 0] = -f * p[0] * inv_z - measured_xy[:, 0]
    residual[:, 1] = -f * p[1] * inv_z - measured_xy[:, 1]
    if row_scale is not None:
        residual *= row_scale[:, None]
    if jk is None or jp is None:
        return
    zero = np.zeros_like(inv_z)
    rows = ((-fz, zero, fz * p[0] * inv_z), (zero, -fz, fz * p[1] * inv_z))  # d(x, y)/dp, scaled
    n = c.size
    out_k = np.empty((2, 12, n))  # [fix k (6), fix k+1 (6)] per residual row
    out_p = np.empty((2, 3, n))
    jinv_k, jinv_k1 = np.moveaxis(corr.jr_inv[k], 0, -1), np.moveaxis(corr.jr_inv[k + 1], 0, -1)
    rfix_k, rfix_k1 = np.moveaxis(corr.world_R_fix[k], 0, -1), np.moveaxis(corr.world_R_fix[k + 1], 0, -1)
    for r, arow in enumerate(rows):
        u = _cross(arow, p)  # a [p]x
        uk = _cross(u, phi)
        ukk = _cross(uk, phi)
        j_phi = [u[i] - b * uk[i] + cc * ukk[i] for i in range(3)]  # a [p]x Jr(phi)
        # a R^T = (R a^T)^T with R = R_obs E, E a^T = a + a_ phi x a + b phi x (phi x a)
        pa = _cross(phi, arow)
        ppa = _cross(phi, pa)
        ea = [arow[i] + a * pa[i] + b * ppa[i] for i in range(3)]
        j_centre = [-(rs[i, 0] * ea[0] + rs[i, 1] * ea[1] + rs[i, 2] * ea[2]) for i in range(3)]
        for col, (jinv, rfix, w) in enumerate(((jinv_k, rfix_k, cw), (jinv_k1, rfix_k1, c1))):
            base = 6 * col
            for j, val in enumerate(_row_times(j_phi, jinv)):
                np.multiply(val, w, out=out_k[r, base + j])
            for j, val in enumerate(_row_times(j_centre, rfix)):
                np.multiply(val, w, out=out_k[r, base + 3 + j])
        for i in range(3):
            np.negative(j_centre[i], out=out_p[r, i])
    jk[...] = np.moveaxis(out_k, -1, 0)
    jp[...] = np.moveaxis(out_p, -1, 0)


def intersect_rays(
    point_index: np.ndarray, centre: np.ndarray, direction: np.ndarray, n_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares forward intersection of rays, grouped by point.

    Parameters
    ----------
    point_index : numpy.ndarray of int, shape (N,)
        Point of each ray.
    centre, direction : numpy.ndarray, shape (N, 3)
        Ray origins (metres) and directions (any length), world frame.
    n_points : int
        Number of points.

    Returns
    -------
    points : numpy.ndarray, shape (n_points, 3)
        Intersections, NaN where fewer than two rays meet.
    condition : numpy.ndarray, shape (n_points,)
        Smallest eigenvalue of the normal matrix per point (0 = parallel rays).
    """
    u = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    proj = np.eye(3)[None] - u[:, :, None] * u[:, None, :]
    a = np.zeros((n_points, 3, 3))
    b = np.zeros((n_points, 3))
    np.add.at(a, point_index, proj)
    np.add.at(b, point_index, np.einsum("nij,nj->ni", proj, centre))
    eig = np.linalg.eigvalsh(a)[:, 0]
    ok = eig > 1e-12
    pts = np.full((n_points, 3), np.nan)
    pts[ok] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    return pts, eig


def ray_directions(world_R_sensor: np.ndarray, xy: np.ndarray, focal_length_m: float | np.ndarray) -> np.ndarray:
    """World-frame ray directions through focal-plane points ``(x, y)``, (N, 3); one focal length or one per point."""
    local = np.column_stack([xy[:, 0], xy[:, 1], np.broadcast_to(-np.asarray(focal_length_m, float), xy.shape[:1])])
    return np.einsum("nij,nj->ni", world_R_sensor, local)


def intersect_terrain(
    centre: np.ndarray,
    direction: np.ndarray,
    height_fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
    start_height_m: float | np.ndarray = 0.0,
    tolerance_m: float = 1e-6,
    max_iterations: int = 100,
) -> np.ndarray:
    """Intersect rays with a height surface ``z = height_fn(x, y)``.

    Parameters
    ----------
    centre, direction : numpy.ndarray, shape (N, 3)
        Ray origins and directions in the world frame (direction pointing down).
    height_fn : callable
        Vectorised ``(x, y) -> z`` in metres; a constant plane may be given as
        ``lambda x, y: np.full_like(x, h)``.
    start_height_m : float or numpy.ndarray
        First height guess.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Ground points, metres.
    """
    z = np.broadcast_to(np.asarray(start_height_m, dtype=float), centre.shape[:1]).copy()
    for _ in range(max_iterations):
        lam = (z - centre[:, 2]) / direction[:, 2]
        xy = centre[:, :2] + lam[:, None] * direction[:, :2]
        z_new = height_fn(xy[:, 0], xy[:, 1])
        done = np.max(np.abs(z_new - z)) < tolerance_m if z.size else True
        z = z_new
        if done:
            break
    lam = (z - centre[:, 2]) / direction[:, 2]
    return centre + lam[:, None] * direction


__all__ = ["BATCH_CHUNK", "BATCH_MIN_OBSERVATIONS", "FixCorrections", "ProjectionJacobians", "camera_coordinates",
           "collinearity", "collinearity_jacobian", "fix_corrections", "interpolate_pose", "intersect_rays",
           "intersect_terrain", "pushbroom_residuals", "ray_directions"]
