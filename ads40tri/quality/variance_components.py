"""Variance component estimation (Förstner's iterative estimator).

For every group ``g`` (``image:<line>``, ``gps``, ``imu``, ``control``) the
variance factor is ``sum_g (s v)^2 / r_g`` with ``s v`` the weighted
whitened residuals and ``r_g`` the sum of the group's redundancy numbers.
The groups' weights are divided by the factor and the block adjusted again
until every factor is 1 within the tolerance; the product of the factors
is the estimate (true variance / a priori variance), with standard error
about ``factor * sqrt(2 / r_g)``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ads40tri.errors import SettingsError
from ads40tri.quality.reliability import Quality, observation_quality
from ads40tri.settings import AdjustmentSettings, QualitySettings
from ads40tri.solve.lm import Solution, solve
from ads40tri.solve.problem import Problem
from ads40tri.solve.weights import ObservationWeights, check_disjoint, group_masks, group_names

if TYPE_CHECKING:
    import gtsam

    from ads40tri.solve.added_factors import AddedFactors

MIN_GROUP_REDUNDANCY = 1.0  # a group asked for by name needs at least this much redundancy
AUTO_GROUP_REDUNDANCY = 10.0  # with no groups named, groups below this are left at factor 1 (and reported)


@dataclass
class VarianceComponents:
    """Estimated variance factors per group.

    Attributes
    ----------
    groups : list of str
        Group names.
    factors : numpy.ndarray
        Estimated variance / a priori variance (the sigma factor is its square root).
    redundancy : numpy.ndarray
        Group redundancies at the last iteration.
    iterations : int
        Adjustments run.
    converged : bool
        Every factor changed by less than the tolerance in the last iteration.
    """

    groups: list[str]
    factors: np.ndarray
    redundancy: np.ndarray
    iterations: int
    converged: bool
    skipped: dict[str, float] | None = None  # groups not estimated for too little redundancy -> their redundancy
    frozen_factors: dict[str, float] | None = None  # of those, the factor they were left at (1 if never estimated)

    @property
    def std_errors(self) -> np.ndarray:
        """Approximate standard errors of the factors, ``factor * sqrt(2 / r)``."""
        return self.factors * np.sqrt(2.0 / self.redundancy)

    def as_dict(self) -> dict[str, dict[str, object]]:
        """Per group: variance factor, sigma factor, standard error, redundancy (skipped: not estimated)."""
        out: dict[str, dict[str, object]] = {
            g: {"variance_factor": float(f), "sigma_factor": float(np.sqrt(f)), "std_error": float(e),
                "redundancy": float(r), "estimated": True}
            for g, f, e, r in zip(self.groups, self.factors, self.std_errors, self.redundancy)}
        for g, r in (self.skipped or {}).items():
            f = (self.frozen_factors or {}).get(g, 1.0)
            out[g] = {"variance_factor": f, "sigma_factor": float(np.sqrt(f)), "std_error": None,
                      "redundancy": float(r), "estimated": False}
        out["_meta"] = {"iterations": self.iterations, "converged": self.converged}
        return out


def _group_statistics(problem: Problem, q: Quality, masks: dict[str, np.ndarray]) -> tuple[float, float]:
    """Weighted sum of squares and redundancy of one group."""
    omega, red = 0.0, 0.0
    for kind, mask in masks.items():
        rq = getattr(q, kind)
        if rq is None or not mask.any():
            continue
        sel = mask & rq.active
        v = rq.residual[sel] * rq.weight[sel, None]
        r = rq.redundancy[sel]
        ok = np.isfinite(r)
        omega += float(np.sum(np.where(ok, v, 0.0) ** 2))
        red += float(np.nansum(r))
    return omega, red


def _weights_with(base: ObservationWeights, all_masks: list[dict[str, np.ndarray]],
                  factors: np.ndarray) -> ObservationWeights:
    scale = {k: np.ones(getattr(base, k).size) for k in ("image", "gps", "imu", "control")}
    for masks, f in zip(all_masks, factors):
        for kind, mask in masks.items():
            scale[kind][mask] /= np.sqrt(f)
    return base.scaled(**scale)


def validate_groups(problem: Problem, groups: Iterable[str]) -> list[str]:
    """The groups to estimate (all if empty); unknown names raise :class:`SettingsError`."""
    names = list(groups) if groups else group_names(problem)
    check_disjoint(problem, names)  # also raises for unknown names, listing the valid ones
    return names


def estimate(problem: Problem, solution: Solution, quality: QualitySettings,
             settings: AdjustmentSettings | None = None, progress: Callable[[str], object] | None = None,
             extra_factors: gtsam.NonlinearFactorGraph | AddedFactors | None = None) -> tuple[Solution, VarianceComponents]:
    """Iterate variance factors from ``solution`` (its weights are the base, e.g. flagged blunders).

    With no groups named, groups with less than ``AUTO_GROUP_REDUNDANCY``
    are not estimated, and a group whose redundancy falls below it while
    iterating keeps the factor it had (both reported as not estimated).
    Named groups must keep at least ``MIN_GROUP_REDUNDANCY``.
    """
    settings = settings or problem.block.settings.adjustment
    groups = validate_groups(problem, quality.vce_groups)
    base = solution.weights or ObservationWeights.ones(problem)
    design = solution.determinability
    skipped: dict[str, float] = {}
    if not quality.vce_groups:  # all groups: leave out those too weak to estimate
        q = observation_quality(problem, solution)
        reds = [_group_statistics(problem, q, group_masks(problem, g))[1] for g in groups]
        skipped = {g: r for g, r in zip(groups, reds) if r < AUTO_GROUP_REDUNDANCY}
        groups = [g for g in groups if g not in skipped]
    all_masks = [group_masks(problem, g) for g in groups]
    factors = np.ones(len(groups))
    red = np.zeros(len(groups))
    frozen = np.zeros(len(groups), bool)
    converged = False
    it = 0
    for it in range(1, quality.vce_max_iterations + 1):
        q = observation_quality(problem, solution)
        stats = [_group_statistics(problem, q, m) for m in all_masks]
        red = np.array([r for _, r in stats])
        low = np.nonzero(red < MIN_GROUP_REDUNDANCY)[0]
        if quality.vce_groups and low.size:
            g = groups[low[0]]
            raise SettingsError(f"variance component of group {g!r} cannot be estimated: its redundancy is "
                                f"{red[low[0]]:.3g} (needs at least {MIN_GROUP_REDUNDANCY:g})")
        if not quality.vce_groups:  # a group whose weight grew until it lost its redundancy: keep its factor
            frozen |= red < AUTO_GROUP_REDUNDANCY
        step = np.where(frozen, 1.0, np.array([o / max(r, 1e-12) for o, r in stats]))
        factors = factors * step
        if progress is not None:
            sigmas = ", ".join(f"{g} {np.sqrt(f):.3f}" for g, f in zip(groups, factors))
            progress(f"variance components, iteration {it}: {sigmas}")
        if np.all(np.abs(step - 1.0) < quality.vce_tolerance):
            converged = True
            break
        solution = solve(problem, settings, extra_factors, weights=_weights_with(base, all_masks, factors),
                         start=solution.state, check=False)
    for g, r in zip(np.array(groups)[frozen], red[frozen]):
        skipped[str(g)] = float(r)
    solution.determinability = design
    keep = ~frozen
    return solution, VarianceComponents(list(np.array(groups)[keep]), factors[keep], red[keep], it, converged, skipped,
                                        {str(g): float(f) for g, f in zip(np.array(groups)[frozen], factors[frozen])})


__all__ = ["AUTO_GROUP_REDUNDANCY", "MIN_GROUP_REDUNDANCY", "VarianceComponents", "estimate", "validate_groups"]
