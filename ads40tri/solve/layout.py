"""The columns of every variable (:class:`Layout`) and the whitened Jacobian as a sparse matrix.

The residuals and Jacobians come from one vectorised pass of
:func:`ads40tri.solve.residuals.evaluate`; :func:`sparse_jacobian` stacks
them over the layout's columns (for the design analysis and the rank check),
:func:`hessian_diagonal` gives LM's damping. The same blocks as GTSAM linear
factors are :mod:`ads40tri.solve.linear_graph`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ads40tri.model import keys as K
from ads40tri.model.addparams import AdditionalParameters
from ads40tri.solve.problem import Problem
from ads40tri.solve.residuals import Linearization


@dataclass(frozen=True)
class Layout:
    """Which variables exist and where their columns sit in a stacked vector.

    Columns: all points (3 each), then all fixes (6 each, ``[w, v]``), then
    the lever arm (3) and the misalignment (3) when they are estimated, then
    the additional parameters (:mod:`ads40tri.model.addparams`: camera, datum,
    strip GPS) when there are any.
    """

    n_points: int
    n_fixes: int
    lever: bool
    misalignment: bool
    extra: AdditionalParameters | None = None

    @classmethod
    def of(cls, problem: Problem) -> Layout:
        sw = problem.switches
        return cls(
            problem.block.n_points,
            problem.n_fixes,
            bool(sw.use_gps and sw.estimate_lever_arm),
            bool(sw.use_imu and sw.estimate_misalignment),
            problem.params,
        )

    @property
    def fix_offset(self) -> int:
        return 3 * self.n_points

    @property
    def lever_offset(self) -> int:
        return self.fix_offset + 6 * self.n_fixes

    @property
    def mis_offset(self) -> int:
        return self.lever_offset + (3 if self.lever else 0)

    @property
    def extra_offset(self) -> int:
        return self.mis_offset + (3 if self.misalignment else 0)

    @property
    def n_extra(self) -> int:
        return 0 if self.extra is None else self.extra.size

    @property
    def size(self) -> int:
        return self.extra_offset + self.n_extra

    def keys(self) -> list[int]:
        """Keys in elimination order: points first (a Schur complement), then :meth:`reduced_keys`."""
        return K.point_keys(np.arange(self.n_points)) + self.reduced_keys()

    def dims(self) -> list[int]:
        """Tangent dimension of each key of :meth:`keys`."""
        return [3] * self.n_points + self.reduced_dims()

    def reduced_keys(self) -> list[int]:
        """Keys of the reduced system (points eliminated): fixes, then lever arm and misalignment."""
        out = K.fix_keys(np.arange(self.n_fixes))
        if self.lever:
            out.append(K.lever_arm_key())
        if self.misalignment:
            out.append(K.misalignment_key())
        return out + [key for key, _ in self.extra_keys()]

    def reduced_dims(self) -> list[int]:
        """Tangent dimension of each key of :meth:`reduced_keys`."""
        return [6] * self.n_fixes + [3] * (int(self.lever) + int(self.misalignment)) + [d for _, d in self.extra_keys()]

    def extra_keys(self) -> list[tuple[int, int]]:
        """(key, dimension) of the additional parameters, in column order."""
        ex = self.extra
        if ex is None:
            return []
        out = ([(K.camera_key(c), int(size)) for c, size in enumerate(ex.camera.camera_sizes())]
               if ex.n_camera else [])
        if ex.datum:
            out.append((K.datum_key(), 7))
        out += [(K.strip_gps_key(i), ex.per_strip) for i in range(len(ex.strip_names))] if ex.per_strip else []
        return out

    def extra_tangent(self, x: np.ndarray) -> np.ndarray:
        """The additional parameters' part of a stacked tangent vector."""
        return x[self.extra_offset : self.extra_offset + self.n_extra]

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Split a stacked tangent vector into (fixes (K,6), points (P,3), mis (3,), lever (3,))."""
        pts = x[: self.fix_offset].reshape(-1, 3)
        fix = x[self.fix_offset : self.lever_offset].reshape(-1, 6)
        lever = x[self.lever_offset : self.lever_offset + 3] if self.lever else np.zeros(3)
        mis = x[self.mis_offset : self.mis_offset + 3] if self.misalignment else np.zeros(3)
        return fix, pts, mis, lever


def sparse_jacobian(problem: Problem, lin: Linearization, layout: Layout,
                    anchored: np.ndarray | None = None) -> tuple[sp.csr_matrix, np.ndarray]:
    """Whitened Jacobian as a sparse matrix over :class:`Layout` columns, and the residuals.

    ``anchored`` points get unit rows (with zero residual) as in :func:`gaussian_graph`.
    """
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    res: list[np.ndarray] = []
    n_rows = 0

    def block(jac: np.ndarray, col_start: np.ndarray) -> None:
        """Jacobian blocks (m, r, c) at columns ``col_start + 0..c-1`` (or at given (m, c) columns)."""
        m, r, c = jac.shape
        rr = n_rows + np.arange(m)[:, None, None] * r + np.arange(r)[None, :, None]
        col_start = np.asarray(col_start)
        cc = (col_start[:, None, None] + np.arange(c)[None, None, :]) if col_start.ndim == 1 else col_start[:, None, :]
        rows.append(np.broadcast_to(rr, jac.shape).ravel())
        cols.append(np.broadcast_to(cc, jac.shape).ravel())
        vals.append(jac.ravel())

    obs = problem.block.observations
    fo = layout.fix_offset
    assert lin.image_jp is not None and lin.image_jk is not None and lin.image_jk1 is not None, \
        "a linearization with Jacobians"
    block(lin.image_jp, 3 * obs.point)
    block(lin.image_jk, fo + 6 * problem.obs_k)
    block(lin.image_jk1, fo + 6 * (problem.obs_k + 1))
    if lin.image_jx is not None:
        assert lin.image_xcols is not None, "the columns come with the Jacobian"
        block(lin.image_jx, layout.extra_offset + lin.image_xcols)
    res.append(lin.image_r.ravel())
    n_rows += lin.image_r.size
    kk = np.arange(problem.n_fixes)
    for r, jf, jc, has_c, off, jx, xc, jprev in (
        (lin.gps_r, lin.gps_jfix, lin.gps_jlever, layout.lever, layout.lever_offset, lin.gps_jx, lin.gps_xcols,
         lin.gps_jprev),
        (lin.imu_r, lin.imu_jfix, lin.imu_jmis, layout.misalignment, layout.mis_offset, lin.imu_jx, lin.imu_xcols,
         lin.imu_jprev),
    ):
        if r is None:
            continue
        assert jf is not None and jc is not None, "a linearization with Jacobians"
        block(jf, fo + 6 * kk)
        if jprev is not None:  # Gauss-Markov rows (zero blocks at the start of a strip)
            assert lin.fix_prev is not None, "the previous fixes come with their Jacobians"
            block(jprev, fo + 6 * lin.fix_prev)
        if has_c:
            block(jc, np.full(kk.size, off))
        if jx is not None:
            assert xc is not None, "the columns come with the Jacobian"
            block(jx, layout.extra_offset + xc)
        res.append(r.ravel())
        n_rows += r.size
    if lin.ctrl_r is not None:
        assert lin.ctrl_w is not None, "control weights come with the control residuals"
        sel = lin.ctrl_w.ravel() > 0
        n = int(sel.sum())
        rows.append(n_rows + np.arange(n))
        cols.append((3 * problem.block.control.point[:, None] + np.arange(3)).ravel()[sel])
        vals.append(lin.ctrl_w.ravel()[sel])
        res.append(lin.ctrl_r.ravel()[sel])
        n_rows += n
    for r, j, off in ((lin.lever_r, lin.lever_j, layout.lever_offset), (lin.mis_r, lin.mis_j, layout.mis_offset),
                      (lin.x_prior_r, lin.x_prior_j, layout.extra_offset)):
        if r is not None:
            assert j is not None, "a linearization with Jacobians"
            block(j[None], np.array([off]))
            res.append(r)
            n_rows += r.size
    if anchored is not None and len(anchored):
        anchored = np.asarray(anchored)
        block(np.broadcast_to(np.eye(3), (anchored.size, 3, 3)), 3 * anchored)
        res.append(np.zeros(3 * anchored.size))
        n_rows += 3 * anchored.size
    jac = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_rows, layout.size)
    )
    return jac, np.concatenate(res)


def hessian_diagonal(jac: sp.csr_matrix) -> np.ndarray:
    """Diagonal of ``J^T J``."""
    return np.asarray(jac.multiply(jac).sum(axis=0)).ravel()


__all__ = ["Layout", "hessian_diagonal", "sparse_jacobian"]
