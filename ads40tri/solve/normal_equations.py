"""The normal equations of one linearization, formed from the factors' Jacobian blocks (numpy/scipy).

With ``H = J^T J`` ordered points first, ``H_pp`` is block diagonal (3x3 per
point) and the rest is ``H_pf`` (points against fixes and calibration) and
``H_ff``. They are formed from the factors' Jacobian blocks, not from a
sparse Jacobian: ``H_pf`` as one 3x6 block per (point, fix) pair, ``H_ff``
from per-fix sums. ``H_fp H_pp^-1 H_pf`` is formed chunk by chunk of points
with similar fixes, one small dense product per chunk
(:class:`~ads40tri.solve.schur_chunks.ChunkPlan`). The passes over all
image rows run on a few threads (:mod:`ads40tri.model.parallel`).
The pattern work depends only on which points and fixes the image rows
touch and is kept with the problem for the next call on the same
observations. Eliminating the points, the damped LM step and the covariances
of the Schur complement are :mod:`ads40tri.solve.elimination`.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
import scipy.sparse as sp

from ads40tri.model.parallel import chunk_slices, run_jobs
from ads40tri.solve.layout import Layout
from ads40tri.solve.problem import Problem
from ads40tri.solve.residuals import Linearization
from ads40tri.solve.schur_chunks import PIECE_VALUES, SCHUR_CHUNK, ChunkPlan

ROW_CHUNK = 16384  # image rows per job of the row-wise terms (their temporaries stay in cache)


def _aggregator(index: np.ndarray, n: int) -> sp.csr_matrix:
    """A (n, m) 0/1 matrix summing the rows with equal ``index`` (m,) in ``0..n-1``, each in row order."""
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(index, minlength=n), out=indptr[1:])
    return sp.csr_matrix((np.ones(index.size), np.argsort(index, kind="stable"), indptr), shape=(n, index.size))


def _sum_rows(agg: sp.csr_matrix, values: np.ndarray) -> np.ndarray:
    """``agg @ values`` for values (m, ...): sums of groups of rows, shape (n, ...)."""
    m = values.shape[0]
    width = int(np.prod(values.shape[1:], dtype=np.int64))
    return np.asarray(agg @ values.reshape(m, width)).reshape((agg.shape[0],) + values.shape[1:])


def _row_products(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a_n^T b_n`` for stacks of row blocks ``a`` (n, r, i) and ``b`` (n, r, j): (n, i, j)."""
    out = a[:, 0, :, None] * b[:, 0, None, :]
    for row in range(1, a.shape[1]):
        out += a[:, row, :, None] * b[:, row, None, :]
    return out


def _gather(source: np.ndarray, index: np.ndarray, out: np.ndarray) -> Callable[[], np.ndarray]:
    """A job: the rows ``index`` of ``source`` into ``out``."""
    return lambda: np.take(source, index, axis=0, out=out)


def _image_row_terms(jp: np.ndarray, r: np.ndarray, jk: np.ndarray, jk1: np.ndarray,
                     jx: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The image rows' terms of the normal equations, row by row, chunks of rows on a few threads.

    Parameters
    ----------
    jp, r, jk, jk1, jx
        The whitened image rows: Jacobians (N, 2, 3) on the point, (N, 2, 6)
        on fixes k and k + 1, (N, 2, p) on the camera parameters (or None),
        and residuals (N, 2).

    Returns
    -------
    per_point : numpy.ndarray, shape (N, 12)
        ``J_p^T J_p`` (9) and ``J_p^T r`` (3) of each row.
    jfr : numpy.ndarray, shape (N, 2, 13 + p)
        ``[J_k, J_k+1, (J_x,) r]`` of each row.
    vals : numpy.ndarray, shape (2, N, 3, 6)
        ``J_p^T J_k`` and ``J_p^T J_k+1`` of each row.
    """
    n = r.shape[0]
    p = 0 if jx is None else jx.shape[2]
    per_point, jfr, vals = np.empty((n, 12)), np.empty((n, 2, 13 + p)), np.empty((2, n, 3, 6))

    def rows(sl: slice) -> Callable[[], None]:
        def job() -> None:
            m, jps = sl.stop - sl.start, jp[sl]
            per_point[sl, :9] = _row_products(jps, jps).reshape(m, 9)
            per_point[sl, 9:] = _row_products(jps, r[sl, :, None]).reshape(m, 3)
            jfr[sl, :, :6], jfr[sl, :, 6:12], jfr[sl, :, -1] = jk[sl], jk1[sl], r[sl]
            if jx is not None and p:
                jfr[sl, :, 12:-1] = jx[sl]
            pf_rows = np.matmul(np.swapaxes(jps, 1, 2), jfr[sl, :, :12])  # (m, 3, 12)
            vals[0, sl], vals[1, sl] = pf_rows[:, :, :6], pf_rows[:, :, 6:]
        return job

    run_jobs([rows(sl) for sl in chunk_slices(n, ROW_CHUNK)])
    return per_point, jfr, vals


def _add_point_terms(blocks: np.ndarray, problem: Problem, lin: Linearization,
                     anchored: np.ndarray | None) -> np.ndarray:
    """Add the unit priors of anchored points and the control rows to point blocks (P, 3, 3), in place."""
    if anchored is not None and len(anchored):
        blocks[np.asarray(anchored)] += np.eye(3)
    if lin.ctrl_w is not None:
        idx = problem.block.control.point
        d = lin.ctrl_w**2
        # numpy's stubs take the indices of ufunc.at as one array, not a tuple mixing arrays and ints
        np.add.at(blocks, (idx, 0, 0), d[:, 0])  # type: ignore[arg-type]
        np.add.at(blocks, (idx, 1, 1), d[:, 1])  # type: ignore[arg-type]
        np.add.at(blocks, (idx, 2, 2), d[:, 2])  # type: ignore[arg-type]
    return blocks


def point_blocks(problem: Problem, lin: Linearization, anchored: np.ndarray | None = None) -> np.ndarray:
    """The 3x3 blocks of ``H_pp`` of all points, (P, 3, 3) (anchored points: unit priors added)."""
    assert lin.image_jp is not None, "a linearization with Jacobians"
    agg = _aggregator(problem.block.observations.point, problem.block.n_points)
    return _add_point_terms(_sum_rows(agg, _row_products(lin.image_jp, lin.image_jp)), problem, lin, anchored)


PIVOT_TOLERANCE = 16 * float(np.finfo(float).eps)  # of a 3x3 block's L D L^T pivots, relative to its diagonal


def inverse_point_blocks(blocks: np.ndarray) -> np.ndarray:
    """Inverses (P, 3, 3) of symmetric 3x3 blocks (P, 3, 3) (their upper triangles are read), exactly symmetric.

    By the factorization ``A = L D L^T`` of each block (the square-root-free
    Cholesky factorization) and ``A^-1 = L^-T D^-1 L^-1``, vectorised over the
    blocks: about twice as fast as ``numpy.linalg.inv`` (a LAPACK call per
    block) on the 231,510 point blocks of the ``huge`` block, and as accurate
    on positive definite blocks (an error of the order of the machine epsilon
    times the condition number, whatever the directions of the weak
    eigenvectors; the inverse by the adjugate is not: its determinant loses
    the digits of the second smallest eigenvalue too). A block whose pivots
    are not clearly positive (``d_1 > PIVOT_TOLERANCE a_11`` and ``d_2 >
    PIVOT_TOLERANCE a_22`` fail for a scaled condition number beyond some
    1e14, and for singular, indefinite, NaN or inf entries), or whose
    inverse is not finite, is inverted by ``numpy.linalg.inv`` instead (and
    made symmetric), so such blocks give and raise what they did before.

    Raises
    ------
    numpy.linalg.LinAlgError
        Where ``numpy.linalg.inv`` does: a block that is not positive definite
        and is singular to LU factorization.
    """
    n = blocks.shape[0]
    a00, a01, a02, a11, a12, a22 = np.ascontiguousarray(blocks.reshape(n, 9)[:, [0, 1, 2, 4, 5, 8]].T, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        r0 = 1.0 / a00  # A = L D L^T, L unit lower triangular, D = diag(1 / r0, 1 / r1, 1 / r2)
        l10 = a01 * r0
        l20 = a02 * r0
        d1 = a11 - l10 * a01
        r1 = 1.0 / d1
        e12 = a12 - l20 * a01
        l21 = e12 * r1
        d2 = a22 - l20 * a02 - l21 * e12
        r2 = 1.0 / d2
        m20 = l10 * l21 - l20  # M = L^-1: unit lower triangular with -l10, -l21 and this
        i22 = r2
        i12 = -l21 * r2
        i02 = m20 * r2
        i11 = r1 + l21 * (l21 * r2)  # (each product in this order: a square of a small l would underflow)
        i01 = m20 * i12 - l10 * r1
        i00 = r0 + l10 * (l10 * r1) + m20 * i02
        out = np.stack((i00, i01, i02, i01, i11, i12, i02, i12, i22), axis=1).reshape(blocks.shape)
        # pivots clearly positive (not by rounding alone: a singular block goes to numpy, which may raise) make
        # the block positive definite; a finite diagonal of its inverse bounds the other entries
        good = ((a00 > 0.0) & (d1 > PIVOT_TOLERANCE * a11) & (d2 > PIVOT_TOLERANCE * a22) & np.isfinite(a00)
                & np.isfinite(a11) & np.isfinite(a22) & np.isfinite(i00) & np.isfinite(i11) & np.isfinite(i22))
    if not good.all():
        bad = np.flatnonzero(~good)
        upper = np.triu(blocks[bad])
        full = upper + np.triu(upper, 1).transpose(0, 2, 1)
        inv = np.linalg.inv(full)
        out[bad] = 0.5 * inv + 0.5 * inv.transpose(0, 2, 1)  # (halves first: a sum near the largest float overflows)
    return out


def block_diagonal(blocks: np.ndarray) -> sp.csr_matrix:
    """A block-diagonal sparse matrix of 3x3 blocks (P, 3, 3), built without a Python loop."""
    n = blocks.shape[0]
    indptr = np.arange(0, 9 * n + 1, 3)
    indices = np.repeat(np.arange(n), 9) * 3 + np.tile([0, 1, 2], 3 * n)
    return sp.csr_matrix((blocks.reshape(-1), indices, indptr), shape=(3 * n, 3 * n))


class PointFixBlocks:
    """``H_pf`` as 3x6 blocks, one per (point, column block) pair, sorted by point, then block.

    Column block ``b`` holds the reduced columns ``6b:6b+6`` (fix ``b``).
    """

    def __init__(self, n_points: int, n_blocks: int, point: np.ndarray, col: np.ndarray, blocks: np.ndarray,
                 plan: ChunkPlan | None = None) -> None:
        self.n_points, self.n_blocks = n_points, n_blocks
        self.point, self.col, self.blocks = point, col, blocks
        self._plan = plan
        self.source: sp.csr_matrix | None = None  # the CSR matrix these blocks are

    @classmethod
    def from_csr(cls, hpf: sp.csr_matrix, n_points: int) -> PointFixBlocks:
        """The blocks of any ``hpf`` (3P, F), its columns padded with zeros to whole blocks."""
        n_blocks = -(-hpf.shape[1] // 6)
        csr = sp.csr_matrix(hpf, dtype=float)
        padded = sp.csr_matrix((csr.data, csr.indices, csr.indptr), shape=(3 * n_points, 6 * n_blocks))
        bsr = padded.tobsr(blocksize=(3, 6))
        bsr.sum_duplicates()
        point = np.repeat(np.arange(n_points), np.diff(bsr.indptr))
        out = cls(n_points, n_blocks, point, bsr.indices.astype(np.int64), bsr.data)
        out.source = hpf
        return out

    def csr(self, blocks: np.ndarray, n_cols: int) -> sp.csr_matrix:
        """A (3P, n_cols) CSR matrix with ``blocks`` (n, 3, 6) at these pairs, exact zeros dropped."""
        indptr = np.zeros(self.n_points + 1, dtype=np.int64)
        np.cumsum(np.bincount(self.point, minlength=self.n_points), out=indptr[1:])
        shape = (3 * self.n_points, 6 * self.n_blocks)
        out = sp.bsr_matrix((blocks, self.col, indptr), shape=shape).tocsr()
        if not out.data.all():
            out.eliminate_zeros()
        if n_cols < shape[1]:
            out = out[:, :n_cols]
        return sp.csr_matrix((out.data, out.indices, out.indptr), shape=(shape[0], n_cols))

    def times(self, x: np.ndarray, blocks: np.ndarray | None = None) -> np.ndarray:
        """``H_pf x`` (3P,) for ``x`` over the reduced columns (F,) (``blocks``: other values on these pairs)."""
        blocks = self.blocks if blocks is None else blocks
        padded = np.zeros(6 * self.n_blocks)
        m = min(x.size, padded.size)
        padded[:m] = x[:m]
        rows = np.einsum("nij,nj->ni", blocks, padded.reshape(-1, 6)[self.col])  # (pairs, 3)
        index = (3 * self.point[:, None] + np.arange(3)).ravel()
        return np.bincount(index, rows.ravel(), minlength=3 * self.n_points)

    def transposed_times(self, y: np.ndarray, n_cols: int, blocks: np.ndarray | None = None) -> np.ndarray:
        """``H_pf^T y`` (n_cols,) for ``y`` over the points' coordinates (3P,)."""
        blocks = self.blocks if blocks is None else blocks
        cols = np.einsum("nij,ni->nj", blocks, y.reshape(-1, 3)[self.point])  # (pairs, 6)
        index = (6 * self.col[:, None] + np.arange(6)).ravel()
        return np.bincount(index, cols.ravel(), minlength=max(6 * self.n_blocks, n_cols))[:n_cols]

    def schur_products(self, hpp_inv: np.ndarray) -> np.ndarray:
        """``H_fp H_pp^-1 H_pf`` over the column blocks, (6 n_blocks, 6 n_blocks)."""
        if self.point.size == 0:
            return np.zeros((6 * self.n_blocks, 6 * self.n_blocks))
        if self._plan is None:
            self._plan = ChunkPlan(self.point, self.col, self.n_points, self.n_blocks)
        return self._plan.products(self.blocks, hpp_inv)


class _ImageStructure:
    """Which (point, column block) pairs the image rows touch, and how to sum their terms; values not included.

    Column blocks are 6 reduced columns wide: block ``b < n_fixes`` is fix
    ``b``; with camera parameters (``cam_cols`` (L, p), the reduced columns
    each CCD line's rows touch) further blocks hold those columns. The fix
    sums are grouped by (earlier fix, CCD line) when there are camera
    parameters, by earlier fix otherwise.
    """

    def __init__(self, point: np.ndarray, k: np.ndarray, n_points: int, n_fixes: int,
                 line: np.ndarray | None = None, cam_cols: np.ndarray | None = None) -> None:
        n = point.size
        self.by_point = _aggregator(point, n_points)
        keys = np.concatenate([point * n_fixes + k, point * n_fixes + k + 1])  # fixes k and k + 1 of each row
        order = np.argsort(keys, kind="stable")
        sk = keys[order]
        starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]]) if n else np.zeros(0, np.int64)
        self.by_pair = sp.csr_matrix((np.ones(2 * n), order, np.r_[starts, 2 * n]), shape=(starts.size, 2 * n))
        self.fix_pair_point, self.fix_pair_block = np.divmod(sk[starts], max(n_fixes, 1))
        self.cam_cols = cam_cols
        n_lines = 1 if cam_cols is None else cam_cols.shape[0]
        group = k * n_lines + (0 if cam_cols is None else line)
        self.k_order = np.argsort(group, kind="stable")
        counts = np.bincount(group, minlength=n_fixes * n_lines)
        self.k_bounds = np.r_[0, np.cumsum(counts)]
        self.k_used = np.flatnonzero(counts)  # used groups: fix k_used // L, line k_used % L
        self.n_lines = n_lines
        self.n_blocks = n_fixes
        self.pair_point, self.pair_fix = self.fix_pair_point, self.fix_pair_block
        self.merge: np.ndarray | None = None
        if cam_cols is not None and cam_cols.size:
            assert line is not None, "camera columns need the CCD line of each row"
            self._camera_pairs(point, line, cam_cols, n_fixes)
        self._plan: ChunkPlan | None = None
        self.n_points, self.n_fixes = n_points, n_fixes

    def _camera_pairs(self, point: np.ndarray, line: np.ndarray, cam_cols: np.ndarray, n_fixes: int) -> None:
        """(point, block) pairs of the camera columns ``cam_cols`` (L, p), merged with the fix pairs."""
        n_lines, _p = cam_cols.shape
        pl, inverse = np.unique(point * n_lines + line, return_inverse=True)
        self.by_point_line = _aggregator(inverse.ravel(), pl.size)
        pl_point, pl_line = np.divmod(pl, n_lines)
        col = cam_cols[pl_line]  # (n_pl, p) reduced columns
        block, pos = np.divmod(col, 6)
        self.n_blocks = int(max(n_fixes, block.max() + 1))
        ckey = pl_point[:, None] * self.n_blocks + block
        uk, cidx = np.unique(ckey, return_inverse=True)
        self.cam_index, self.cam_pos, self.n_cam_pairs = cidx.reshape(ckey.shape), pos, uk.size
        cam_point, cam_block = np.divmod(uk, self.n_blocks)
        all_point = np.concatenate([self.fix_pair_point, cam_point])
        all_block = np.concatenate([self.fix_pair_block, cam_block])
        self.merge = np.lexsort((all_block, all_point))
        self.pair_point, self.pair_fix = all_point[self.merge], all_block[self.merge]

    def camera_blocks(self, pc: np.ndarray) -> np.ndarray:
        """3x6 blocks of the camera pairs from the rows' ``J_p^T J_x`` (N, 3, p)."""
        vals = _sum_rows(self.by_point_line, pc)  # (n_pl, 3, p)
        _n_pl, _, _p = vals.shape
        flat = ((self.cam_index[:, None, :] * 3 + np.arange(3)[None, :, None]) * 6 + self.cam_pos[:, None, :])
        out = np.bincount(flat.ravel(), vals.ravel(), minlength=self.n_cam_pairs * 18)
        return out.reshape(self.n_cam_pairs, 3, 6)

    def group_columns(self) -> np.ndarray:
        """Reduced columns of the used fix-sum groups: fixes k, k + 1 (and the line's camera columns)."""
        k, ln = np.divmod(self.k_used, self.n_lines)
        cols = 6 * k[:, None] + np.arange(12)
        if self.cam_cols is not None and self.cam_cols.size:
            cols = np.concatenate([cols, self.cam_cols[ln]], axis=1)
        return cols

    def plan(self) -> ChunkPlan:
        """The chunk plan of the pairs (made once)."""
        if self._plan is None:
            self._plan = ChunkPlan(self.pair_point, self.pair_fix, self.n_points, self.n_blocks)
        return self._plan

    def fix_sums(self, jfr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per used group: ``Jf^T Jf`` and ``Jf^T r`` of its image rows ``[Jf, r]`` (N, 2, c + 1).

        The rows are grouped and the groups' products formed on a few
        threads, each group's product by one call as on one thread.
        """
        n, _, width = jfr.shape
        grouped = np.empty_like(jfr)  # rows grouped
        run_jobs([_gather(jfr, self.k_order[sl], grouped[sl]) for sl in chunk_slices(n, ROW_CHUNK)])
        a = grouped.reshape(-1, width)
        gram = np.empty((self.k_used.size, width, width))
        ends = np.searchsorted(self.k_bounds[self.k_used + 1], np.arange(ROW_CHUNK, n, ROW_CHUNK))
        cuts = np.unique(np.r_[0, ends, self.k_used.size])
        run_jobs([self._grams(a, gram, lo, hi) for lo, hi in itertools.pairwise(cuts)])
        return gram[:, :-1, :-1], gram[:, :-1, -1]

    def _grams(self, a: np.ndarray, gram: np.ndarray, lo: int, hi: int) -> Callable[[], None]:
        """A job: ``rows^T rows`` of the grouped rows ``a`` of the used groups ``lo:hi`` into ``gram[lo:hi]``."""
        def job() -> None:
            for i in range(lo, hi):
                q = self.k_used[i]
                rows = a[2 * self.k_bounds[q] : 2 * self.k_bounds[q + 1]]
                gram[i] = rows.T @ rows
        return job


CachedStructure: TypeAlias = tuple[np.ndarray, np.ndarray, int, int, np.ndarray | None, np.ndarray | None,
                                   _ImageStructure]
"""What ``Problem.structures`` keeps: the image rows' points, fixes, sizes, camera columns, lines, structure."""


def _same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    """Whether two optional arrays are both None or equal."""
    if a is None or b is None:
        return a is b
    return bool(np.array_equal(a, b))


def camera_columns(problem: Problem, layout: Layout) -> np.ndarray | None:
    """Reduced columns (L, p) of the camera parameters each CCD line's image rows touch (None: none)."""
    ex = layout.extra
    if ex is None or ex.n_camera == 0:
        return None
    lines = np.arange(len(ex.camera.line_names))  # the lines of all cameras
    return layout.extra_offset - layout.fix_offset + ex.camera.columns(lines)


def _image_structure(problem: Problem, layout: Layout) -> _ImageStructure:
    """The structure of the problem's image rows, reused from the last call if they touch the same columns.

    The last structure is kept in ``problem.structures``.
    """
    point, k = problem.block.observations.point, problem.obs_k
    n_points, n_fixes = problem.block.n_points, problem.n_fixes
    cam = camera_columns(problem, layout)
    line = problem.lines if cam is not None else None
    for key_point, key_k, np_, nk_, key_cam, key_line, structure in problem.structures:
        if (np_ == n_points and nk_ == n_fixes and np.array_equal(key_point, point) and np.array_equal(key_k, k)
                and _same(key_cam, cam) and _same(key_line, line)):
            return structure
    structure = _ImageStructure(point, k, n_points, n_fixes, line, cam)
    problem.structures[:] = [(np.array(point), np.array(k), n_points, n_fixes, None if cam is None else cam.copy(),
                       None if line is None else np.array(line), structure)]
    return structure


@dataclass
class NormalEquations:
    """``H = J^T J`` split at the points, and the gradient ``g = J^T r``.

    ``H_pf`` is held as (point, fix) blocks, or as a CSR matrix, or both:
    :attr:`hpf` gives the CSR matrix (made from the blocks when first asked
    for; the solver's steps need the blocks only).
    """

    hpp: np.ndarray  # (P, 3, 3)
    csr_hpf: sp.csr_matrix | None  # (3P, F), None: from the blocks when asked for
    hff: np.ndarray  # (F, F)
    g_p: np.ndarray  # (3P,)
    g_f: np.ndarray  # (F,)
    _blocks: PointFixBlocks | None = field(default=None, repr=False)  # hpf by (point, fix) blocks, if known

    @property
    def hpf(self) -> sp.csr_matrix:
        """``H_pf`` (3P, F) as a CSR matrix (exact zeros dropped)."""
        if self.csr_hpf is None:
            pf = self._blocks
            assert pf is not None, "normal equations hold H_pf as blocks or as a matrix"
            self.csr_hpf = pf.csr(pf.blocks, self.hff.shape[0])
            pf.source = self.csr_hpf
        return self.csr_hpf

    def point_fix_blocks(self) -> PointFixBlocks:
        """``hpf`` as (point, fix) blocks (from ``normal_equations``, else derived from ``hpf`` once)."""
        if self._blocks is None or (self.csr_hpf is not None and self._blocks.source is not self.csr_hpf):
            self._blocks = PointFixBlocks.from_csr(self.hpf, self.hpp.shape[0])
        return self._blocks

    def hpf_times(self, x: np.ndarray) -> np.ndarray:
        """``H_pf x`` (3P,) for ``x`` (F,)."""
        if self.csr_hpf is None and self._blocks is not None:
            return self._blocks.times(x)
        return np.asarray(self.hpf @ x)

    def hpf_transposed_times(self, y: np.ndarray) -> np.ndarray:
        """``H_pf^T y`` (F,) for ``y`` (3P,)."""
        if self.csr_hpf is None and self._blocks is not None:
            return self._blocks.transposed_times(y, self.hff.shape[0])
        return np.asarray(self.hpf.T @ y)


def normal_equations(problem: Problem, lin: Linearization, layout: Layout,
                     anchored: np.ndarray | None = None) -> NormalEquations:
    """The normal equations of a (whitened, weighted) linearization.

    Formed directly from the factors' Jacobian blocks: the same ``J^T J`` and
    ``J^T r`` as with :func:`~ads40tri.solve.layout.sparse_jacobian`.
    """
    n_p = layout.n_points
    fo = layout.fix_offset
    f = layout.size - fo
    st = _image_structure(problem, layout)
    jp, r = lin.image_jp, lin.image_r
    assert jp is not None and lin.image_jk is not None and lin.image_jk1 is not None, "a linearization with Jacobians"
    jx = lin.image_jx if st.merge is not None else None
    per_point, jfr, vals = _image_row_terms(jp, r, lin.image_jk, lin.image_jk1, jx)
    n = r.shape[0]
    # image rows on points: H_pp (plus anchored points and control) and g_p
    per_point = _sum_rows(st.by_point, per_point)
    hpp = _add_point_terms(np.ascontiguousarray(per_point[:, :9]).reshape(n_p, 3, 3), problem, lin, anchored)
    g_p = np.ascontiguousarray(per_point[:, 9:]).ravel()
    if lin.ctrl_r is not None:  # control rows (diagonal, on points)
        w = lin.ctrl_w
        assert w is not None, "control weights come with the control residuals"
        np.add.at(g_p, 3 * problem.block.control.point[:, None] + np.arange(3), np.where(w > 0, w * lin.ctrl_r, 0.0))
    # H_pf: a 3x6 block per (point, fix) pair, each image row touching fixes k and k + 1
    blocks = _sum_rows(st.by_pair, vals.reshape(2 * n, 3, 6))
    del vals
    if jx is not None and jx.shape[2]:  # the camera columns' pairs, merged in (sorted by point, then block)
        blocks = np.concatenate([blocks, st.camera_blocks(_row_products(jp, jx))])[st.merge]
    pf = PointFixBlocks(n_p, st.n_blocks, st.pair_point, st.pair_fix, blocks, st.plan())
    # H_ff and g_f: image rows (fixes k, k + 1), GPS and IMU (fix k, calibration), priors (calibration)
    hff = np.zeros((f, f))
    g_f = np.zeros(f)
    h, g = st.fix_sums(jfr)
    del jfr
    cols = st.group_columns()
    np.add.at(hff, (cols[:, :, None], cols[:, None, :]), h)
    np.add.at(g_f, cols, g)
    for cols, a, res in fix_rows(lin, layout):
        np.add.at(hff, (cols[:, :, None], cols[:, None, :]), np.einsum("nri,nrj->nij", a, a))
        np.add.at(g_f, cols, np.einsum("nri,nr->ni", a, res))
    for off, j, res in prior_rows(lin, layout):
        m = j.shape[1]
        hff[off : off + m, off : off + m] += j.T @ j
        g_f[off : off + m] += j.T @ res
    # anchored points: unit rows with zero residual, in H_pp only
    return NormalEquations(hpp, None, hff, g_p, g_f, pf)  # H_pf as a CSR matrix only when asked for


def fix_rows(lin: Linearization, layout: Layout) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The GPS and IMU rows as ``(reduced columns (K, c), whitened Jacobian (K, 3, c), residual (K, 3))``.

    Each row touches its fix and the calibration variables it depends on
    (lever arm or misalignment, datum, strip GPS), and with GPS/IMU errors
    correlated in time the previous fix of its strip (repeating the fix's
    own columns, with zero blocks, at the start of a strip).
    """
    fo = layout.fix_offset
    n_k = layout.n_fixes
    fixes = 6 * np.arange(n_k)[:, None] + np.arange(6)
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for res, jfix, jcal, has_cal, off, jx, xc, jprev in (
        (lin.gps_r, lin.gps_jfix, lin.gps_jlever, layout.lever, layout.lever_offset - fo, lin.gps_jx, lin.gps_xcols,
         lin.gps_jprev),
        (lin.imu_r, lin.imu_jfix, lin.imu_jmis, layout.misalignment, layout.mis_offset - fo, lin.imu_jx, lin.imu_xcols,
         lin.imu_jprev),
    ):
        if res is None:
            continue
        assert jfix is not None, "a linearization with Jacobians"
        cols, a = [fixes], [jfix]
        if jprev is not None:  # Gauss-Markov rows: the previous fix of the strip too
            assert lin.fix_prev is not None, "the previous fixes come with their Jacobians"
            cols.append(fixes[lin.fix_prev])
            a.append(jprev)
        if has_cal:
            assert jcal is not None, "a linearization with Jacobians"
            cols.append(np.broadcast_to(off + np.arange(3), (n_k, 3)))
            a.append(jcal)
        if jx is not None:
            assert xc is not None, "the columns come with the Jacobian"
            cols.append(layout.extra_offset - fo + xc)
            a.append(jx)
        out.append((np.concatenate(cols, axis=1), np.concatenate(a, axis=2), res))
    return out


def prior_rows(lin: Linearization, layout: Layout) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """The calibration priors' rows: ``(first reduced column, whitened Jacobian (m, c), residual (m,))``.

    Lever arm, misalignment and the additional parameters, those with a
    linearization (Jacobians asked for).
    """
    fo = layout.fix_offset
    return [(off, j, r) for r, j, off in ((lin.lever_r, lin.lever_j, layout.lever_offset - fo),
                                          (lin.mis_r, lin.mis_j, layout.mis_offset - fo),
                                          (lin.x_prior_r, lin.x_prior_j, layout.extra_offset - fo))
            if r is not None and j is not None]


def prior_information(lin: Linearization, layout: Layout) -> sp.csr_matrix:
    """The calibration priors' share ``J^T J`` of the reduced normal matrix (F, F), sparse (calibration blocks only)."""
    f = layout.size - layout.fix_offset
    rows, cols, vals = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)], [np.zeros(0)]
    for off, j, _ in prior_rows(lin, layout):
        m = j.shape[1]
        idx = off + np.arange(m)
        rows.append(np.repeat(idx, m))
        cols.append(np.tile(idx, m))
        vals.append((j.T @ j).ravel())
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(f, f))


def reduced_matrix(ne: NormalEquations, hpp_inv: np.ndarray) -> np.ndarray:
    """``S = H_ff - H_fp H_pp^-1 H_pf`` (symmetrised), chunk by chunk of points."""
    s = ne.hff.copy()
    if ne.hpp.size:
        pf = ne.point_fix_blocks()
        m = min(6 * pf.n_blocks, s.shape[0])
        s[:m, :m] -= pf.schur_products(hpp_inv)[:m, :m]
    return 0.5 * (s + s.T)


__all__ = [
    "PIECE_VALUES",
    "PIVOT_TOLERANCE",
    "ROW_CHUNK",
    "SCHUR_CHUNK",
    "ChunkPlan",
    "NormalEquations",
    "PointFixBlocks",
    "block_diagonal",
    "camera_columns",
    "fix_rows",
    "inverse_point_blocks",
    "normal_equations",
    "point_blocks",
    "prior_information",
    "prior_rows",
    "reduced_matrix",
]
