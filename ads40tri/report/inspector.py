"""Interactive inspection of flagged observations, for Jupyter (CAP-A's interactive error analysis).

:class:`Inspector` lists the flagged observations of an adjustment worst
first (optionally also the active ones with a large standardised residual),
shows each with its neighbours (the other rays of the same point, or the
neighbouring fixes), records decisions on a copy of the weights and adjusts
again::

    insp = Inspector(results, suspect_w=2.5)
    insp                      # the table of items (HTML in Jupyter)
    insp.show(0)              # the worst one and the other rays of its point
    insp.keep(3)              # reinstate (weight 1)
    insp.drop(5)              # exclude (weight 0)
    insp.reweight(6, 2.0)     # sigma times 2 (weight 1/2)
    new = insp.readjust()     # ads40tri.adjust with these weights

Weights are the multipliers of :class:`ads40tri.ObservationWeights`: the
whitened residual of a factor is multiplied by its weight ``s``, so
``reweight(i, sigma_factor)`` sets ``s = 1 / sigma_factor`` (the a priori
sigma multiplied by ``sigma_factor``), ``drop`` sets 0, ``keep`` sets 1.
"""

from __future__ import annotations

import html
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, SupportsFloat, TypeAlias

import numpy as np

from ads40tri.errors import InputError, SettingsError
from ads40tri.solve.weights import ObservationWeights

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure, SubFigure

    from ads40tri.quality.reliability import Quality
    from ads40tri.report.results import Results
    from ads40tri.settings import QualitySettings

KINDS = ("image", "gps", "imu", "control")
STAGES = {1: "robust", 2: "snooping", 3: "too few rays"}  # BlunderRun.flagged_by codes
UNITS = {"image": "px", "gps": "m", "imu": "deg", "control": "m"}


@dataclass(frozen=True)
class Item:
    """One observation under inspection.

    Attributes
    ----------
    kind : str
        ``image``, ``gps``, ``imu`` or ``control``.
    index : int
        Index of the factor within its kind (image observation, fix, control point).
    label : str
        What it is, e.g. ``"P00028 S2/N"`` or ``"fix 0 of strip S2"``.
    w : float
        Largest |standardised residual| (prediction test if excluded).
    size : float
        Estimated blunder, in ``unit`` (px, m or deg).
    unit : str
        Unit of ``size``.
    stage : str
        Why it is listed: robust, snooping, too few rays, dropped, suspect.
    excluded : bool
        Whether it is excluded (weight 0) in the current results.
    """

    kind: str
    index: int
    label: str
    w: float
    size: float
    unit: str
    stage: str
    excluded: bool


def _table_html(header: Sequence[object], rows: Iterable[Sequence[object]]) -> str:
    e = html.escape
    head = "".join(f"<th>{e(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _table_text(header: Sequence[object], rows: Sequence[Sequence[object]]) -> str:
    cols = list(zip(header, *rows))
    widths = [max(len(str(c)) for c in col) for col in cols]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip() for r in [header, *rows]]
    return "\n".join(lines)


Cell: TypeAlias = "SupportsFloat | str"
"""A value shown in a table: a number (bools and integers included) or text."""


def _fmt(v: Cell, fmt: str = ".3f") -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(v)
    try:
        x = float(v)
        return format(x, fmt) if np.isfinite(x) else "n/a"
    except (TypeError, ValueError):
        return str(v)


@dataclass(repr=False)
class ObservationView:
    """What :meth:`Inspector.show` returns: the observation and its neighbours.

    ``observation`` is a dict (residual, w, estimated size, weight, ...);
    ``neighbours`` a list of dicts, one per neighbouring observation (the
    other rays of the same point, or the neighbouring fixes). Shown as
    tables in Jupyter (``_repr_html_``) and by ``print``.
    """

    title: str
    observation: dict[str, Cell]
    neighbours: list[dict[str, Cell]] = field(default_factory=list)

    def as_dict(self) -> dict[str, object]:
        """The observation and its neighbours as plain Python data (floats, ints, bools, str)."""
        plain = lambda d: {k: v.item() if isinstance(v, np.generic) else v for k, v in d.items()}  # noqa: E731
        return {"title": self.title, "observation": plain(self.observation),
                "neighbours": [plain(n) for n in self.neighbours]}

    def _rows(self) -> tuple[list[list[str]], list[str], list[list[str]]]:
        obs = [[k, _fmt(v)] for k, v in self.observation.items()]
        keys = list(dict.fromkeys(k for n in self.neighbours for k in n))
        return obs, keys, [[_fmt(n[k]) if k in n else "" for k in keys] for n in self.neighbours]

    def _repr_html_(self) -> str:
        obs, keys, rows = self._rows()
        out = f"<h4>{html.escape(self.title)}</h4>" + _table_html(["field", "value"], obs)
        return out + (f"<p>neighbours</p>{_table_html(keys, rows)}" if rows else "<p>no neighbours</p>")

    def __repr__(self) -> str:
        return str(self)

    def __str__(self) -> str:
        obs, keys, rows = self._rows()
        out = f"{self.title}\n{_table_text(['field', 'value'], obs)}"
        return out + (f"\n\nneighbours\n{_table_text(keys, rows)}" if rows else "\n\nno neighbours")


def base_weights(results: Results) -> ObservationWeights:
    """A copy of the 0/1 (or user) weights of an adjustment, without variance factors.

    The blunder detection's weights if it ran; else the weights the
    adjustment was given (reduced to 0/1 if variance components scaled
    them, since a new adjustment estimates those again); else all 1.
    """
    if results.blunders is not None:
        w = results.blunders.weights
    elif results.solution.weights is not None:
        w = results.solution.weights
        if results.variance_components is not None:
            w = ObservationWeights(*[(getattr(w, k) > 0).astype(float) for k in KINDS])
    else:
        w = ObservationWeights.ones(results.problem)
    return ObservationWeights(*[np.array(getattr(w, k), dtype=float, copy=True) for k in KINDS])


class Inspector:
    """Flagged observations of an adjustment, worst first, with decisions and a new adjustment.

    Parameters
    ----------
    results : ads40tri.Results
        The adjustment (the Python object).
    suspect_w : float, optional
        Also list the active observations whose largest |w| reaches this.
    quality : ads40tri.QualitySettings, optional
        For :meth:`readjust` (default: the results' own); blunder detection
        does not run when weights are given, variance components do if set.
    """

    def __init__(self, results: Results, suspect_w: float | None = None,
                 quality: QualitySettings | None = None) -> None:
        self.results = results
        self.suspect_w = suspect_w
        self.quality = quality if quality is not None else results.quality_settings
        self.weights = base_weights(results)
        self.decisions: dict[tuple[str, int], tuple[str, float]] = {}  # (kind, index) -> (action, weight)
        self._stages = self._stages_of(results)
        self._items = self._collect()

    @staticmethod
    def _stages_of(results: Results) -> dict[tuple[str, int], str]:
        run = results.blunders
        if run is None:
            return {}
        return {(k, int(i)): STAGES.get(int(run.flagged_by[k][i]), "") for k in KINDS
                for i in np.nonzero(run.flagged_by[k])[0]}

    # ---- the list ---------------------------------------------------------------------------
    def _sigmas(self, kind: str) -> np.ndarray:
        """A priori sigmas (n, d) of the factors of a kind, in the unit of :data:`UNITS`."""
        block = self.results.problem.block
        if kind == "image":
            return np.repeat(block.observations.sigma_px[:, None], 2, axis=1)
        if kind == "control":
            return np.where(block.control.mask(), block.control.sigma_m, np.nan)
        prob = self.results.problem  # the fixes' own sigmas (per epoch when the trajectories give them)
        return prob.gps_sigma_m() if kind == "gps" else prob.imu_sigma_deg()

    def _label(self, kind: str, i: int) -> str:
        prob = self.results.problem
        block = prob.block
        if kind == "image":
            obs = block.observations
            line = block.strip_camera(int(obs.strip[i])).line_names[obs.line[i]]
            return f"{block.point_ids[obs.point[i]]} {block.strip_names[obs.strip[i]]}/{line}"
        if kind == "control":
            return f"control {block.point_ids[block.control.point[i]]} ({block.control.kind[i]})"
        return f"{kind.upper()} fix {int(prob.fix_local[i])} of strip {block.strip_names[prob.fix_strip[i]]}"

    def _stage(self, kind: str, i: int, excluded: bool) -> str:
        action = self.decisions.get((kind, i), (None,))[0]
        if excluded and action in ("drop", "too few rays"):
            return "dropped" if action == "drop" else action
        if excluded:
            return self._stages.get((kind, i), "excluded")
        return action if action in ("keep", "reweight") else "suspect"

    def _kind_items(self, kind: str, q: Quality) -> list[Item]:
        rq = getattr(q, kind)
        if rq is None:
            return []
        w = np.nanmax(np.nan_to_num(np.abs(rq.standardised), nan=-np.inf), axis=1)
        size = np.sqrt(np.nansum((rq.blunder_estimate * self._sigmas(kind)) ** 2, axis=1))
        excluded = self.results.flagged(kind)
        listed = excluded.copy()
        if self.suspect_w is not None:
            listed |= rq.active & (w >= self.suspect_w)
        listed[[i for (k, i) in self.decisions if k == kind]] = True
        return [Item(kind, int(i), self._label(kind, int(i)), float(w[i]) if np.isfinite(w[i]) else float("nan"),
                     float(size[i]), UNITS[kind], self._stage(kind, int(i), bool(excluded[i])), bool(excluded[i]))
                for i in np.nonzero(listed)[0]]

    def _collect(self) -> list[Item]:
        q = self.results.observation_quality()
        items = [it for kind in KINDS for it in self._kind_items(kind, q)]
        return sorted(items, key=lambda it: -it.w if np.isfinite(it.w) else np.inf)

    def items(self) -> list[Item]:
        """The observations under inspection, worst |w| first (:class:`Item`)."""
        return list(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self) -> Iterator[Item]:
        return iter(self._items)

    def __getitem__(self, i: int) -> Item:
        return self._items[i]

    # ---- one observation --------------------------------------------------------------------
    def _values(self, kind: str, i: int) -> dict[str, float]:
        """Residual (in the kind's unit), w, estimated size and weight of one factor."""
        rq = getattr(self.results.observation_quality(), kind)
        sig = self._sigmas(kind)[i]
        v = rq.residual[i] * sig
        w = rq.standardised[i]
        comps = ("x", "y") if kind == "image" else ("x", "y", "z")
        out = {f"v{c} ({UNITS[kind]})": v[a] for a, c in enumerate(comps)}
        out.update({f"w_{c}": w[a] for a, c in enumerate(comps)})
        out["weight"] = float(getattr(self.weights, kind)[i])
        return out

    def _image_neighbours(self, point: int, skip: int | None) -> list[dict[str, Cell]]:
        block = self.results.problem.block
        obs = block.observations
        rows: list[dict[str, Cell]] = []
        for j in np.nonzero(obs.point == point)[0]:
            if j == skip:
                continue
            rows.append({"ray": self._label("image", int(j)), "row": obs.row[j], "col": obs.col[j],
                         **self._values("image", int(j)), "excluded": bool(self.results.flagged("image")[j])})
        return rows

    def _fix_neighbours(self, kind: str, k: int) -> list[dict[str, Cell]]:
        prob = self.results.problem
        rows: list[dict[str, Cell]] = []
        for other in (k - 1, k + 1):
            if 0 <= other < prob.n_fixes and prob.fix_strip[other] == prob.fix_strip[k]:
                rows.append({"factor": self._label(kind, other), **self._values(kind, other)})
        twin = "imu" if kind == "gps" else "gps"
        if getattr(self.results.observation_quality(), twin) is not None:
            rows.append({"factor": self._label(twin, k), **self._values(twin, k)})
        return rows

    def show(self, i: int) -> ObservationView:
        """Item ``i``: its residual, w, estimated size, weight, and its neighbours.

        Image and control items list the other rays of the same point with
        their residuals (pixels); GPS and IMU items the same kind at the
        neighbouring fixes of the strip and the other kind at the same fix.
        """
        it = self._items[i]
        obs: dict[str, Cell] = {"kind": it.kind, "stage": it.stage, **self._values(it.kind, it.index),
                                "|w| max": it.w, f"estimated size ({it.unit})": it.size, "excluded": it.excluded}
        block = self.results.problem.block
        if it.kind == "image":
            nb = self._image_neighbours(int(block.observations.point[it.index]), it.index)
        elif it.kind == "control":
            nb = self._image_neighbours(int(block.control.point[it.index]), None)
        else:
            nb = self._fix_neighbours(it.kind, it.index)
        return ObservationView(f"#{i}: {it.label}", obs, nb)

    def figure(self, i: int, ax: Axes | None = None) -> Figure | SubFigure:
        """Residual vectors (pixels) of every ray of item ``i``'s point, or |w| of the strip's fixes.

        Returns the matplotlib Figure (``ax``: Axes to draw into; then its Figure, or SubFigure).
        """
        from matplotlib.figure import Figure

        fig = ax.figure if ax is not None else Figure(figsize=(5.5, 4.5), layout="constrained")
        ax = ax if ax is not None else fig.subplots()
        it = self._items[i]
        if it.kind in ("image", "control"):
            self._draw_rays(ax, it)
        else:
            self._draw_fixes(ax, it)
        ax.set_title(f"#{i}: {it.label}, |w| {it.w:.2f}")
        return fig

    def _draw_rays(self, ax: Axes, it: Item) -> None:
        block = self.results.problem.block
        point = block.observations.point[it.index] if it.kind == "image" else block.control.point[it.index]
        res = self.results.image_residuals_px()
        flagged = self.results.flagged("image")
        for j in np.nonzero(block.observations.point == point)[0]:
            colour = "red" if (it.kind == "image" and j == it.index) else ("orange" if flagged[j] else "tab:blue")
            ax.annotate("", xy=(res[j, 1], res[j, 0]), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": colour})
            ax.plot([res[j, 1]], [res[j, 0]], ".", color=colour)
            ax.text(res[j, 1], res[j, 0], " " + self._label("image", int(j)).split(" ", 1)[1], fontsize="small")
        ax.axhline(0, color="0.7", lw=0.5)
        ax.axvline(0, color="0.7", lw=0.5)
        ax.set(xlabel="vy across (px)", ylabel="vx along (px)")

    def _draw_fixes(self, ax: Axes, it: Item) -> None:
        prob = self.results.problem
        rq = getattr(self.results.observation_quality(), it.kind)
        sel = np.nonzero(prob.fix_strip == prob.fix_strip[it.index])[0]
        for a, c in enumerate("xyz"):
            ax.plot(prob.fix_time_s[sel], rq.standardised[sel, a], "o-", ms=4, label=f"w_{c}")
        ax.axvline(prob.fix_time_s[it.index], color="red", lw=1.0)
        ax.set(xlabel="time (s)", ylabel=f"{it.kind} standardised residual")
        ax.legend(fontsize="small")

    # ---- decisions --------------------------------------------------------------------------
    def _set(self, i: int, action: str, weight: float) -> Item:
        it = self._items[i]
        arr = getattr(self.weights, it.kind).copy()
        arr[it.index] = weight
        self.weights = replace(self.weights, **{it.kind: arr})
        self.decisions[(it.kind, it.index)] = (action, float(weight))
        return it

    def drop(self, i: int) -> Item:
        """Exclude item ``i`` (weight 0) in the next adjustment."""
        return self._set(i, "drop", 0.0)

    def keep(self, i: int) -> Item:
        """Reinstate item ``i`` with its a priori sigma (weight 1)."""
        return self._set(i, "keep", 1.0)

    def reweight(self, i: int, sigma_factor: float) -> Item:
        """Multiply the a priori sigma of item ``i`` by ``sigma_factor`` (weight ``1 / sigma_factor``)."""
        if not (np.isfinite(sigma_factor) and sigma_factor > 0):
            raise SettingsError(f"sigma_factor must be a positive number, got {sigma_factor!r}")
        return self._set(i, "reweight", 1.0 / float(sigma_factor))

    def _exclude_single_rays(self) -> None:
        """Exclude the last ray of points left with one (as blunder detection does); refuse a kept one."""
        prob = self.results.problem
        obs, ctrl = prob.block.observations, prob.block.control
        active = self.weights.image > 0
        rays = np.bincount(obs.point[active], minlength=prob.block.n_points)
        held = np.zeros(prob.block.n_points, bool)
        held[ctrl.point[(ctrl.kind == "full") & (self.weights.control > 0)]] = True
        lone = np.nonzero(active & (rays[obs.point] == 1) & ~held[obs.point])[0]
        for j in lone:
            if self.decisions.get(("image", int(j)), ("",))[0] in ("keep", "reweight"):
                raise InputError(f"{self._label('image', int(j))} would be the only ray of its point; "
                                 "keep another ray of the point too, or drop it")
            self.decisions[("image", int(j))] = ("too few rays", 0.0)
        self.weights = self.weights.without(image=np.isin(np.arange(obs.point.size), lone))

    def readjust(self, **kwargs: Any) -> Results:
        """Adjust again with the recorded weights; returns the new Results and inspects them.

        Keyword arguments go to :func:`ads40tri.adjust` (e.g. ``settings``).
        A point left with a single ray loses it, as in blunder detection.
        Factors and variables of one's own in the results are added again.
        """
        from ads40tri.api import adjust

        self._exclude_single_rays()
        added = self.results.solution.added
        if added is not None:
            kwargs = {"extra_factors": added.graph, "extra_values": added.initial, **kwargs}
        new = adjust(self.results.problem, weights=self.weights, quality=self.quality, **kwargs)
        self.results = new
        self._items = self._collect()
        return new

    # ---- display ----------------------------------------------------------------------------
    def _summary_rows(self) -> list[list[str]]:
        return [[str(n), it.kind, it.label, _fmt(it.w, ".2f"), f"{_fmt(it.size)} {it.unit}", it.stage,
                 self.decisions.get((it.kind, it.index), ("",))[0], "yes" if it.excluded else "no"]
                for n, it in enumerate(self._items)]

    HEADER = ("#", "kind", "observation", "|w|", "estimated size", "stage", "decision", "excluded")

    def _repr_html_(self) -> str:
        head = (f"<p><b>Inspector</b>: {len(self)} observations, {len(self.decisions)} decisions, "
                f"sigma0 {self.results.sigma0:.3f}</p>")
        return head + _table_html(self.HEADER, self._summary_rows())

    def __repr__(self) -> str:
        return (f"Inspector: {len(self)} observations, {len(self.decisions)} decisions, sigma0 "
                f"{self.results.sigma0:.3f}\n" + _table_text(self.HEADER, self._summary_rows()))


__all__ = ["Inspector", "Item", "ObservationView", "base_weights"]
