"""The points eliminated: the reduced system, the damped LM step and the factored Schur system.

With ``H_pp`` block diagonal (3x3 per point), the reduced matrix over fixes
and calibration is ``S = H_ff - H_fp H_pp^-1 H_pf`` and, with
``W = H_pp^-1 H_pf``::

    Cov(fixes, calibration) = S^-1
    Cov(point i, point j)   = delta_ij H_pp,i^-1 + W_i S^-1 W_j^T

This is what ``gtsam.Marginals`` computes from the same linear system (a
test checks that they agree), but without one query per point: each point
needs only the few fixes its rays touch.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ads40tri.errors import SingularDesignError
from ads40tri.model.parallel import run_jobs
from ads40tri.solve.layout import Layout
from ads40tri.solve.normal_equations import (
    NormalEquations,
    PointFixBlocks,
    inverse_point_blocks,
    normal_equations,
    reduced_matrix,
)
from ads40tri.solve.problem import Problem
from ads40tri.solve.residuals import Linearization

PRODUCT_JOBS = 16  # jobs the point products' patterns are shared out in (ads40tri.model.parallel)


@dataclass
class SchurSystem:
    """The factored normal equations: ``H_pp^-1`` blocks, ``W`` and ``S^-1``.

    ``W`` is held as (point, fix) blocks (``pairs``) or as a CSR matrix;
    :attr:`w` gives the CSR matrix (made from the blocks when first asked for).
    """

    hpp_inv: np.ndarray  # (P, 3, 3)
    csr_w: sp.csr_matrix | None  # (3P, F), None: from ``pairs`` when asked for
    s_inv: np.ndarray  # (F, F), F = 6 K + calibration
    layout: Layout
    pairs: PointFixBlocks | None = None  # W as 3x6 (point, fix) blocks, if known
    _gathered: tuple[np.ndarray, np.ndarray] | None = None  # point patterns, pair positions
    _points: np.ndarray | None = None
    _products: np.ndarray | None = None

    @property
    def w(self) -> sp.csr_matrix:
        """``W = H_pp^-1 H_pf`` (3P, F) as a CSR matrix."""
        if self.csr_w is None:
            assert self.pairs is not None, "a Schur system holds W as blocks or as a matrix"
            self.csr_w = self.pairs.csr(self.pairs.blocks, self.s_inv.shape[0])
        return self.csr_w

    def point_patterns(self) -> tuple[np.ndarray, int]:
        """Per point, the reduced columns its row block of ``W`` touches, padded with ``F``.

        Returns ``(idx (P, m), F)``, each row ascending; padding points at an
        extra zero column.
        """
        return self._patterns()[0], self.s_inv.shape[0]

    def _patterns(self) -> tuple[np.ndarray, np.ndarray]:
        """``point_patterns`` and each pair's position in its point's row (computed once)."""
        if self._gathered is not None:
            return self._gathered
        n, f = self.layout.n_points, self.s_inv.shape[0]
        if self.pairs is None:
            self.pairs = PointFixBlocks.from_csr(self.w, n)
        point, col = self.pairs.point, self.pairs.col
        counts = np.bincount(point, minlength=n)
        m = int(counts.max()) if counts.size else 0
        pos = np.arange(point.size) - (np.cumsum(counts) - counts)[point]  # pairs sorted by point, then column
        idx = np.full((n, max(m, 1), 6), f, dtype=np.int32 if f < 2**31 - 1 else np.int64)
        idx[point, pos] = 6 * col[:, None] + np.arange(6)
        idx[idx >= f] = f  # columns of a last, partly used block (from_csr pads to whole blocks)
        self._gathered = (idx.reshape(n, -1), pos)
        return self._gathered

    def _padded_w(self) -> np.ndarray:
        """Each point's row block of ``W`` on its own columns (P, 3, m), zero in the padding (made anew, not kept)."""
        idx, pos = self._patterns()
        assert self.pairs is not None, "the patterns come from the pairs"
        n, m = idx.shape
        wc = np.zeros((n, 3, m // 6, 6))  # (each block written into its place of the point's rows, no transposed copy)
        wc[self.pairs.point, :, pos] = self.pairs.blocks
        return wc.reshape(n, 3, m)

    def s_inv_padded(self) -> np.ndarray:
        """``S^-1`` with a zero row and column appended (the padding column)."""
        f = self.s_inv.shape[0]
        out = np.zeros((f + 1, f + 1))
        out[:f, :f] = self.s_inv
        return out

    def point_covariances(self) -> np.ndarray:
        """Covariances (P, 3, 3) of all points (computed once)."""
        if self._points is None:
            self._points = self._point_covariances()
        return self._points

    def point_products(self) -> np.ndarray:
        """``M_i = W_i S^-1`` of every point on its own columns, (P, 3, m) (computed once).

        ``-M_i`` is the cross covariance of point ``i`` with the fixes and
        calibration it touches (columns ``point_patterns()[0][i]``). Points
        that touch the same columns share one block of ``S^-1`` and one
        matrix product.
        """
        if self._products is None:
            self._products = self._point_products(self._padded_w())
        return self._products

    def _point_products(self, wc: np.ndarray) -> np.ndarray:
        """:meth:`point_products` from :meth:`_padded_w`."""
        idx = self._patterns()[0]
        n, m = idx.shape
        out = np.empty_like(wc)
        if n:
            s_pad = self.s_inv_padded()
            rows = np.ascontiguousarray(idx).view(np.dtype((np.void, idx.dtype.itemsize * m))).ravel()
            _, first, group = np.unique(rows, return_index=True, return_inverse=True)
            order = np.argsort(group.ravel(), kind="stable")
            bounds = np.r_[0, np.cumsum(np.bincount(group.ravel(), minlength=first.size))]

            def groups(g0: int, g1: int) -> None:  # patterns g0:g1, each writing its own points' rows
                for g in range(g0, g1):
                    members = order[bounds[g] : bounds[g + 1]]
                    cols = idx[first[g]]
                    block = s_pad[cols[:, None], cols[None, :]]
                    out[members] = (wc[members].reshape(-1, m) @ block).reshape(-1, 3, m)

            step = max(1, -(-first.size // PRODUCT_JOBS))
            run_jobs([partial(groups, g0, min(g0 + step, first.size)) for g0 in range(0, first.size, step)])
        return out

    def _point_covariances(self) -> np.ndarray:
        n = self.layout.n_points
        out = self.hpp_inv.copy()
        if n == 0 or self.s_inv.shape[0] == 0:
            return out
        wc = self._padded_w()
        if self._products is None:
            self._products = self._point_products(wc)
        return out + np.matmul(self._products, wc.transpose(0, 2, 1))

    def joint_points(self, points: np.ndarray) -> np.ndarray:
        """Joint covariance (3n, 3n) of the given points."""
        points = np.asarray(points)
        rows = (3 * points[:, None] + np.arange(3)).ravel()
        wd = self.w[rows].toarray()
        joint = wd @ self.s_inv @ wd.T
        for a, i in enumerate(points):
            joint[3 * a : 3 * a + 3, 3 * a : 3 * a + 3] += self.hpp_inv[i]
        return joint


def reduce(ne: NormalEquations) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray]:
    """``H_pp^-1`` blocks, ``W = H_pp^-1 H_pf`` and the reduced matrix ``S``.

    Raises
    ------
    numpy.linalg.LinAlgError
        If a point block is singular.
    """
    hpp_inv, w, _, s = _reduce(ne)
    return hpp_inv, w, s


def _reduce(ne: NormalEquations) -> tuple[np.ndarray, sp.csr_matrix, PointFixBlocks | None, np.ndarray]:
    """:func:`reduce`, and ``W`` also as (point, fix) blocks (None without points)."""
    hpp_inv, wb, s = _reduce_blocks(ne)
    return hpp_inv, ne.hpf if wb is None else wb.csr(wb.blocks, ne.hff.shape[0]), wb, s


def _reduce_blocks(ne: NormalEquations) -> tuple[np.ndarray, PointFixBlocks | None, np.ndarray]:
    """``H_pp^-1``, ``W`` as (point, fix) blocks (None without points) and ``S``."""
    if not ne.hpp.size:
        return ne.hpp, None, reduced_matrix(ne, ne.hpp)
    hpp_inv = inverse_point_blocks(ne.hpp)
    s = reduced_matrix(ne, hpp_inv)
    return hpp_inv, _w_blocks(ne, hpp_inv), s


def _w_blocks(ne: NormalEquations, hpp_inv: np.ndarray) -> PointFixBlocks:
    """``W = H_pp^-1 H_pf`` as (point, fix) blocks, on the pairs of ``H_pf`` (a system with points)."""
    pf = ne.point_fix_blocks()
    return PointFixBlocks(pf.n_points, pf.n_blocks, pf.point, pf.col, np.matmul(hpp_inv[pf.point], pf.blocks))


def damped_reduction(ne: NormalEquations, diag: np.ndarray, lam: float,
                     undamped_points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One LM step's damped system with the points eliminated: ``(d, H_pp^-1, S, W^T g_p)``.

    ``d = lam diag(H)`` (floored) is the damping of every column;
    ``undamped_points`` are points damped elsewhere (their blocks get none).

    Raises
    ------
    numpy.linalg.LinAlgError
        If a damped point block is singular.
    """
    fo = ne.hpp.shape[0] * 3
    d = lam * np.maximum(diag, 1e-12 * max(float(diag.max()), 1.0))
    d_p = d[:fo].reshape(-1, 3)
    if undamped_points is not None and len(undamped_points):
        d_p = d_p.copy()
        d_p[undamped_points] = 0.0
    hpp = ne.hpp + d_p[:, :, None] * np.eye(3)
    if hpp.size:
        ne.point_fix_blocks()  # (the damped system shares the blocks and the CSR matrix, whichever are made)
    damped = replace(ne, hpp=hpp, hff=ne.hff + np.diag(d[fo:]))
    hpp_inv = inverse_point_blocks(hpp) if hpp.size else hpp
    s = reduced_matrix(damped, hpp_inv)
    wt_g = ne.hpf_transposed_times(np.einsum("nji,nj->ni", hpp_inv, ne.g_p.reshape(-1, 3)).ravel())  # W^T g_p
    return d, hpp_inv, s, wt_g


def back_substitute(ne: NormalEquations, hpp_inv: np.ndarray, dx_f: np.ndarray) -> np.ndarray:
    """The points' step (P, 3) from the reduced one: ``dx_p = -H_pp^-1 (g_p + H_pf dx_f)``."""
    rhs_p = (ne.g_p + ne.hpf_times(dx_f)).reshape(-1, 3)
    return -np.einsum("nij,nj->ni", hpp_inv, rhs_p)


def damped_step(ne: NormalEquations, diag: np.ndarray, lam: float, n_points: int) -> np.ndarray | None:
    """The LM step ``(H + lam diag(H)) dx = -g`` by the points' Schur complement (None if singular)."""
    try:
        _, hpp_inv, s, wt_g = damped_reduction(ne, diag, lam)
        dx_f = -sla.cho_solve(sla.cho_factor(s), ne.g_f - wt_g)
    except np.linalg.LinAlgError:
        return None
    return np.concatenate([back_substitute(ne, hpp_inv, dx_f).ravel(), dx_f])


def factor_schur(problem: Problem, lin: Linearization, layout: Layout,
                 anchored: np.ndarray | None = None) -> SchurSystem:
    """Eliminate the points and invert the reduced system.

    Raises
    ------
    SingularDesignError
        If a point block or the reduced system is not positive definite.
    """
    return factor_system(normal_equations(problem, lin, layout, anchored), layout)


def factor_system(ne: NormalEquations, layout: Layout) -> SchurSystem:
    """:func:`factor_schur` of normal equations at hand (e.g. with added factors, over more reduced columns).

    Raises
    ------
    SingularDesignError
        If a point block or the reduced system is not positive definite.
    """
    try:
        hpp_inv, wb, s = _reduce_blocks(ne)
    except np.linalg.LinAlgError:
        raise SingularDesignError("singular design: a point's normal matrix is singular") from None
    try:
        s_inv = inverse_spd(s)
    except np.linalg.LinAlgError:
        raise SingularDesignError("singular design: the reduced normal matrix is not positive definite") from None
    return SchurSystem(hpp_inv, ne.hpf if wb is None else None, s_inv, layout, wb)


def inverse_spd(s: np.ndarray) -> np.ndarray:
    """The inverse of a symmetric positive definite matrix from its Cholesky factor (LAPACK ``potri``), symmetric.

    Less work than solving for the identity (``potrs`` with ``F``
    right-hand sides): 1.5 s instead of 2.0 s, factorization included, for
    2,472 reduced columns (the ``huge`` block) with one BLAS thread.

    Raises
    ------
    numpy.linalg.LinAlgError
        If ``s`` is not positive definite.
    """
    if s.shape[0] == 0:
        return np.zeros((0, 0))
    c, lower = sla.cho_factor(s)
    inv, info = sla.lapack.dpotri(c, lower=lower)
    if info != 0:
        raise np.linalg.LinAlgError(f"potri failed (info {info})")
    half = np.tril(inv) if lower else np.triu(inv)
    out: np.ndarray = half + np.tril(inv, -1).T if lower else half + np.triu(inv, 1).T
    return out


__all__ = ["PRODUCT_JOBS", "SchurSystem", "back_substitute", "damped_reduction", "damped_step", "factor_schur", "factor_system",
           "inverse_spd", "reduce"]
