"""Blunder detection: robust estimation, then data snooping (CAP-A's way).

1. A robust adjustment (an M-estimator, IRLS) from the GPS/IMU start, so
   that gross errors hardly move the solution; factors whose whitened
   residual norm then exceeds ``prefilter_sigma`` are excluded.
2. Data snooping on the least-squares solution: standardised residuals
   ``w = v / sqrt(r)`` (see :mod:`ads40tri.quality.reliability`) beyond the critical
   value of the two-sided test of size ``alpha`` are excluded, in rounds:
   largest |w| first, at most one factor per point and one GPS/IMU factor
   per fix in a round, so that one blunder does not drag the other rays of
   its point out with it.
3. A final least-squares adjustment without the flagged observations.

A point left with fewer than two rays loses them all (it cannot be
determined) and is reported; it is held out of the adjustment.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from ads40tri.quality.reliability import Quality, observation_quality
from ads40tri.settings import AdjustmentSettings, QualitySettings
from ads40tri.solve.lm import Solution, solve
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

    def flagged(self, kind: str) -> np.ndarray:
        """Boolean mask of the flagged factors of one kind."""
        return self.flagged_by[kind] > 0

    def count(self) -> int:
        """Number of flagged factors."""
        return int(sum(np.count_nonzero(v) for v in self.flagged_by.values()))


def critical_value(alpha: float) -> float:
    """Critical value of the two-sided standard-normal test of size ``alpha``."""
    from scipy import stats  # imported here: scipy.stats takes 0.4 s to import
    return float(stats.norm.ppf(1.0 - alpha / 2.0))


def exclude(problem: Problem, weights: ObservationWeights, masks: dict[str, np.ndarray],
            flagged_by: dict[str, np.ndarray], stage: int) -> ObservationWeights:
    """Exclude the masked factors; points left with fewer than two rays lose them all."""
    for kind, mask in masks.items():
        new = mask & (getattr(weights, kind) > 0)
        flagged_by[kind][new] = stage
    weights = weights.without(**masks)
    obs = problem.block.observations
    ctrl = problem.block.control
    active = weights.image > 0
    rays = np.bincount(obs.point[active], minlength=problem.block.n_points)
    held = np.zeros(problem.block.n_points, bool)
    held[ctrl.point[(ctrl.kind == "full") & (weights.control > 0)]] = True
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


def snooping_candidates(problem: Problem, q: Quality, limit: float) -> dict[str, np.ndarray]:
    """The factors to exclude in one round: the largest |w| beyond ``limit`` first, then
    every further one that shares no point with one already taken (a blunder inflates
    the residuals of its point's other rays; the fixes are held by hundreds of
    observations and GPS/IMU, so its effect through them is small); a GPS or IMU fix
    only if no other factor of that fix was taken."""
    kinds: list[str] = []
    scores: list[np.ndarray] = []
    index: list[np.ndarray] = []
    for kind in KINDS:
        rq = getattr(q, kind)
        if rq is None:
            continue
        w = np.abs(rq.standardised)
        score = np.where(rq.active & np.any(np.isfinite(w), axis=1), np.nanmax(np.nan_to_num(w, nan=0.0), axis=1), 0.0)
        cand = np.nonzero(score > limit)[0]
        kinds += [kind] * cand.size
        scores.append(score[cand])
        index.append(cand)
    masks = {k: np.zeros(getattr(q, k).weight.size, bool) for k in KINDS if getattr(q, k) is not None}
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
        elif kind == "control":
            point, fixes = int(ctrl.point[i]), set()
        else:
            point, fixes = None, {i}
        if (point is not None and point in used_points) or (point is None and fixes & used_fixes):
            continue
        masks[kind][i] = True
        if point is not None:
            used_points.add(point)
        else:
            used_fixes |= fixes
    return masks


def prefilter_candidates(problem: Problem, norms: dict[str, np.ndarray | None], limit: float,
                         weights: ObservationWeights) -> dict[str, np.ndarray]:
    """Active factors beyond ``limit`` sigmas after the robust pass: the worst of each point, of
    each strip's GPS and IMU fixes and of the control points (the next, if still beyond, in the
    next pass)."""
    groups = {"image": problem.block.observations.point, "gps": problem.fix_strip, "imu": problem.fix_strip,
              "control": np.zeros(len(problem.block.control), int)}
    return {k: _worst_per_group(np.where(getattr(weights, k) > 0, v, 0.0), groups[k], limit)
            for k, v in norms.items() if v is not None}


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
    robust_solution = None
    say = progress or (lambda msg: None)
    start = None
    if quality.robust_loss != "none":
        loss = RobustLoss(quality.robust_loss, quality.robust_threshold)
        robust_solution = solve(problem, coarse, extra_factors, weights=weights, robust=loss)
        lin = evaluate(problem, robust_solution.state, weights=weights)
        norms = factor_norms(lin)
        while True:  # the robust solution hardly feels a blunder: peel them off point by point
            masks = prefilter_candidates(problem, norms, quality.prefilter_sigma, weights)
            if not any(m.any() for m in masks.values()):
                break
            weights = exclude(problem, weights, masks, flagged_by, stage=1)
        start = robust_solution.state
        n1 = int(sum(np.count_nonzero(v == 1) for v in flagged_by.values()))
        say(f"robust {loss.name} (k = {loss.k:g}): {n1} factors beyond {quality.prefilter_sigma:g} sigma excluded")
    limit = critical_value(quality.alpha)
    # the least-squares adjustments of snooping start near their solution and converge within two or
    # three steps; iterating on from snooping_tolerance (1e-6) to 1e-10 changes the cost by 3e-13
    # relative (tests/test_quality.py)
    ls = replace(settings, relative_tolerance=max(settings.relative_tolerance, quality.snooping_tolerance))
    rounds = 0
    history: list[int] = []
    q: Quality | None = None
    first = ls if start is not None else settings  # without the robust pass it starts at the initial values
    solution = solve(problem, first, extra_factors, weights=weights, start=start, check=robust_solution is None)
    design = (robust_solution or solution).determinability  # analysed once, at the first solve
    for rounds in range(1, quality.max_snooping_rounds + 1):
        q = observation_quality(problem, solution)
        scale = solution.sigma0 if quality.use_posterior_sigma0 else 1.0
        masks = snooping_candidates(problem, q, limit * scale)
        n_new = int(sum(m.sum() for m in masks.values()))
        history.append(n_new)
        if n_new == 0:
            rounds -= 1
            break
        weights = exclude(problem, weights, masks, flagged_by, stage=2)
        say(f"data snooping round {rounds}: {n_new} observations beyond |w| = {limit * scale:.2f} excluded")
        solution = solve(problem, ls, extra_factors, weights=weights, start=solution.state, check=False)
        q = None
    solution.determinability = design
    run = BlunderRun(weights, flagged_by, rounds, robust_solution, history, q)
    return solution, run


__all__ = [
    "KINDS",
    "ROUGH_TOLERANCE",
    "BlunderRun",
    "critical_value",
    "detect_blunders",
    "exclude",
    "prefilter_candidates",
    "snooping_candidates",
]
