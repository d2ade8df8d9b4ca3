"""The GPS and IMU residuals along each strip (``fix_residuals.csv``) as a figure."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure

from ads40tri.report.plots import CORRECTIONS, Panels, PlotSource, load, plot_fix_corrections

SENSORS = (("gps", "GPS", "m"), ("imu", "IMU", "deg"))


def strip_offsets(times: dict[str, np.ndarray]) -> dict[str, float]:
    """Shifts that put the strips one after the other along one time axis: each strip from its first time, 5% of its
    duration (and 1 s) after the previous one."""
    out, offset = {}, 0.0
    for strip, t in times.items():
        out[strip] = offset - float(t.min()) if t.size else offset
        offset += float(np.ptp(t)) * 1.05 + 1.0 if t.size else 0.0
    return out


def _strip_labels(a: Axes, times: dict[str, np.ndarray], shifts: dict[str, float]) -> None:
    """Grey lines where the strips begin, their names above."""
    for strip, t in times.items():
        if t.size:
            a.axvline(t.min() + shifts[strip], color="0.7", lw=0.6)
            a.text(t.min() + shifts[strip] + 0.5 * np.ptp(t), 1.02, strip, transform=a.get_xaxis_transform(),
                   ha="center", fontsize="small")


def _outage_bands(a: Axes, outages: list[dict], shifts: dict[str, float]) -> None:
    """Light bands over the GPS outages (``summary.json`` ``gps_imu_epochs``): fixes there have no GPS residual."""
    for o in outages:
        if o["strip"] in shifts:
            a.axvspan(o["start_s"] + shifts[o["strip"]], o["end_s"] + shifts[o["strip"]], color="0.9", lw=0, zorder=0)


def plot_fix_residuals(source: PlotSource, ax: Panels | None = None) -> Figure | SubFigure:
    """GPS (world frame, metres) and IMU (about the IMU axes, degrees) residuals of every fix, strip after strip.

    Three rows (x, y, z) and a column per sensor; the strips follow each
    other along the time axis (:func:`strip_offsets`), one colour each;
    flagged fixes as red crosses, GPS outages as light bands (no GPS
    residual there). ``v`` is adjusted minus observed.

    Parameters
    ----------
    source : Results, path or ResultsData
        The adjustment.
    ax : Figure or sequence of Axes, optional
        Where to draw (3 x 2 panels).
    """
    data = load(source)
    if ax is None or isinstance(ax, Figure):
        fig = ax if ax is not None else Figure(figsize=(12.0, 6.5), layout="constrained")
        axes = fig.subplots(3, 2, squeeze=False)
    else:
        axes = np.asarray(ax, dtype=object).reshape(3, 2)
        fig = axes[0, 0].figure
    fr = data.fix_residuals
    outages = (data.summary.get("gps_imu_epochs") or {}).get("gps_outages", [])
    for c, (kind, name, unit) in enumerate(SENSORS):
        sel = np.zeros(0, bool) if fr is None else fr["sensor"] == kind
        for r, axis in enumerate("xyz"):
            a = axes[r, c]
            if not sel.any():
                a.text(0.5, 0.5, f"no {name} observations", ha="center", va="center", transform=a.transAxes)
                continue
            assert fr is not None
            times = {strip: fr["time_s"][sel & (fr["strip"] == strip)] for strip in data.strips}
            shifts = strip_offsets(times)
            for k, strip in enumerate(data.strips):
                s = sel & (fr["strip"] == strip)
                a.plot(fr["time_s"][s] + shifts[strip], fr[f"v{axis}"][s], ".-", ms=3, lw=0.7, color=f"C{k % 10}")
                bad = s & fr["flagged"]
                a.plot(fr["time_s"][bad] + shifts[strip], fr[f"v{axis}"][bad], "x", color="red", ms=6)
            a.axhline(0.0, color="0.5", lw=0.6)
            if kind == "gps":
                _outage_bands(a, outages, shifts)
            a.set_ylabel(f"v{axis} ({unit})")
            if r == 0:
                _strip_labels(a, times, shifts)
        axes[0, c].set_title(f"{name} residuals at the fixes", fontsize="medium", pad=14)
        axes[-1, c].set_xlabel("time along the block (s; strip after strip)")
    fig.suptitle("GPS and IMU residuals along the strips (adjusted - observed; red x: flagged"
                 + ("; grey bands: GPS outages)" if outages else ")"))
    return fig


STRIPS_SIDE_BY_SIDE = 3  # up to this many strips the fix corrections get a column each; beyond, one row along the block


def plot_fix_corrections_along_block(source: PlotSource, ax: Panels | None = None) -> Figure | SubFigure:
    """The corrections of the fixes (as :func:`ads40tri.report.plots.plot_fix_corrections`), the strips one after
    the other along one time axis (each strip's times shifted to follow the previous strip, a gap between), so
    that a block of many strips stays one readable figure; up to :data:`STRIPS_SIDE_BY_SIDE` strips the figure of
    :mod:`ads40tri.report.plots` (a column per strip).
    """
    data = load(source)
    if len(data.strips) <= STRIPS_SIDE_BY_SIDE:
        return plot_fix_corrections(data, ax)
    if ax is None or isinstance(ax, Figure):
        fig = ax if ax is not None else Figure(figsize=(12.0, 9.0), layout="constrained")
        axes = fig.subplots(len(CORRECTIONS), 1, squeeze=False, sharex=True)[:, 0]
    else:
        axes = np.asarray(ax, dtype=object).ravel()
        fig = axes[0].figure
    times = {s: data.fixes["time_s"][data.fixes["strip"] == s] for s in data.strips}
    shifts = strip_offsets(times)
    for j, s in enumerate(data.strips):
        sel = data.fixes["strip"] == s
        for a, (col, label) in zip(axes, CORRECTIONS):
            a.plot(times[s] + shifts[s], data.fixes[col][sel], ".-", ms=3, lw=0.8, color=f"C{j % 10}")
            a.set_ylabel(label)
    _strip_labels(axes[0], times, shifts)
    axes[-1].set_xlabel("time along the block (s; each strip from its first fix, grey lines between strips)")
    fig.suptitle("corrections of the orientation fixes against GPS/IMU (seed, figure 7), strip after strip")
    return fig


__all__ = ["STRIPS_SIDE_BY_SIDE", "plot_fix_corrections_along_block", "plot_fix_residuals", "strip_offsets"]
