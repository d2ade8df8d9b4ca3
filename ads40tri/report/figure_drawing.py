"""The report's figures drawn to base64 PNG, some of them in a second process where there are two cores.

Drawing is matplotlib's work on one core: laying out and drawing every
axes, tick and label. On a machine of two or more cores (Linux, where a
process can be forked with the data already in memory), :func:`draw_figures`
forks one process that draws :data:`SECOND_PROCESS` while this one builds
the tables and draws the others; the child sends back only the PNG text.
The PNGs are the same byte for byte either way (Agg draws the same pixels).
If the second process cannot be started or fails, its figures are drawn here.
"""

from __future__ import annotations

import base64
import io
import multiprocessing
import os
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from matplotlib.figure import Figure, SubFigure

from ads40tri.report.plots import ResultsData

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


def _child(conn: Any, data: ResultsData, plots: Mapping[str, Plot], names: Sequence[str]) -> None:
    """The second process: draw ``names`` and send ``("ok", pngs)`` or ``("error", traceback)``."""
    try:
        number = {n: i for i, n in enumerate(plots, 1)}
        conn.send(("ok", _drawn(data, plots, names, lambda message: None, number)))
    except BaseException:  # everything goes back to the parent, which draws the figures itself
        conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


def _second_process_possible() -> bool:
    """Whether a forked second process can draw: Linux, and two cores or more for this process."""
    if not sys.platform.startswith("linux") or "fork" not in multiprocessing.get_all_start_methods():
        return False
    return len(os.sched_getaffinity(0)) > 1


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
        there are two cores and processes can be forked).

    Returns
    -------
    dict of str to str
        Name -> base64 PNG.
    """
    say = progress or (lambda message: None)
    number = {n: i for i, n in enumerate(plots, 1)}
    away = [n for n in plots if n in SECOND_PROCESS]
    use_child = (_second_process_possible() if parallel is None else parallel) and bool(away)
    child, conn = (_start(data, plots, away) if use_child else (None, None))
    if child is None:
        away = []
    if meanwhile is not None:
        meanwhile()
    out = _drawn(data, plots, [n for n in plots if n not in away], say, number)
    if child is not None and conn is not None:
        out.update(_collected(child, conn, data, plots, away, say, number))
    return {n: out[n] for n in plots}


def _start(data: ResultsData, plots: Mapping[str, Plot], names: Sequence[str]) -> tuple[Any, Any]:
    """The forked process drawing ``names`` and the end of its pipe, or ``(None, None)`` if it cannot start."""
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    try:
        child = ctx.Process(target=_child, args=(send, data, plots, names), daemon=True)
        child.start()
    except OSError:
        receive.close()
        return None, None
    finally:
        send.close()  # the parent's copy: the pipe ends when the child closes its own
    return child, receive


def _collected(child: Any, conn: Any, data: ResultsData, plots: Mapping[str, Plot], names: Sequence[str],
               say: Progress, number: Mapping[str, int]) -> dict[str, str]:
    """The figures of the second process; drawn here if it failed (said on the progress)."""
    try:
        status, value = conn.recv()
    except (EOFError, OSError):
        status, value = "error", "the second process ended without an answer"
    finally:
        conn.close()
        child.join()
    if status == "ok":
        for name in names:
            say(f"figure {number[name]}/{len(number)}: {name} (drawn in a second process)")
        return value
    say(f"the second drawing process failed, drawing its figures here: {str(value).strip().splitlines()[-1]}")
    return _drawn(data, plots, names, say, number)


__all__ = ["FIGURE_DPI", "SECOND_PROCESS", "draw_figures", "figure_png_base64"]
