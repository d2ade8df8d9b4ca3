"""Free effects the model does not estimate, to compare the calibration's determinability against.

A :class:`Nuisance` is such an effect as whitened Jacobian columns against
the fixes and calibration; :func:`variances_with_nuisances_free` gives the
calibration's variances with the nuisances added as free unknowns. The one
used today is the GPS shift (:func:`gps_shift`): a constant world-frame
offset of all antenna positions, the translation of the seed's eq. 18.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ads40tri.solve.layout import Layout
from ads40tri.solve.problem import Problem
from ads40tri.solve.residuals import Linearization


@dataclass(frozen=True)
class Nuisance:
    """A free effect the model does not estimate: whitened Jacobian columns against fixes and calibration.

    ``b`` (F, m) is ``J^T J_n`` (the model's columns against the nuisance's),
    ``c`` (m, m) is ``J_n^T J_n``; ``m`` is the nuisance's dimension.
    """

    name: str
    b: np.ndarray
    c: np.ndarray


def gps_shift(problem: Problem, lin: Linearization, layout: Layout,
              gps_weight: np.ndarray | None = None) -> Nuisance | None:
    """A constant world-frame offset of all GPS antenna positions (None without GPS).

    ``gps_weight`` (K,) are the factor weights the solution used (0 drops a
    fix's GPS; None: all 1).
    """
    if lin.gps_r is None or lin.gps_jfix is None:
        return None
    k = problem.n_fixes
    f = layout.size - layout.fix_offset
    wg = problem.gps_weights()  # (K, 3): per fix, 0 in a GPS outage
    w = np.ones(k) if gps_weight is None else np.asarray(gps_weight, float)
    jt = w[:, None, None] * wg[:, :, None] * np.eye(3)[None]  # (K, 3, 3): whitened d residual / d shift
    if lin.gps_jprev is not None:  # Gauss-Markov rows: a shift enters as scale (1 - phi) (ads40tri.solve.gauss_markov)
        from ads40tri.solve.gauss_markov import coefficients, gps_restarts

        phi, scale = coefficients(problem, problem.block.settings.gps_imu_errors.gps_tau_s)
        share = scale * (1.0 - phi)
        share[gps_restarts(problem)] = 1.0  # a fresh start after an outage: a white row
        jt = jt * share[:, :, None]
    b = np.zeros((f, 3))
    b[: 6 * k] = np.einsum("kri,krj->kij", lin.gps_jfix, jt).reshape(6 * k, 3)
    if lin.gps_jprev is not None and lin.fix_prev is not None:  # the rows' share on the previous fixes
        prev = np.einsum("kri,krj->kij", lin.gps_jprev, jt)
        np.add.at(b[: 6 * k].reshape(k, 6, 3), lin.fix_prev, prev)
    if layout.lever:
        assert lin.gps_jlever is not None, "the lever arm's Jacobian comes with the fixes'"
        off = layout.lever_offset - layout.fix_offset
        b[off : off + 3] = np.einsum("kri,krj->ij", lin.gps_jlever, jt)
    return Nuisance("GPS shift", b, np.einsum("kri,krj->ij", jt, jt))


NUISANCE_RCOND = 1e-9  # relative cut-off of the pseudo-inverse when a freed nuisance is itself undetermined


def variances_with_nuisances_free(s_inv: np.ndarray, nuisances: list[Nuisance],
                                  columns: np.ndarray) -> np.ndarray | None:
    """Variances of ``columns`` of the joint covariance with the nuisances added as free unknowns (None if none).

    ``s_inv + S^-1 B (C - B^T S^-1 B)^+ B^T S^-1`` (the inverse of the
    bordered normal matrix); the pseudo-inverse keeps components that stay
    estimable right even when a nuisance cannot be told from a datum motion
    (a GPS shift in a block without control moves the block with it).
    """
    if not nuisances:
        return None
    b = np.concatenate([n.b for n in nuisances], axis=1)
    c = np.zeros((b.shape[1], b.shape[1]))
    off = 0
    for n in nuisances:
        m = n.c.shape[0]
        c[off : off + m, off : off + m] = n.c
        off += m
    sb = s_inv @ b
    inner = np.linalg.pinv(c - b.T @ sb, rcond=NUISANCE_RCOND, hermitian=True)
    rows = sb[columns]
    return np.diag(s_inv)[columns] + np.einsum("ci,ij,cj->c", rows, inner, rows)


def nuisances(problem: Problem, lin: Linearization, layout: Layout,
              gps_weight: np.ndarray | None = None) -> list[Nuisance]:
    """The effects freed for comparison: the GPS shift, unless a datum or strip GPS shifts estimate it."""
    if layout.extra is not None and (layout.extra.datum or layout.extra.per_strip):
        return []
    shift = gps_shift(problem, lin, layout, gps_weight)
    return [] if shift is None or not layout.lever else [shift]


__all__ = ["NUISANCE_RCOND", "Nuisance", "gps_shift", "nuisances", "variances_with_nuisances_free"]
