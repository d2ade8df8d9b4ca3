"""Precision of points and calibration: error ellipses, ellipsoids, correlations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CORRELATION_WARNING = 0.9  # |rho| above this is reported as a warning


def confidence_scale(dim: int, level: float = 0.95) -> float:
    """Factor from 1-sigma semi-axes to a ``level`` confidence region in ``dim`` dimensions."""
    from scipy.special import chdtri  # scipy.special, not scipy.stats: the latter takes 0.4 s to import

    return float(np.sqrt(chdtri(dim, 1.0 - level)))


@dataclass(frozen=True)
class Ellipses:
    """Horizontal error ellipses and 3-D ellipsoids of points (1 sigma; scale for 95%).

    ``a``, ``b`` (P,) semi-axes in metres (a >= b), ``theta_deg`` (P,) the
    direction of ``a`` counter-clockwise from the world x axis (east),
    ``sz`` (P,) the vertical sigma, ``axes3`` (P, 3) the ellipsoid's semi-axes
    (largest first) and ``directions3`` (P, 3, 3) their unit vectors (columns).
    """

    a: np.ndarray
    b: np.ndarray
    theta_deg: np.ndarray
    sz: np.ndarray
    axes3: np.ndarray
    directions3: np.ndarray

    scale95_2d = confidence_scale(2)
    scale95_3d = confidence_scale(3)

    def inside95(self, error_xy: np.ndarray, cov_xy: np.ndarray) -> np.ndarray:
        """Whether horizontal errors (P, 2) lie inside their 95% ellipses."""
        d2 = np.einsum("ni,nij,nj->n", error_xy, np.linalg.inv(cov_xy), error_xy)
        return d2 <= self.scale95_2d**2


def ellipses(points_cov: np.ndarray) -> Ellipses:
    """Error ellipses of point covariances (P, 3, 3), metres^2."""
    hor = points_cov[:, :2, :2]
    ok = np.all(np.isfinite(hor), axis=(1, 2))
    w2 = np.full((hor.shape[0], 2), np.nan)
    v2 = np.full((hor.shape[0], 2, 2), np.nan)
    w2[ok], v2[ok] = np.linalg.eigh(hor[ok])
    theta = np.degrees(np.arctan2(v2[:, 1, 1], v2[:, 0, 1]))
    theta = (theta + 90.0) % 180.0 - 90.0
    w3 = np.full((hor.shape[0], 3), np.nan)
    v3 = np.full((hor.shape[0], 3, 3), np.nan)
    ok3 = np.all(np.isfinite(points_cov), axis=(1, 2))
    w3[ok3], v3[ok3] = np.linalg.eigh(points_cov[ok3])
    return Ellipses(
        np.sqrt(np.clip(w2[:, 1], 0, None)), np.sqrt(np.clip(w2[:, 0], 0, None)), theta,
        np.sqrt(np.clip(points_cov[:, 2, 2], 0, None)), np.sqrt(np.clip(w3[:, ::-1], 0, None)), v3[:, :, ::-1],
    )


def read_only_ellipses(points_cov: np.ndarray) -> Ellipses:
    """:func:`ellipses` with read-only arrays (to be shared: nobody can change what others read)."""
    found = ellipses(points_cov)
    for value in vars(found).values():
        value.flags.writeable = False
    return found


def correlations(cov: np.ndarray, names: list[str]) -> tuple[np.ndarray, list[tuple[str, str, float]]]:
    """Correlation matrix and warnings ``(name_i, name_j, rho)`` with |rho| above the threshold."""
    d = np.sqrt(np.diag(cov))
    rho = cov / np.outer(d, d)
    warnings = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(rho[i, j]) > CORRELATION_WARNING:
                warnings.append((names[i], names[j], float(rho[i, j])))
    return rho, warnings


__all__ = ["CORRELATION_WARNING", "Ellipses", "confidence_scale", "correlations", "ellipses", "read_only_ellipses"]
