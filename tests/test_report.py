"""The report of a results folder (report.html, report.txt), the plots and ``ads40tri report``."""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import folder_digest
from matplotlib.figure import Figure
from matplotlib.path import Path as MplPath

import ads40tri
from ads40tri.errors import InputError
from ads40tri.report.document import FIGURES, REPORT_FILES, SECTIONS, write_report
from ads40tri.report.figure_drawing import (
    NO_RESIDUALS,
    SECOND_PROCESS,
    draw_figures,
    figure_png_base64,
    read_with_figures,
)
from ads40tri.report.forked import second_process_possible
from ads40tri.report.plots import (
    PLOTS,
    footprint_path,
    line_footprints,
    load,
    plot_block_overview,
    plot_fix_corrections,
    results_data,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
VCE_GROUPS = ("image:F", "image:N", "image:B", "gps", "imu")  # control has too little redundancy in `small`
INSIDE_FRACTION = 0.95  # points observed on a line inside its approximate footprint (terrain relief), at least
ATOL_W = 2e-3  # w is written with 3 decimals


@pytest.fixture(scope="module")
def adjusted(tmp_path_factory):
    """A small block with planted image and control blunders, adjusted with VCE and written."""
    settings = ads40tri.preset("small", seed=1, image_blunder_fraction=0.02, control_blunders=2)
    block, _ = ads40tri.simulate(settings)
    quality = ads40tri.QualitySettings(variance_components=True, vce_groups=VCE_GROUPS)
    results = ads40tri.adjust(block, quality=quality)
    folder = results.write(tmp_path_factory.mktemp("report") / "results", orientation_step=25)
    return results, folder


@pytest.fixture(scope="module")
def report(adjusted):
    """The report of the results folder: folder, files written, HTML, text, and the folder's files before."""
    _, folder = adjusted
    before = folder_digest(folder)
    written = write_report(folder)
    return (folder, written, (folder / "report.html").read_text("utf-8"), (folder / "report.txt").read_text("utf-8"),
            before)


def test_write_report_writes_both_files_and_nothing_else(report):
    folder, written, _, _, before = report
    assert [p.name for p in written] == list(REPORT_FILES)
    assert all(p.is_file() and p.stat().st_size > 0 for p in written)
    after = folder_digest(folder)
    assert sorted(after) == sorted([*before, *REPORT_FILES]), "temporary or other files left behind"
    assert {name: after[name] for name in before} == before, "a results file was changed"


def test_html_has_every_section(report):
    _, _, page, _, _ = report
    for n, title in enumerate(SECTIONS, 1):
        assert re.search(rf"<h2 id=\"s{n}\">{n}\. {re.escape(title)}</h2>", page), title


def test_html_images_are_embedded_pngs(report):
    _, _, page, _, _ = report
    sources = re.findall(r"<img[^>]*src=\"([^\"]*)\"", page)
    assert len(sources) == len(FIGURES)  # the plots of ads40tri.report.plots and the GPS/IMU residuals
    for src in sources:
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == PNG_MAGIC and len(png) > 1000
    assert not re.search(r"(src|href)=\"(?!data:|#)", page), "the report refers to an external file"


def test_text_has_every_section(report):
    _, _, _, text, _ = report
    for n, title in enumerate(SECTIONS, 1):
        assert re.search(rf"^{n}\. {re.escape(title.upper())}\n-+$", text, re.M), title


def test_report_numbers_match_the_results(adjusted, report):
    _results, folder = adjusted
    _, _, page, text, _ = report
    s = json.loads((folder / "summary.json").read_text())
    for doc in (page, text):
        assert f"{s['sigma0']:.4f}" in doc
        assert f"{s['redundancy']}" in doc
        for v in s["check_points"]["rmse_m"]:
            assert f"{v:.3f}" in doc
        for v in s["check_points"]["rmse_gsd"]:
            assert f"{v:.2f}" in doc
        for g, vc in s["variance_components"].items():
            if g.startswith("_"):  # "_meta": iterations, converged
                continue
            assert g in doc and f"{vc['variance_factor']:.4f}" in doc
    n_flagged = len((folder / "blunders.csv").read_text().splitlines()) - 1
    assert n_flagged == s["blunders_flagged"] > 0
    assert f"{n_flagged} flagged observations." in text


@pytest.mark.slow  # a second report
def test_report_on_a_copy_without_variance_components(adjusted, tmp_path):
    _, folder = adjusted
    copy = tmp_path / "elsewhere"
    shutil.copytree(folder, copy)
    s = json.loads((copy / "summary.json").read_text())
    del s["variance_components"]
    (copy / "summary.json").write_text(json.dumps(s))
    written = write_report(copy)
    assert all(p.parent == copy for p in written)
    assert "Variance components were not estimated" in (copy / "report.txt").read_text()


@pytest.mark.slow  # a second report
def test_cli_report(adjusted, report, tmp_path, run_cli):
    """``ads40tri report`` writes the report :func:`write_report` writes, into the folder it is given."""
    _, folder = adjusted
    _, _, _, text, _ = report
    copy = tmp_path / "cli"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("report.*"))
    run = run_cli(["--json", "report", copy])
    assert run.json()["written"] == [str(copy / name) for name in REPORT_FILES]
    assert (copy / "report.txt").read_text("utf-8") == text.replace(str(folder), str(copy))
    page = (copy / "report.html").read_text("utf-8")
    for n, title in enumerate(SECTIONS, 1):
        assert f'<h2 id="s{n}">{n}. {title}</h2>' in page, title


def test_cli_report_says_each_stage_on_stderr(adjusted, tmp_path, run_cli):
    """A line per file read, the tables, a line per figure (``figure 3/6: ...``) and the writing, on stderr; with
    ``--json``, stdout holds the JSON alone."""
    _, folder = adjusted
    copy = tmp_path / "progress"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("report.*"))
    run = run_cli(["--json", "report", copy])
    assert run.code == 0 and json.loads(run.out)["written"] == [str(copy / name) for name in REPORT_FILES]
    lines = run.err.splitlines()
    assert all(line.startswith(("report: ", "wrote ")) for line in lines), lines
    assert "report: reading residuals.csv" in lines
    if not second_process_possible():  # else the other tables are read in a second process (said in one line)
        for name in ("points.csv", "fixes.csv", "precision.csv", "fix_residuals.csv", "orientation_S1.csv"):
            assert f"report: reading {name}" in lines
    figures = sorted(int(m[1]) for line in lines if (m := re.match(rf"report: figure (\d+)/{len(FIGURES)}: ", line)))
    assert figures == list(range(1, len(FIGURES) + 1))
    assert lines.index("report: tables") < lines.index("report: writing report.html, report.txt")
    assert lines[-2:] == [f"wrote {copy / name}" for name in REPORT_FILES]


@pytest.mark.parametrize("parallel", [True, False])
def test_figures_drawn_in_a_second_process_are_the_same(adjusted, parallel):
    """The tables and PNGs of the second processes are those read and drawn here, byte for byte, in the order of
    the figures; in one process (one core, a Jupyter kernel) every table is read, residuals.csv included."""
    _, folder = adjusted
    data = load(folder)
    tables, early = read_with_figures(folder, FIGURES, parallel=parallel)
    assert tables.residuals["w_x"].size == data.residuals["w_x"].size > 0
    if not parallel:
        assert early == {}
    else:
        assert set(early) == set(NO_RESIDUALS) and not set(early) & set(SECOND_PROCESS)
    for name in ("points", "fixes", "residuals", "precision", "blunders", "control", "fix_residuals"):
        ours, theirs = getattr(data, name), getattr(tables, name)
        assert list(ours) == list(theirs) and all(np.array_equal(ours[c], theirs[c], equal_nan=ours[c].dtype.kind == "f")
                                                 for c in ours), name
    assert all(np.array_equal(data.tracks[s]["x"], tables.tracks[s]["x"]) for s in data.strips)
    if not parallel:
        return
    plots = {name: FIGURES[name] for name in FIGURES if name in SECOND_PROCESS or name == "block overview"}
    here = {name: figure_png_base64(plot(data)) for name, plot in plots.items()}
    assert early["block overview"] == here["block overview"]
    said: list[str] = []
    drawn = draw_figures(data, plots, said.append, parallel=True)
    assert list(drawn) == list(plots) and drawn == here
    assert len(said) == len(plots)
    assert draw_figures(data, plots, parallel=True, drawn={"block overview": "given"})["block overview"] == "given"


def test_cli_report_on_a_missing_folder(tmp_path, run_cli):
    missing = tmp_path / "nothing"
    run = run_cli(["report", missing])
    assert run.code == 2 and str(missing) in run.error_line()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["residuals.csv", "summary.json", "points.csv"])
def test_missing_file_is_named_and_nothing_written(adjusted, tmp_path, name):
    _, folder = adjusted
    copy = tmp_path / "broken"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("report.*"))
    (copy / name).unlink()
    with pytest.raises(InputError, match=re.escape(name)):
        write_report(copy)
    assert not any((copy / r).exists() for r in REPORT_FILES)
    assert not [p for p in copy.iterdir() if p.name.startswith(".")]


def test_invalid_files_are_named(adjusted, tmp_path):
    _, folder = adjusted
    copy = tmp_path / "invalid"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("report.*"))
    (copy / "summary.json").write_text("{not json")
    with pytest.raises(InputError, match=r"summary\.json"):
        write_report(copy)
    shutil.copy(folder / "summary.json", copy / "summary.json")
    lines = (copy / "residuals.csv").read_text().splitlines()
    lines[3] = lines[3].replace("false", "maybe").replace("true", "maybe")
    (copy / "residuals.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"residuals.csv, row 3"):
        write_report(copy)
    assert not any((copy / r).exists() for r in REPORT_FILES)


def test_the_report_has_the_gps_and_imu_residuals(report):
    _, _, page, text, _ = report
    assert "GPS and IMU residuals along the strips" in page
    assert "not part of the results folder" not in text
    assert re.search(r"^gps +\S+ +\S+ +\d+\.\d+", text, re.M), "GPS residual RMS in the group table"


@pytest.mark.slow  # the report (fixture `report`) draws every plot from the folder in the fast tests already
@pytest.mark.parametrize("name", list(PLOTS))
@pytest.mark.parametrize("source", ["folder", "object"])
def test_every_plot_draws_to_png(adjusted, tmp_path, name, source):
    results, folder = adjusted
    fig = PLOTS[name](folder if source == "folder" else results)
    assert isinstance(fig, Figure)
    out = tmp_path / "plot.png"
    fig.savefig(out, dpi=60)
    assert out.stat().st_size > 1000 and out.read_bytes()[:8] == PNG_MAGIC


def test_plots_draw_into_given_axes(adjusted):
    _, folder = adjusted
    fig = Figure()
    ax = fig.subplots()
    assert plot_block_overview(folder, ax=ax) is fig
    target = Figure()
    assert plot_fix_corrections(folder, ax=target) is target
    assert len(target.axes) == 6 * 2
    with pytest.raises(InputError, match="12 Axes"):
        plot_fix_corrections(folder, ax=[ax])


def test_data_from_the_object_matches_the_folder(adjusted):
    results, folder = adjusted
    a, b = results_data(results), load(folder)
    assert a.strips == b.strips and a.lines == b.lines
    np.testing.assert_allclose(a.residuals["w_x"], b.residuals["w_x"], atol=ATOL_W)
    np.testing.assert_array_equal(a.residuals["flagged"], b.residuals["flagged"])
    np.testing.assert_allclose(a.fixes["dz_m"], b.fixes["dz_m"], atol=1e-6)
    assert list(a.blunders["point_id"]) == list(b.blunders["point_id"])


def test_line_footprints_hold_their_observed_points(adjusted):
    _, folder = adjusted
    data = load(folder)
    xy = dict(zip(data.points["point_id"], zip(data.points["x"], data.points["y"])))
    res = data.residuals
    for strip in data.strips:
        for line, poly in line_footprints(data, strip).items():
            ids = res["point_id"][(res["strip"] == strip) & (res["line"] == line)]
            inside = MplPath(poly).contains_points([xy[i] for i in ids])
            assert inside.mean() >= INSIDE_FRACTION, (strip, line)
        assert footprint_path(data, strip).contains_points([xy[i] for i in res["point_id"][res["strip"] == strip]]).any()


@pytest.mark.slow  # a new interpreter draws every plot
def test_plots_do_not_need_pyplot(adjusted):
    _, folder = adjusted
    code = ("import sys; from ads40tri.report.document import figure_png_base64; from ads40tri.report.plots import PLOTS; "
            "[figure_png_base64(plot(sys.argv[1])) for plot in PLOTS.values()]; "
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot was imported'")
    run = subprocess.run([sys.executable, "-c", code, str(folder)], capture_output=True, text=True,
                         env={k: v for k, v in os.environ.items() if k not in ("MPLBACKEND", "DISPLAY")},
                         timeout=120)
    assert run.returncode == 0, run.stderr


def test_many_ellipses_are_thinned_to_one_per_grid_cell_with_a_reference(adjusted, monkeypatch):
    from matplotlib.collections import EllipseCollection
    from matplotlib.patches import Circle

    from ads40tri.report import plots

    _, folder = adjusted
    data = load(folder)
    n_tie = int(np.sum(data.points["kind"] == "tie"))
    others = int(np.sum(data.points["kind"] != "tie"))
    monkeypatch.setattr(plots, "MAX_ELLIPSES", 16)  # a 4 x 4 grid
    assert n_tie > 16
    ax = plots.plot_error_ellipses(data).axes[0]
    drawn = sum(len(c.get_offsets()) for c in ax.collections if isinstance(c, EllipseCollection))
    assert others < drawn <= 16 + others  # at most one tie point per cell, every control and check point
    assert drawn > others + 8  # most cells of a block's grid hold tie points
    assert any(isinstance(p, Circle) for p in ax.patches)  # the reference circle
    assert "reference: 1 sigma" in " ".join(t.get_text() for t in ax.get_legend().get_texts())
    assert ax.get_legend().get_bbox_to_anchor().x0 > ax.bbox.x1 - 1  # the legend is beside the data, not on them
