"""Marginal covariances at the solution: the points' Schur complement, or ``gtsam.Marginals``.

The covariances of all points, fixes, calibration variables and the user's
variables come from the undamped normal equations at the solution with the
points eliminated (:mod:`ads40tri.solve.elimination`): 3x3 blocks per point,
the reduced system inverted once. Factors a user added are folded into the
same structure (:mod:`ads40tri.solve._reduced_engine`): a point they tie to
nothing but the reduced variables keeps its 3x3 block, the user's variables
and the points an added factor ties together join the reduced system.
``method="marginals"`` asks ``gtsam.Marginals`` on the whole linear graph
instead; tests check that both agree within 1e-8. :meth:`Covariances.joint`
gives the joint covariance of any keys from the same factored system.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
import numpy.typing as npt

from ads40tri.errors import SettingsError
from ads40tri.model import keys as K
from ads40tri.solve._reduced_engine import extended_normal_equations
from ads40tri.solve.added_factors import AddedFactors, ExtendedColumns, added_factors
from ads40tri.solve.elimination import SchurSystem, factor_schur, factor_system
from ads40tri.solve.factor_graph import state_to_values
from ads40tri.solve.layout import Layout
from ads40tri.solve.linear_graph import gaussian_graph
from ads40tri.solve.lm import Solution
from ads40tri.solve.problem import Problem
from ads40tri.solve.residuals import Linearization, evaluate


@dataclass
class Covariances:
    """Marginal covariances at the solution.

    Attributes
    ----------
    points : numpy.ndarray, shape (P, 3, 3)
        World-frame point covariances, m^2.
    fixes : numpy.ndarray, shape (K, 6, 6)
        Fix covariances in the Pose3 tangent ``[w, v]`` (body frame), rad^2 / m^2.
    fix_position_world : numpy.ndarray, shape (K, 3, 3)
        Fix centre covariances rotated to the world frame, m^2.
    lever_arm, misalignment : numpy.ndarray or None
        3x3 covariances (m^2, rad^2) if estimated.
    extra : numpy.ndarray or None
        Covariance (q, q) of the additional parameters
        (:mod:`ads40tri.model.addparams`, in their units), if any are estimated.
    scale : float
        Factor applied (sigma0^2 or 1).
    method : str
        ``"schur"`` (numpy Schur complement) or ``"marginals"`` (gtsam.Marginals).
    source : SchurSystem or gtsam.Marginals
        What the covariances came from (of ``method``), for joint covariances.
    columns : ExtendedColumns or None
        Where each variable sits in ``source`` (with added factors: the
        user's variables and the joined points as reduced columns).
    """

    points: np.ndarray
    fixes: np.ndarray
    fix_position_world: np.ndarray
    lever_arm: np.ndarray | None
    misalignment: np.ndarray | None
    scale: float
    method: str = "schur"
    source: SchurSystem | gtsam.Marginals | None = field(repr=False, default=None)
    extra: np.ndarray | None = None
    layout: Layout | None = field(repr=False, default=None)
    columns: ExtendedColumns | None = field(repr=False, default=None)

    def calibration(self) -> tuple[np.ndarray, list[str]]:
        """Joint covariance of all estimated calibration variables and their component names.

        Lever arm, misalignment, then the additional parameters, in the
        layout's column order.
        """
        names: list[str] = []
        keys_: list[int] = []
        if self.lever_arm is not None:
            names += ["lever arm x", "lever arm y", "lever arm z"]
            keys_.append(K.lever_arm_key())
        if self.misalignment is not None:
            names += ["misalignment omega", "misalignment phi", "misalignment kappa"]  # as in the determinability
            keys_.append(K.misalignment_key())
        lay = self.layout
        if lay is not None and lay.extra is not None:
            names += lay.extra.labels()
            keys_ += [key for key, _ in lay.extra_keys()]
        if not names:
            return np.zeros((0, 0)), names
        if self.method == "schur":
            assert isinstance(self.source, SchurSystem)
            s_inv = self.source.s_inv
            f = self.columns.n_model if self.columns is not None else s_inv.shape[0]  # the model's reduced columns
            return self.scale * s_inv[f - len(names) : f, f - len(names) : f], names
        assert isinstance(self.source, gtsam.Marginals)
        return self.scale * joint_marginal(self.source, keys_), names

    def joint_points(self, point_indices: npt.ArrayLike) -> np.ndarray:
        """Joint covariance (3n, 3n) of several points (a JointMarginal), scaled like the others."""
        idx = np.asarray(point_indices)
        if self.method == "schur" and (self.columns is None or self.columns.joined.size == 0):
            assert isinstance(self.source, SchurSystem)
            return self.scale * self.source.joint_points(idx)
        return self.joint(K.point_keys(idx))

    def marginal(self, key: int) -> np.ndarray:
        """Marginal covariance of one variable in its tangent space (GTSAM's ``marginalCovariance``), scaled."""
        return self.joint([key])

    def joint(self, keys: list[int]) -> np.ndarray:
        """Joint covariance of any variables, blocks in the order of ``keys`` (GTSAM's ``jointMarginalCovariance``).

        Points, fixes, calibration and the user's variables, in their
        tangent spaces (fixes ``[w, v]``, body frame), scaled like the
        others. From the factored system: no further solve.

        Raises
        ------
        InputError
            For a key that is no variable of the adjustment.
        """
        keys = [int(k) for k in keys]
        if self.method != "schur":
            assert isinstance(self.source, gtsam.Marginals)
            return self.scale * joint_marginal(self.source, keys)
        assert isinstance(self.source, SchurSystem) and self.columns is not None
        return self.scale * schur_joint(self.source, self.columns, keys)


def joint_marginal(marginals: gtsam.Marginals, keys: list[int]) -> np.ndarray:
    """The joint marginal covariance of ``keys`` from ``gtsam.Marginals`` as one matrix, blocks in key order."""
    joint = marginals.jointMarginalCovariance(gtsam.KeyVector(keys))
    return np.block([[joint.at(a, b) for b in keys] for a in keys])


def schur_joint(system: SchurSystem, columns: ExtendedColumns, keys: list[int]) -> np.ndarray:
    """Joint covariance (unscaled) of ``keys`` from a factored Schur system over ``columns``.

    With ``W = H_pp^-1 H_pf``: ``Cov(p_i, p_j) = delta_ij H_pp,i^-1 + W_i S^-1 W_j^T``,
    ``Cov(p_i, r) = -W_i S^-1[:, r]``, ``Cov(r, r') = S^-1[r, r']``.
    """
    start, dim = columns.starts(keys)
    fo = columns.layout.fix_offset
    is_point = start < fo
    prow = np.concatenate([s + np.arange(d) for s, d in zip(start[is_point], dim[is_point])] or [np.zeros(0, int)])
    rcol = np.concatenate([s - fo + np.arange(d) for s, d in zip(start[~is_point], dim[~is_point])]
                          or [np.zeros(0, int)])
    w = system.w[prow]
    s_inv = system.s_inv
    ws = np.asarray(w @ s_inv) if prow.size else np.zeros((0, s_inv.shape[0]))
    pp = np.asarray(ws @ w.T.toarray()) if prow.size else np.zeros((0, 0))
    for a, i in enumerate(prow[::3] // 3):
        pp[3 * a : 3 * a + 3, 3 * a : 3 * a + 3] += system.hpp_inv[i]
    pr = -ws[:, rcol]
    whole = np.block([[pp, pr], [pr.T, s_inv[np.ix_(rcol, rcol)]]])
    # from (points, reduced) back to the order of the keys
    pos = np.empty(len(keys), np.int64)
    pos[is_point] = np.r_[0, np.cumsum(dim[is_point])[:-1]] if is_point.any() else []
    pos[~is_point] = prow.size + (np.r_[0, np.cumsum(dim[~is_point])[:-1]] if (~is_point).any() else np.zeros(0, np.int64))
    order = np.concatenate([p + np.arange(d) for p, d in zip(pos, dim)]) if keys else np.zeros(0, int)
    return whole[np.ix_(order, order)]


COVARIANCE_METHODS = ("schur", "marginals")


def covariances(problem: Problem, solution: Solution, scale_by_sigma0: bool = True,
                extra_factors: gtsam.NonlinearFactorGraph | None = None, method: str = "auto",
                system: SchurSystem | None = None) -> Covariances:
    """Marginal covariances of all fixes, points, calibration variables and the user's variables.

    Parameters
    ----------
    extra_factors : gtsam.NonlinearFactorGraph, optional
        Factors of the user's own, for a solution made without them in it
        (``solution.added``, the factors and variables a solution was made
        with, is used otherwise).
    method : str
        ``"schur"``: the points' Schur complement in numpy, with any added
        factors folded in (fast, the default, also ``"auto"``);
        ``"marginals"``: ``gtsam.Marginals`` on the whole linearized graph.
    system : SchurSystem, optional
        The factored system at ``solution`` if it is at hand (e.g. from
        :func:`ads40tri.quality.reliability.observation_quality`), to avoid factoring again.
    """
    if method not in COVARIANCE_METHODS + ("auto",):
        raise SettingsError(f"covariance method {method!r} is unknown; valid: auto, {', '.join(COVARIANCE_METHODS)}")
    method = "schur" if method == "auto" else method
    added = solution.added
    if added is None and extra_factors is not None:
        added = added_factors(problem, extra_factors, solution.state.user)
    layout = Layout.of(problem)
    columns = added.columns if added is not None else ExtendedColumns(layout)
    state = solution.state
    scale = solution.sigma0**2 if scale_by_sigma0 and np.isfinite(solution.sigma0) else 1.0
    source: SchurSystem | gtsam.Marginals
    if method == "schur":
        # the system at hand, or factored from the solver's linearization (linearized again only without it)
        source = system if system is not None and added is None else solution_system(problem, solution, None, added)
        pts = source.point_covariances().copy()
        red = source.s_inv
        for i in columns.joined:
            c = columns.joined_start(int(i))
            pts[i] = red[c : c + 3, c : c + 3]
        fo = 6 * problem.n_fixes
        fx = np.array([red[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] for i in range(problem.n_fixes)])
        lever = red[fo : fo + 3, fo : fo + 3] if layout.lever else None
        off = fo + (3 if layout.lever else 0)
        mis = red[off : off + 3, off : off + 3] if layout.misalignment else None
        xo, f = layout.extra_offset - layout.fix_offset, columns.n_model
        extra = red[xo:f, xo:f] if layout.n_extra else None
    else:
        lin = solution.solution_linearization()
        if lin is None:
            lin = evaluate(problem, state, jacobians=True, weights=solution.weights)
        source = _marginals(problem, solution, lin, added)
        pts = np.array([source.marginalCovariance(k) for k in K.point_keys(np.arange(problem.block.n_points))])
        fx = np.array([source.marginalCovariance(k) for k in K.fix_keys(np.arange(problem.n_fixes))])
        lever = source.marginalCovariance(K.lever_arm_key()) if layout.lever else None
        mis = source.marginalCovariance(K.misalignment_key()) if layout.misalignment else None
        extra = None
        if layout.n_extra:
            extra = joint_marginal(source, [key for key, _ in layout.extra_keys()])
    pts = pts.reshape(-1, 3, 3)
    pts[solution.anchored] = np.nan  # points whose rays were all excluded have no precision
    r = state.world_R_fix
    pos_world = r @ fx[:, 3:, 3:] @ np.swapaxes(r, -1, -2)
    return Covariances(
        pts * scale, fx * scale, pos_world * scale,
        None if lever is None else lever * scale, None if mis is None else mis * scale, scale, method, source,
        None if extra is None else extra * scale, layout, columns,
    )


def solution_system(problem: Problem, solution: Solution, lin: Linearization | None = None,
                    added: AddedFactors | None = None, points_eliminated: bool = False) -> SchurSystem:
    """The factored undamped system at ``solution`` (``lin``: its weighted linearization), added factors included.

    ``added`` defaults to ``solution.added``. ``points_eliminated`` asks for
    a system in which every point is eliminated by its own block, as the
    observations' redundancy numbers need: without the added factors if
    some of them tie points together.
    """
    layout = Layout.of(problem)
    if lin is None:
        lin = solution.solution_linearization()
    if lin is None:
        lin = evaluate(problem, solution.state, jacobians=True, weights=solution.weights)
    added = added if added is not None else solution.added
    if added is None or (points_eliminated and added.columns.joined.size):
        return factor_schur(problem, lin, layout, solution.anchored)
    ne = extended_normal_equations(problem, lin, layout, solution.anchored, added, solution.state)
    return factor_system(ne, layout)


def _marginals(problem: Problem, solution: Solution, lin: Linearization, added: AddedFactors | None) -> gtsam.Marginals:
    """``gtsam.Marginals`` of the whole linear graph at ``solution``, the added factors included."""
    gfg = gaussian_graph(problem, lin, Layout.of(problem), solution.anchored)
    values = state_to_values(problem, solution.state)
    if added is not None:
        gfg.push_back(added.graph.linearize(added.values(problem, solution.state)))
        values.insert(added.user_values(solution.state))
    return gtsam.Marginals(gfg, values)


def shared_system(cov: Covariances | None, solution: Solution) -> SchurSystem | None:
    """The factored system of ``cov`` if it is the one the observation quality needs at ``solution``, else None.

    That is the Schur system of the same solution in which every point is
    eliminated by its own block (no added factor ties points together).
    """
    if cov is None or cov.method != "schur" or not isinstance(cov.source, SchurSystem):
        return None
    added = solution.added
    return cov.source if added is None or not added.columns.joined.size else None


__all__ = ["COVARIANCE_METHODS", "Covariances", "covariances", "joint_marginal", "schur_joint", "shared_system",
           "solution_system"]
