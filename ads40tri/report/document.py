"""The adjustment report of a results folder: ``report.html`` and ``report.txt``.

:func:`write_report` reads only the files of a results folder (it works on a
copy of the folder anywhere) and writes two files into it:

- ``report.html``: self-contained, every figure embedded as a base64 PNG;
- ``report.txt``: plain text in the manner of ISIS ``bundleout.txt`` and
  CAP-A listings, the same sections without the figures.

Sections (see :data:`SECTIONS`): the warnings first, sigma0 and degrees of
freedom with the global model test per group, residual statistics per
observation group (GPS and IMU from ``fix_residuals.csv``), residuals per strip and CCD line,
the blunder list, variance components, calibration with sigmas, its
determinability (a verdict next to each estimate) and correlations, check
points (metres and GSD), precision and reliability, the figures, and last the
settings. Both files are written completely or not at all.
"""

from __future__ import annotations

import html
import itertools
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, SupportsFloat, TypeAlias

import numpy as np

from ads40tri.io.atomic import write_texts
from ads40tri.model.addparams import display_unit
from ads40tri.report.console import MARKOV_HEADER, MARKOV_INTRO, markov_rows
from ads40tri.report.epochs import epoch_lines
from ads40tri.report.figure_drawing import draw_figures, figure_png_base64, read_with_figures
from ads40tri.report.fix_plots import plot_fix_corrections_along_block, plot_fix_residuals
from ads40tri.report.plots import PLOTS
from ads40tri.report.results_folder import ResultsData

SECTIONS = ("Warnings", "Sigma0 and degrees of freedom", "Residual statistics per group",
            "Residuals per strip and CCD line", "Blunders", "Variance components", "Calibration", "Check points",
            "Precision", "Reliability", "Figures", "Settings")  # section headings, in order: the results first
REPORT_FILES = ("report.html", "report.txt")
# the report's figures, in order: the plots, the fix corrections strip after strip on a block of many strips
FIGURES = {**PLOTS, "fix corrections (seed figure 7)": plot_fix_corrections_along_block,
           "GPS and IMU residuals along the strips": plot_fix_residuals}
WEAKEST_SHOWN = 10  # image observations with the largest MDB listed under reliability
NA = "n/a"


@dataclass
class Table:
    """A table of formatted cells; ``title`` is printed above it."""

    header: list[str]
    rows: list[list[str]]
    title: str = ""


@dataclass
class Section:
    """A report section: paragraphs (str) and tables, in order."""

    title: str
    items: list[SectionItem] = field(default_factory=list)


SectionItem: TypeAlias = "str | Table"
"""An item of a :class:`Section`: a paragraph or a table."""


def _f(value: SupportsFloat | str | None, fmt: str = ".3f") -> str:
    """A number formatted with ``fmt``; ``n/a`` for None, NaN or text that is no number."""
    if value is None:
        return NA
    try:
        v = float(value)
    except (TypeError, ValueError):
        return NA if value == "" else str(value)
    return format(v, fmt) if np.isfinite(v) else NA


def _rms(v: np.ndarray) -> float:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v**2))) if v.size else float("nan")


def _max_abs(v: np.ndarray) -> float:
    v = np.abs(np.asarray(v, dtype=float))
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else float("nan")


def warnings_section(data: ResultsData) -> Section:
    """The warnings of the adjustment (summary.json, ``warnings``), before anything else."""
    found = data.summary.get("warnings") or []
    if not found:
        return Section(SECTIONS[0], ["No warnings."])
    return Section(SECTIONS[0], [f"{len(found)} warning{'s' if len(found) != 1 else ''}: look at these before "
                                 "trusting the results.",
                                 Table(["code", "concerns", "message"],
                                       [[w["code"], ", ".join(w["concerns"]) if isinstance(w["concerns"], list)
                                         else str(w["concerns"]), w["message"]] for w in found])])


def model_test_table(data: ResultsData) -> Table | None:
    """The global model test per observation group (summary.json, ``model_test``)."""
    mt = data.summary.get("model_test")
    if not mt:
        return None
    rows = [[name, _f(t.get("redundancy"), ".1f"), _f(t.get("sigma_factor"), ".3f"), _f(t.get("p_value"), ".3g"),
             {True: "passed", False: "FAILED", None: NA}[t.get("passed")]]
            for name, t in [("all", mt["global"]), *mt["groups"].items()]]
    return Table(["group", "redundancy", "sigma factor", "p-value", f"test (two-sided, alpha {mt['alpha']:g})"], rows,
                 "Global model test: the sigma factor of each group against the a priori model")


def settings_section(data: ResultsData) -> Section:
    """The settings of ``summary.json``, one row per field."""
    rows = []
    for group, values in (data.summary.get("settings") or {}).items():
        if values is None:
            rows.append([group, "", "not recorded"])
            continue
        for key, value in values.items():
            text = ", ".join(str(v) for v in value) if isinstance(value, (list, tuple)) else str(value)
            rows.append([group, key, text])
    items: list[SectionItem] = ([Table(["section", "setting", "value"], rows)] if rows
                                else ["No settings recorded in summary.json."])
    return Section(SECTIONS[11], items)


def sigma0_section(data: ResultsData) -> Section:
    """sigma0, its 95% interval under the a priori model, redundancy, counts and convergence."""
    from scipy.special import gammaincinv  # the chi-square quantile without importing scipy.stats (seconds)
    s = data.summary
    r = s["redundancy"]
    lo, hi = (np.sqrt(2.0 * gammaincinv(r / 2, np.array([0.025, 0.975])) / r) if r and r > 0 else (np.nan, np.nan))
    rows = [["sigma0 (a posteriori, unit weight)", _f(s["sigma0"], ".4f")],
            ["95% range of sigma0 if the a priori model holds", f"{_f(lo, '.4f')} .. {_f(hi, '.4f')}"],
            ["degrees of freedom (redundancy n - u)", str(r)],
            ["observations n (scalar, excluded ones not counted)", str(s.get("n_observations", NA))],
            ["unknowns u", str(s.get("n_unknowns", NA))],
            ["sum of redundancy numbers", _f(s.get("total_redundancy_numbers"), ".2f")],
            ["converged", f"{s.get('converged', NA)} ({s.get('stop_reason', '')}), {s.get('iterations', NA)} iterations"],
            ["image observations / points / fixes",
             f"{s.get('n_image_observations', NA)} / {s.get('n_points', NA)} / {s.get('n_fixes', NA)}"],
            ["fix interval (s)", ", ".join(f"{k} {_f(v, '.2f')}" for k, v in (s.get("fix_interval_s") or {}).items())],
            ["GSD (m)", _f(s["gsd_m"], ".4f")],
            ["heights held (vertical control only)", "none" if not s.get("heights_held") else
             f"{s['heights_held']['points']} points, median sigma {s['heights_held']['sigma_m']:g} m"],
            ["GPS / IMU used", f"{s.get('use_gps', NA)} / {s.get('use_imu', NA)}"],
            ["covariances scaled by sigma0^2", str(s.get("covariances_scaled_by_sigma0", NA))],
            ["flagged observations", str(s.get("blunders_flagged", NA))]]
    test = model_test_table(data)
    return Section(SECTIONS[1], [Table(["quantity", "value"], rows), *([test] if test else [])])


def _group_info(data: ResultsData, group: str) -> list[str]:
    """Redundancy, mean redundancy number and variance factor of a group (from summary.json)."""
    rel = (data.summary.get("reliability") or {}).get("groups", {}).get(group, {})
    vc = (data.summary.get("variance_components") or {}).get(group, {})
    return [_f(rel.get("redundancy"), ".1f"), _f(rel.get("mean_r"), ".3f"), _f(vc.get("variance_factor"), ".3f")]


def group_section(data: ResultsData) -> Section:
    """Residual statistics of the image observations per CCD line, GPS, IMU and control."""
    res = data.residuals
    rows = []
    for ln in data.lines:
        sel = res["line"] == ln
        ok = sel & ~res["flagged"]
        rows.append([f"image:{ln}", str(sel.sum()), str((sel & res["flagged"]).sum()), _f(_rms(res["vx_px"][ok])),
                     _f(_rms(res["vy_px"][ok])), "", "px", _f(_max_abs(np.r_[res["w_x"][ok], res["w_y"][ok]]), ".2f"),
                     *_group_info(data, f"image:{ln}")])
    fr = data.fix_residuals
    for kind in ("gps", "imu"):
        if fr is not None and np.any(fr["sensor"] == kind):
            sel = fr["sensor"] == kind
            ok = sel & ~fr["flagged"]
            w = np.r_[fr["w_x"][ok], fr["w_y"][ok], fr["w_z"][ok]]
            fmt = ".3f" if kind == "gps" else ".5f"
            rows.append([kind, str(sel.sum()), str((sel & fr["flagged"]).sum()), _f(_rms(fr["vx"][ok]), fmt),
                         _f(_rms(fr["vy"][ok]), fmt), _f(_rms(fr["vz"][ok]), fmt), "m" if kind == "gps" else "deg",
                         _f(_max_abs(w), ".2f"), *_group_info(data, kind)])
    ctrl = data.control
    if ctrl is not None and np.any(ctrl["kind"] != "check"):
        sel = ctrl["kind"] != "check"
        ok = sel & ~ctrl["flagged"]
        w = np.r_[ctrl["w_x"][ok], ctrl["w_y"][ok], ctrl["w_z"][ok]]
        rows.append(["control", str(sel.sum()), str((sel & ctrl["flagged"]).sum()), _f(_rms(ctrl["vx"][ok])),
                     _f(_rms(ctrl["vy"][ok])), _f(_rms(ctrl["vz"][ok])), "m", _f(_max_abs(w), ".2f"),
                     *_group_info(data, "control")])
    header = ["group", "count", "flagged", "RMS x/along", "RMS y/across", "RMS z", "unit", "max |w|", "redundancy",
              "mean r", "variance factor"]
    notes = ["RMS and max |w| over the observations not flagged; image residuals v = projected - measured, "
             "control v = adjusted - given, GPS and IMU v = adjusted - observed (fix_residuals.csv; GPS in the "
             "world frame, IMU about the IMU axes)."]
    return Section(SECTIONS[2], [Table(header, rows), *notes, *epoch_lines(data.summary)])


STRIP_LINE_COLUMNS = ("vx_px", "vy_px", "w_x", "w_y", "flagged")  # the columns of residuals.csv the table uses


def _strip_line_row(cols: dict[str, np.ndarray], strip: str, line: str) -> list[str]:
    """A row of the table: ``cols`` holds the observations of one strip and line (or all of a strip, or all)."""
    flagged = cols["flagged"]
    ok = ~flagged
    v = np.hypot(cols["vx_px"][ok], cols["vy_px"][ok])
    return [strip, line, str(flagged.size), str(flagged.sum()), _f(_rms(cols["vx_px"][ok])),
            _f(_rms(cols["vy_px"][ok])), _f(_max_abs(v)), _f(_max_abs(np.r_[cols["w_x"][ok], cols["w_y"][ok]]), ".2f")]


def _codes(values: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """The index of each value in ``names`` (``len(names)`` for any other), compared in C, not object by object."""
    text = values.astype(str)
    out = np.full(text.size, len(names), np.int64)
    for i, name in enumerate(names):
        out[text == name] = i
    return out


def _grouped(res: dict[str, np.ndarray], codes: np.ndarray, n_groups: int) -> list[dict[str, np.ndarray]]:
    """The observations of each group (code 0 .. n_groups - 1) in the order of the file: slices of a stable sort."""
    order = np.argsort(codes, kind="stable")
    sorted_cols = {c: res[c][order] for c in STRIP_LINE_COLUMNS}
    bounds = np.searchsorted(codes[order], np.arange(n_groups + 1))
    return [{c: v[a:b] for c, v in sorted_cols.items()} for a, b in itertools.pairwise(bounds)]


def strip_line_section(data: ResultsData) -> Section:
    """Image residuals per strip and CCD line (and per strip over all lines); groups sorted once, not masked."""
    res = data.residuals
    strips, lines = data.strips, data.lines
    strip_code, line_code = _codes(res["strip"], strips), _codes(res["line"], lines)
    per_strip = _grouped(res, strip_code, len(strips))
    per_pair = _grouped(res, strip_code * (len(lines) + 1) + line_code, len(strips) * (len(lines) + 1))
    rows = []
    for i, s in enumerate(strips):
        for j, ln in enumerate(lines):
            rows.append(_strip_line_row(per_pair[i * (len(lines) + 1) + j], s, ln))
        rows.append(_strip_line_row(per_strip[i], s, "all"))
    rows.append(_strip_line_row({c: res[c] for c in STRIP_LINE_COLUMNS}, "all", "all"))
    header = ["strip", "line", "observations", "flagged", "RMS vx (px)", "RMS vy (px)", "max |v| (px)", "max |w|"]
    return Section(SECTIONS[3], [Table(header, rows), "Statistics over the observations not flagged."])


def blunder_section(data: ResultsData) -> Section:
    """The blunder list (``blunders.csv``), worst first."""
    bl = data.blunders
    if not bl["kind"].size:
        return Section(SECTIONS[4], ["No observation was flagged."])
    rows = []
    for i in range(bl["kind"].size):
        what = bl["point_id"][i] or (f"fix {bl['fix'][i]}" if bl["fix"][i] != "" else "")
        rows.append([str(i + 1), bl["kind"][i], what, bl["strip"][i], bl["line"][i], _f(bl["row"][i], ".1f"),
                     _f(bl["col"][i], ".1f"), _f(bl["time_s"][i], ".3f"), _f(bl["w"][i], ".2f"),
                     f"{_f(bl['size'][i], '.3f')} {bl['unit'][i]}", bl["stage"][i]])
    header = ["#", "kind", "point / fix", "strip", "line", "row", "col", "time (s)", "|w|", "estimated size", "stage"]
    note = ("w of a flagged observation is its prediction test against the final solution; the estimated size is "
            "the residual over the redundancy number (pixels, metres or degrees).")
    return Section(SECTIONS[4], [f"{len(rows)} flagged observations.", Table(header, rows), note])


def _a_priori_sigma(data: ResultsData, group: str) -> str:
    sto = (data.summary.get("settings") or {}).get("stochastic") or {}
    if group.startswith("image"):
        return f"{_f(sto.get('image_sigma_px'), '.3f')} px"
    if group in ("gps", "imu"):
        key, unit = ("gps_sigma_m", "m") if group == "gps" else ("imu_sigma_deg", "deg")
        return " / ".join(_f(v, ".4f") for v in sto.get(key, [])) + f" {unit}"
    return "per point"


def vce_section(data: ResultsData) -> Section:
    """Variance components (``summary.json`` ``variance_components``)."""
    vc = data.summary.get("variance_components")
    gm = data.summary.get("gps_imu_errors_estimated")
    estimated: list[SectionItem] = [] if not gm else [MARKOV_INTRO, Table(list(MARKOV_HEADER), markov_rows(gm))]
    if not vc:
        return Section(SECTIONS[5], ["Variance components were not estimated (adjust with --vce or --vce-groups).",
                                     *estimated])
    rows = [[g, _f(v.get("variance_factor"), ".4f"), _f(v.get("sigma_factor"), ".4f"), _f(v.get("std_error"), ".4f"),
             _f(v.get("redundancy"), ".1f"), "yes" if v.get("estimated", True) else "no", _a_priori_sigma(data, g)]
            for g, v in vc.items() if not g.startswith("_")]
    header = ["group", "variance factor", "sigma factor", "std error", "redundancy", "estimated", "a priori sigma"]
    items: list[SectionItem] = [
        Table(header, rows), "The a posteriori sigma of a group is its a priori sigma times the sigma factor; "
        "a group not estimated (too little redundancy) keeps the factor shown."]
    meta = vc.get("_meta")
    if meta:
        items.append(f"{meta.get('iterations', NA)} iterations, converged: {meta.get('converged', NA)}.")
    return Section(SECTIONS[5], items + estimated)


def _calibration_table(data: ResultsData) -> Table:
    rows = []
    sto = (data.summary.get("settings") or {}).get("stochastic") or {}
    verdicts = {p["name"]: p["verdict"] for p in (data.summary.get("determinability") or {}).get("parameters", [])}
    for key, names, unit, prior in (("misalignment_deg", ("omega", "phi", "kappa"), "deg", "misalignment_sigma_deg"),
                                    ("lever_arm_m", ("x", "y", "z"), "m", "lever_arm_sigma_m")):
        c = data.summary.get(key) or {}
        sig = c.get("sigmas") or [None] * 3
        pri = sto.get(prior) or [None] * 3
        for i, n in enumerate(names):
            variable = key.rsplit("_", 1)[0].replace("_", " ")
            rows.append([variable, n, _f(c.get("values", [None] * 3)[i], ".5f"), _f(sig[i], ".5f"), _f(pri[i], ".5f"),
                         unit, str(c.get("estimated", NA)), verdicts.get(f"{variable} {n}", "")])
    return Table(["variable", "component", "value", "sigma", "a priori sigma", "unit", "estimated", "verdict"], rows)


def determinability_items(data: ResultsData) -> list[SectionItem]:
    """The ``determinability`` of ``summary.json``: a table with the verdict next to each estimate, then the reasons."""
    det = data.summary.get("determinability")
    if not det or not det.get("assessed", True):
        why = (det or {}).get("reason", "calibration not estimated or no covariances")
        return [f"Determinability: not assessed ({why})."]
    params = det.get("parameters") or []
    rows = [[p["name"], _f(p.get("estimate"), ".5f"), _f(p.get("sigma"), ".5f"), _f(p.get("prior_sigma"), ".5f"),
             p.get("unit", ""), _f(p.get("sigma_over_prior"), ".2f"), _f(p.get("sigma_with_free_gps_shift"), ".5f"),
             p.get("verdict", NA)] for p in params]
    items: list[SectionItem] = [Table(["component", "estimate", "sigma", "prior sigma", "unit", "sigma / prior",
                    "sigma, GPS free to shift", "verdict"], rows, "determinability of the calibration")]
    for p in params:
        if p.get("verdict") != "determined":
            items.append(f"{p['name']} ({p['verdict']}, estimate {_f(p.get('estimate'), '.5f')} {p.get('unit', '')}): "
                         + "; ".join(p.get("reasons") or []))
    items.append("sigma / prior on the a priori covariance: near 1 the estimate is its prior, not a result of the data.")
    return items


def additional_parameter_items(data: ResultsData) -> list[SectionItem]:
    """The ``additional_parameters`` of ``summary.json``: one row per parameter (camera, datum, strip GPS)."""
    extra = data.summary.get("additional_parameters")
    if not extra:
        return []
    rows = []
    for p in extra.get("parameters", []):
        unit, k = display_unit(p["name"], p.get("unit", ""))
        high = ", ".join(f"{c['with']} ({c['correlation']:+.2f})" for c in p.get("correlations_above_0.9", [])[:3])
        rows.append([p["name"], _f(p.get("value") * k if p.get("value") is not None else None, ".4f"),
                     _f(p.get("sigma") * k if p.get("sigma") is not None else None, ".4f"),
                     _f(p.get("prior_sigma") * k if p.get("prior_sigma") is not None else None, ".4f"), unit, high])
    items: list[SectionItem] = [Table(["parameter", "value", "sigma", "a priori sigma", "unit",
                                       "correlated above 0.9 with"], rows, "additional parameters")]
    items.append("Camera parameters correct the a priori focal-plane coordinates of each CCD line (ads40tri.model.selfcal); "
                 "the datum is the similarity from the ground to the GPS frame (seed eq. 18: rotation, shift X0, "
                 "scale); strip GPS shifts and drifts are in the GPS frame, drifts from the middle of each strip.")
    if extra.get("adjusted_camera"):
        items.append(f"The adjusted camera is in {extra['adjusted_camera']} (with its per-pixel table).")
    for name, file in (extra.get("adjusted_cameras") or {}).items():  # a block of several cameras
        items.append(f"The adjusted camera {name} is in {file} (with its per-pixel table).")
    return items


def user_variable_items(data: ResultsData) -> list[SectionItem]:
    """The added factors and the ``user_variables`` of ``summary.json``: one row per variable of the user's own."""
    added = data.summary.get("added_factors")
    if not added:
        return []
    items: list[SectionItem] = [f"Added factors: {added['count']} ({added['rows']} rows), error {_f(added['error'])}; "
                                f"their whitened residuals are in {added['residuals']}."]
    rows = []
    for key, var in (data.summary.get("user_variables") or {}).items():
        value = var.get("value", var.get("translation", var.get("theta")))
        shown = " ".join(_f(v, ".6g") for v in np.atleast_1d(value)) if value is not None else NA
        sig = var.get("tangent_sigmas")
        rows.append([key, var["type"], shown, " ".join(_f(v, ".3g") for v in sig) if sig else NA])
    if rows:
        items.append(Table(["key", "type", "value", "sigmas (tangent space)"], rows, "variables of your own"))
    return items


def calibration_section(data: ResultsData) -> Section:
    """Misalignment and lever arm with sigmas, the additional parameters, determinability, correlations and warnings."""
    items: list[SectionItem] = [
        _calibration_table(data), "Misalignment: omega, phi, kappa of sensor_R_imu, sigmas about the IMU axes; "
        "lever arm in the sensor frame.", *additional_parameter_items(data), *user_variable_items(data),
        *determinability_items(data)]
    cc = data.summary.get("calibration_correlations")
    if not cc:
        return Section(SECTIONS[6], items + ["No correlations (calibration not estimated or no covariances)."])
    rows = [[n] + [_f(v, "+.3f") for v in row] for n, row in zip(cc["names"], cc["matrix"])]
    items.append(Table([""] + list(cc["names"]), rows, "correlation coefficients"))
    warn = cc.get("warnings") or []
    items += [f"WARNING: |rho| {w['a']} / {w['b']} = {w['rho']:+.3f} above {cc.get('threshold', 0.9)}" for w in warn]
    if not warn:
        items.append(f"No correlation above |rho| = {cc.get('threshold', 0.9)}.")
    return Section(SECTIONS[6], items)


def check_section(data: ResultsData) -> Section:
    """Check points: errors (adjusted minus given) in metres and GSD, predicted sigmas, RMSE."""
    cp, gsd = data.summary["check_points"], data.summary["gsd_m"]
    if not cp.get("count"):
        return Section(SECTIONS[7], ["No check points."])
    items: list[SectionItem] = []
    ctrl = data.control
    if ctrl is not None and np.any(ctrl["kind"] == "check"):
        pts = {p: i for i, p in enumerate(data.points["point_id"])}
        rows = []
        for j in np.nonzero(ctrl["kind"] == "check")[0]:
            v = [ctrl[c][j] for c in ("vx", "vy", "vz")]
            i = pts.get(ctrl["point_id"][j])
            sig = [data.points[c][i] if i is not None else np.nan for c in ("sx", "sy", "sz")]
            rows.append([ctrl["point_id"][j], *[_f(x, "+.3f") for x in v], *[_f(x / gsd, "+.2f") for x in v],
                         *[_f(x, ".3f") for x in sig]])
        items.append(Table(["point", "vx (m)", "vy (m)", "vz (m)", "vx (GSD)", "vy (GSD)", "vz (GSD)", "sx (m)",
                            "sy (m)", "sz (m)"], rows))
    rm, rg = cp.get("rmse_m") or [None] * 3, cp.get("rmse_gsd") or [None] * 3
    items.append(Table(["", "x", "y", "z"], [["RMSE (m)", *[_f(v, ".3f") for v in rm]],
                                             ["RMSE (GSD)", *[_f(v, ".2f") for v in rg]]],
                       f"{cp['count']} check points, GSD {gsd:.4f} m"))
    return Section(SECTIONS[7], items)


def precision_section(data: ResultsData) -> Section:
    """Point precision per kind (``summary.json`` and ``precision.csv``), metres and GSD."""
    gsd, pr = data.summary["gsd_m"], data.precision
    kinds = dict(zip(data.points["point_id"], data.points["kind"]))
    kind = np.array([kinds.get(p, "?") for p in pr["point_id"]], dtype=object)
    summ = data.summary.get("precision") or {}
    rows = []
    for k in dict.fromkeys(kind):
        sel = (kind == k) & np.isfinite(pr["sx"])
        if not sel.any():
            continue
        s = summ.get(k, {})
        rms = [_rms(pr[c][sel]) for c in ("sx", "sy", "sz")]
        rows.append([k, str(sel.sum()), *[_f(v, ".3f") for v in rms], *[_f(v / gsd, ".2f") for v in rms],
                     _f(s.get("median_a95_m", np.median(pr["a95"][sel]))), _f(s.get("max_a95_m", np.max(pr["a95"][sel])))])
    items: list[SectionItem] = ([Table(["kind", "points", "RMS sx (m)", "RMS sy (m)", "RMS sz (m)", "sx (GSD)",
                                        "sy (GSD)", "sz (GSD)", "median a95 (m)", "max a95 (m)"], rows)]
                                if rows else ["No precision (covariances not computed)."])
    lost = pr["point_id"][~np.isfinite(pr["sx"])]
    if rows and lost.size:
        items.append(f"{lost.size} points without precision (all their rays excluded): {', '.join(lost)}.")
    items.append("a95: semi-major axis of the 95% horizontal error ellipse.")
    return Section(SECTIONS[8], items)


def reliability_section(data: ResultsData) -> Section:
    """Internal and external reliability per group and per strip; the weakest image observations."""
    rel = data.summary.get("reliability")
    if not rel:
        return Section(SECTIONS[9], ["No reliability in summary.json."])
    items: list[SectionItem] = [f"alpha {rel['alpha']}, power {rel['power']}, delta0 {rel['delta0']:.3f}."]
    keys: tuple[str, ...] = ("rows", "redundancy", "mean_r", "min_r", "median_mdb_sigma", "max_mdb_sigma",
                             "median_external_sigma", "max_external_sigma")
    rows = [[g, *[_f(v.get(k), ".3f") if k != "rows" else str(v.get(k)) for k in keys]] for g, v in rel["groups"].items()]
    items.append(Table(["group", "rows", "redundancy", "mean r", "min r", "median MDB (sigma)", "max MDB (sigma)",
                        "median external (sigma)", "max external (sigma)"], rows, "per observation group"))
    keys = ("image_rows", "median_mdb_px", "max_mdb_px", "median_point_shift_m", "max_point_shift_m")
    rows = [[s, *[_f(v.get(k), ".3f") if k != "image_rows" else str(v.get(k)) for k in keys]]
            for s, v in rel.get("strips", {}).items()]
    items.append(Table(["strip", "image rows", "median MDB (px)", "max MDB (px)", "median point shift (m)",
                        "max point shift (m)"], rows, "image observations per strip"))
    items.append(_weakest_table(data))
    return Section(SECTIONS[9], items)


def _weakest_table(data: ResultsData) -> Table:
    """The image observations with the largest minimal detectable blunder."""
    res = data.residuals
    mdb = np.fmax(res["mdb_x_px"], res["mdb_y_px"])
    order = np.argsort(-np.nan_to_num(mdb, nan=-1.0))
    order = order[np.isfinite(mdb[order])][:WEAKEST_SHOWN]
    rows = [[res["point_id"][i], res["strip"][i], res["line"][i], _f(res["mdb_x_px"][i], ".2f"),
             _f(res["mdb_y_px"][i], ".2f")] for i in order]
    return Table(["point", "strip", "line", "MDB x (px)", "MDB y (px)"], rows,
                 f"the {len(rows)} weakest image observations (largest MDB)")


def figures_section(names: Iterable[str]) -> Section:
    """The figures; embedded in the HTML report, listed in the text report."""
    return Section(SECTIONS[10], ["Embedded in report.html: " + ", ".join(names) + "."])


def build_sections(data: ResultsData) -> list[Section]:
    """Every section of the report, in the order of :data:`SECTIONS`."""
    makers = (warnings_section, sigma0_section, group_section, strip_line_section, blunder_section, vce_section,
              calibration_section, check_section, precision_section, reliability_section)
    return [m(data) for m in makers] + [figures_section(FIGURES), settings_section(data)]


def _numeric(cell: object) -> bool:
    """Whether a cell reads as a number (or n/a), so that it is right-aligned."""
    text = str(cell).split(" ")[0]
    try:
        float(text)
    except ValueError:
        return text == NA
    return True


def _text_table(t: Table) -> list[str]:
    """Lines of a fixed-width table: numeric columns right-aligned, the others left."""
    cols = list(zip(t.header, *t.rows))
    widths = [max(len(str(c)) for c in col) for col in cols]
    right = [bool(col[1:]) and all(_numeric(c) or c == "" for c in col[1:]) for col in cols]

    def line(cells: Sequence[object]) -> str:
        return "  ".join(str(c).rjust(w) if r else str(c).ljust(w) for c, w, r in zip(cells, widths, right)).rstrip()

    out = [t.title, ""] if t.title else []
    return out + [line(t.header), "  ".join("-" * w for w in widths), *[line(r) for r in t.rows], ""]


def render_text(sections: list[Section], folder: Path, summary: dict[str, Any]) -> str:
    """The plain-text report."""
    rule = "=" * 78
    out = [rule, "ads40tri bundle adjustment report".center(78), rule, f"results folder: {folder}",
           f"block: {summary.get('block', NA)}", ""]
    for n, sec in enumerate(sections, 1):
        title = f"{n}. {sec.title.upper()}"
        out += [title, "-" * len(title), ""]
        for item in sec.items:
            out += _text_table(item) if isinstance(item, Table) else [item, ""]
    return "\n".join(out) + "\n"


def _html_table(t: Table) -> str:
    e = html.escape
    head = "".join(f"<th>{e(str(c))}</th>" for c in t.header)
    body = "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in t.rows)
    cap = f"<caption>{e(t.title)}</caption>" if t.title else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


CSS = ("body{font-family:sans-serif;margin:2em;max-width:1200px}table{border-collapse:collapse;margin:0.8em 0}"
       "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right;font-size:90%}th{background:#eee}"
       "td:first-child{text-align:left}caption{text-align:left;font-weight:bold;padding:4px 0}"
       "img{max-width:100%;border:1px solid #ddd}")


def render_html(sections: list[Section], figures: dict[str, str], folder: Path, summary: dict[str, Any]) -> str:
    """The self-contained HTML report; ``figures`` maps names to base64 PNG."""
    e = html.escape
    toc = "".join(f'<li><a href="#s{n}">{e(s.title)}</a></li>' for n, s in enumerate(sections, 1))
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>ads40tri report</title><style>{CSS}</style>"
             f"</head><body><h1>ads40tri bundle adjustment report</h1><p>results folder: {e(str(folder))}<br>"
             f"block: {e(str(summary.get('block', NA)))}</p><ol>{toc}</ol>"]
    for n, sec in enumerate(sections, 1):
        parts.append(f'<h2 id="s{n}">{n}. {e(sec.title)}</h2>')
        parts += [_html_table(i) if isinstance(i, Table) else f"<p>{e(i)}</p>" for i in sec.items]
        if sec.title == SECTIONS[10]:
            parts += [f'<h3>{e(name)}</h3><img alt="{e(name)}" src="data:image/png;base64,{png}">'
                      for name, png in figures.items()]
    return "\n".join(parts + ["</body></html>\n"])


def write_report(results_folder: str | PathLike[str], progress: Callable[[str], object] | None = None) -> list[Path]:
    """Write ``report.html`` and ``report.txt`` into a results folder.

    Parameters
    ----------
    results_folder : str or pathlib.Path
        A folder written by ``ads40tri adjust`` or :meth:`Results.write`.
    progress : callable, optional
        ``progress(message)``: a line per stage (each file read, the tables, each figure ``figure 3/6:
        name``, the writing).

    Returns
    -------
    list of pathlib.Path
        The two files written.

    Raises
    ------
    InputError
        If the folder or one of its files is missing or invalid (naming the
        file); nothing is written then.
    """
    say = progress or (lambda message: None)
    folder = Path(results_folder)
    data, drawn = read_with_figures(folder, FIGURES, say)  # errors name the file; nothing is written then
    say(f"read {data.residuals['row'].size} image observations, {data.points['x'].size} points")
    sections: list[Section] = []

    def tables() -> None:  # while a second process draws figures
        say("tables")
        sections.extend(build_sections(data))

    figures = draw_figures(data, FIGURES, say, meanwhile=tables, drawn=drawn)
    say(f"writing {', '.join(REPORT_FILES)}")
    return write_texts({folder / REPORT_FILES[0]: render_html(sections, figures, folder, data.summary),
                       folder / REPORT_FILES[1]: render_text(sections, folder, data.summary)})


__all__ = ["SECTIONS", "Section", "Table", "build_sections", "figure_png_base64", "render_html", "render_text",
           "write_report"]
