"""GPS/IMU errors drawn as first-order Gauss-Markov processes (the simulator's ``trajectory_errors="gauss-markov"``).

The process of steady-state ``sigma`` and correlation time ``tau`` is
``e_{k+1} = exp(-dt/tau) e_k + w_k`` with ``w_k ~ N(0, sigma^2 (1 -
exp(-2 dt/tau)))`` and ``e_0 ~ N(0, sigma^2)``: stationary, covariance
``sigma^2 exp(-|t_i - t_j| / tau)``, the model of
:mod:`ads40tri.solve.gauss_markov` exactly.
"""

from __future__ import annotations

import numpy as np

TRAJECTORY_ERROR_MODELS = ("sinusoids", "gauss-markov")  # how the simulator's realistic GPS/IMU errors vary in time


def gauss_markov(rng: np.random.Generator, times_s: np.ndarray, sigma: np.ndarray, tau_s: float) -> np.ndarray:
    """One sample path per axis (n, a) at increasing ``times_s`` (n,) with steady-state ``sigma`` (a,).

    ``tau_s = 0`` gives white noise of ``sigma``.
    """
    t = np.asarray(times_s, float)
    sigma = np.atleast_1d(np.asarray(sigma, float))
    n = rng.normal(0.0, 1.0, (t.size, sigma.size))
    if tau_s <= 0 or t.size < 2:
        return n * sigma
    phi = np.exp(-np.diff(t) / tau_s)
    drive = np.empty_like(n)
    drive[0] = n[0]
    drive[1:] = n[1:] * np.sqrt(1.0 - phi**2)[:, None]
    if np.allclose(phi, phi[0], rtol=1e-9, atol=0.0):  # evenly sampled: one recursive filter
        from scipy.signal import lfilter  # here: scipy.signal takes most of a second to import

        e = lfilter([1.0], [1.0, -float(phi[0])], drive, axis=0)
    else:
        e = drive.copy()
        for k in range(1, t.size):
            e[k] += phi[k - 1] * e[k - 1]
    return np.asarray(e) * sigma


__all__ = ["TRAJECTORY_ERROR_MODELS", "gauss_markov"]
