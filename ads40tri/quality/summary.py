"""Quality-control tables and summaries of an adjusted block.

Files written into a results folder (besides those of :mod:`ads40tri.report.results`):

- ``residuals.csv``: one row per image observation: ``point_id, strip,
  line, row, col, vx_px, vy_px, w_x, w_y, r_x, r_y, mdb_x_px, mdb_y_px,
  flagged`` (standardised residuals, redundancy numbers, minimal detectable
  blunders; for a flagged row ``w`` is the prediction test and ``r``, ``mdb`` nan);
- ``control_residuals.csv``: ``point_id, kind, vx, vy, vz, w_x, w_y, w_z,
  flagged`` (``v = adjusted - given``, metres);
- ``blunders.csv``: every flagged factor, worst first: ``kind, index,
  point_id, strip, line, row, col, fix, time_s, w, size, unit, stage``
  (``index``: the factor's row in ``residuals.csv``, ``fix_residuals.csv``
  or ``control_residuals.csv``, counted from 0); ``size`` is
  the estimated blunder (pixels for image observations, metres for GPS and
  control, degrees for IMU), ``stage`` robust | snooping | too few rays;
- ``fix_residuals.csv``: per fix and sensor (``gps``, ``imu``): ``sensor,
  strip, fix, time_s, vx, vy, vz, w_x, w_y, w_z, r_x, r_y, r_z, flagged``
  (``v`` adjusted minus observed: metres for GPS, degrees for IMU about the
  IMU axes);
- ``precision.csv``: per point ``point_id, sx, sy, sz, a, b, theta_deg,
  a95, b95, sz95, e1, e2, e3`` (error ellipse semi-axes and direction
  counter-clockwise from x, 95% values, ellipsoid semi-axes), metres.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, SupportsFloat, TypeAlias

import numpy as np

from ads40tri.io.tables import FLOAT64, write_table
from ads40tri.quality.blunders import test_size
from ads40tri.quality.model_test import model_tests
from ads40tri.quality.precision import CORRELATION_WARNING, correlations, ellipses
from ads40tri.quality.reliability import MAX_CUSTOM_POINTS, noncentrality

if TYPE_CHECKING:
    from ads40tri.report.results import Results

STAGES = {1: "robust", 2: "snooping", 3: "too few rays"}
NAN = float("nan")
_BlunderRow: TypeAlias = tuple[str, int, str, str, str, float, float, int | str, float, float, float, str, str]
"""A row of ``blunders.csv``: kind, index, point_id, strip, line, row, col, fix, time_s, w, size, unit, stage."""


def _stage_of(results: Results, kind: str) -> np.ndarray:
    run = results.blunders
    size = results.flagged(kind).size
    return np.zeros(size, np.int8) if run is None else run.flagged_by[kind]


def _delta0(results: Results) -> float:
    qs = results.quality_settings
    return noncentrality(test_size(results.problem, qs, results.blunders), qs.power if qs is not None else 0.8)


def image_table(results: Results) -> dict[str, np.ndarray]:
    """Columns of ``residuals.csv``."""
    prob = results.problem
    block = prob.block
    obs = block.observations
    q = results.observation_quality()
    res = results.image_residuals_px()
    w = q.image.standardised
    r = q.image.redundancy
    mdb = q.image.mdb(_delta0(results)) * obs.sigma_px[:, None]
    return {"point_id": block.point_ids[obs.point], "strip": np.array(block.strip_names, dtype=object)[obs.strip],
            "line": block.observation_line_names(), "row": obs.row, "col": obs.col,
            "vx_px": res[:, 0], "vy_px": res[:, 1], "w_x": w[:, 0], "w_y": w[:, 1], "r_x": r[:, 0], "r_y": r[:, 1],
            "mdb_x_px": mdb[:, 0], "mdb_y_px": mdb[:, 1],
            "flagged": np.where(results.flagged("image"), "true", "false")}


def control_table(results: Results) -> dict[str, np.ndarray]:
    """Columns of ``control_residuals.csv``."""
    block = results.problem.block
    ctrl = block.control
    v = results.solution.state.points_m[ctrl.point] - ctrl.xyz_m
    q = results.observation_quality()
    w = q.control.standardised if q.control is not None else np.full((len(ctrl), 3), np.nan)
    w = np.where(ctrl.mask(), w, np.nan)
    return {"point_id": block.point_ids[ctrl.point], "kind": ctrl.kind, "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2],
            "w_x": w[:, 0], "w_y": w[:, 1], "w_z": w[:, 2],
            "flagged": np.where(results.flagged("control"), "true", "false")}


def blunder_table(results: Results) -> dict[str, np.ndarray]:
    """Columns of ``blunders.csv``: flagged factors, worst first."""
    prob = results.problem
    block = prob.block
    q = results.observation_quality()
    rows: list[_BlunderRow] = []
    obs = block.observations
    flagged = np.nonzero(results.flagged("image"))[0]
    w = np.abs(q.image.standardised)
    size = q.image.blunder_estimate * obs.sigma_px[:, None]
    stage = _stage_of(results, "image")
    for j in flagged:
        line = block.strip_camera(int(obs.strip[j])).line_names[obs.line[j]]
        rows.append(("image", int(j), block.point_ids[obs.point[j]], block.strip_names[obs.strip[j]],
                     line, obs.row[j], obs.col[j], "", prob.obs_time_s[j],
                     float(np.nanmax(w[j])), float(np.hypot(*size[j])), "px", STAGES.get(int(stage[j]), "")))
    offset = 0  # rows of fix_residuals.csv: GPS first, then IMU
    for kind, unit, sigmas in (("gps", "m", prob.gps_sigma_m()), ("imu", "deg", prob.imu_sigma_deg())):
        rq = getattr(q, kind)
        if rq is None:
            continue
        base, offset = offset, offset + prob.n_fixes
        st = _stage_of(results, kind)
        for k in np.nonzero(results.flagged(kind))[0]:
            rows.append((kind, base + int(k), "", block.strip_names[prob.fix_strip[k]], "", NAN, NAN, int(prob.fix_local[k]),
                         prob.fix_time_s[k], float(np.nanmax(np.abs(rq.standardised[k]))),
                         float(np.linalg.norm(rq.blunder_estimate[k] * sigmas[k])), unit, STAGES.get(int(st[k]), "")))
    if q.control is not None:
        ctrl = block.control
        st = _stage_of(results, "control")
        for j in np.nonzero(results.flagged("control"))[0]:
            est = np.where(ctrl.mask()[j], q.control.blunder_estimate[j] * ctrl.sigma_m[j], 0.0)
            rows.append(("control", int(j), block.point_ids[ctrl.point[j]], "", "", NAN, NAN, "", NAN,
                         float(np.nanmax(np.abs(q.control.standardised[j]))), float(np.linalg.norm(np.nan_to_num(est))),
                         "m", STAGES.get(int(st[j]), "")))
    rows.sort(key=lambda r: -r[9] if np.isfinite(r[9]) else 0.0)
    names = ("kind", "index", "point_id", "strip", "line", "row", "col", "fix", "time_s", "w", "size", "unit", "stage")
    return {n: np.array([r[i] for r in rows], dtype=object) for i, n in enumerate(names)}


def fix_table(results: Results) -> dict[str, np.ndarray]:
    """Columns of ``fix_residuals.csv`` (GPS rows, then IMU rows)."""
    prob = results.problem
    q = results.observation_quality()
    parts = []
    for kind, sigma in (("gps", prob.gps_sigma_m()), ("imu", prob.imu_sigma_deg())):
        rq = getattr(q, kind)
        if rq is None:
            continue
        v = rq.residual * sigma
        w = rq.standardised
        if kind == "gps":  # no GPS observation in an outage
            v = np.where(prob.gps_outage()[:, None], np.nan, v)
            w = np.where(prob.gps_outage()[:, None], np.nan, w)
        parts.append({"sensor": np.full(prob.n_fixes, kind, dtype=object),
                      "strip": np.array(prob.block.strip_names, dtype=object)[prob.fix_strip],
                      "fix": prob.fix_local, "time_s": prob.fix_time_s,
                      **{f"v{a}": v[:, i] for i, a in enumerate("xyz")},
                      **{f"w_{a}": w[:, i] for i, a in enumerate("xyz")},
                      **{f"r_{a}": rq.redundancy[:, i] for i, a in enumerate("xyz")},
                      "flagged": np.where(results.flagged(kind), "true", "false")})
    if not parts:
        return {}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def precision_table(results: Results) -> dict[str, np.ndarray]:
    """Columns of ``precision.csv`` (NaN without covariances)."""
    block = results.problem.block
    el = results.point_ellipses()
    if results.covariances is None or el is None:  # (both or neither; the first for the type checker)
        cov = np.full((block.n_points, 3, 3), np.nan)
        el = ellipses(cov)
    else:
        cov = results.covariances.points
    sig = np.sqrt(np.einsum("nii->ni", cov))
    # (copies of the shared ellipses' read-only arrays: the columns are the caller's)
    return {"point_id": block.point_ids, "sx": sig[:, 0], "sy": sig[:, 1], "sz": sig[:, 2], "a": el.a.copy(),
            "b": el.b.copy(), "theta_deg": el.theta_deg.copy(), "a95": el.a * el.scale95_2d,
            "b95": el.b * el.scale95_2d, "sz95": el.sz * 1.959963984540054, "e1": el.axes3[:, 0].copy(),
            "e2": el.axes3[:, 1].copy(), "e3": el.axes3[:, 2].copy()}


def _group_reliability(results: Results) -> dict[str, dict[str, float | None]]:
    """Per group and per strip: redundancy, MDB and external reliability (medians and maxima)."""
    from ads40tri.solve.weights import group_masks, group_names

    prob = results.problem
    q = results.observation_quality()
    d0 = _delta0(results)
    out: dict[str, dict[str, float | None]] = {}
    for g in group_names(prob):
        masks = group_masks(prob, g)
        r_all, mdb_all, ext_all = [], [], []
        for kind, mask in masks.items():
            rq = getattr(q, kind)
            if rq is None or not mask.any():
                continue
            sel = mask & rq.active
            r_all.append(rq.redundancy[sel].ravel())
            mdb_all.append(rq.mdb(d0)[sel].ravel())
            ext_all.append(rq.external(d0)[sel].ravel())
        r = np.concatenate(r_all) if r_all else np.zeros(0)
        mdb = np.concatenate(mdb_all) if mdb_all else np.zeros(0)
        ext = np.concatenate(ext_all) if ext_all else np.zeros(0)
        ok = np.isfinite(r)
        out[g] = {"rows": int(ok.sum()), "redundancy": float(np.sum(r[ok])), "mean_r": _stat(np.mean, r[ok]),
                  "min_r": _stat(np.min, r[ok]), "median_mdb_sigma": _stat(np.nanmedian, mdb),
                  "max_mdb_sigma": _stat(np.nanmax, mdb), "median_external_sigma": _stat(np.nanmedian, ext),
                  "max_external_sigma": _stat(np.nanmax, ext)}
    return out


def _stat(fn: Callable[[np.ndarray], SupportsFloat], values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    return float(fn(values)) if values.size else None


def _strip_reliability(results: Results) -> dict[str, dict[str, float | None]]:
    prob = results.problem
    q = results.observation_quality()
    obs = prob.block.observations
    d0 = _delta0(results)
    mdb = q.image.mdb(d0) * obs.sigma_px[:, None]
    # shift of the own point by an undetected MDB: s^2 * MDB * |Q_p,local a^T| (metres)
    assert q.image.point_shift_per_sigma is not None, "image rows carry the shift of their point"
    shift = np.linalg.norm(q.image.point_shift_per_sigma, axis=2) * q.image.mdb(d0) * (q.image.weight**2)[:, None]
    out: dict[str, dict[str, float | None]] = {}
    for i, name in enumerate(prob.block.strip_names):
        sel = (obs.strip == i) & q.image.active
        out[name] = {"image_rows": int(2 * sel.sum()), "median_mdb_px": _stat(np.nanmedian, mdb[sel].ravel()),
                     "max_mdb_px": _stat(np.nanmax, mdb[sel].ravel()),
                     "max_point_shift_m": _stat(np.nanmax, shift[sel].ravel()),
                     "median_point_shift_m": _stat(np.nanmedian, shift[sel].ravel())}
    return out


def quality_summary(results: Results) -> dict[str, object]:
    """The quality part of ``summary.json``."""
    out: dict[str, object] = {
        "blunders_flagged": int(sum(results.flagged(k).sum() for k in ("image", "gps", "imu", "control")))}
    out["blunders_by_kind"] = {k: int(results.flagged(k).sum()) for k in ("image", "gps", "imu", "control")}
    run = results.blunders
    if run is not None:
        out["snooping_rounds"] = run.rounds
        out["snooping"] = {"critical_value": run.limit, "row_alpha": run.row_alpha, "tested_rows": run.tested_rows,
                           "alpha_family": results.quality_settings.alpha_family if results.quality_settings else None,
                           "expected_false_alarms": run.row_alpha * run.tested_rows}
    out["model_test"] = model_tests(results)
    if results.variance_components is not None:
        out["variance_components"] = results.variance_components.as_dict()
    if results.gps_imu_fit is not None:
        out["gps_imu_errors_estimated"] = results.gps_imu_fit.as_dict()
    qs = results.quality_settings
    reliability: dict[str, object] = {"alpha": test_size(results.problem, qs, run), "power": qs.power if qs else 0.8,
                                      "delta0": _delta0(results), "groups": _group_reliability(results),
                                      "strips": _strip_reliability(results)}
    out["reliability"] = reliability
    out["total_redundancy_numbers"] = results.observation_quality().total_redundancy()
    if qs is not None and any(qs.reliability_area):
        chosen = results.points_in_area(qs.reliability_area)
        entry: dict[str, object] = {"area": list(qs.reliability_area), "points": int(chosen.size)}
        if chosen.size > MAX_CUSTOM_POINTS:
            entry["not_computed"] = f"{chosen.size} points in the area; at most {MAX_CUSTOM_POINTS}"
        elif chosen.size:
            entry["strips"] = results.customized_reliability(chosen).summary(results.problem)
        reliability["customized"] = entry
    if results.covariances is not None:
        cov, names = results.covariances.calibration()
        if names:
            rho, warnings = correlations(cov, names)
            out["calibration_correlations"] = {"names": names, "matrix": rho.tolist(),
                                               "warnings": [{"a": a, "b": b, "rho": r} for a, b, r in warnings],
                                               "threshold": CORRELATION_WARNING}
        el = results.point_ellipses()
        assert el is not None, "ellipses come with the covariances"
        kinds = results.point_kinds()
        prec: dict[str, dict[str, float]] = {}
        for kind in ("tie", "check", "full", "horizontal", "vertical"):
            sel = (kinds == kind) & np.isfinite(el.a)
            if np.any(sel):
                prec[kind] = {"count": int(sel.sum()), "median_a95_m": float(np.median(el.a[sel] * el.scale95_2d)),
                              "max_a95_m": float(np.max(el.a[sel] * el.scale95_2d)),
                              "median_sz_m": float(np.median(el.sz[sel])), "max_sz_m": float(np.max(el.sz[sel]))}
        out["precision"] = prec
    return out


def write_quality_tables(results: Results, folder: Path, binary: bool = False) -> None:
    """Write residuals (``binary``: in their binary columnar form), control residuals, blunders and precision tables."""
    f4, f5 = "%.4f", "%.5f"
    write_table(folder / "residuals.csv", image_table(results),
                {"row": f4, "col": f4, "vx_px": f5, "vy_px": f5, "w_x": "%.3f", "w_y": "%.3f", "r_x": f4, "r_y": f4,
                 "mdb_x_px": "%.3f", "mdb_y_px": "%.3f"}, binary)
    if len(results.problem.block.control):
        write_table(folder / "control_residuals.csv", control_table(results),
                    {"vx": f4, "vy": f4, "vz": f4, "w_x": "%.3f", "w_y": "%.3f", "w_z": "%.3f"})
    fixes = fix_table(results)
    if fixes:
        write_table(folder / "fix_residuals.csv", fixes,
                    {"time_s": FLOAT64, **{f"v{a}": "%.6f" for a in "xyz"}, **{f"w_{a}": "%.3f" for a in "xyz"},
                     **{f"r_{a}": "%.4f" for a in "xyz"}})
    bl = blunder_table(results)
    write_table(folder / "blunders.csv", bl, {"row": f4, "col": f4, "time_s": FLOAT64, "w": "%.3f", "size": f4})
    precision_formats = dict.fromkeys(("sx", "sy", "sz", "a", "b", "a95", "b95", "sz95", "e1", "e2", "e3"), "%.6f")
    write_table(folder / "precision.csv", precision_table(results), precision_formats | {"theta_deg": "%.3f"})


__all__ = [
    "blunder_table",
    "control_table",
    "fix_table",
    "image_table",
    "precision_table",
    "quality_summary",
    "write_quality_tables",
]
