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

from dataclasses import dataclass

import numpy as np

from .rotation import exp_so3, log_so3, right_jacobian, right_jacobian_inverse, skew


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
    """
    rot, centre, phi = interpolate_pose(obs_R, obs_centre, c, corr, k)
    p = camera_coordinates(rot, centre, point)
    residual = collinearity(p, focal_length_m) - measured_xy
    if not jacobians:
        return residual, None
    a = collinearity_jacobian(p, focal_length_m)
    j_phi = a @ skew(p) @ right_jacobian(phi)  # d r / d phi
    j_centre = -a @ np.swapaxes(rot, -1, -2)  # d r / d X
    cc = c[:, None, None]
    jk = np.concatenate([cc * (j_phi @ corr.jr_inv[k]), cc * (j_centre @ corr.world_R_fix[k])], axis=2)
    c1 = 1.0 - cc
    jk1 = np.concatenate(
        [c1 * (j_phi @ corr.jr_inv[k + 1]), c1 * (j_centre @ corr.world_R_fix[k + 1])], axis=2
    )
    return residual, ProjectionJacobians(jk, jk1, -j_centre)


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


def ray_directions(world_R_sensor: np.ndarray, xy: np.ndarray, focal_length_m: float) -> np.ndarray:
    """World-frame ray directions through focal-plane points ``(x, y)``, (N, 3)."""
    local = np.column_stack([xy[:, 0], xy[:, 1], np.full(xy.shape[0], -focal_length_m)])
    return np.einsum("nij,nj->ni", world_R_sensor, local)


def intersect_terrain(
    centre: np.ndarray,
    direction: np.ndarray,
    height_fn,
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
