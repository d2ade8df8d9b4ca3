"""The report's figures drawn to base64 PNG, some of them in a second process where there are two cores.

Reading and drawing are numpy's and matplotlib's work on one core. On a
machine of two or more cores (:class:`ads40tri.report.forked.Forked`),
:func:`read_with_figures` reads every table but ``residuals.csv`` and draws
:data:`NO_RESIDUALS` in a forked process while this one reads
``residuals.csv``; then :func:`draw_figures` draws :data:`SECOND_PROCESS`
in another while this one builds the tables and draws the rest. A child
sends back only its tables and PNG text. The PNGs are the same byte for
byte either way (Agg draws the same pixels). If a second process cannot be
started or fails, its work is done here (and an error is raised here).
"""

from __future__ import annotations

import base64
import io
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from os import PathLike
from pathlib import Path

from matplotlib.figure import Figure, SubFigure

from ads40tri.errors import InputError
from ads40tri.report.forked import Forked
from ads40tri.report.results_folder import ResultsData, read_residuals, read_results_folder, read_summary

FIGURE_DPI = 90  # resolution of the embedded PNG figures
# figures drawn from every table but residuals.csv: in a second process that reads those tables while this one
# reads residuals.csv (the costliest file)
NO_RESIDUALS = ("block overview", "error ellipses", "fix corrections (seed figure 7)",
                "GPS and IMU residuals along the strips")
# of the others, drawn in a second process while this one builds the tables and draws the rest
SECOND_PROCESS = ("image residual vectors",)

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


def _tables_and_figures(folder: str | PathLike[str], plots: Mapping[str, Plot], names: Sequence[str],
                        say: Progress) -> tuple[ResultsData, dict[str, str]]:
    """Every table of a results folder but ``residuals.csv``, and the figures ``names`` drawn from them."""
    data = read_results_folder(folder, say, residuals=False)
    return data, _drawn(data, plots, names, say, {n: i for i, n in enumerate(plots, 1)})


def read_with_figures(folder: str | PathLike[str], plots: Mapping[str, Plot], progress: Progress | None = None,
                      parallel: bool | None = None) -> tuple[ResultsData, dict[str, str]]:
    """A results folder read, and those of ``plots`` that need no image residuals (:data:`NO_RESIDUALS`) drawn.

    Where a second process can be forked (``parallel``; default: where it
    helps), it reads every table but ``residuals.csv`` and draws those
    figures while this process reads ``residuals.csv``.

    Returns
    -------
    ResultsData, dict of str to str
        The folder's tables; name -> base64 PNG of the figures drawn.
    """
    say = progress or (lambda message: None)
    if not Path(folder).is_dir():
        raise InputError("results folder not found (expected a folder written by ads40tri adjust)", folder)
    read_summary(folder)  # a folder that is none: the error comes alone, before any progress
    names = [n for n in plots if n in NO_RESIDUALS]
    quiet: Progress = lambda message: None  # noqa: E731  (the child's lines are said when its work comes)
    job = Forked(lambda: _tables_and_figures(folder, plots, names, quiet), parallel)
    if not job.forked:  # one process: every table, residuals.csv included, and no figure yet
        return read_results_folder(folder, say), {}
    say(f"reading every table but residuals.csv, and drawing {len(names)} figures, in a second process")
    try:
        residuals = read_residuals(folder, say)
    except BaseException:
        job.stop()  # not left reading and drawing (and blocked on its pipe) behind an error
        raise
    tables, figures = job.result()
    number = {n: i for i, n in enumerate(plots, 1)}
    for name in names:
        say(f"figure {number[name]}/{len(number)}: {name} (drawn in a second process"
            + (f" that failed, so drawn here: {job.failure})" if job.failure else ")"))
    return replace(tables, residuals=residuals), figures


def draw_figures(data: ResultsData, plots: Mapping[str, Plot], progress: Progress | None = None,
                 meanwhile: Callable[[], object] | None = None, parallel: bool | None = None,
                 drawn: Mapping[str, str] | None = None) -> dict[str, str]:
    """Every figure of ``plots`` as base64 PNG, in the order of ``plots`` (those in ``drawn`` taken from it).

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
    drawn : dict of str to str, optional
        Figures drawn already (name -> base64 PNG), not drawn again.

    Returns
    -------
    dict of str to str
        Name -> base64 PNG.
    """
    say = progress or (lambda message: None)
    number = {n: i for i, n in enumerate(plots, 1)}
    out = dict(drawn or {})
    away = [n for n in plots if n in SECOND_PROCESS and n not in out]
    quiet: Progress = lambda message: None  # noqa: E731  (the child's lines are said when its figures come)
    job = Forked(lambda: _drawn(data, plots, away, quiet, number), parallel if away else False)
    if not job.forked:
        away = []
    try:
        if meanwhile is not None:
            meanwhile()
        out.update(_drawn(data, plots, [n for n in plots if n not in away and n not in out], say, number))
    except BaseException:
        job.stop()
        raise
    if away:
        out.update(job.result())
        for name in away:
            say(f"figure {number[name]}/{len(number)}: {name} (drawn in a second process"
                + (f" that failed, so drawn here: {job.failure})" if job.failure else ")"))
    return {n: out[n] for n in plots}


__all__ = ["FIGURE_DPI", "NO_RESIDUALS", "SECOND_PROCESS", "draw_figures", "figure_png_base64", "read_with_figures"]
