"""Batch linearization into GTSAM: the whole model as linear factors at once.

The residuals and Jacobians come from one vectorised pass of
:func:`ads40tri.solve.residuals.evaluate`; here they become one
``gtsam.JacobianFactor`` per observation (already whitened, unit noise), so
no Python callback runs inside GTSAM. Factors on more than three keys become
pairwise ``gtsam.HessianFactor`` terms (:func:`quadratic_factors`).
"""

from __future__ import annotations

from collections.abc import Iterable

import gtsam
import numpy as np

from ads40tri.model import keys as K
from ads40tri.solve.layout import Layout
from ads40tri.solve.problem import Problem
from ads40tri.solve.residuals import Linearization


def gaussian_graph(problem: Problem, lin: Linearization, layout: Layout,
                   anchored: np.ndarray | None = None) -> gtsam.GaussianFactorGraph:
    """Whitened linear factors of the whole model (``A dx = b`` with ``b = -r``).

    ``anchored`` points (all rays excluded) get a unit prior that holds them
    where they are and touches nothing else.
    """
    gfg = gtsam.GaussianFactorGraph()
    add_anchor_factors(gfg, () if anchored is None else anchored)
    unit3 = gtsam.noiseModel.Unit.Create(3)
    fk = K.fix_keys(np.arange(problem.n_fixes))
    extra = ExtraColumns(layout)
    add_image_factors(gfg, problem, lin, extra, range(lin.image_r.shape[0]))
    for r, jf, jc, has_c, ckey, jx, xc, jprev in (
        (lin.gps_r, lin.gps_jfix, lin.gps_jlever, layout.lever, K.lever_arm_key(), lin.gps_jx, lin.gps_xcols,
         lin.gps_jprev),
        (lin.imu_r, lin.imu_jfix, lin.imu_jmis, layout.misalignment, K.misalignment_key(), lin.imu_jx, lin.imu_xcols,
         lin.imu_jprev),
    ):
        if r is None:
            continue
        assert jf is not None and jc is not None, "a linearization with Jacobians"
        assert jx is None or xc is not None, "the columns come with the Jacobian"
        prev = lin.fix_prev
        for k in range(r.shape[0]):
            terms = [(fk[k], jf[k])] + ([(ckey, jc[k])] if has_c else [])
            if jprev is not None and prev is not None and prev[k] != k:  # Gauss-Markov rows
                terms.append((fk[int(prev[k])], jprev[k]))
            if jx is not None and xc is not None:
                terms += extra.terms(jx[k], xc[k])
            add_linear_factor(gfg, terms, -r[k])
    if lin.ctrl_r is not None:
        add_control_factors(gfg, problem, lin, range(lin.ctrl_r.shape[0]))
    if lin.lever_r is not None:
        assert lin.lever_j is not None, "a linearization with Jacobians"
        gfg.add(gtsam.JacobianFactor(K.lever_arm_key(), lin.lever_j, -lin.lever_r, unit3))
    if lin.mis_r is not None:
        assert lin.mis_j is not None, "a linearization with Jacobians"
        gfg.add(gtsam.JacobianFactor(K.misalignment_key(), lin.mis_j, -lin.mis_r, unit3))
    if lin.x_prior_r is not None:
        assert lin.x_prior_j is not None, "a linearization with Jacobians"
        add_linear_factor(gfg, extra.terms(lin.x_prior_j, np.arange(layout.n_extra)), -lin.x_prior_r)
    return gfg


def add_image_factors(gfg: gtsam.GaussianFactorGraph, problem: Problem, lin: Linearization, extra: ExtraColumns,
                      rows: Iterable[int]) -> None:
    """The whitened image rows ``rows`` as linear factors on (point, fix k, fix k+1[, camera])."""
    obs = problem.block.observations
    jp, jk, jk1, jx, xcols = lin.image_jp, lin.image_jk, lin.image_jk1, lin.image_jx, lin.image_xcols
    assert jp is not None and jk is not None and jk1 is not None, "a linearization with Jacobians"
    assert jx is None or xcols is not None, "the columns come with the Jacobian"
    for j in rows:
        k = int(problem.obs_k[j])
        terms = [(K.point_key(int(obs.point[j])), jp[j]), (K.fix_key(k), jk[j]), (K.fix_key(k + 1), jk1[j])]
        if jx is not None and xcols is not None:
            terms += extra.terms(jx[j], xcols[j])
        add_linear_factor(gfg, terms, -lin.image_r[j])


def add_control_factors(gfg: gtsam.GaussianFactorGraph, problem: Problem, lin: Linearization,
                        rows: Iterable[int]) -> None:
    """The whitened rows of control points ``rows``, on their observed coordinates."""
    ctrl = problem.block.control
    w, r = lin.ctrl_w, lin.ctrl_r
    assert w is not None and r is not None, "a linearization with control points"
    for j in rows:
        sel = np.nonzero(w[j] > 0)[0]
        if sel.size:
            gfg.add(gtsam.JacobianFactor(K.point_key(int(ctrl.point[j])), np.diag(w[j])[sel],
                                         -r[j][sel], gtsam.noiseModel.Unit.Create(sel.size)))


def add_anchor_factors(gfg: gtsam.GaussianFactorGraph, points: Iterable[int]) -> None:
    """Unit priors that hold points without rays where they are (zero right-hand side)."""
    for i in points:
        gfg.add(gtsam.JacobianFactor(K.point_key(int(i)), np.eye(3), np.zeros(3), gtsam.noiseModel.Unit.Create(3)))


class ExtraColumns:
    """Maps columns of the additional parameters to their GTSAM keys (camera, datum, strip GPS)."""

    def __init__(self, layout: Layout) -> None:
        self.keys: list[int] = []
        self.starts: list[int] = []
        start = 0
        for key, dim in layout.extra_keys():
            self.keys.append(key)
            self.starts.append(start)
            start += dim
        self.dims = [d for _, d in layout.extra_keys()]

    def terms(self, jac: np.ndarray, cols: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """``(key, dense block)`` pairs of a Jacobian (r, c) on extra columns ``cols`` (c,)."""
        out = []
        cols = np.asarray(cols)
        for key, start, dim in zip(self.keys, self.starts, self.dims):
            sel = (cols >= start) & (cols < start + dim)
            if np.any(sel):
                a = np.zeros((jac.shape[0], dim))
                np.add.at(a, (slice(None), cols[sel] - start), jac[:, sel])  # type: ignore[arg-type]  # stubs: no tuple index
                out.append((key, a))
        return out


def add_linear_factor(gfg: gtsam.GaussianFactorGraph, terms: list[tuple[int, np.ndarray]], b: np.ndarray) -> None:
    """Add the whitened rows ``sum A_i dx_i = b`` over ``(key, A_i)`` terms to a linear graph.

    Up to three variables become one ``gtsam.JacobianFactor`` (what the
    wrapper constructs); more become the same quadratic as unary and
    pairwise ``gtsam.HessianFactor``s (:func:`quadratic_factors`).
    """
    if len(terms) <= 3:
        args = [x for t in terms for x in t]
        # one to three (key, block) pairs: the overloads of the wrapper, which mypy cannot match to star arguments
        gfg.add(gtsam.JacobianFactor(*args, b, gtsam.noiseModel.Unit.Create(b.size)))  # type: ignore[call-overload]
        return
    a = np.hstack([t[1] for t in terms])
    gfg.push_back(quadratic_factors(a.T @ a, -a.T @ b, [t[0] for t in terms], [t[1].shape[1] for t in terms],
                                    float(b @ b)))


def quadratic_factors(s: np.ndarray, g: np.ndarray, keys: list[int], dims: list[int],
                      constant: float = 0.0) -> gtsam.GaussianFactorGraph:
    """``0.5 x^T S x + g^T x + 0.5 constant`` as unary and pairwise ``gtsam.HessianFactor``s over ``keys``.

    The diagonal blocks go to one factor per variable, each non-zero
    off-diagonal block to a factor of its pair (with zero diagonal blocks):
    the factors sum to the whole quadratic, which GTSAM's elimination needs,
    not each factor being positive definite on its own.
    """
    starts = np.r_[0, np.cumsum(dims)]
    gfg = gtsam.GaussianFactorGraph()
    n = len(keys)
    for a in range(n):
        sa = slice(starts[a], starts[a + 1])
        gfg.add(gtsam.HessianFactor(keys[a], s[sa, sa], -g[sa], constant if a == 0 else 0.0))
    if n < 2:
        return gfg
    mags = np.add.reduceat(np.add.reduceat(np.abs(s), starts[:-1], axis=0), starts[:-1], axis=1)
    ia, ib = np.nonzero(np.triu(mags, 1) > 0)
    for a, b in zip(ia.tolist(), ib.tolist()):
        sa, sb = slice(starts[a], starts[a + 1]), slice(starts[b], starts[b + 1])
        gfg.add(gtsam.HessianFactor(keys[a], keys[b], np.zeros((dims[a], dims[a])), s[sa, sb], np.zeros(dims[a]),
                                    np.zeros((dims[b], dims[b])), np.zeros(dims[b]), 0.0))
    return gfg


def ordering(layout: Layout, extra_keys: Iterable[int] = ()) -> gtsam.Ordering:
    """Elimination order: points, fixes, calibration, then any other keys."""
    order = gtsam.Ordering()
    known: set[int] = set()
    for key in layout.keys():  # noqa: SIM118 (Layout.keys() is a method of its own)
        order.push_back(key)
        known.add(key)
    for key in extra_keys:
        if key not in known:
            order.push_back(key)
            known.add(key)
    return order


__all__ = ["ExtraColumns", "add_anchor_factors", "add_control_factors", "add_image_factors", "add_linear_factor",
           "gaussian_graph", "ordering", "quadratic_factors"]
