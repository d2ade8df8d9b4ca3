"""Marginal covariances at the solution: the points' Schur complement, or ``gtsam.Marginals``.

Without factors of the user's own, the covariances of all points, fixes and
calibration variables come from the undamped normal equations at the
solution with the points eliminated (:mod:`ads40tri.solve.elimination`):
3x3 blocks per point, the reduced system inverted once. With added factors
they come from ``gtsam.Marginals`` on the whole linear graph. A test checks
that both agree within 1e-8.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
import numpy.typing as npt

from ads40tri.errors import SettingsError
from ads40tri.model import keys as K
from ads40tri.solve.elimination import SchurSystem, factor_schur
from ads40tri.solve.factor_graph import state_to_values
from ads40tri.solve.layout import Layout
from ads40tri.solve.linear_graph import gaussian_graph
from ads40tri.solve.lm import Solution
from ads40tri.solve.problem import Problem
from ads40tri.solve.residuals import evaluate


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
            n = s_inv.shape[0] - len(names)
            return self.scale * s_inv[n:, n:], names
        assert isinstance(self.source, gtsam.Marginals)
        return self.scale * joint_marginal(self.source, keys_), names

    def joint_points(self, point_indices: npt.ArrayLike) -> np.ndarray:
        """Joint covariance (3n, 3n) of several points (a JointMarginal), scaled like the others."""
        idx = np.asarray(point_indices)
        if self.method == "schur":
            assert isinstance(self.source, SchurSystem)
            return self.scale * self.source.joint_points(idx)
        assert isinstance(self.source, gtsam.Marginals)
        return self.scale * joint_marginal(self.source, K.point_keys(idx))


def joint_marginal(marginals: gtsam.Marginals, keys: list[int]) -> np.ndarray:
    """The joint marginal covariance of ``keys`` from ``gtsam.Marginals`` as one matrix, blocks in key order."""
    joint = marginals.jointMarginalCovariance(gtsam.KeyVector(keys))
    return np.block([[joint.at(a, b) for b in keys] for a in keys])


COVARIANCE_METHODS = ("schur", "marginals")


def covariances(problem: Problem, solution: Solution, scale_by_sigma0: bool = True,
                extra_factors: gtsam.NonlinearFactorGraph | None = None, method: str = "auto",
                system: SchurSystem | None = None) -> Covariances:
    """Marginal covariances of all fixes, points and calibration variables.

    Parameters
    ----------
    method : str
        ``"schur"``: the points' Schur complement in numpy (fast, the
        default); ``"marginals"``: ``gtsam.Marginals`` on the linearized
        graph (used automatically when the user added factors); ``"auto"``.
    system : SchurSystem, optional
        The factored system at ``solution`` if it is at hand (e.g. from
        :func:`ads40tri.quality.reliability.observation_quality`), to avoid factoring again.
    """
    if method not in COVARIANCE_METHODS + ("auto",):
        raise SettingsError(f"covariance method {method!r} is unknown; valid: auto, {', '.join(COVARIANCE_METHODS)}")
    has_extra = extra_factors is not None and extra_factors.size() > 0
    if method == "auto":
        method = "marginals" if has_extra else "schur"
    if method == "schur" and has_extra:
        raise SettingsError("the schur covariance method cannot include added factors; use marginals")
    layout = Layout.of(problem)
    state = solution.state
    lin = evaluate(problem, state, jacobians=True, weights=solution.weights)
    scale = solution.sigma0**2 if scale_by_sigma0 and np.isfinite(solution.sigma0) else 1.0
    source: SchurSystem | gtsam.Marginals
    if method == "schur":
        system = system if system is not None else factor_schur(problem, lin, layout, solution.anchored)
        pts = system.point_covariances()
        red = system.s_inv
        fo = 6 * problem.n_fixes
        fx = np.array([red[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] for i in range(problem.n_fixes)])
        lever = red[fo : fo + 3, fo : fo + 3] if layout.lever else None
        off = fo + (3 if layout.lever else 0)
        mis = red[off : off + 3, off : off + 3] if layout.misalignment else None
        xo = layout.extra_offset - layout.fix_offset
        extra = red[xo:, xo:] if layout.n_extra else None
        source = system
    else:
        gfg = gaussian_graph(problem, lin, layout, solution.anchored)
        values = state_to_values(problem, state)
        if has_extra and extra_factors is not None:
            gfg.push_back(extra_factors.linearize(values))
        source = gtsam.Marginals(gfg, values)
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
        None if extra is None else extra * scale, layout,
    )


__all__ = ["COVARIANCE_METHODS", "Covariances", "covariances", "joint_marginal"]
