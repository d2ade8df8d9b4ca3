"""Design analysis: counting, rank and the weak directions of a block, in words.

Without solving, for a block (or a :class:`~ads40tri.solve.problem.Problem`) and
its settings:

- the counting table of the seed (section 3.3): observations, unknowns by
  kind, datum constraints the observations leave open, redundancy;
- the rank of the normal matrix with the points eliminated (scaled to unit
  diagonal, as :mod:`ads40tri.solve.rank` does), its smallest eigenvalues and
  their eigenvectors put into words ("fixes 3-4 of strip S1: rotation about
  the flight axis", "datum: translation x, y");
- the influence of each image observation on its two neighbouring fixes,
  the interpolation weights ``c`` and ``1 - c`` of eq. 3 (the weight of the
  seed's dashed lines in figure 9).

Fix numbers are 0-based within a strip, as everywhere in the package.
Rotations and translations of a fix are about and along the sensor axes:
x along the flight, y to the left (across the flight), z up.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from os import PathLike
from typing import TYPE_CHECKING

import numpy as np

from ads40tri.errors import InputError
from ads40tri.solve.layout import Layout, sparse_jacobian
from ads40tri.solve.normal_equations import prior_information
from ads40tri.solve.problem import Problem, build_problem
from ads40tri.solve.rank import (
    DATUM_NAMES,
    MAX_DENSE_UNKNOWNS,
    RANK_TOLERANCE,
    REDUCED_FLOOR,
    Determinability,
    analyse,
    datum_generators,
    held_by_prior,
    reduced_normal_matrix,
)
from ads40tri.solve.residuals import evaluate

if TYPE_CHECKING:
    import scipy.sparse as sp

    from ads40tri.model.block import Block

DATUM_SHARE = 0.95  # an eigenvector this much (norm fraction) inside the similarity directions is a datum direction
DENSE_JACOBIAN_LIMIT = 2e7  # reduced Jacobians with more entries than this go through the normal matrix
NAMED_SHARE = 0.3  # a fix (or motion component) with at least this share of the largest is named
FIX_MOTIONS = ("rotation about the flight axis", "rotation about the across-track axis",
               "rotation about the vertical axis", "shift along the flight", "shift across the flight",
               "shift in height")  # the fix tangent [w, v] in the sensor frame


@dataclass(frozen=True)
class CountingTable:
    """The seed's count of observations and unknowns (section 3.3).

    Attributes
    ----------
    observations : dict of str to int
        Scalar observations by group (image coordinates count 2 each).
    unknowns : dict of str to int
        Scalar unknowns by kind (a fix 6, a point 3, lever arm 3, misalignment 3).
    datum_constraints : int
        Datum parameters no observation fixes (7 without control and GPS, else 0).
    """

    observations: dict
    unknowns: dict
    datum_constraints: int

    @property
    def n_observations(self) -> int:
        return int(sum(self.observations.values()))

    @property
    def n_unknowns(self) -> int:
        return int(sum(self.unknowns.values()))

    @property
    def redundancy(self) -> int:
        """Observations plus datum constraints minus unknowns."""
        return self.n_observations + self.datum_constraints - self.n_unknowns

    @classmethod
    def from_counts(cls, n_fixes: int, n_points: int, n_scenes: int, datum_constraints: int = 7) -> CountingTable:
        """The table for tie points seen in ``n_scenes`` scenes each, nothing else observed."""
        return cls({"image": 2 * n_scenes * n_points}, {"fixes": 6 * n_fixes, "points": 3 * n_points},
                   datum_constraints)

    def rows(self) -> list[tuple[str, int]]:
        """``(label, value)`` rows in the seed's order."""
        out = [(f"unknowns: {k}", v) for k, v in self.unknowns.items()]
        out += [(f"observations: {k}", v) for k, v in self.observations.items()]
        out += [("datum constraints", self.datum_constraints), ("redundancy", self.redundancy)]
        return out

    def text(self) -> str:
        """The table as aligned text."""
        return "\n".join(f"{label:<28s}{value:>7d}" for label, value in self.rows())


def counting_table(problem: Problem) -> CountingTable:
    """The counting table of a problem (only observations that are switched on)."""
    block, sw = problem.block, problem.switches
    obs = {"image": 2 * len(block.observations)}
    if sw.use_gps:
        obs["gps"] = 3 * (problem.n_fixes - int(np.count_nonzero(problem.gps_outage())))  # none in an outage
    if sw.use_imu:
        obs["imu"] = 3 * problem.n_fixes
    control = block.control
    full = int(np.sum(control.kind == "full"))
    if full:
        obs["control"] = 3 * full
    layout = Layout.of(problem)
    unknowns = {"fixes": 6 * problem.n_fixes, "points": 3 * block.n_points}
    if layout.lever:
        unknowns["lever arm"] = 3
        obs["lever arm prior"] = 3
    if layout.misalignment:
        unknowns["misalignment"] = 3
        obs["misalignment prior"] = 3
    if layout.n_extra:
        unknowns["additional parameters"] = layout.n_extra
        obs["additional parameter priors"] = layout.n_extra
    datum = 0 if (sw.use_gps or full >= 3) else 7
    return CountingTable(obs, unknowns, datum)


@dataclass(frozen=True)
class WeakDirection:
    """One eigenvector of the scaled reduced normal matrix, in words.

    Attributes
    ----------
    eigenvalue : float
        Eigenvalue of the unit-diagonal reduced normal matrix (dimensionless).
    description : str
        What moves: ``"datum: translation x"`` or ``"fixes 3-4 of strip S1: ..."``.
    datum : bool
        True if the direction is (almost) a similarity motion of the whole block.
    null : bool
        True if the eigenvalue counts as zero (a rank defect).
    """

    eigenvalue: float
    description: str
    datum: bool
    null: bool


@dataclass(frozen=True)
class ObservationInfluence:
    """Weights of each image observation on its two fixes (eq. 3-4).

    Attributes
    ----------
    fix_k, fix_k1 : numpy.ndarray of int, shape (N,)
        Global indices of the earlier and the later neighbouring fix.
    weight_k, weight_k1 : numpy.ndarray, shape (N,)
        ``c`` and ``1 - c``: the share of the observation's orientation taken from each.
    """

    fix_k: np.ndarray
    fix_k1: np.ndarray
    weight_k: np.ndarray
    weight_k1: np.ndarray

    def per_fix(self, n_fixes: int) -> np.ndarray:
        """Sum of the weights of all observations on each fix, shape (K,)."""
        out = np.zeros(n_fixes)
        np.add.at(out, self.fix_k, self.weight_k)
        np.add.at(out, self.fix_k1, self.weight_k1)
        return out


def observation_influence(problem: Problem) -> ObservationInfluence:
    """Influence of every image observation on its two neighbouring fixes."""
    k = problem.obs_k.astype(np.int64)
    return ObservationInfluence(k, k + 1, problem.obs_c.copy(), 1.0 - problem.obs_c)


@dataclass
class DesignAnalysis:
    """Counting, rank and weak directions of a design.

    Attributes
    ----------
    counting : CountingTable
        The seed's count.
    n_reduced : int
        Unknowns of the reduced system (fixes and calibration; points eliminated).
    rank : int
        Rank of the reduced normal matrix (``n_reduced - rank_defect``).
    rank_defect : int
        Dimension of its null space (the datum defect included).
    directions : list of WeakDirection
        The smallest eigenvalues, smallest first, with their eigenvectors in words.
    determinability : Determinability
        What the solver's own check (:func:`ads40tri.solve.rank.analyse`, on the
        normal matrix) reports; on badly conditioned designs it can differ
        from the rank above, which eliminates the points from the Jacobian.
    influence : ObservationInfluence
        Weights of each observation on its two fixes.
    """

    counting: CountingTable
    n_reduced: int
    rank: int
    rank_defect: int
    directions: list = field(default_factory=list)
    determinability: Determinability = field(default_factory=Determinability)
    influence: ObservationInfluence | None = None

    @property
    def datum_defect(self) -> int:
        """Null directions that are similarity motions of the whole block."""
        return sum(1 for d in self.directions if d.null and d.datum)

    @property
    def extra_defect(self) -> int:
        """Null directions beyond the datum (a singular design even with the datum fixed)."""
        return self.rank_defect - self.datum_defect

    @property
    def determinable_with_datum(self) -> bool:
        """True if only the datum is undetermined."""
        return self.extra_defect == 0

    def text(self) -> str:
        """A multi-line report: table, rank, weak directions."""
        lines = [self.counting.text(), f"reduced unknowns {self.n_reduced}, rank {self.rank}, "
                 f"rank defect {self.rank_defect} (datum {self.datum_defect}, beyond it {self.extra_defect})"]
        for d in self.directions:
            lines.append(f"  {d.eigenvalue:10.3e}  {'null ' if d.null else '     '}{d.description}")
        return "\n".join(lines)


def analyse_design(block: Block | Problem | str | PathLike[str], n_directions: int = 8) -> DesignAnalysis:
    """Analyse a design at its initial values, without adjusting.

    Parameters
    ----------
    block : str, pathlib.Path, Block or Problem
        The block (with its settings: fix spacing, switches).
    n_directions : int
        How many of the smallest eigenvalues to explain (all null ones always).

    Returns
    -------
    DesignAnalysis

    Raises
    ------
    InputError
        If the reduced system is too large for the dense analysis.
    """
    from ads40tri.api import load_block

    problem = block if isinstance(block, Problem) else build_problem(load_block(block))
    layout = Layout.of(problem)
    n_red = layout.size - layout.fix_offset
    if n_red > MAX_DENSE_UNKNOWNS:
        raise InputError(f"the design analysis is dense and limited to {MAX_DENSE_UNKNOWNS} fix and "
                         f"calibration unknowns; this block has {n_red}")
    lin = evaluate(problem, problem.initial, True)
    jac, _ = sparse_jacobian(problem, lin, layout)
    prior = prior_information(lin, layout)
    det = analyse(jac, layout, problem.keymap, problem.initial, prior)
    table = counting_table(problem)
    influence = observation_influence(problem)
    if det.singular and not det.datum_directions and det.free_variables and det.free_variables[0].startswith("point"):
        # points without the geometry of an intersection: the reduced matrix does not exist
        dirs = [WeakDirection(float(e), f"{name}: not intersected", False, True)
                for e, name in zip(det.smallest_eigenvalues, det.free_variables)]
        return DesignAnalysis(table, n_red, n_red, det.rank_defect, dirs, det, influence)
    w, v, d = _reduced_spectrum(jac, layout)
    small = w < RANK_TOLERANCE * max(w[-1], 1.0)
    null = small & ~held_by_prior(w, v, d, prior, small)  # a direction only the priors hold is determined
    null_idx, rest = np.nonzero(null)[0], np.nonzero(~null)[0]
    defect = int(null_idx.size)
    gen = datum_generators(layout, problem.initial.world_R_fix, problem.initial.fix_centre_m,
                            problem.initial.points_m)[layout.fix_offset:] * d[:, None]
    names = _reduced_names(problem, layout)
    count = min(w.size, max(n_directions, defect))
    dirs = _null_directions(w[null_idx], v[:, null_idx], gen, names)
    dirs += [_describe(w[i], v[:, i], False, gen, names) for i in rest[: count - defect]]
    return DesignAnalysis(table, n_red, n_red - defect, defect, dirs, det, influence)


def _reduced_spectrum(jac: sp.csr_matrix, layout: Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues (ascending), eigenvectors and scale of the scaled reduced normal matrix.

    Small systems eliminate the points from the Jacobian itself (per point,
    the fix columns of its rows are projected off the span of its own
    columns) and take the SVD, which avoids squaring the condition number;
    larger ones use :func:`ads40tri.solve.rank.reduced_normal_matrix`.
    """
    fo = layout.fix_offset
    if jac.shape[0] * (layout.size - fo) > DENSE_JACOBIAN_LIMIT:
        red_s, d = reduced_normal_matrix(jac, layout)
        w, v = np.linalg.eigh(red_s)
        return w, v, d
    jp = jac[:, :fo].tocsr()
    jf = jac[:, fo:].toarray()
    owner = np.full(jac.shape[0], -1)
    coo = jp.tocoo()
    owner[coo.row] = coo.col // 3
    order = np.argsort(owner, kind="stable")
    bounds = np.searchsorted(owner[order], np.arange(layout.n_points + 1))
    for i in range(layout.n_points):
        rows = order[bounds[i]:bounds[i + 1]]
        q, _ = np.linalg.qr(jp[rows][:, 3 * i:3 * i + 3].toarray())
        jf[rows] -= q @ (q.T @ jf[rows])
    full = np.sqrt((jac[:, fo:].multiply(jac[:, fo:])).sum(axis=0)).A1
    d = np.maximum(np.linalg.norm(jf, axis=0), np.sqrt(REDUCED_FLOOR) * full).clip(1e-300)
    short = jf.shape[0] < jf.shape[1]  # fewer rows than unknowns: the missing singular values are zeros
    _, s, vt = np.linalg.svd(jf / d, full_matrices=short)
    s = np.concatenate([s, np.zeros(vt.shape[0] - s.size)])
    return s[::-1] ** 2, vt[::-1].T, d


def _reduced_names(problem: Problem, layout: Layout) -> list[tuple]:
    """Per reduced column: (kind, strip name, local fix index, component); None where it does not apply."""
    out: list[tuple[str, str | None, int | None, int]] = []
    strips = problem.block.strip_names
    for k in range(problem.n_fixes):
        for comp in range(6):
            out.append(("fix", strips[problem.fix_strip[k]], int(problem.fix_local[k]), comp))
    for flag, name in ((layout.lever, "lever arm"), (layout.misalignment, "misalignment")):
        if flag:
            out += [(name, None, None, comp) for comp in range(3)]
    if layout.extra is not None:
        out += [(label, None, None, 0) for label in layout.extra.labels()]
    return out


def _null_directions(values: np.ndarray, null: np.ndarray, gen: np.ndarray, names: list[tuple]) -> list[WeakDirection]:
    """The null space in words: first the datum generators inside it, then the rest by what it moves."""
    out: list[WeakDirection] = []
    kept = []
    for g in range(gen.shape[1]):
        vec = gen[:, g]
        norm = np.linalg.norm(vec)
        if norm > 0 and np.linalg.norm(null.T @ vec) > 0.999 * norm:
            kept.append(g)
            out.append(WeakDirection(float(values[len(out)]), f"datum: {DATUM_NAMES[g]}", True, True))
    rest = null
    if kept:
        q, _ = np.linalg.qr(gen[:, kept])
        rest = null - q @ (q.T @ null)
    u, s, _ = np.linalg.svd(rest, full_matrices=False)
    for i in np.nonzero(s > 0.5)[0][: len(values) - len(out)]:
        out.append(WeakDirection(float(values[len(out)]), _name_motion(u[:, i], names), False, True))
    return out


def _describe(value: float, vec: np.ndarray, null: bool, gen: np.ndarray, names: list[tuple]) -> WeakDirection:
    """Put one scaled eigenvector into words."""
    q, r = np.linalg.qr(gen)
    keep = np.abs(np.diag(r)) > 1e-9 * max(np.abs(np.diag(r)).max(), 1e-300)
    q = q[:, keep]
    inside = q @ (q.T @ vec)
    if np.linalg.norm(inside) >= DATUM_SHARE * np.linalg.norm(vec):
        coef, *_ = np.linalg.lstsq(gen / np.linalg.norm(gen, axis=0).clip(1e-300), vec, rcond=None)
        share = np.abs(coef) / np.abs(coef).max()
        parts = [DATUM_NAMES[g] for g in np.argsort(-share) if share[g] >= NAMED_SHARE]
        return WeakDirection(float(value), "datum: " + ", ".join(parts), True, bool(null))
    rest = vec - inside
    return WeakDirection(float(value), _name_motion(rest, names), False, bool(null))


def _name_motion(vec: np.ndarray, names: list[tuple]) -> str:
    """``"fixes 3-4 of strip S1: rotation about the flight axis"`` for a non-datum vector."""
    weight: dict = {}
    for x, (kind, strip, index, _) in zip(vec, names):
        key = (kind, strip, index)
        weight[key] = weight.get(key, 0.0) + x * x
    top = max(weight.values())
    named = [key for key, val in weight.items() if val >= NAMED_SHARE * top]
    motion: dict = {}
    for x, (kind, strip, index, comp) in zip(vec, names):
        if kind == "fix" and (kind, strip, index) in named:
            motion[comp] = motion.get(comp, 0.0) + x * x
    parts = []
    strips = sorted({s for kind, s, _ in named if kind == "fix"})
    for s in strips:
        idx = sorted(i for kind, st, i in named if kind == "fix" and st == s)
        parts.append(f"{_ranges(idx)} of strip {s}")
    parts += sorted({kind for kind, _, _ in named if kind != "fix"})
    text = "; ".join(parts)
    if motion:
        mtop = max(motion.values())
        comps = [FIX_MOTIONS[c] for c in sorted(motion, key=lambda c: -motion[c]) if motion[c] >= NAMED_SHARE * mtop]
        text += ": " + " with ".join(comps)
    return text


def _ranges(idx: list[int]) -> str:
    """``"fix 3"``, ``"fixes 3-4"`` or ``"fixes 0-2, 5"`` for sorted indices."""
    groups: list[str] = []
    start = idx[0]
    for i, a in enumerate(idx):
        if i + 1 < len(idx) and idx[i + 1] == a + 1:
            continue
        groups.append(f"{start}" if start == a else f"{start}-{a}")
        if i + 1 < len(idx):
            start = idx[i + 1]
    word = "fix" if len(idx) == 1 else "fixes"
    return f"{word} {', '.join(groups)}"


__all__ = ["CountingTable", "DesignAnalysis", "ObservationInfluence", "WeakDirection", "analyse_design",
           "counting_table", "observation_influence"]
