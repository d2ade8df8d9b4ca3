"""GPS and IMU errors correlated in time: first-order Gauss-Markov processes along each strip.

With ``gps_imu_errors: gauss-markov`` (:class:`ads40tri.settings.GpsImuErrors`)
the error ``e_k`` of the GPS antenna position (world x, y, z) and of the IMU
attitude (about IMU x, y, z) at fix ``k`` of a strip follows, per axis,

    e_{k+1} = phi_k e_k + w_k,   phi_k = exp(-(t_{k+1} - t_k) / tau),
    w_k ~ N(0, sigma^2 (1 - phi_k^2)),   e_0 ~ N(0, sigma^2),

with the steady-state ``sigma`` of the stochastic model and the correlation
time ``tau``. The residual of eq. 17 (GPS) or eq. 9 (IMU) at a fix *is* that
error, so the process's density is that of the whitened differences of
consecutive residuals (the derivation is in ``docs/model.md``)::

    z_0 = r_0 / sigma,   z_k = (r_k - phi_{k-1} r_{k-1}) / (sigma sqrt(1 - phi_{k-1}^2)).

Each row ``z_k`` replaces the white row ``r_k / sigma`` of fix ``k``: it
touches fix ``k``, the strip's previous fix and the calibration variables
both residuals depend on. With ``tau -> 0`` (``phi = 0``) the rows are the
white model's. :func:`correlate` applies it to a batch linearization
(:mod:`ads40tri.solve.residuals`), :func:`correlated_factors` to the GTSAM
graph's factors (:mod:`ads40tri.solve.factor_graph`): the same rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import gtsam
import numpy as np

from ads40tri.solve.problem import Problem

if TYPE_CHECKING:  # the residuals call correlate(): their module imports this one
    from ads40tri.solve.residuals import Linearization


def previous_fix(problem: Problem) -> np.ndarray:
    """Global index (K,) of the previous fix of the same strip; the fix itself at the start of a strip."""
    k = np.arange(problem.n_fixes)
    prev = k - 1
    start = (problem.fix_local == 0) | (prev < 0)
    return np.where(start, k, prev)


def gps_restarts(problem: Problem) -> np.ndarray:
    """The fixes (K,) bool that start the GPS error process afresh: the first fix after a GPS outage.

    Such a fix has its white GPS row (variance sigma^2, nothing on the previous fix), in the batch
    linearization, in the graph and in the likelihood of the correlation times alike.
    """
    outage = problem.gps_outage()
    return ~outage & outage[previous_fix(problem)]


def coefficients(problem: Problem, tau_s: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """``phi`` (K, 3) towards the previous fix and the row scale ``1 / sqrt(1 - phi^2)`` (K, 3), per axis.

    ``phi`` is 0 at the first fix of a strip and on axes with ``tau = 0``.
    """
    prev = previous_fix(problem)
    dt = problem.fix_time_s - problem.fix_time_s[prev]  # 0 at the strip starts
    tau = np.asarray(tau_s, float)
    with np.errstate(divide="ignore"):
        phi = np.where((dt[:, None] > 0) & (tau[None, :] > 0), np.exp(-dt[:, None] / np.where(tau > 0, tau, 1.0)), 0.0)
    return phi, 1.0 / np.sqrt(1.0 - phi**2)


def _difference(a: np.ndarray, prev: np.ndarray, phi: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``scale (a_k - phi a_prev)`` row by row of a (K, 3, ...) stack."""
    shape = (-1, 3) + (1,) * (a.ndim - 2)
    return scale.reshape(shape) * (a - phi.reshape(shape) * a[prev])


def correlate(problem: Problem, lin: Linearization) -> None:
    """Turn the white GPS and IMU rows of a linearization (before weights) into Gauss-Markov rows, in place.

    Sets ``gps_jprev`` and ``imu_jprev`` (K, 3, 6), the rows' Jacobians on
    the previous fix ``fix_prev`` (K,) (zero at the start of a strip).
    """
    errs = problem.block.settings.gps_imu_errors
    prev = previous_fix(problem)
    lin.fix_prev = prev
    for group, tau in (("gps", errs.gps_tau_s), ("imu", errs.imu_tau_s)):
        r = getattr(lin, f"{group}_r")
        if r is None:
            continue
        phi, scale = coefficients(problem, tau)
        cal = "jlever" if group == "gps" else "jmis"
        jfix = getattr(lin, f"{group}_jfix")
        if jfix is not None:
            setattr(lin, f"{group}_jprev", -(scale * phi)[:, :, None] * jfix[prev])
            setattr(lin, f"{group}_jfix", scale[:, :, None] * jfix)
        for name in (cal, "jx"):
            j = getattr(lin, f"{group}_{name}")
            if j is not None:
                if name == "jx":
                    cols = getattr(lin, f"{group}_xcols")
                    if cols is not None and not np.array_equal(cols, cols[prev]):
                        raise ValueError("the additional parameters of consecutive fixes of a strip differ in columns")
                setattr(lin, f"{group}_{name}", _difference(j, prev, phi, scale))
        setattr(lin, f"{group}_r", _difference(r, prev, phi, scale))


def correlated_factors(problem: Problem, white: Sequence[gtsam.NonlinearFactor],
                       tau_s: Sequence[float]) -> list[gtsam.NonlinearFactor]:
    """The Gauss-Markov factors of one group from its white factors ``white`` (one per fix, all K).

    Factor ``k`` is ``white[k]`` at the start of a strip, otherwise a
    ``gtsam.CustomFactor`` on the keys of ``white[k]`` and ``white[prev]``
    whose unit-noise error is ``scale (z_k - phi z_prev)`` of the two white
    factors' whitened errors ``z`` (the rows of :func:`correlate`).
    """
    from ads40tri.solve.layout import Layout  # the layout's module imports the residuals', which import this one

    prev = previous_fix(problem)
    phi, scale = coefficients(problem, tau_s)
    layout = Layout.of(problem)
    dims = dict(zip(layout.keys(), layout.dims()))
    out: list[gtsam.NonlinearFactor] = []
    for k, factor in enumerate(white):
        p = int(prev[k])
        if p == k:
            out.append(factor)
            continue
        out.append(_pair_factor(factor, white[p], phi[k], scale[k], dims))
    return out


def _pair_factor(this_fix: gtsam.NonlinearFactor, prev_fix: gtsam.NonlinearFactor, phi: np.ndarray,
                 scale: np.ndarray, dims: dict[int, int]) -> gtsam.CustomFactor:
    keys = list(this_fix.keys())
    keys += [key for key in prev_fix.keys() if key not in keys]  # noqa: SIM118 (gtsam factors, not dicts)

    def blocks(factor: gtsam.NonlinearFactor, values: gtsam.Values) -> tuple[dict[int, np.ndarray], np.ndarray]:
        jf = factor.linearize(values)
        a, b = jf.jacobian()
        out, start = {}, 0
        for key in jf.keys():  # noqa: SIM118 (a gtsam factor, not a dict)
            out[key] = a[:, start : start + dims[key]]
            start += dims[key]
        return out, -b

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: gtsam.JacobianVector | None) -> np.ndarray:
        a_k, z_k = blocks(this_fix, values)
        a_p, z_p = blocks(prev_fix, values)
        if jacobians is not None:
            for i, key in enumerate(keys):
                j = np.zeros((3, dims[key]))
                if key in a_k:
                    j += a_k[key]
                if key in a_p:
                    j -= phi[:, None] * a_p[key]
                jacobians[i] = scale[:, None] * j
        return scale * (z_k - phi * z_p)

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(3), keys, error)


__all__ = ["coefficients", "correlate", "correlated_factors", "gps_restarts", "previous_fix"]
