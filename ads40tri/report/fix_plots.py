"""The GPS and IMU residuals along each strip (``fix_residuals.csv``) as a figure."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure, SubFigure

from ads40tri.report.plots import Panels, PlotSource, load

SENSORS = (("gps", "GPS", "m"), ("imu", "IMU", "deg"))


def plot_fix_residuals(source: PlotSource, ax: Panels | None = None) -> Figure | SubFigure:
    """GPS (world frame, metres) and IMU (about the IMU axes, degrees) residuals of every fix over time.

    Three rows (x, y, z) and a column per sensor; one colour per strip;
    flagged fixes as red crosses. ``v`` is adjusted minus observed.

    Parameters
    ----------
    source : Results, path or ResultsData
        The adjustment.
    ax : Figure or sequence of Axes, optional
        Where to draw (3 x 2 panels).
    """
    data = load(source)
    if ax is None or isinstance(ax, Figure):
        fig = ax if ax is not None else Figure(figsize=(11.0, 6.5), layout="constrained")
        axes = fig.subplots(3, 2, squeeze=False)
    else:
        axes = np.asarray(ax, dtype=object).reshape(3, 2)
        fig = axes[0, 0].figure
    fr = data.fix_residuals
    for c, (kind, name, unit) in enumerate(SENSORS):
        sel = np.zeros(0, bool) if fr is None else fr["sensor"] == kind
        for r, axis in enumerate("xyz"):
            a = axes[r, c]
            if not sel.any():
                a.text(0.5, 0.5, f"no {name} observations", ha="center", va="center", transform=a.transAxes)
                continue
            assert fr is not None
            for k, strip in enumerate(data.strips):
                s = sel & (fr["strip"] == strip)
                a.plot(fr["time_s"][s], fr[f"v{axis}"][s], ".-", ms=3, lw=0.7, color=f"C{k % 10}",
                       label=f"strip {strip}" if r == 0 and c == 0 else None)
                bad = s & fr["flagged"]
                a.plot(fr["time_s"][bad], fr[f"v{axis}"][bad], "x", color="red", ms=6)
            a.axhline(0.0, color="0.5", lw=0.6)
            a.set_ylabel(f"v{axis} ({unit})")
        axes[0, c].set_title(f"{name} residuals at the fixes", fontsize="medium")
        axes[-1, c].set_xlabel("time (s)")
    if fr is not None and len(data.strips) > 1:
        fig.legend(loc="outside lower center", ncols=min(len(data.strips), 8), fontsize="small")
    fig.suptitle("GPS and IMU residuals along the strips (adjusted - observed; red x: flagged)")
    return fig


__all__ = ["plot_fix_residuals"]
