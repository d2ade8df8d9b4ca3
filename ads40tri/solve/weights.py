"""Per-factor weights on top of the stochastic model, and the observation groups.

:class:`ObservationWeights` multiplies the whitened residual (and Jacobian)
of every factor by a factor ``s``: 1 leaves the a priori sigma, 0 excludes
the observation (a flagged blunder), ``1 / sqrt(v)`` applies a variance
factor ``v`` (variance components). Robust estimation multiplies by
``sqrt(w(e))`` on top, recomputed at every linearization.

Groups (for variance components and reports): ``image:<line>`` per CCD
line, ``gps``, ``imu``, ``control``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from ads40tri.errors import SettingsError
from ads40tri.solve.problem import Problem


@dataclass(frozen=True)
class ObservationWeights:
    """Multipliers of the whitened residuals: ``image`` (N,), ``gps`` and ``imu`` (K,), ``control`` (C,).

    ``control_axes`` (C, 3), optional: 0 for a coordinate of a control point
    excluded on its own (its horizontal or its vertical component), else 1;
    None: every observed coordinate takes part.
    """

    image: np.ndarray
    gps: np.ndarray
    imu: np.ndarray
    control: np.ndarray
    control_axes: np.ndarray | None = None

    @classmethod
    def ones(cls, problem: Problem) -> ObservationWeights:
        """Weights that leave the stochastic model as it is."""
        return cls(np.ones(len(problem.block.observations)), np.ones(problem.n_fixes), np.ones(problem.n_fixes),
                   np.ones(len(problem.block.control)))

    def excluded(self) -> dict[str, np.ndarray]:
        """Boolean masks of the excluded factors per kind."""
        return {k: getattr(self, k) == 0 for k in ("image", "gps", "imu", "control")}

    def control_rows(self) -> np.ndarray:
        """The multipliers of the control coordinates, (C, 3): the point's weight times its axis weight."""
        axes = np.ones((self.control.size, 3)) if self.control_axes is None else self.control_axes
        return self.control[:, None] * axes

    def control_whole(self) -> np.ndarray:
        """Control points that take part with every coordinate, (C,) boolean."""
        return np.all(self.control_rows() > 0, axis=1)

    def without_control_axes(self, mask: npt.ArrayLike) -> ObservationWeights:
        """A copy with the control coordinates selected by the boolean (C, 3) ``mask`` excluded."""
        axes = np.ones((self.control.size, 3)) if self.control_axes is None else self.control_axes.copy()
        axes[np.asarray(mask, dtype=bool)] = 0.0
        return replace(self, control_axes=axes)

    def without(self, **masks: npt.ArrayLike) -> ObservationWeights:
        """A copy with the factors selected by boolean ``masks`` (per kind) excluded."""
        out = {}
        for kind, mask in masks.items():
            w = getattr(self, kind).copy()
            w[np.asarray(mask, dtype=bool)] = 0.0
            out[kind] = w
        return replace(self, **out)

    def scaled(self, **factors: npt.ArrayLike) -> ObservationWeights:
        """A copy with the given kinds multiplied by arrays or scalars (excluded stay excluded)."""
        return replace(self, **{k: getattr(self, k) * np.asarray(v, dtype=float) for k, v in factors.items()})


def group_names(problem: Problem) -> list[str]:
    """The observation groups of a problem, in a fixed order."""
    names = [f"image:{n}" for n in _line_names(problem)]
    sw = problem.switches
    if sw.use_gps:
        names.append("gps")
    if sw.use_imu:
        names.append("imu")
    if np.any(problem.block.control.kind != "check"):
        names.append("control")
    return names


def _line_names(problem: Problem) -> tuple[str, ...]:
    """The CCD line names of the block's cameras (a name that several cameras share once), in order."""
    return tuple(dict.fromkeys(ln for _, ln in problem.block.all_line_names()))


def group_masks(problem: Problem, name: str) -> dict[str, np.ndarray]:
    """Boolean masks per factor kind of the observations in group ``name``.

    Names: ``image``, ``image:<line>``, ``image@<strip>``,
    ``image:<line>@<strip>``, ``gps``, ``gps@<strip>``, ``imu``,
    ``imu@<strip>`` and ``control`` (the default groups are those of
    :func:`group_names`; the others let a user define groups per strip).
    """
    block = problem.block
    base, _, strip = name.partition("@")
    kind, _, line = base.partition(":")
    valid = ", ".join(group_names(problem)) + " (and kind@strip, image:line@strip)"
    sw = problem.switches
    known = {"image": True, "gps": sw.use_gps, "imu": sw.use_imu,
             "control": bool(np.any(block.control.kind != "check"))}
    if not known.get(kind) or (line and kind != "image") or (line and line not in _line_names(problem)) \
            or (strip and (strip not in block.strip_names or kind == "control")):
        raise SettingsError(f"unknown observation group {name!r}; valid: {valid}")
    masks = {"image": np.zeros(len(block.observations), bool), "gps": np.zeros(problem.n_fixes, bool),
             "imu": np.zeros(problem.n_fixes, bool), "control": np.zeros(len(block.control), bool)}
    if kind == "image":
        sel = np.ones(len(block.observations), bool)
        if line:
            sel &= block.observation_line_names() == line  # the line of that name of every camera
        if strip:
            sel &= block.observations.strip == block.strip_names.index(strip)
        masks["image"] = sel
    elif kind == "control":
        masks["control"] = block.control.kind != "check"
    else:
        masks[kind] = problem.fix_strip == block.strip_names.index(strip) if strip else np.ones(problem.n_fixes, bool)
    return masks


def check_disjoint(problem: Problem, names: Iterable[str]) -> None:
    """Raise :class:`SettingsError` if two groups share an observation."""
    seen: dict[str, tuple[np.ndarray, str]] = {}
    for name in names:
        for kind, mask in group_masks(problem, name).items():
            prev = seen.get(kind)
            if prev is not None and np.any(prev[0] & mask):
                raise SettingsError(f"observation groups {prev[1]!r} and {name!r} overlap; each observation "
                                    "may belong to one group only")
            seen[kind] = (mask if prev is None else prev[0] | mask, name if prev is None else prev[1])


__all__ = ["ObservationWeights", "check_disjoint", "group_masks", "group_names"]
