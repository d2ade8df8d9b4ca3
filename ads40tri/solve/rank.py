"""Determinability: find and explain a singular design in the project's terms.

The points are eliminated from the normal equations per point (3x3 Schur
complement), the reduced matrix over fixes and calibration is scaled to unit
diagonal and its null space found by a dense eigen-decomposition. Null
directions are then explained: first the 7 similarity (datum) directions of
the whole block (translations, rotations, scale), then what is left is named
by the variables it moves most ("fix 3 of strip S2").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ads40tri.model import keys as K
from ads40tri.model.keys import KeyMap
from ads40tri.solve.layout import Layout
from ads40tri.solve.normal_equations import NormalEquations, block_diagonal, inverse_point_blocks, reduced_matrix
from ads40tri.solve.problem import Problem, State

RANK_TOLERANCE = 5e-7  # eigenvalue below this (unit-diagonal scaling, relative) counts as zero
POINT_TOLERANCE = 1e-9  # same, for the 3x3 block of a point
REDUCED_FLOOR = 1e-12  # reduced diagonal below this fraction of the unreduced one counts as eliminated
MAX_DENSE_UNKNOWNS = 6000  # largest reduced system analysed densely
BOUND_MIN_UNKNOWNS = 1500  # from this size a determinable system is recognised by eigenvalue bounds
DATUM_NAMES = ("translation x", "translation y", "translation z", "rotation about x",
               "rotation about y", "rotation about z", "scale")


@dataclass
class Determinability:
    """Result of the design analysis.

    Attributes
    ----------
    rank_defect : int
        Dimension of the null space (0 = determinable).
    datum_directions : list of str
        Datum directions (of :data:`DATUM_NAMES`) that lie in the null space.
    free_variables : list of str
        Variables moved by the null directions that are not datum directions.
    smallest_eigenvalues : numpy.ndarray
        Smallest eigenvalues of the scaled reduced normal matrix.
    analysed : bool
        False if the system was too large for the dense analysis.
    eigenvalue_bound : float, optional
        For a large determinable system: a lower bound of the smallest
        scaled eigenvalue, found instead of the eigenvalues themselves.
    held_by_priors : int
        Near-null directions that the calibration priors alone determine
        (not counted in ``rank_defect``).
    """

    rank_defect: int = 0
    datum_directions: list[str] = field(default_factory=list)
    free_variables: list[str] = field(default_factory=list)
    smallest_eigenvalues: np.ndarray = field(default_factory=lambda: np.zeros(0))
    analysed: bool = True
    eigenvalue_bound: float | None = None
    held_by_priors: int = 0  # near-null directions that only the calibration priors determine

    @property
    def smallest(self) -> float:
        """The smallest scaled eigenvalue, or its certified lower bound for a large system (NaN if unknown)."""
        if self.smallest_eigenvalues.size:
            return float(self.smallest_eigenvalues[0])
        return float(self.eigenvalue_bound) if self.eigenvalue_bound is not None else float("nan")

    @property
    def singular(self) -> bool:
        """Whether the design has a rank defect."""
        return self.rank_defect > 0

    def message(self) -> str:
        """One line that says what is undetermined."""
        if not self.singular:
            return "the design is determinable"
        parts = []
        if self.datum_directions:
            parts.append(
                f"datum defect ({len(self.datum_directions)}: {', '.join(self.datum_directions)} "
                "of the whole block; add control points or GPS/IMU)"
            )
        if self.free_variables:
            shown = ", ".join(self.free_variables[:8])
            more = f" and {len(self.free_variables) - 8} more" if len(self.free_variables) > 8 else ""
            parts.append(f"undetermined: {shown}{more}")
        return f"singular design, rank defect {self.rank_defect}: " + "; ".join(parts)


def datum_generators(layout: Layout, world_R_fix: np.ndarray, fix_centre: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Tangent vectors (n, 7) of a similarity motion of the whole block."""
    centroid = fix_centre.mean(axis=0)
    n = layout.size
    gen = np.zeros((n, 7))
    pts = points - centroid
    ctr = fix_centre - centroid
    fo = layout.fix_offset
    for a in range(3):
        e = np.eye(3)[a]
        # translation: points move by e, fix centres by e (body frame: R^T e)
        gen[: fo, a] = np.tile(e, layout.n_points)
        rotated = world_R_fix.transpose(0, 2, 1) @ e
        gen[fo:layout.lever_offset, a] = np.concatenate([np.zeros((layout.n_fixes, 3)), rotated], axis=1).ravel()
        # rotation about axis a through the centroid: dP = e x P; dR: R Exp(R^T e)
        gen[: fo, 3 + a] = np.cross(e, pts).ravel()
        rot = world_R_fix.transpose(0, 2, 1) @ e
        trans = np.einsum("kji,kj->ki", world_R_fix, np.cross(e, ctr))
        gen[fo:layout.lever_offset, 3 + a] = np.concatenate([rot, trans], axis=1).ravel()
    gen[: fo, 6] = pts.ravel()
    gen[fo:layout.lever_offset, 6] = np.concatenate(
        [np.zeros((layout.n_fixes, 3)), np.einsum("kji,kj->ki", world_R_fix, ctr)], axis=1
    ).ravel()
    return gen


def _sparse_normal(jac: sp.csr_matrix, layout: Layout) -> tuple[sp.csr_matrix, np.ndarray]:
    """``H = J^T J`` (sparse) and its 3x3 point blocks (P, 3, 3)."""
    h = (jac.T @ jac).tocsr()
    idx = np.arange(layout.fix_offset).reshape(-1, 3)
    blocks = np.zeros((layout.n_points, 3, 3))
    for a in range(3):
        for b in range(3):
            blocks[:, a, b] = np.asarray(h[idx[:, a], idx[:, b]]).ravel()
    return h, blocks


def analyse(jac: sp.csr_matrix, layout: Layout, keymap: KeyMap, state: State,
            prior: sp.spmatrix | np.ndarray | None = None) -> Determinability:
    """Rank and null-space explanation of the whitened Jacobian ``jac``.

    ``prior``, the priors' share of the reduced normal matrix (F, F), lets
    directions that the priors hold count as determined (see :func:`explain`).
    """
    h, blocks = _sparse_normal(jac, layout)
    return explain(blocks, lambda inv: _sparse_reduced(h, inv, layout), layout, keymap, state, prior)


def analyse_normal_equations(ne: NormalEquations, layout: Layout, keymap: KeyMap, state: State,
                             prior: sp.spmatrix | np.ndarray | None = None) -> Determinability:
    """As :func:`analyse`, from the block normal equations of the Schur engine.

    ``ne`` is a :class:`ads40tri.solve.normal_equations.NormalEquations` of the same
    linearization; nothing sparse is formed.
    """
    return explain(ne.hpp, lambda inv: (reduced_matrix(ne, inv), np.diag(ne.hff)), layout, keymap, state, prior)


def explain(blocks: np.ndarray, reduced: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], layout: Layout,
            keymap: KeyMap, state: State, prior: sp.spmatrix | np.ndarray | None = None) -> Determinability:
    """Rank and null space from the points' 3x3 normal blocks and the reduced matrix.

    Parameters
    ----------
    blocks : numpy.ndarray, shape (P, 3, 3)
        ``H_pp`` per point.
    reduced : callable
        ``H_pp^-1 blocks (P, 3, 3) -> (S, diag(H_ff))``: the points' Schur
        complement over fixes and calibration (dense) and the diagonal of
        the unreduced matrix.
    prior : scipy.sparse matrix or numpy.ndarray, shape (F, F), optional
        The calibration priors' part of ``S``. A near-null direction that
        gets most of its information from the priors (the weak directions
        of a self-calibration, held by the priors of the parameters and of
        the misalignment) is determined, if weakly; it is counted in
        ``held_by_priors``, not in the rank defect.
    """
    scale_p = np.sqrt(np.maximum(np.einsum("nii->ni", blocks), 1e-300))
    scaled = blocks / (scale_p[:, :, None] * scale_p[:, None, :])
    eig_p = np.linalg.eigvalsh(scaled)[:, 0] if layout.n_points else np.zeros(0)
    weak_points = np.nonzero(eig_p < POINT_TOLERANCE)[0]
    if weak_points.size:
        free = [keymap.name(K.point_key(int(i))) for i in weak_points]
        return Determinability(int(weak_points.size), [], free, eig_p[weak_points])
    n_red = layout.size - layout.fix_offset
    if n_red > MAX_DENSE_UNKNOWNS:
        return Determinability(analysed=False)
    red, unreduced = reduced(inverse_point_blocks(blocks) if layout.n_points else blocks)
    red_s, d = _scale_reduced(red, unreduced)
    if red_s.shape[0] >= BOUND_MIN_UNKNOWNS:
        bounds = smallest_eigenvalue_bound(red_s)
        if bounds is not None and bounds[0] >= RANK_TOLERANCE * max(bounds[1], 1.0):
            return Determinability(0, [], [], np.zeros(0), eigenvalue_bound=bounds[0])
    w = np.linalg.eigvalsh(red_s)
    if w[0] >= RANK_TOLERANCE * max(w[-1], 1.0):  # determinable: no need for the eigenvectors
        return Determinability(0, [], [], w[: min(10, w.size)])
    w, v = np.linalg.eigh(red_s)
    small = w < RANK_TOLERANCE * max(w[-1], 1.0)
    by_prior = held_by_prior(w, v, d, prior, small)
    held = int(by_prior.sum())
    small &= ~by_prior
    null = v[:, small]
    defect = null.shape[1]
    result = Determinability(defect, [], [], w[: min(10, w.size)], held_by_priors=held)
    if defect == 0:
        return result
    fo = layout.fix_offset
    null_unscaled = null / d[:, None]  # directions in the reduced tangent space
    gen = datum_generators(layout, state.world_R_fix, state.fix_centre_m, state.points_m)[fo:]
    # a datum generator lies in the null space if projecting it there keeps it whole
    q, _ = np.linalg.qr(null_unscaled)
    kept = []
    for g in range(7):
        vec = gen[:, g]
        norm = np.linalg.norm(vec)
        if norm > 0 and np.linalg.norm(q.T @ vec) > 0.999 * norm:
            kept.append(g)
    result.datum_directions = [DATUM_NAMES[g] for g in kept]
    if len(kept) < defect:
        rest = null_unscaled
        if kept:
            gq, _ = np.linalg.qr(gen[:, kept])
            rest = rest - gq @ (gq.T @ rest)
        weight = _per_variable_weight(layout, rest)
        order = np.argsort(-weight)
        top = order[weight[order] > 0.05 * weight.max()]
        reduced_keys = layout.reduced_keys()
        result.free_variables = [keymap.name(reduced_keys[int(i)]) for i in top]
    return result


PRIOR_HELD_SHARE = 0.5  # a near-null direction with at least this share of its information from the priors is held by them
PRIOR_HELD_FLOOR = 1e-3  # ... if that information is also above this fraction of the rank tolerance (not round-off)


def held_by_prior(w: np.ndarray, v: np.ndarray, d: np.ndarray, prior: sp.spmatrix | np.ndarray | None,
                  small: np.ndarray) -> np.ndarray:
    """Which of the ``small`` eigen-directions (``w``, ``v`` of the scaled reduced matrix) the priors hold.

    ``v^T P v`` (``P``: the priors' share, scaled by ``d`` like the matrix)
    must carry at least :data:`PRIOR_HELD_SHARE` of the direction's
    eigenvalue and lie above :data:`PRIOR_HELD_FLOOR` times the rank
    tolerance: an exactly null direction, whose eigenvalue is round-off
    and may be negative, is never held.
    """
    out = np.zeros(w.size, bool)
    if prior is None or not np.any(small):
        return out
    idx = np.nonzero(small)[0]
    scale = sp.diags(1.0 / d)
    ps = scale @ sp.csr_matrix(prior) @ scale
    vpv = np.sum(v[:, idx] * (ps @ v[:, idx]), axis=0)
    floor = PRIOR_HELD_FLOOR * RANK_TOLERANCE * max(float(w[-1]), 1.0)
    out[idx] = (vpv >= PRIOR_HELD_SHARE * np.maximum(w[idx], 0.0)) & (vpv > floor)
    return out


def smallest_eigenvalue_bound(s: np.ndarray) -> tuple[float, float] | None:
    """Bounds ``(lo, hi)`` with ``lo <= lambda_min(S)`` and ``lambda_max(S) <= hi``.

    ``lo = 1 / trace(S^-1)`` from a Cholesky factor (``trace(S^-1)`` is the
    sum of all ``1 / lambda``); ``hi`` is the largest absolute row sum
    (Gershgorin). About a third of the cost of a symmetric eigenvalue
    decomposition. None if ``S`` is not positive definite.
    """
    try:
        low = sla.cholesky(s, lower=True)
    except np.linalg.LinAlgError:
        return None
    inv, info = sla.lapack.dtrtri(low, lower=1)
    if info != 0:
        return None
    trace = float(np.einsum("ij,ij->", inv, inv))
    return 1.0 / trace, float(np.abs(s).sum(axis=1).max())


def _sparse_reduced(h: sp.csr_matrix, inv: np.ndarray, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Reduced normal matrix (points eliminated) of a sparse ``H`` and the diagonal of ``H_ff``."""
    fo = layout.fix_offset
    red = h[fo:, fo:].toarray()
    if layout.n_points:
        hpf = h[:fo, fo:]
        red = red - (hpf.T @ block_diagonal(inv) @ hpf).toarray()
    return red, h.diagonal()[fo:]


def _scale_reduced(red: np.ndarray, unreduced: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reduced matrix scaled to unit diagonal, and the scale ``d``.

    A column the points' elimination empties entirely (diagonal below
    :data:`REDUCED_FLOOR` of its unreduced one) is scaled by that floor,
    so that it shows as a clean zero.
    """
    d = np.sqrt(np.maximum(np.diag(red), np.maximum(REDUCED_FLOOR * unreduced, 1e-300)))
    return red / np.outer(d, d), d


def reduced_normal_matrix(jac: sp.csr_matrix, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """The scaled reduced normal matrix of the whitened Jacobian ``jac``.

    Parameters
    ----------
    jac : scipy.sparse.csr_matrix
        Whitened Jacobian over :class:`~ads40tri.solve.layout.Layout` columns.
    layout : Layout
        Column layout (points first).

    Returns
    -------
    red_s : numpy.ndarray, shape (U, U)
        ``D^-1 (H_ff - H_fp H_pp^-1 H_pf) D^-1`` over fixes and calibration
        (unit diagonal, dimensionless).
    d : numpy.ndarray, shape (U,)
        The scale: sqrt of the unscaled diagonal (1/rad or 1/m per column).
    """
    h, blocks = _sparse_normal(jac, layout)
    return _scale_reduced(*_sparse_reduced(h, inverse_point_blocks(blocks) if layout.n_points else blocks, layout))


def _per_variable_weight(layout: Layout, rest: np.ndarray) -> np.ndarray:
    """Norm of the non-datum null space per reduced variable (fix, lever, mis)."""
    dims = layout.reduced_dims()
    u, s, _ = np.linalg.svd(rest, full_matrices=False)
    u = u[:, s > 1e-8 * max(s.max(), 1e-300)]
    out, off = [], 0
    for dim in dims:
        out.append(float(np.linalg.norm(u[off : off + dim])))
        off += dim
    return np.array(out)


def unreached_fixes(problem: Problem) -> list[int]:
    """Global indices of fixes that no image observation reaches with weight."""
    k, c = problem.obs_k, problem.obs_c
    reach = np.zeros(problem.n_fixes)
    np.add.at(reach, k, c)
    np.add.at(reach, k + 1, 1.0 - c)
    return [int(i) for i in np.nonzero(reach < 1e-6)[0]]


__all__ = [
    "BOUND_MIN_UNKNOWNS",
    "DATUM_NAMES",
    "MAX_DENSE_UNKNOWNS",
    "POINT_TOLERANCE",
    "PRIOR_HELD_FLOOR",
    "PRIOR_HELD_SHARE",
    "RANK_TOLERANCE",
    "REDUCED_FLOOR",
    "Determinability",
    "analyse",
    "analyse_normal_equations",
    "datum_generators",
    "explain",
    "held_by_prior",
    "reduced_normal_matrix",
    "smallest_eigenvalue_bound",
    "unreached_fixes",
]
