"""Blunder detection: robust estimation, then data snooping (CAP-A's way).

1. A robust adjustment (an M-estimator, IRLS) from the GPS/IMU start, so
   that gross errors hardly move the solution; factors whose whitened
   residual norm then exceeds ``prefilter_sigma`` are excluded.
2. Data snooping on the least-squares solution: standardised residuals
   ``w = v / sqrt(r)`` (see :mod:`ads40tri.quality.reliability`) beyond the critical
   value (:func:`snooping_limit`) are excluded, in rounds: the largest norm
   of a factor's |w| first, at most one factor per point and one GPS/IMU
   factor per fix in a round, so that one blunder does not drag the other
   rays of its point out with it. Each round's adjustment starts from the
   previous round's solution.
3. Re-admission (:mod:`ads40tri.quality.readmission`): in the first round
   and whenever a round finds nothing to exclude, the excluded
   observations are tested again against the solution; those that pass
   come back and the rounds go on.

A point left with fewer than two rays loses them all (it cannot be
determined) and is reported; it is held out of the adjustment.

Control points are tested per component, horizontal (x, y) and vertical
(z), as CAP-A does: a horizontal blunder excludes the plan coordinates and
keeps the height. Detection never excludes the last control that holds a
datum component GPS does not hold (:func:`datum_minimum`): such a component
stays in, is marked in :attr:`BlunderRun.kept_control`, and the results warn.
Fixed control coordinates (sigma 0) are never tested.

The critical value is by default the Bonferroni value of ``alpha_family /
n`` for ``n`` tested rows (:func:`snooping_limit`), which bounds the
expected number of false alarms of the whole block instead of their rate;
with ``alpha_family`` None that of the per-row size ``alpha``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from ads40tri.quality.readmission import Readmission, admitted, readmit
from ads40tri.quality.reliability import Quality, observation_quality
from ads40tri.settings import AdjustmentSettings, QualitySettings
from ads40tri.solve.lm import Solution, points_moved, solve
from ads40tri.solve.problem import Problem
from ads40tri.solve.residuals import evaluate
from ads40tri.solve.robust import RobustLoss, factor_norms
from ads40tri.solve.weights import ObservationWeights

if TYPE_CHECKING:
    import gtsam

    from ads40tri.solve.added_factors import AddedFactors

KINDS = ("image", "gps", "imu", "control")
ROUGH_TOLERANCE = 1e-6  # relative cost decrease that ends the robust pass


@dataclass
class BlunderRun:
    """What blunder detection did.

    Attributes
    ----------
    weights : ObservationWeights
        Final weights (0 = flagged).
    flagged_by : dict of str to numpy.ndarray
        Per kind, the stage that flagged each factor: 0 none, 1 the robust
        pre-filter, 2 data snooping, 3 too few rays left.
    rounds : int
        Data-snooping rounds run.
    robust : Solution or None
        The robust solution.
    """

    weights: ObservationWeights
    flagged_by: dict[str, np.ndarray]
    rounds: int
    robust: Solution | None = None
    history: list[int] = field(default_factory=list)  # factors excluded in each snooping round
    quality: Quality | None = field(default=None, repr=False)  # at the final solution, if computed there
    # (C, 3): control coordinates beyond the critical value kept in because they hold a datum component
    kept_control: np.ndarray | None = None
    limit: float = float("nan")  # the critical value of |w| data snooping used
    row_alpha: float = float("nan")  # the size of the test of each row that it corresponds to
    tested_rows: int = 0  # observation rows tested
    readmitted: int = 0  # excluded observations re-admitted after the snooping rounds (ads40tri.quality.readmission)

    def flagged(self, kind: str) -> np.ndarray:
        """Boolean mask of the flagged factors of one kind."""
        return self.flagged_by[kind] > 0

    def count(self) -> int:
        """Number of flagged factors."""
        return int(sum(np.count_nonzero(v) for v in self.flagged_by.values()))


def critical_value(alpha: float) -> float:
    """Critical value of the two-sided standard-normal test of size ``alpha``."""
    from scipy.special import ndtri  # scipy.special, not scipy.stats: the latter takes 0.4 s to import

    return float(ndtri(1.0 - alpha / 2.0))


def tested_rows(problem: Problem) -> int:
    """Observation rows data snooping tests: two per image observation, three per GPS and IMU fix, the observed
    coordinates of the control points."""
    sw = problem.switches
    ctrl = problem.block.control
    gps_fixes = problem.n_fixes - int(np.count_nonzero(problem.gps_outage()))  # none in a GPS outage
    return int(2 * len(problem.block.observations) + 3 * (gps_fixes * int(sw.use_gps) + problem.n_fixes * int(sw.use_imu))
               + ctrl.mask().sum())


def snooping_limit(problem: Problem, quality: QualitySettings) -> tuple[float, float, int]:
    """The critical value of |w|, the size of each row's test it stands for, and the number of rows tested.

    Per row: the two-sided value of ``alpha``. Family-wise (``alpha_family``
    set): the value of ``alpha_family / n`` (Bonferroni), so that the
    expected number of false alarms on a blunder-free block, ``n`` times
    the row's size, is ``alpha_family`` at any size.
    """
    n = tested_rows(problem)
    row_alpha = quality.alpha if quality.alpha_family is None else quality.alpha_family / max(n, 1)
    return critical_value(row_alpha), row_alpha, n


def test_size(problem: Problem, quality: QualitySettings | None, run: BlunderRun | None = None) -> float:
    """The size of each row's w-test: the one data snooping used (``run``), else the one ``quality`` gives
    (the per-row ``alpha``, or ``alpha_family / n``); the minimal detectable blunders refer to it."""
    if run is not None and np.isfinite(run.row_alpha):
        return run.row_alpha
    return snooping_limit(problem, quality or QualitySettings())[1]


def datum_minimum(problem: Problem) -> tuple[int, int]:
    """Control points needed in plan and in height for the datum components GPS does not hold.

    Without GPS, or with a datum transformation estimated, the control holds
    position, height, scale and rotation: two plan points (position, scale,
    rotation about z) and three height points (height, the tilts). With GPS
    shifts per strip, the control holds the position and the height: one of
    each. With GPS alone, none.
    """
    sw = problem.switches
    if not sw.use_gps or sw.estimate_datum:
        return 2, 3
    if sw.strip_gps != "none":
        return 1, 1
    return 0, 0


def control_components(w: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Per control point the score of its horizontal and of its vertical component, (C, 2).

    ``w`` (C, 3) standardised residuals or whitened norms (NaN where not
    observed), ``active`` (C, 3) the coordinates taking part.
    """
    a = np.where(active & np.isfinite(w), np.abs(np.nan_to_num(w, nan=0.0)), 0.0)
    return np.column_stack([np.max(a[:, :2], axis=1), a[:, 2]])


def protect_datum(problem: Problem, weights: ObservationWeights, axes: np.ndarray, score: np.ndarray,
                  kept: np.ndarray) -> np.ndarray:
    """The control coordinates ``axes`` (C, 3) to exclude, less those that hold the last of a datum component.

    Candidates are taken worst ``score`` (C, 2: horizontal, vertical) first;
    one kept in is marked in ``kept`` (C, 3), in place.
    """
    need_plan, need_height = datum_minimum(problem)
    rows = weights.control_rows() * problem.block.control.mask()
    left = [int(np.sum(rows[:, 0] > 0)), int(np.sum(rows[:, 2] > 0))]
    need = (need_plan, need_height)
    out = axes.copy()
    cand = [(float(score[j, c]), j, c) for c in (0, 1) for j in np.nonzero(axes[:, 2 * c])[0]]
    for _, j, c in sorted(cand, reverse=True):
        cols = slice(0, 2) if c == 0 else slice(2, 3)
        if left[c] - 1 < need[c]:
            out[j, cols] = False
            kept[j, cols] = True
        else:
            left[c] -= 1
    return out


def exclude(problem: Problem, weights: ObservationWeights, masks: dict[str, np.ndarray],
            flagged_by: dict[str, np.ndarray], stage: int) -> ObservationWeights:
    """Exclude the masked factors (``control_axes``: control coordinates, (C, 3)); points left with fewer than
    two rays lose them all."""
    masks = dict(masks)
    axes = masks.pop("control_axes", None)
    for kind, mask in masks.items():
        new = mask & (getattr(weights, kind) > 0)
        flagged_by[kind][new] = stage
    weights = weights.without(**masks)
    if axes is not None and axes.any():
        new = np.any(axes & (weights.control_rows() > 0), axis=1) & (flagged_by["control"] == 0)
        flagged_by["control"][new] = stage
        weights = weights.without_control_axes(axes)
    obs = problem.block.observations
    ctrl = problem.block.control
    active = weights.image > 0
    rays = np.bincount(obs.point[active], minlength=problem.block.n_points)
    held = np.zeros(problem.block.n_points, bool)
    held[ctrl.point[(ctrl.kind == "full") & weights.control_whole()]] = True
    orphan = (rays < 2) & ~held
    lost = active & orphan[obs.point]
    if np.any(lost):
        flagged_by["image"][lost] = 3
        weights = weights.without(image=lost)
    return weights


def _worst_per_group(score: np.ndarray, groups: np.ndarray, limit: float) -> np.ndarray:
    """Mask of the largest ``score`` of each group, where it exceeds ``limit``."""
    mask = np.zeros(score.size, bool)
    cand = np.nonzero(score > limit)[0]
    if cand.size == 0:
        return mask
    order = cand[np.lexsort((-score[cand], groups[cand]))]
    first = np.ones(order.size, bool)
    first[1:] = groups[order][1:] != groups[order][:-1]
    mask[order[first]] = True
    return mask


def _axes_of(components: np.ndarray) -> np.ndarray:
    """(C, 2) horizontal / vertical choices -> (C, 3) coordinates."""
    return np.column_stack([components[:, 0], components[:, 0], components[:, 1]])


def snooping_candidates(problem: Problem, q: Quality, limit: float,
                        kept: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The factors to exclude in one round: of those with a row's |w| beyond ``limit``, the largest norm of
    the factor's |w| first (with one redundancy along the strip the rows in x of a point's three rays share
    the same |w|; the rows across tell the blunder), then every further one that shares no point with one
    already taken (a blunder inflates
    the residuals of its point's other rays; the fixes are held by hundreds of
    observations and GPS/IMU, so its effect through them is small); a GPS or IMU fix
    only if no other factor of that fix was taken. Control points are tested per
    component (``control_axes``, (C, 3)); those in ``kept`` (C, 3) are not candidates again."""
    kinds: list[str] = []
    scores: list[np.ndarray] = []
    index: list[np.ndarray] = []
    for kind in KINDS:
        rq = getattr(q, kind)
        if rq is None:
            continue
        if kind == "control":
            comp = control_components(rq.standardised, rq.active_rows & ~problem.block.control.fixed())
            if kept is not None:
                comp = np.where(kept[:, [0, 2]], 0.0, comp)
            w2 = np.where(rq.active_rows & ~problem.block.control.fixed(), np.nan_to_num(rq.standardised) ** 2, 0.0)
            norm = np.sqrt(np.column_stack([w2[:, 0] + w2[:, 1], w2[:, 2]]))
            for c, name in enumerate(("control_h", "control_v")):
                cand = np.nonzero(comp[:, c] > limit)[0]
                kinds += [name] * cand.size
                scores.append(norm[cand, c])
                index.append(cand)
            continue
        w = np.abs(rq.standardised)
        score = np.where(rq.active & np.any(np.isfinite(w), axis=1), np.nanmax(np.nan_to_num(w, nan=0.0), axis=1), 0.0)
        cand = np.nonzero(score > limit)[0]
        kinds += [kind] * cand.size
        scores.append(np.sqrt(np.nansum(w[cand] ** 2, axis=1)))
        index.append(cand)
    masks = {k: np.zeros(getattr(q, k).weight.size, bool) for k in KINDS if getattr(q, k) is not None}
    axes = np.zeros((len(problem.block.control), 3), bool)
    if q.control is not None:
        masks["control_axes"] = axes
    if not kinds:
        return masks
    all_scores, all_index = np.concatenate(scores), np.concatenate(index)
    obs, ctrl = problem.block.observations, problem.block.control
    used_points: set[int] = set()
    used_fixes: set[int] = set()
    for j in np.argsort(-all_scores, kind="stable"):
        kind, i = kinds[j], int(all_index[j])
        point: int | None
        if kind == "image":
            point, fixes = int(obs.point[i]), {int(problem.obs_k[i]), int(problem.obs_k[i]) + 1}
        elif kind.startswith("control"):
            point, fixes = int(ctrl.point[i]), set()
        else:
            point, fixes = None, {i}
        if (point is not None and point in used_points) or (point is None and fixes & used_fixes):
            continue
        if kind == "control_h":
            axes[i, :2] = True
        elif kind == "control_v":
            axes[i, 2] = True
        else:
            masks[kind][i] = True
        if point is not None:
            used_points.add(point)
        else:
            used_fixes |= fixes
    return masks


def prefilter_candidates(problem: Problem, norms: dict[str, np.ndarray | None], limit: float,
                         weights: ObservationWeights) -> dict[str, np.ndarray]:
    """Active factors beyond ``limit`` sigmas after the robust pass: the worst of each point, of
    each strip's GPS and IMU fixes and of the control components (``norms["control"]``: (C, 2),
    horizontal and vertical; the next, if still beyond, in the next pass)."""
    groups = {"image": problem.block.observations.point, "gps": problem.fix_strip, "imu": problem.fix_strip}
    out = {k: _worst_per_group(np.where(getattr(weights, k) > 0, v, 0.0), groups[k], limit)
           for k, v in norms.items() if v is not None and k != "control"}
    comp = norms.get("control")
    if comp is not None:
        worst = _worst_per_group(comp.ravel(), np.zeros(comp.size, int), limit).reshape(comp.shape)
        out["control"] = np.zeros(comp.shape[0], bool)
        out["control_axes"] = _axes_of(worst)
    return out


def _control_norms(problem: Problem, ctrl_r: np.ndarray | None, weights: ObservationWeights,
                   kept: np.ndarray) -> np.ndarray | None:
    """Whitened norms of the horizontal and the vertical component of every control point, (C, 2).

    ``ctrl_r`` (C, 3): the control points' whitened residuals of the pre-filter's one linearization (weights all
    one then); the coordinates excluded since (weight 0) are masked here, so the same residuals serve every pass.
    """
    if ctrl_r is None:
        return None
    comp = control_components(ctrl_r, (weights.control_rows() > 0) & ~problem.block.control.fixed())
    return np.where(kept[:, [0, 2]], 0.0, comp)


def _protect(problem: Problem, weights: ObservationWeights, masks: dict[str, np.ndarray], score: np.ndarray | None,
             kept: np.ndarray) -> dict[str, np.ndarray]:
    axes = masks.get("control_axes")
    if axes is None or score is None or not axes.any():
        return masks
    return {**masks, "control_axes": protect_datum(problem, weights, axes, score, kept)}


class _Snooping:
    """The rounds of data snooping with re-admission: one exclusion per point per round; in the first round and in
    each round that finds nothing to exclude, the excluded observations that pass come back."""

    def __init__(self, problem: Problem, quality: QualitySettings, ls: AdjustmentSettings,
                 extra_factors: gtsam.NonlinearFactorGraph | AddedFactors | None, limit: float, kept: np.ndarray,
                 flagged_by: dict[str, np.ndarray], say: Callable[[str], object]) -> None:
        self.problem, self.quality, self.ls, self.extra = problem, quality, ls, extra_factors
        self.limit, self.kept, self.flagged_by, self.say = limit, kept, flagged_by, say
        self.rounds = 0
        self.history: list[int] = []  # factors excluded in each round (0: the round that found none)
        self.readmitted = 0
        self.passes = 0  # rounds that re-admitted something
        # re-admitted once: excluded again, they stay out
        self.final = {k: np.zeros(v.size, bool) for k, v in flagged_by.items()}
        self.final["control_axes"] = np.zeros((len(problem.block.control), 3), bool)

    def run(self, solution: Solution, weights: ObservationWeights) -> tuple[Solution, ObservationWeights, Quality]:
        """Rounds from ``solution`` until none excludes or re-admits anything (or the rounds run out); the
        solution, its weights and its quality."""
        problem, quality, kept = self.problem, self.quality, self.kept
        fixed = problem.block.control.fixed()
        while True:
            q = observation_quality(problem, solution)
            if self.rounds >= quality.max_snooping_rounds:
                return solution, weights, q
            limit = self.limit * (solution.sigma0 if quality.use_posterior_sigma0 else 1.0)
            masks = snooping_candidates(problem, q, limit, kept)
            score = None if q.control is None else control_components(q.control.standardised,
                                                                       q.control.active_rows & ~fixed)
            masks = _protect(problem, weights, masks, score, kept)
            n_new = int(sum(m.sum() for k, m in masks.items() if k != "control_axes"))
            if "control_axes" in masks:
                n_new += int(masks["control_axes"][:, [0, 2]].sum())
            back = None
            if self.passes < quality.readmission_passes and (not self.history or n_new == 0):
                back = readmit(problem, solution.state, q, weights, limit, self.final, self._busy(masks))
                back = back if back.count() else None
            self.history.append(n_new)
            if n_new == 0 and back is None:
                return solution, weights, q
            # this round's quality (its factored system) is not needed past here: freed before the next
            # adjustment and quality are formed (1 GiB on the huge block); the solution's linearization starts
            # the next adjustment, only the rows whose weight or point changed evaluated anew
            del q
            start_lin = solution.take_linearization()
            start = solution.state
            if n_new:
                self.rounds += 1
                weights = exclude(problem, weights, masks, self.flagged_by, stage=2)
                self.say(f"data snooping round {self.rounds}: {n_new} observations beyond |w| = {limit:.2f} excluded")
            if back is not None:
                weights, start = self._admit(weights, back), back.state
                moved = points_moved(solution.state, start)
                if start_lin is not None:
                    start_lin = None if moved is None else replace(start_lin, moved=moved)
            solution = solve(problem, self.ls, self.extra, weights=weights, start=start, check=False,
                             start_linearization=start_lin)
            del start_lin

    def _busy(self, masks: dict[str, np.ndarray]) -> np.ndarray:
        """Points with an observation excluded in this round."""
        block = self.problem.block
        busy = np.zeros(block.n_points, bool)
        busy[block.observations.point[masks["image"]]] = True
        axes = masks.get("control_axes")
        if axes is not None:
            busy[block.control.point[np.any(axes, axis=1)]] = True
        return busy

    def _admit(self, weights: ObservationWeights, back: Readmission) -> ObservationWeights:
        """Re-admit ``back``'s observations; their stage is reset."""
        self.passes += 1
        self.readmitted += back.count()
        for kind, mask in back.masks.items():
            self.final[kind] |= mask
            if kind != "control_axes":
                self.flagged_by[kind][mask] = 0
        weights = admitted(weights, back.masks)
        ctrl = self.problem.block.control
        self.flagged_by["control"][np.all((weights.control_rows() > 0) | ~ctrl.mask(), axis=1)] = 0
        self.say(f"re-admission: {back.count()} excluded observations pass against the solution")
        return weights


def detect_blunders(problem: Problem, quality: QualitySettings, settings: AdjustmentSettings | None = None,
                    progress: Callable[[str], object] | None = None,
                    extra_factors: gtsam.NonlinearFactorGraph | AddedFactors | None = None) -> tuple[Solution, BlunderRun]:
    """Robust adjustment and data snooping; returns the final LS solution and the run.

    Parameters
    ----------
    progress : callable, optional
        ``progress(message)`` after each stage and round.
    """
    settings = settings or problem.block.settings.adjustment
    # the robust pass only has to separate the blunders: fewer steps and a looser tolerance there
    coarse = replace(settings, relative_tolerance=max(settings.relative_tolerance, ROUGH_TOLERANCE),
                     max_iterations=quality.robust_max_iterations)
    weights = ObservationWeights.ones(problem)
    flagged_by = {k: np.zeros(getattr(weights, k).size, dtype=np.int8) for k in KINDS}
    kept = np.zeros((len(problem.block.control), 3), bool)
    robust_solution = None
    say = progress or (lambda msg: None)
    start = None
    if quality.robust_loss != "none":
        loss = RobustLoss(quality.robust_loss, quality.robust_threshold)
        robust_solution = solve(problem, coarse, extra_factors, weights=weights, robust=loss)
        lin = robust_solution.linearization  # least squares, before the robust reweighting
        if lin is None:
            lin = evaluate(problem, robust_solution.state, weights=weights)
        norms = factor_norms(lin)
        while True:  # the robust solution hardly feels a blunder: peel them off point by point
            norms["control"] = _control_norms(problem, lin.ctrl_r, weights, kept)
            masks = prefilter_candidates(problem, norms, quality.prefilter_sigma, weights)
            masks = _protect(problem, weights, masks, norms["control"], kept)
            if not any(m.any() for m in masks.values()):
                break
            weights = exclude(problem, weights, masks, flagged_by, stage=1)
        del lin  # (it starts the least-squares adjustment below, changed in place there)
        start = robust_solution.state
        n1 = int(sum(np.count_nonzero(v == 1) for v in flagged_by.values()))
        say(f"robust {loss.name} (k = {loss.k:g}): {n1} factors beyond {quality.prefilter_sigma:g} sigma excluded")
    limit, row_alpha, n_rows = snooping_limit(problem, quality)
    # the least-squares adjustments of snooping start near their solution and converge within two or
    # three steps; iterating on from snooping_tolerance (1e-6) to 1e-10 changes the cost by 3e-13
    # relative (tests/test_quality.py)
    ls = replace(settings, relative_tolerance=max(settings.relative_tolerance, quality.snooping_tolerance))
    first = ls if start is not None else settings  # without the robust pass it starts at the initial values
    start_lin = None if robust_solution is None else robust_solution.take_linearization()
    solution = solve(problem, first, extra_factors, weights=weights, start=start, check=robust_solution is None,
                     start_linearization=start_lin)
    del start_lin
    design = (robust_solution or solution).determinability  # analysed once, at the first solve
    loop = _Snooping(problem, quality, ls, extra_factors, limit, kept, flagged_by, say)
    solution, weights, q = loop.run(solution, weights)
    solution.determinability = design
    if kept.any():
        say(f"{int(np.any(kept, axis=1).sum())} control points beyond the critical value kept: they hold the datum")
    run = BlunderRun(weights, flagged_by, loop.rounds, robust_solution, loop.history, q, kept, limit, row_alpha, n_rows,
                     loop.readmitted)
    return solution, run


__all__ = [
    "KINDS",
    "ROUGH_TOLERANCE",
    "BlunderRun",
    "control_components",
    "critical_value",
    "datum_minimum",
    "detect_blunders",
    "exclude",
    "prefilter_candidates",
    "protect_datum",
    "snooping_candidates",
    "snooping_limit",
    "test_size",
    "tested_rows",
]
