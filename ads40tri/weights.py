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

from dataclasses import dataclass, replace

import numpy as np

from .errors import SettingsError


@dataclass(frozen=True)
class ObservationWeights:
    """Multipliers of the whitened residuals: ``image`` (N,), ``gps`` and ``imu`` (K,), ``control`` (C,)."""

    image: np.ndarray
    gps: np.ndarray
    imu: np.ndarray
    control: np.ndarray

    @classmethod
    def ones(cls, problem) -> "ObservationWeights":
        """Weights that leave the stochastic model as it is."""
        return cls(np.ones(len(problem.block.observations)), np.ones(problem.n_fixes), np.ones(problem.n_fixes),
                   np.ones(len(problem.block.control)))

    def excluded(self) -> dict:
        """Boolean masks of the excluded factors per kind."""
        return {k: getattr(self, k) == 0 for k in ("image", "gps", "imu", "control")}

    def without(self, **masks) -> "ObservationWeights":
        """A copy with the factors selected by boolean ``masks`` (per kind) excluded."""
        out = {}
        for kind, mask in masks.items():
            w = getattr(self, kind).copy()
            w[np.asarray(mask, dtype=bool)] = 0.0
            out[kind] = w
        return replace(self, **out)

    def scaled(self, **factors) -> "ObservationWeights":
        """A copy with the given kinds multiplied by arrays or scalars (excluded stay excluded)."""
        return replace(self, **{k: getattr(self, k) * np.asarray(v, dtype=float) for k, v in factors.items()})


def group_names(problem) -> list[str]:
    """The observation groups of a problem, in a fixed order."""
    names = [f"image:{n}" for n in problem.block.camera.line_names]
    sw = problem.switches
    if sw.use_gps:
        names.append("gps")
    if sw.use_imu:
        names.append("imu")
    if np.any(problem.block.control.kind != "check"):
        names.append("control")
    return names


def group_masks(problem, name: str) -> dict:
    """Boolean masks per factor kind of the observations in group ``name``."""
    valid = group_names(problem)
    if name not in valid:
        raise SettingsError(f"unknown observation group {name!r}; valid: {', '.join(valid)}")
    masks = {"image": np.zeros(len(problem.block.observations), bool), "gps": np.zeros(problem.n_fixes, bool),
             "imu": np.zeros(problem.n_fixes, bool), "control": np.zeros(len(problem.block.control), bool)}
    if name.startswith("image:"):
        line = problem.block.camera.line_names.index(name.split(":", 1)[1])
        masks["image"] = problem.block.observations.line == line
    elif name == "control":
        masks["control"] = problem.block.control.kind != "check"
    else:
        masks[name] = np.ones(problem.n_fixes, bool)
    return masks
