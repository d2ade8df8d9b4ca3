"""The normal equations with the factors a user added, the points still eliminated one by one.

The added factors' information (their whitened Jacobian from GTSAM,
:class:`ads40tri.solve.added_factors.AddedFactors`) is folded into the
model's normal equations in the columns of
:class:`ads40tri.solve.added_factors.ExtendedColumns`:

- a factor's rows on one point add to that point's 3x3 block ``H_pp`` and to
  its coupling ``H_pf`` with the reduced variables (fixes, calibration, the
  user's variables): the point is still eliminated by its own block;
- the user's variables are further reduced columns;
- a point that an added factor ties to another point (joined) leaves the
  eliminated points: its block, its coupling and its gradient move into the
  reduced system (its own columns get a unit block and nothing else).

The result is an ordinary :class:`~ads40tri.solve.normal_equations.NormalEquations`
over the extended columns, so the damped LM step
(:func:`ads40tri.solve.elimination.damped_step`) and the covariances
(:func:`ads40tri.solve.elimination.factor_system`) are those of the model
alone: the cost grows with the added factors and the reduced system, not
with the observations. :func:`whole_graph_step` solves the same step with
every factor in GTSAM (the ``gtsam`` engine, for comparison).
"""

from __future__ import annotations

import gtsam
import numpy as np
import scipy.sparse as sp

from ads40tri.solve.added_factors import AddedFactors, ExtendedColumns
from ads40tri.solve.layout import Layout
from ads40tri.solve.linear_graph import gaussian_graph, ordering
from ads40tri.solve.normal_equations import ChunkPlan, NormalEquations, PointFixBlocks, normal_equations
from ads40tri.solve.problem import Problem, State
from ads40tri.solve.residuals import Linearization

PlanCache = list[tuple[np.ndarray, np.ndarray, int, ChunkPlan]]  # the last pairs' chunk plan, kept by the caller


def extended_normal_equations(problem: Problem, lin: Linearization, layout: Layout, anchored: np.ndarray | None,
                              added: AddedFactors, state: State) -> NormalEquations:
    """The normal equations of the model's linearization ``lin`` and of the added factors at ``state``."""
    return with_added_factors(problem, normal_equations(problem, lin, layout, anchored), added, state)


def with_added_factors(problem: Problem, ne: NormalEquations, added: AddedFactors, state: State) -> NormalEquations:
    """The model's normal equations ``ne`` (consumed) with the added factors, linearized by GTSAM at ``state``, folded in."""
    jac, r = added.linearize(problem, state)
    return extend(ne, added.columns, jac, r, added.plan_cache)


def extend(ne: NormalEquations, cols: ExtendedColumns, jac: sp.csr_matrix, r: np.ndarray,
           cache: PlanCache | None = None) -> NormalEquations:
    """The model's normal equations ``ne`` with whitened rows ``jac dx + r`` (over ``cols``) added.

    ``ne`` is consumed: its blocks are added to in place. ``cache`` keeps the chunk plan of the last (point, block) pairs for the
    next call with the same pairs.
    """
    fo, f, fe = cols.layout.fix_offset, cols.n_model, cols.n_reduced
    hx = (jac.T @ jac).tocoo()
    gx = np.asarray(jac.T @ r).ravel()
    row, col, v = hx.row.astype(np.int64), hx.col.astype(np.int64), hx.data
    hpp = ne.hpp  # the model's arrays are added to in place (``ne`` is consumed)
    pp = (row < fo) & (col < fo)  # one point per factor: within a point's 3x3 block
    np.add.at(hpp, (row[pp] // 3, row[pp] % 3, col[pp] % 3), v[pp])
    if fe == f:
        hff = ne.hff
    else:
        hff = np.zeros((fe, fe))
        hff[:f, :f] = ne.hff
    ff = (row >= fo) & (col >= fo)
    np.add.at(hff, (row[ff] - fo, col[ff] - fo), v[ff])
    g_p = ne.g_p + gx[:fo]
    g_f = np.zeros(fe)
    g_f[:f] = ne.g_f
    g_f += gx[fo:]
    if cols.joined.size:
        _move_joined(ne, cols, hpp, hff, g_p, g_f)
    pf = (row < fo) & (col >= fo)
    pairs = _merged_pairs(ne.point_fix_blocks(), cols, row[pf], col[pf] - fo, v[pf], cache)
    if pairs is None:  # the model's pairs as they are: the same CSR arrays, wider
        pairs = ne.point_fix_blocks()
        hpf = sp.csr_matrix((ne.hpf.data, ne.hpf.indices, ne.hpf.indptr), shape=(fo, fe))
    else:
        hpf = pairs.csr(pairs.blocks, fe)
    pairs.source = hpf
    return NormalEquations(hpp, hpf, hff, g_p, g_f, pairs)


def _move_joined(ne: NormalEquations, cols: ExtendedColumns, hpp: np.ndarray, hff: np.ndarray, g_p: np.ndarray,
                 g_f: np.ndarray) -> None:
    """Move the joined points' model rows (block, coupling, gradient) into the reduced system, in place."""
    f = cols.n_model
    j = cols.joined
    idx = (cols.joined_start(int(j[0])) + 3 * np.arange(j.size))[:, None] + np.arange(3)  # (J, 3) reduced columns
    hff[idx[:, :, None], idx[:, None, :]] += ne.hpp[j]
    prow = (3 * j[:, None] + np.arange(3)).ravel()
    coupling = ne.hpf[prow].toarray()[:, :f]  # (3J, F)
    hff[idx.ravel(), :f] += coupling
    hff[:f, idx.ravel()] += coupling.T
    g_f[idx.ravel()] += ne.g_p[prow]
    hpp[j] = np.eye(3)
    g_p[prow] = 0.0


def _merged_pairs(model: PointFixBlocks, cols: ExtendedColumns, prow: np.ndarray, pcol: np.ndarray, pv: np.ndarray,
                  cache: PlanCache | None) -> PointFixBlocks | None:
    """The model's (point, block) pairs with the added coupling ``(prow, pcol, pv)`` summed in (None: nothing to add)."""
    joined = cols.joined
    if pv.size == 0 and joined.size == 0:
        return None
    nb = max(model.n_blocks, -(-cols.n_reduced // 6))
    keep = ~np.isin(model.point, joined) if joined.size else np.ones(model.point.size, bool)
    mkey = model.point[keep] * nb + model.col[keep]
    blocks = model.blocks[keep].copy()
    xkey_all = (prow // 3) * nb + pcol // 6
    xkey, inverse = np.unique(xkey_all, return_inverse=True)
    xblocks = np.zeros((xkey.size, 3, 6))
    np.add.at(xblocks, (inverse.ravel(), prow % 3, pcol % 6), pv)
    pos = np.searchsorted(mkey, xkey)
    found = pos < mkey.size
    found[found] = mkey[pos[found]] == xkey[found]
    np.add.at(blocks, pos[found], xblocks[found])
    if not found.all():
        mkey = np.concatenate([mkey, xkey[~found]])
        order = np.argsort(mkey, kind="stable")
        mkey, blocks = mkey[order], np.concatenate([blocks, xblocks[~found]])[order]
    point, col = np.divmod(mkey, nb)
    plan = _cached_plan(point, col, model.n_points, nb, cache)
    return PointFixBlocks(model.n_points, nb, point, col, blocks, plan)


def _cached_plan(point: np.ndarray, col: np.ndarray, n_points: int, n_blocks: int,
                 cache: PlanCache | None) -> ChunkPlan:
    """The chunk plan of these pairs, from ``cache`` if it holds the same pairs (it then keeps the new one)."""
    if cache:
        c_point, c_col, c_nb, plan = cache[0]
        if c_nb == n_blocks and np.array_equal(c_point, point) and np.array_equal(c_col, col):
            return plan
    plan = ChunkPlan(point, col, n_points, n_blocks)
    if cache is not None:
        cache[:] = [(point, col, n_blocks, plan)]
    return plan


def whole_graph_step(problem: Problem, lin: Linearization, layout: Layout, anchored: np.ndarray | None,
                     added: AddedFactors | None, state: State, cols: ExtendedColumns, diag: np.ndarray,
                     lam: float) -> np.ndarray:
    """The LM step with every factor in GTSAM's linear graph (multifrontal), stacked as in ``cols``.

    Raises
    ------
    RuntimeError
        From GTSAM, if the damped system is indeterminate.
    """
    gfg = gaussian_graph(problem, lin, layout, anchored)
    user = list(cols.user_keys)
    if added is not None:
        gfg.push_back(added.graph.linearize(added.values(problem, state)))
    d = lam * np.maximum(diag, 1e-12 * max(float(diag.max()), 1.0))
    keys = layout.keys() + user
    starts, dims = cols.starts(keys)
    for key, s, n in zip(keys, starts, dims):
        gfg.add(gtsam.JacobianFactor(key, np.diag(np.sqrt(d[s : s + n])), np.zeros(n), gtsam.noiseModel.Unit.Create(n)))
    delta = gfg.optimize(ordering(layout, user))
    dx = np.zeros(cols.size)
    for key, s, n in zip(keys, starts, dims):
        dx[s : s + n] = np.asarray(delta.at(key))
    return dx


__all__ = ["PlanCache", "extend", "extended_normal_equations", "whole_graph_step", "with_added_factors"]
