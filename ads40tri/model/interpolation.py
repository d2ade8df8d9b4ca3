"""Interpolation schemes of a trajectory between its samples (numpy only, vectorised over many times).

Positions: Lagrange polynomials through a window of samples and cubic
Hermite curves through two samples and their velocities. Attitudes: a cubic
Hermite curve on SO(3), in the rotation vectors relative to the interval's
first sample, with angular rates estimated from five samples.

Every function takes the interval of each time already located: ``i``
(the sample that starts the interval, ``0 .. S - 2``) and ``s`` (the
fraction of the interval, 0 .. 1). Every scheme returns a sample itself at
``s = 0``, bit for bit (the trajectory returns the sample at ``s = 1``).
"""

from __future__ import annotations

import numpy as np

from ads40tri.geometry.rotation import exp_so3, log_so3, right_jacobian_inverse

RATE_STENCIL = 5  # samples of the angular rate estimate at a sample (fewer when the trajectory has fewer)


def _products_without_each(d: np.ndarray) -> np.ndarray:
    """``out[m, ...] = prod_{k != m} d[k, ...]`` without division (exact where some ``d`` are 0).

    The product axis is the first, so that each step is one multiplication of
    contiguous rows (``2 (K - 1)`` of them for ``K`` factors).
    """
    k = d.shape[0]
    before = np.empty_like(d)
    after = np.empty_like(d)
    before[0] = 1.0
    after[-1] = 1.0
    for m in range(1, k):
        np.multiply(before[m - 1], d[m - 1], out=before[m])
        np.multiply(after[k - m], d[k - m], out=after[k - m - 1])
    return before * after


def lagrange_denominators(time_s: np.ndarray, order: int) -> np.ndarray:
    """``prod_{k != m} (t_m - t_k)`` of every window of ``order`` samples, shape (S - order + 1, order).

    Depends on the sample times only: a trajectory forms them once.
    """
    tw = time_s[np.arange(time_s.size - order + 1)[:, None] + np.arange(order)]  # (W, order)
    # the same products as the numerators at t = t_m, so that a sample's own weight at its time is exactly 1
    diff = np.moveaxis(tw[:, None, :] - tw[:, :, None], 1, 0)  # [k, w, m] = t_m - t_k
    return np.diagonal(_products_without_each(diff), axis1=0, axis2=2)  # [w, m]: prod_{k != m} (t_m - t_k)


def window_start(i: np.ndarray, s: np.ndarray, order: int, n_samples: int) -> np.ndarray:
    """First sample of the Lagrange window of ``order`` samples for times in interval ``i`` at fraction ``s``.

    An even window is centred on the interval (``order / 2`` samples either
    side), an odd one on the nearer sample; at the ends of the trajectory
    the window is shifted inwards so that it stays inside the samples.
    """
    centre = i + ((s >= 0.5) if order % 2 else 0)
    return np.clip(centre - (order - 1) // 2, 0, n_samples - order)


def lagrange(time_s: np.ndarray, values: np.ndarray, t: np.ndarray, i: np.ndarray, s: np.ndarray,
             order: int, denominators: np.ndarray | None = None) -> np.ndarray:
    """Lagrange interpolation of ``values`` through a window of ``order`` samples.

    Parameters
    ----------
    time_s : numpy.ndarray, shape (S,)
        Sample times, seconds, strictly increasing; ``S >= order``.
    values : numpy.ndarray, shape (S, D)
        Sampled values (e.g. positions, metres).
    t, i, s : numpy.ndarray, shape (N,)
        Times (seconds, inside the span), their intervals and fractions.
    order : int
        Samples in the window (the polynomial has degree ``order - 1``).
    denominators : numpy.ndarray, shape (S - order + 1, order), optional
        :func:`lagrange_denominators` of the samples, if formed already.

    Returns
    -------
    numpy.ndarray, shape (N, D)
        Interpolated values; a sample's own value at its time, exactly.
    """
    if denominators is None:
        denominators = lagrange_denominators(time_s, order)
    start = window_start(i, s, order, time_s.size)
    idx = np.arange(order)[:, None] + start  # (order, N)
    numerators = _products_without_each(t - time_s[idx])
    weights = numerators / denominators[start].T  # (order, N)
    out = weights[0, :, None] * values[idx[0]]
    for k in range(1, order):
        out += weights[k, :, None] * values[idx[k]]
    return out


def hermite(time_s: np.ndarray, values: np.ndarray, rates: np.ndarray, i: np.ndarray,
            s: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation through two neighbouring samples and their rates.

    Parameters
    ----------
    time_s : numpy.ndarray, shape (S,)
        Sample times, seconds.
    values, rates : numpy.ndarray, shape (S, D)
        Sampled values (e.g. positions, metres) and their time derivatives
        (e.g. velocities, metres per second, same frame).
    i, s : numpy.ndarray, shape (N,)
        Intervals and fractions of the times.
    """
    h = (time_s[i + 1] - time_s[i])[:, None]
    s = s[:, None]
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * values[i] + (s3 - 2 * s2 + s) * h * rates[i]
            + (3 * s2 - 2 * s3) * values[i + 1] + (s3 - s2) * h * rates[i + 1])


def angular_rates(time_s: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Body angular rates (S, 3), rad/s, at every sample of a rotation sequence.

    The rate at sample ``j`` is the time derivative at ``t_j`` of the
    Lagrange polynomial through the rotation vectors ``Log(R_j^T R_m)`` of
    :data:`RATE_STENCIL` samples ``m`` centred on ``j`` (shifted at the ends).
    """
    n_samples = time_s.size
    n = min(RATE_STENCIL, n_samples)
    j = np.arange(n_samples)
    start = np.clip(j - (n - 1) // 2, 0, n_samples - n)
    idx = start[:, None] + np.arange(n)
    own = idx == j[:, None]  # the sample itself in its stencil
    vec = log_so3(np.swapaxes(rotations, -1, -2)[:, None] @ rotations[idx])  # (S, n, 3)
    d = np.where(own, 1.0, time_s[:, None] - time_s[idx])
    # derivative of l_m at t_j (m != j): prod_{k != m, j} (t_j - t_k) / prod_{k != m} (t_m - t_k)
    weights = np.where(own, 0.0, _products_without_each(d.T).T / lagrange_denominators(time_s, n)[start])
    return np.einsum("sk,skd->sd", weights, vec)


def cubic_rotation_tangents(time_s: np.ndarray, rotations: np.ndarray,
                            rel_rotvec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The end tangents (S - 1, 3) of the cubic SO(3) curve of every interval, in its rotation vectors.

    Interval ``i`` is ``R(s) = R_i Exp(w(s))`` with ``w(0) = 0``,
    ``w(1) = Log(R_i^T R_{i+1})`` (``rel_rotvec``) and ``w'(0) = h_i omega_i``,
    ``w'(1) = h_i Jr^-1(w(1)) omega_{i+1}`` (``omega``: body rates of
    :func:`angular_rates`), so that neighbouring intervals meet with equal
    attitude and equal rate.
    """
    rates = angular_rates(time_s, rotations)
    h = np.diff(time_s)[:, None]
    start = h * rates[:-1]
    end = h * np.einsum("nij,nj->ni", right_jacobian_inverse(rel_rotvec), rates[1:])
    return start, end


def cubic_rotations(rotations: np.ndarray, rel_rotvec: np.ndarray, tangent_start: np.ndarray,
                    tangent_end: np.ndarray, i: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Attitudes (N, 3, 3) on the cubic SO(3) curves of :func:`cubic_rotation_tangents`."""
    s = s[:, None]
    s2, s3 = s * s, s * s * s
    w = (s3 - 2 * s2 + s) * tangent_start[i] + (3 * s2 - 2 * s3) * rel_rotvec[i] + (s3 - s2) * tangent_end[i]
    return rotations[i] @ exp_so3(w)


__all__ = ["RATE_STENCIL", "angular_rates", "cubic_rotation_tangents", "cubic_rotations", "hermite", "lagrange",
           "lagrange_denominators", "window_start"]
