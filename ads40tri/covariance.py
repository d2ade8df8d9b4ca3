"""Marginal covariances by the points' Schur complement, vectorised (numpy/scipy).

With ``H = J^T J`` ordered points first, ``H_pp`` is block diagonal (3x3 per
point), the reduced matrix over fixes and calibration is
``S = H_ff - H_fp H_pp^-1 H_pf`` and, with ``W = H_pp^-1 H_pf``::

    Cov(fixes, calibration) = S^-1
    Cov(point i, point j)   = delta_ij H_pp,i^-1 + W_i S^-1 W_j^T

This is what ``gtsam.Marginals`` computes from the same linear system (a
test checks that they agree), but without one query per point: each point
needs only the few fixes its rays touch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .errors import SingularDesignError
from .factors import Linearization
from .linear import Layout, sparse_jacobian
from .problem import Problem

CHUNK_POINTS = 2000  # points per vectorised block (memory: about 60 MB per 1000 fix unknowns)


@dataclass
class SchurSystem:
    """The factored normal equations: ``H_pp^-1`` blocks, ``W`` and ``S^-1``."""

    hpp_inv: np.ndarray  # (P, 3, 3)
    w: sp.csr_matrix  # (3P, F)
    s_inv: np.ndarray  # (F, F), F = 6 K + calibration
    layout: Layout
    _patterns: tuple | None = None
    _gathered: tuple | None = None
    _points: np.ndarray | None = None

    def point_patterns(self) -> tuple[np.ndarray, int]:
        """Per point, the reduced columns its row block of ``W`` touches, padded with ``F``.

        Returns ``(idx (P, m), F)``; padding points at an extra zero column.
        """
        if getattr(self, "_patterns", None) is not None:
            return self._patterns
        n = self.layout.n_points
        f = self.s_inv.shape[0]
        agg = sp.csr_matrix((np.ones(3 * n), (np.repeat(np.arange(n), 3), np.arange(3 * n))), shape=(n, 3 * n))
        pattern = (agg @ abs(self.w)).tocsr()
        pattern.sort_indices()
        counts = np.diff(pattern.indptr)
        m = int(counts.max()) if counts.size else 0
        idx = np.full((n, max(m, 1)), f)
        rows = np.repeat(np.arange(n), counts)
        pos = np.arange(pattern.indices.size) - np.repeat(pattern.indptr[:-1], counts)
        idx[rows, pos] = pattern.indices
        self._patterns = (idx, f)
        return self._patterns

    def gathered(self, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """``W`` of points ``start:stop`` on their own columns: (idx (n, m), wc (n, 3, m))."""
        idx, wc = self._gathered_all()
        return idx[start:stop], wc[start:stop]

    def _gathered_all(self) -> tuple[np.ndarray, np.ndarray]:
        if getattr(self, "_gathered", None) is not None:
            return self._gathered
        idx, f = self.point_patterns()
        n, m = idx.shape
        coo = self.w.tocoo()
        point, comp = coo.row // 3, coo.row % 3
        keys = (np.arange(n)[:, None] * (f + 1) + idx).ravel()  # sorted: idx rows are sorted
        pos = np.searchsorted(keys, point * (f + 1) + coo.col)
        wc = np.zeros((n, 3, m))
        wc[point, comp, pos - point * m] = coo.data
        self._gathered = (idx, wc)
        return self._gathered

    def s_inv_padded(self) -> np.ndarray:
        """``S^-1`` with a zero row and column appended (the padding column)."""
        f = self.s_inv.shape[0]
        out = np.zeros((f + 1, f + 1))
        out[:f, :f] = self.s_inv
        return out

    def point_covariances(self) -> np.ndarray:
        """Covariances (P, 3, 3) of all points (computed once)."""
        if getattr(self, "_points", None) is None:
            self._points = self._point_covariances()
        return self._points

    def _point_covariances(self) -> np.ndarray:
        n = self.layout.n_points
        out = self.hpp_inv.copy()
        if n == 0 or self.w.shape[1] == 0:
            return out
        s_pad = self.s_inv_padded()
        for start in range(0, n, CHUNK_POINTS):
            stop = min(n, start + CHUNK_POINTS)
            idx, wc = self.gathered(start, stop)
            sub = s_pad[idx[:, :, None], idx[:, None, :]]
            out[start:stop] += np.einsum("nim,nmk,njk->nij", wc, sub, wc, optimize=True)
        return out

    def joint_points(self, points: np.ndarray) -> np.ndarray:
        """Joint covariance (3n, 3n) of the given points."""
        points = np.asarray(points)
        rows = (3 * points[:, None] + np.arange(3)).ravel()
        wd = self.w[rows].toarray()
        joint = wd @ self.s_inv @ wd.T
        for a, i in enumerate(points):
            joint[3 * a : 3 * a + 3, 3 * a : 3 * a + 3] += self.hpp_inv[i]
        return joint


def point_blocks(problem: Problem, lin: Linearization, anchored=None) -> np.ndarray:
    """The 3x3 blocks of ``H_pp`` of all points, (P, 3, 3) (anchored points: unit priors added)."""
    blocks = np.zeros((problem.block.n_points, 3, 3))
    if anchored is not None and len(anchored):
        blocks[np.asarray(anchored)] += np.eye(3)
    jp = lin.image_jp
    np.add.at(blocks, problem.block.observations.point, np.einsum("nri,nrj->nij", jp, jp))
    if lin.ctrl_w is not None:
        idx = problem.block.control.point
        d = lin.ctrl_w**2
        np.add.at(blocks, (idx, 0, 0), d[:, 0])
        np.add.at(blocks, (idx, 1, 1), d[:, 1])
        np.add.at(blocks, (idx, 2, 2), d[:, 2])
    return blocks


def block_diagonal(blocks: np.ndarray) -> sp.csr_matrix:
    """A block-diagonal sparse matrix of 3x3 blocks (P, 3, 3), built without a Python loop."""
    n = blocks.shape[0]
    indptr = np.arange(0, 9 * n + 1, 3)
    indices = np.repeat(np.arange(n), 9) * 3 + np.tile([0, 1, 2], 3 * n)
    return sp.csr_matrix((blocks.reshape(-1), indices, indptr), shape=(3 * n, 3 * n))


@dataclass
class NormalEquations:
    """``H = J^T J`` split at the points, and the gradient ``g = J^T r``."""

    hpp: np.ndarray  # (P, 3, 3)
    hpf: sp.csr_matrix  # (3P, F)
    hff: np.ndarray  # (F, F)
    g_p: np.ndarray  # (3P,)
    g_f: np.ndarray  # (F,)


def normal_equations(problem: Problem, lin: Linearization, layout: Layout, anchored=None) -> NormalEquations:
    """The normal equations of a (whitened, weighted) linearization."""
    jac, res = sparse_jacobian(problem, lin, layout, anchored)
    fo = layout.fix_offset
    g = jac.T @ res
    jac = jac.tocsc()
    jp, jf = jac[:, :fo], jac[:, fo:]
    return NormalEquations(point_blocks(problem, lin, anchored), (jp.T @ jf).tocsr(), (jf.T @ jf).toarray(),
                           g[:fo], g[fo:])


def reduce(ne: NormalEquations) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray]:
    """``H_pp^-1`` blocks, ``W = H_pp^-1 H_pf`` and the reduced matrix ``S``.

    Raises
    ------
    numpy.linalg.LinAlgError
        If a point block is singular.
    """
    hpp_inv = np.linalg.inv(ne.hpp) if ne.hpp.size else ne.hpp
    w = (block_diagonal(hpp_inv) @ ne.hpf).tocsr() if ne.hpp.size else ne.hpf
    s = ne.hff - (ne.hpf.T @ w).toarray()
    return hpp_inv, w, 0.5 * (s + s.T)


def damped_step(ne: NormalEquations, diag: np.ndarray, lam: float, n_points: int) -> np.ndarray | None:
    """The LM step ``(H + lam diag(H)) dx = -g`` by the points' Schur complement (None if singular)."""
    fo = 3 * n_points
    d = lam * np.maximum(diag, 1e-12 * max(float(diag.max()), 1.0))
    hpp = ne.hpp + np.einsum("ni,ij->nij", d[:fo].reshape(-1, 3), np.eye(3))
    hff = ne.hff + np.diag(d[fo:])
    damped = NormalEquations(hpp, ne.hpf, hff, ne.g_p, ne.g_f)
    try:
        hpp_inv, w, s = reduce(damped)
        dx_f = -sla.cho_solve(sla.cho_factor(s), ne.g_f - w.T @ ne.g_p)
    except np.linalg.LinAlgError:
        return None
    rhs_p = (ne.g_p + ne.hpf @ dx_f).reshape(-1, 3)
    dx_p = -np.einsum("nij,nj->ni", hpp_inv, rhs_p).ravel()
    return np.concatenate([dx_p, dx_f])


def factor_schur(problem: Problem, lin: Linearization, layout: Layout, anchored=None) -> SchurSystem:
    """Eliminate the points and invert the reduced system.

    Raises
    ------
    SingularDesignError
        If a point block or the reduced system is not positive definite.
    """
    ne = normal_equations(problem, lin, layout, anchored)
    try:
        hpp_inv, w, s = reduce(ne)
    except np.linalg.LinAlgError:
        raise SingularDesignError("singular design: a point's normal matrix is singular") from None
    try:
        factor = sla.cho_factor(s)
    except np.linalg.LinAlgError:
        raise SingularDesignError("singular design: the reduced normal matrix is not positive definite") from None
    s_inv = sla.cho_solve(factor, np.eye(s.shape[0]))
    return SchurSystem(hpp_inv, w, 0.5 * (s_inv + s_inv.T), layout)
