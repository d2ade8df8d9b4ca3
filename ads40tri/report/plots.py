"""Quality-control plots of an adjusted block, for Python, Jupyter and the report.

Every plot takes the data of an adjustment: a :class:`ads40tri.Results`
object, a results folder (path), or the :class:`ResultsData` that
:func:`load` makes of either; and an optional ``ax`` (an Axes for the
one-panel plots; for the multi-panel plots a Figure to draw into or a
sequence of Axes, one per panel). Each returns the matplotlib Figure (the
SubFigure when it draws into Axes of one) and never calls ``plt.show()``.
Figures are made with ``matplotlib.figure.Figure``
(no pyplot, no global backend), so the module is safe on headless machines;
in Jupyter, ``display(fig)`` or the figure as a cell's last value shows it.

Plots:

- :func:`plot_block_overview`: strip footprints, fixes, tie, control and
  check points, flagged points and fixes;
- :func:`plot_image_residuals`: residual vectors per strip and CCD line;
- :func:`plot_error_ellipses`: horizontal 1-sigma error ellipses, magnified;
- :func:`plot_fix_corrections`: the seed's figure 7, the six corrections of
  the fixes over time and their linear interpolation per line;
- :func:`plot_residual_histograms`: standardised image residuals per CCD
  line against the standard normal density.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure, SubFigure
from matplotlib.patches import Circle, PathPatch
from matplotlib.path import Path as MplPath

from ads40tri.errors import InputError
from ads40tri.geometry.rotation import matrix_to_opk, opk_to_matrix
from ads40tri.report.folder_tables import as_kinds, read_csv, read_results_table
from ads40tri.report.results_folder import (
    ANGLES,
    BLUNDERS,
    CONTROL,
    FIX_RESIDUALS,
    FIXES,
    POINTS,
    PRECISION,
    RESIDUALS,
    TRACK_STEP,
    ResultsData,
    read_results_folder,
    read_summary,
)

if TYPE_CHECKING:
    from ads40tri.report.results import Results

CORRECTIONS = (("dx_m", "dx (m)"), ("dy_m", "dy (m)"), ("dz_m", "dz (m)"), ("phi_x_deg", "phi x (deg)"),
               ("phi_y_deg", "phi y (deg)"), ("phi_z_deg", "phi z (deg)"))  # fixes.csv columns, world / sensor
FOOTPRINT_VERTICES = 100  # track samples per footprint edge, at most
W_RANGE = 5.0  # histograms of w span -W_RANGE .. W_RANGE
MAX_LAID_OUT_PANELS = 12  # figures with more panels get fixed margins instead of the constrained layout
MAX_ELLIPSES = 600  # tie-point error ellipses drawn at most: beyond, one per cell of an even grid (all control and check)
VECTORS_SHOWN = 2000  # residual vectors drawn one by one in a panel, at most; beyond: grid means
GRID_CELLS = (24, 12)  # rows x columns of the grid of mean residual vectors
MAX_DOTS = 50_000  # tie points drawn as dots at most (a seeded random subset beyond, said in the legend or title)
DENSE_DOTS = 5_000  # beyond this many tie points, their dots are drawn small and light



PlotSource: TypeAlias = "Results | ResultsData | str | Path"
"""What the plots take: a Results object, a results folder or :class:`ResultsData`."""
Panels: TypeAlias = "Figure | Sequence[Axes] | np.ndarray"
"""Where a multi-panel plot draws: a Figure, or Axes (a sequence or an array of them), one per panel."""



def results_data(results: Results, track_step: int = TRACK_STEP) -> ResultsData:
    """:class:`ResultsData` of a :class:`ads40tri.Results` object (what its results folder would hold)."""
    from ads40tri.quality.summary import blunder_table, control_table, fix_table, image_table, precision_table
    from ads40tri.report.results import strict_json

    block = results.problem.block
    pts, sig = results.solution.state.points_m, results.point_sigmas()
    points = {"point_id": block.point_ids, "x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "sx": sig[:, 0],
              "sy": sig[:, 1], "sz": sig[:, 2], "n_rays": block.rays_per_point(), "kind": results.point_kinds()}
    control = as_kinds(control_table(results), CONTROL) if len(block.control) else None
    data = ResultsData(strict_json(results.summary()), as_kinds(points, POINTS), _fix_table(results),
                       as_kinds(image_table(results), RESIDUALS),
                       as_kinds(precision_table(results), PRECISION),
                       as_kinds(blunder_table(results), BLUNDERS), control)
    data.tracks = {name: _track(results, i, track_step) for i, name in enumerate(block.strip_names)}
    fixes = fix_table(results)
    data.fix_residuals = as_kinds(fixes, FIX_RESIDUALS) if fixes else None
    return data


def _fix_table(results: Results) -> dict[str, np.ndarray]:
    """Columns of ``fixes.csv`` used by the plots."""
    prob, st = results.problem, results.solution.state
    corr = results.fix_corrections()
    table = {"strip": np.array(prob.block.strip_names, dtype=object)[prob.fix_strip], "index": prob.fix_local,
             "time_s": prob.fix_time_s, "x": st.fix_centre_m[:, 0], "y": st.fix_centre_m[:, 1],
             "z": st.fix_centre_m[:, 2]}
    table.update(zip(ANGLES, matrix_to_opk(st.world_R_fix).T))
    for a, axis in enumerate("xyz"):
        table[f"d{axis}_m"] = corr.d[:, a]
        table[f"phi_{axis}_deg"] = np.degrees(corr.phi[:, a])
    return as_kinds(table, FIXES)


def _track(results: Results, strip: int, step: int) -> dict[str, np.ndarray]:
    """Projection centres of every ``step``-th Level 0 row of one strip."""
    from ads40tri.report.orientation import line_poses

    st = results.problem.block.strips[strip]
    rows = np.unique(np.r_[st.rows(step), st.last_row])
    t, rot, centre, _ = line_poses(results.problem, results.solution.state, strip, rows)
    return {"time_s": t, "x": centre[:, 0], "y": centre[:, 1], "z": centre[:, 2],
            **dict(zip(ANGLES, matrix_to_opk(rot).T))}


def load(source: PlotSource) -> ResultsData:
    """:class:`ResultsData` of a Results object, a results folder or ResultsData itself."""
    if isinstance(source, ResultsData):
        return source
    if isinstance(source, (str, Path)):
        return read_results_folder(source)
    return results_data(source)


def _panels(ax: Axes | Panels | None, nrows: int, ncols: int,
            size: tuple[float, float] = (4.0, 3.2)) -> tuple[Figure | SubFigure, np.ndarray]:
    """The Figure and an (nrows, ncols) array of Axes: new, inside a given Figure, or the given Axes."""
    if ax is None:
        many = nrows * ncols > MAX_LAID_OUT_PANELS
        fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), layout=None if many else "constrained")
        if many:  # fixed margins: the constrained layout measures every tick label of every panel, twice
            fig.subplots_adjust(left=0.8 / (size[0] * ncols), right=1 - 0.2 / (size[0] * ncols),
                                bottom=0.6 / (size[1] * nrows), top=1 - 1.0 / (size[1] * nrows), wspace=0.4, hspace=0.5)
        return fig, fig.subplots(nrows, ncols, squeeze=False)
    if isinstance(ax, Figure):
        return ax, ax.subplots(nrows, ncols, squeeze=False)
    axes = np.atleast_1d(np.asarray(ax, dtype=object)).ravel()
    if axes.size != nrows * ncols:
        raise InputError(f"this plot needs {nrows * ncols} Axes ({nrows} x {ncols}), got {axes.size}; "
                         "pass a Figure to draw into, or none")
    return axes[0].figure, axes.reshape(nrows, ncols)


def _nice(value: float) -> float:
    """The largest of 1, 2, 5 times a power of ten not above ``value`` (> 0)."""
    p = 10.0 ** np.floor(np.log10(value))
    return float(max(m * p for m in (1, 2, 5) if m * p <= value * (1 + 1e-9)))


def line_footprints(data: ResultsData, strip: str) -> dict[str, np.ndarray]:
    """Approximate ground footprint of each CCD line of a strip: name -> polygon (M, 2), metres.

    The rays through the first and last pixel of each line, from the
    projection centres and attitudes of the strip's track, intersected
    with the horizontal plane at the mean height of the points.
    """
    cam = data.strip_camera(strip)
    tr = data.tracks[strip]
    step = max(1, len(tr["x"]) // FOOTPRINT_VERTICES)
    sel = np.unique(np.r_[0:len(tr["x"]):step, len(tr["x"]) - 1])
    centre = np.column_stack([tr["x"], tr["y"], tr["z"]])[sel]
    rot = opk_to_matrix(np.column_stack([tr["omega_deg"], tr["phi_deg"], tr["kappa_deg"]])[sel])
    z0 = float(np.nanmean(data.points["z"]))
    out = {}
    for name, ln in cam["lines"].items():
        half = 0.5 * ln["pixels"] * cam["pixel_pitch_m"]
        edges = []
        for y in (half, -half):
            d = rot @ np.array([ln["x_m"], y, -cam["focal_length_m"]])
            edges.append(centre[:, :2] + ((z0 - centre[:, 2]) / d[:, 2])[:, None] * d[:, :2])
        out[name] = np.vstack([edges[0], edges[1][::-1]])
    return out


def footprint_path(data: ResultsData, strip: str) -> MplPath:
    """The union of a strip's line footprints as one compound path (filled by the nonzero rule)."""
    polys = list(line_footprints(data, strip).values())
    codes = [np.r_[MplPath.MOVETO, np.full(len(p) - 1, MplPath.LINETO), MplPath.CLOSEPOLY] for p in polys]
    return MplPath(np.vstack([np.vstack([p, p[:1]]) for p in polys]), np.concatenate(codes))


def flagged_points(data: ResultsData) -> np.ndarray:
    """Boolean mask over ``points`` of points with a flagged image or control observation."""
    bl = data.blunders
    ids = set(bl["point_id"][np.isin(bl["kind"], ["image", "control"])])
    return np.isin(data.points["point_id"], list(ids))


def plot_block_overview(source: PlotSource, ax: Axes | None = None) -> Figure | SubFigure:
    """Map of the block: strip footprints, fixes, tie / control / check points, flagged ones marked.

    Parameters
    ----------
    source : Results, path or ResultsData
        The adjustment.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into (default: a new Figure).
    """
    data = load(source)
    fig, axes = _panels(ax, 1, 1, (10.0, 6.5))
    ax = axes[0, 0]
    for i, name in enumerate(data.strips):
        colour = f"C{i % 10}"
        ax.add_patch(PathPatch(footprint_path(data, name), alpha=0.12, color=colour, lw=0,
                               label=f"strip {name} footprint"))
        sel = data.fixes["strip"] == name
        ax.plot(data.fixes["x"][sel], data.fixes["y"][sel], "-^", color=colour, ms=5, lw=0.8)
    _plot_points(ax, data)
    bad = _flagged_fixes(data)
    if bad.any():
        ax.plot(data.fixes["x"][bad], data.fixes["y"][bad], "o", mfc="none", mec="red", ms=12, mew=1.5,
                label="flagged GPS/IMU fix")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(xlabel="x (m)", ylabel="y (m)", title="block overview: footprints, fixes (triangles), points")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")  # outside: the data stay visible
    return fig


def _plot_points(ax: Axes, data: ResultsData) -> None:
    """Tie, control and check points; points with flagged observations circled in red."""
    pts, kind = data.points, data.points["kind"]
    styles: dict[str, tuple[str, float, str]] = {"tie": (".", 3, "0.3"), "full": ("s", 7, "black"),
                                                 "horizontal": ("D", 6, "black"), "vertical": ("v", 6, "black"),
                                                 "check": ("P", 8, "tab:green")}
    for k, (marker, ms, colour) in styles.items():
        sel = kind == k
        if sel.any():
            label = f"{k} ({sel.sum()})" if k in ("tie", "check") else f"control {k} ({sel.sum()})"
            if k == "tie" and sel.sum() > MAX_DOTS:
                sel = dots_drawn(sel)
                label = f"tie ({(kind == k).sum()}; {MAX_DOTS:,} drawn at random)".replace(",", " ")
            if k == "tie" and sel.sum() > DENSE_DOTS:  # many: small and light, so footprints and fixes show through
                ms, colour = 1.0, "0.55"
            ax.plot(pts["x"][sel], pts["y"][sel], marker, ms=ms, color=colour, ls="none", label=label)
    bad = flagged_points(data)
    if bad.any():
        ax.plot(pts["x"][bad], pts["y"][bad], "o", mfc="none", mec="red", ms=10, mew=1.2,
                label=f"flagged observation ({bad.sum()} points)")


def dots_drawn(sel: np.ndarray, limit: int = MAX_DOTS, seed: int = 0) -> np.ndarray:
    """The mask ``sel`` itself, or beyond ``limit`` a seeded random subset of ``limit`` of it (the same every time):
    a figure cannot show more dots than that one by one."""
    idx = np.flatnonzero(sel)
    if idx.size <= limit:
        return sel
    out = np.zeros(sel.size, bool)
    out[np.random.default_rng(seed).choice(idx, limit, replace=False)] = True
    return out


def _flagged_fixes(data: ResultsData) -> np.ndarray:
    """Boolean mask over ``fixes`` of fixes with a flagged GPS or IMU observation."""
    bl = data.blunders
    sel = np.isin(bl["kind"], ["gps", "imu"])
    keys = {(s, int(float(f))) for s, f in zip(bl["strip"][sel], bl["fix"][sel]) if f != ""}
    return np.array([(s, int(i)) in keys for s, i in zip(data.fixes["strip"], data.fixes["index"])], dtype=bool)


def _arrow_scale(v: np.ndarray, extent: float) -> float:
    """A round magnification making the median residual vector about 4% of ``extent``."""
    med = np.nanmedian(np.hypot(v[:, 0], v[:, 1])) if len(v) else np.nan
    return _nice(0.04 * extent / med) if np.isfinite(med) and med > 0 else 1.0


def plot_image_residuals(source: PlotSource, scale: float | None = None,
                         ax: Panels | None = None) -> Figure | SubFigure:
    """Image residual vectors at their Level 0 position, one panel per strip and CCD line.

    Columns on the x axis, rows on the y axis (pixels); beyond :data:`VECTORS_SHOWN`
    observations a panel shows the mean vector of each cell of a :data:`GRID_CELLS`
    grid (the systematic pattern stays visible at any block size). Arrows ``(vy_px,
    vx_px)`` magnified by ``scale`` (default: the median drawn vector about 4% of
    the image width), a reference arrow of a round length; flagged observations
    red, their arrows capped at 10% of the width (direction only).

    Parameters
    ----------
    source : Results, path or ResultsData
        The adjustment.
    scale : float, optional
        Plot pixels per pixel of residual.
    ax : Figure or sequence of Axes, optional
        Where to draw (strips x lines panels).
    """
    data = load(source)
    res = data.residuals
    strips, lines = data.strips, data.lines
    fig, axes = _panels(ax, len(strips), len(lines), (4.0, 4.0) if len(strips) <= 3 else (3.0, 2.4))
    width = max(ln["pixels"] for s in strips for ln in data.strip_camera(s)["lines"].values())
    v = np.column_stack([res["vy_px"], res["vx_px"]])
    strip_of, line_of = res["strip"].astype(str), res["line"].astype(str)  # compared in C, not object by object
    panels = [(i, j, (strip_of == s) & (line_of == n)) for i, s in enumerate(strips) for j, n in enumerate(lines)]
    shown = [_shown_vectors(res, sel & ~res["flagged"], v) for _, _, sel in panels]
    drawn = np.concatenate([d[2] for d in shown]) if shown else np.zeros((0, 2))
    scale = scale or _arrow_scale(drawn, width)
    ref = _nice(float(np.nanmedian(np.hypot(drawn[:, 0], drawn[:, 1])))) if len(drawn) else 1.0
    means = any(d[3] for d in shown)
    for (i, j, sel), d in zip(panels, shown):
        q = _residual_panel(axes[i, j], res, sel, v, d, scale, 0.1 * width)
        if q is not None and i == 0 and j == len(lines) - 1 and np.isfinite(ref) and ref > 0:
            axes[i, j].quiverkey(q, 0.97, 1.16, ref * scale, f"{ref:g} px", labelpos="W", coordinates="axes")
        axes[i, j].set_title(f"strip {strips[i]}, line {lines[j]}", fontsize="medium")
    fig.suptitle(f"image residuals (arrows x {scale:g}{'; grid cell means' if means else ''}; red: flagged, length capped)")
    return fig


def _shown_vectors(res: dict[str, np.ndarray], ok: np.ndarray,
                   v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Positions and vectors drawn for the good observations ``ok`` of a panel: each, or the mean of each grid cell."""
    x, y, vv = res["col"][ok], res["row"][ok], v[ok]
    if ok.sum() <= VECTORS_SHOWN:
        return x, y, vv, False
    cx = np.clip(((x - x.min()) / max(np.ptp(x), 1.0) * GRID_CELLS[1]).astype(int), 0, GRID_CELLS[1] - 1)
    cy = np.clip(((y - y.min()) / max(np.ptp(y), 1.0) * GRID_CELLS[0]).astype(int), 0, GRID_CELLS[0] - 1)
    cell = cy * GRID_CELLS[1] + cx
    n = np.bincount(cell, minlength=GRID_CELLS[0] * GRID_CELLS[1])
    has = n > 0
    mx, my = (np.bincount(cell, w, n.size)[has] / n[has] for w in (x, y))
    return mx, my, np.column_stack([np.bincount(cell, vv[:, k], n.size)[has] / n[has] for k in (0, 1)]), True


def _residual_panel(ax: Axes, res: dict[str, np.ndarray], sel: np.ndarray, v: np.ndarray,
                    shown: tuple[np.ndarray, np.ndarray, np.ndarray, bool], scale: float,
                    cap: float) -> Any:
    """Draw one panel; the quiver of the good observations (None if there are none)."""
    bad = sel & res["flagged"]
    x, y, vv, _ = shown
    q = ax.quiver(x, y, vv[:, 0] * scale, vv[:, 1] * scale, angles="xy", scale_units="xy", scale=1.0, width=0.004,
                  color="tab:blue") if len(x) else None
    if bad.any():
        vb = v[bad] * scale
        n = np.hypot(vb[:, 0], vb[:, 1])[:, None]
        vb = np.where(n > cap, vb * cap / np.where(n > 0, n, 1.0), vb)
        ax.quiver(res["col"][bad], res["row"][bad], vb[:, 0], vb[:, 1], angles="xy", scale_units="xy", scale=1.0,
                  width=0.006, color="red")
    ax.set(xlabel="column (px)", ylabel="row (px)")
    return q


def plot_error_ellipses(source: PlotSource, scale: float | None = None, ax: Axes | None = None) -> Figure | SubFigure:
    """Horizontal 1-sigma error ellipses of the points (``precision.csv``), magnified by ``scale``.

    Beyond :data:`MAX_ELLIPSES` tie points, one tie point per cell of an even
    grid over the block (so that the ellipses stay apart and readable); every
    control and check point always. A reference circle of a round radius
    (metres, before magnification) beside the data gives the scale.

    Parameters
    ----------
    source : Results, path or ResultsData
        The adjustment.
    scale : float, optional
        Magnification (default: a round number making the median semi-major
        axis about 1.5% of the block's extent, or a third of a grid cell).
    ax : matplotlib.axes.Axes, optional
        Axes to draw into.
    """
    data = load(source)
    fig, axes = _panels(ax, 1, 1, (10.0, 6.5))
    ax = axes[0, 0]
    pts, pr = data.points, data.precision
    ok = np.isfinite(pr["a"]) & np.isfinite(pr["b"]) & np.isfinite(pr["theta_deg"])
    extent = max(np.ptp(pts["x"]), np.ptp(pts["y"]), 1.0)
    med = np.median(pr["a"][ok]) if ok.any() else np.nan
    tie = np.flatnonzero(ok & (pts["kind"] == "tie"))
    fraction = 0.015
    thinned = tie.size > MAX_ELLIPSES
    if thinned:  # one tie point per grid cell, every control and check point
        cells = int(np.sqrt(MAX_ELLIPSES))
        cx = np.minimum(((pts["x"][tie] - pts["x"].min()) / extent * cells).astype(int), cells - 1)
        cy = np.minimum(((pts["y"][tie] - pts["y"].min()) / extent * cells).astype(int), cells - 1)
        ok = ok & (pts["kind"] != "tie")
        ok[tie[np.unique(cy * cells + cx, return_index=True)[1]]] = True
        fraction = 0.33 / cells
    scale = scale or (_nice(fraction * extent / med) if np.isfinite(med) and med > 0 else 1.0)
    colours = {"tie": "tab:blue", "check": "tab:green"}
    xy = np.column_stack([pts["x"], pts["y"]])[ok]
    ax.add_collection(EllipseCollection(2 * scale * pr["a"][ok], 2 * scale * pr["b"][ok], pr["theta_deg"][ok],
                                        units="xy", offsets=xy, offset_transform=ax.transData, facecolors="none",
                                        edgecolors=[colours.get(k, "black") for k in pts["kind"][ok]], lw=0.8))
    dots = dots_drawn(pts["kind"] == "tie") | (pts["kind"] != "tie")
    ax.plot(pts["x"][dots], pts["y"][dots], ".", ms=1.0 if thinned else 1.5, color="0.75" if thinned else "0.5")
    for kind, colour in (("tie", "tab:blue"), ("check", "tab:green"), ("control", "black")):
        ax.plot([], [], "o", mfc="none", color=colour, label=kind)
    if np.isfinite(med) and med > 0 and len(pts["x"]):
        ref = _nice(float(med))
        r = scale * ref
        centre = (float(np.max(pts["x"])) + 2.0 * r, float(np.min(pts["y"])) - 2.0 * r)
        ax.add_patch(Circle(centre, r, fill=False, color="red", lw=1.2))
        ax.plot([], [], "o", mfc="none", color="red", label=f"reference: 1 sigma = {ref:g} m")
        ax.text(centre[0], centre[1] - 1.2 * r, f"{ref:g} m", ha="center", va="top", fontsize="small", color="red")
        ax.update_datalim([(centre[0] - r, centre[1] - 2 * r), (centre[0] + r, centre[1] + r)])
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")  # outside: the data stay visible
    shown = f"\none tie point per cell of a {int(np.sqrt(MAX_ELLIPSES))} x {int(np.sqrt(MAX_ELLIPSES))} grid" \
        if thinned else ""
    if not dots.all():
        n_tie = int(np.sum(pts["kind"] == "tie"))
        shown += f"; dots: {MAX_DOTS:,} of {n_tie:,} tie points at random".replace(",", " ")
    ax.set(xlabel="x (m)", ylabel="y (m)", title=f"1-sigma horizontal error ellipses, magnified x {scale:g}{shown}")
    return fig


def plot_fix_corrections(source: PlotSource, ax: Panels | None = None) -> Figure | SubFigure:
    """The seed's figure 7: the six corrections of every fix over time, per strip.

    Markers are the corrections of the fixes against GPS/IMU (``fixes.csv``
    ``dx_m, dy_m, dz_m``: world frame, metres; ``phi_x_deg, phi_y_deg,
    phi_z_deg``: sensor frame, degrees); the line between them is the
    correction of every Level 0 line, their linear interpolation (the model,
    eqs. 3-5); dashed: lines outside the fixes, which keep the nearest fix's.

    Parameters
    ----------
    source : Results, path or ResultsData
        The adjustment.
    ax : Figure or sequence of Axes, optional
        Where to draw (6 x strips panels).
    """
    data = load(source)
    strips = data.strips
    fig, axes = _panels(ax, len(CORRECTIONS), len(strips), (5.0, 1.7))
    for j, s in enumerate(strips):
        sel = data.fixes["strip"] == s
        t = data.fixes["time_s"][sel]
        span = data.tracks[s]["time_s"]
        for i, (col, label) in enumerate(CORRECTIONS):
            a, y = axes[i, j], data.fixes[col][sel]
            a.plot(t, y, "-", color=f"C{j % 10}", lw=1.0)
            a.plot(t, y, "o", color=f"C{j % 10}", ms=4)
            a.plot([min(span.min(), t[0]), t[0]], [y[0]] * 2, "--", color="0.5", lw=0.8)
            a.plot([t[-1], max(span.max(), t[-1])], [y[-1]] * 2, "--", color="0.5", lw=0.8)
            a.set_ylabel(label)
        axes[0, j].set_title(f"strip {s}: fixes (markers), per-line correction (line)", fontsize="medium")
        axes[-1, j].set_xlabel("time (s)")
    fig.suptitle("corrections of the orientation fixes against GPS/IMU (seed, figure 7)")
    return fig


def plot_residual_histograms(source: PlotSource, bins: int = 40,
                             ax: Panels | None = None) -> Figure | SubFigure:
    """Histograms of the standardised image residuals ``w_x``, ``w_y`` per CCD line, flagged excluded.

    Each panel shows the density of ``w`` on ``-5 .. 5`` (values beyond are
    counted in the title) against the standard normal density.

    Parameters
    ----------
    source : Results, path or ResultsData
        The adjustment.
    bins : int
        Number of bins.
    ax : Figure or sequence of Axes, optional
        Where to draw (2 x lines panels).
    """
    data = load(source)
    res, lines = data.residuals, data.lines
    fig, axes = _panels(ax, 2, len(lines), (4.0, 3.0))
    edges = np.linspace(-W_RANGE, W_RANGE, bins + 1)
    grid = np.linspace(-W_RANGE, W_RANGE, 201)
    line_of = res["line"].astype(str)  # compared in C, not object by object
    for j, ln in enumerate(lines):
        for i, comp in enumerate(("w_x", "w_y")):
            w = res[comp][(line_of == ln) & ~res["flagged"]]
            w = w[np.isfinite(w)]
            a = axes[i, j]
            a.hist(np.clip(w, -W_RANGE, W_RANGE), bins=edges, density=True, color="tab:blue", alpha=0.6)
            a.plot(grid, np.exp(-grid**2 / 2.0) / np.sqrt(2.0 * np.pi), "k-", lw=1.0, label="N(0, 1)")
            out = int(np.sum(np.abs(w) > W_RANGE))
            a.set_title(f"line {ln} {comp}: n {w.size}, sd {np.std(w) if w.size else np.nan:.2f}, "
                        f"|w| > {W_RANGE:g}: {out}", fontsize="small")
            a.set_xlabel(comp)
        axes[0, j].legend(fontsize="small")
    fig.suptitle("standardised image residuals (flagged excluded)")
    return fig


PLOTS: dict[str, Callable[[PlotSource], Figure | SubFigure]] = {  # name -> plot, in report order
    "block overview": plot_block_overview, "image residual vectors": plot_image_residuals,
    "error ellipses": plot_error_ellipses, "fix corrections (seed figure 7)": plot_fix_corrections,
    "standardised residual histograms": plot_residual_histograms}


__all__ = [
    "PLOTS",
    "ResultsData",
    "dots_drawn",
    "flagged_points",
    "footprint_path",
    "line_footprints",
    "load",
    "plot_block_overview",
    "plot_error_ellipses",
    "plot_fix_corrections",
    "plot_image_residuals",
    "plot_residual_histograms",
    "read_csv",
    "read_results_folder",
    "read_results_table",
    "read_summary",
    "results_data",
]
