"""The report's figures drawn to base64 PNG, some of them in a second process where there are two cores.

Drawing is matplotlib's work on one core: laying out and drawing every
axes, tick and label. On a machine of two or more cores, :func:`draw_figures`
draws :data:`SECOND_PROCESS` in a forked process (:class:`ads40tri.report.forked.Forked`)
while this one builds the tables and draws the others; the child sends back
only the PNG text. The PNGs are the same byte for byte either way (Agg
draws the same pixels). If the second process cannot be started or fails,
its figures are drawn here.
"""

from __future__ import annotations

import base64
import io
from collections.abc import Callable, Mapping, Sequence

from matplotlib.figure import Figure, SubFigure

from ads40tri.report.forked import Forked
from ads40tri.report.results_folder import ResultsData

FIGURE_DPI = 90  # resolution of the embedded PNG figures
# figures drawn in the second process: the costliest, about half of the drawing time on huge
SECOND_PROCESS = ("image residual vectors", "error ellipses", "standardised residual histograms")

Plot = Callable[[ResultsData], "Figure | SubFigure"]
Progress = Callable[[str], object]


def figure_png_base64(fig: Figure) -> str:
    """A Figure as base64-encoded PNG (drawn once, by ``savefig``)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=FIGURE_DPI)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _drawn(data: ResultsData, plots: Mapping[str, Plot], names: Sequence[str],
           say: Progress, number: Mapping[str, int]) -> dict[str, str]:
    """The figures ``names`` drawn here, one progress line each."""
    out = {}
    for name in names:
        say(f"figure {number[name]}/{len(number)}: {name}")
        fig = plots[name](data)
        if not isinstance(fig, Figure):
            raise TypeError(f"the plot {name!r} returned {type(fig).__name__}, not a Figure")
        out[name] = figure_png_base64(fig)
    return out


def draw_figures(data: ResultsData, plots: Mapping[str, Plot], progress: Progress | None = None,
                 meanwhile: Callable[[], object] | None = None, parallel: bool | None = None) -> dict[str, str]:
    """Every figure of ``plots`` as base64 PNG, in the order of ``plots``.

    Parameters
    ----------
    data : ResultsData
        The adjustment.
    plots : dict of str to callable
        Name -> plot (data -> Figure).
    progress : callable, optional
        ``progress(message)``: a line per figure (``figure 3/6: name``).
    meanwhile : callable, optional
        Called here while the second process draws (the report's tables).
    parallel : bool, optional
        Draw :data:`SECOND_PROCESS` in a second process (default: where
        there are two cores and processes can be forked, see
        :func:`ads40tri.report.forked.second_process_possible`).

    Returns
    -------
    dict of str to str
        Name -> base64 PNG.
    """
    say = progress or (lambda message: None)
    number = {n: i for i, n in enumerate(plots, 1)}
    away = [n for n in plots if n in SECOND_PROCESS]
    quiet: Progress = lambda message: None  # noqa: E731  (the child's lines are said when its figures come)
    job = Forked(lambda: _drawn(data, plots, away, quiet, number), parallel if away else False)
    if not job.forked:
        away = []
    if meanwhile is not None:
        meanwhile()
    out = _drawn(data, plots, [n for n in plots if n not in away], say, number)
    if away:
        out.update(job.result())
        for name in away:
            say(f"figure {number[name]}/{len(number)}: {name} (drawn in a second process"
                + (f" that failed, so drawn here: {job.failure})" if job.failure else ")"))
    return {n: out[n] for n in plots}


__all__ = ["FIGURE_DPI", "SECOND_PROCESS", "draw_figures", "figure_png_base64"]
