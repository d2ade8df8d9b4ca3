"""Warnings of an adjustment: what a user must look at before trusting the results.

Each warning is a dict ``{"code", "message", "concerns"}``; ``summary.json``
carries them as ``warnings`` (first key), the report shows them first, the
command line prints them and ``adjust --strict`` exits with code 3 if there
is any. Codes:

- ``systematic_error_likely``: two or more control points, or more than a
  quarter of them, were flagged, or the control as a whole failed its
  global model test with residuals too large; an unmodelled systematic
  error (camera calibration, datum, coordinate order or CRS) is more likely
  than blunders;
- ``datum_control_kept``: control coordinates beyond the critical value were
  kept because they hold a datum component GPS does not hold;
- ``model_test_failed``: the global model test of an observation group
  failed (:mod:`ads40tri.quality.model_test`);
- ``suspect_input``: a probable input mistake that does not stop the
  adjustment (control x and y swapped, :mod:`ads40tri.model.checks`);
- ``not_converged``: the adjustment stopped before converging;
- ``calibration_correlation``: two calibration parameters correlate beyond
  the warning threshold.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ads40tri.model.checks import control_problems

if TYPE_CHECKING:
    from ads40tri.report.results import Results

SYSTEMATIC_COUNT = 2  # this many flagged control points (or more) ...
SYSTEMATIC_SHARE = 0.25  # ... or more than this share of them: a systematic error is more likely than blunders
SYSTEMATIC_CAUSES = ("a camera calibration that differs from the camera file (try --self-calibration), a datum "
                     "between the GPS frame and the ground (try --datum, or --strip-gps shift for GPS shifts per "
                     "strip), or control coordinates in another order (x and y swapped) or another CRS than the "
                     "block's")


def warning(code: str, message: str, concerns: str | list[str]) -> dict[str, Any]:
    """One warning."""
    return {"code": code, "message": message, "concerns": concerns}


def control_misfit(tests: dict[str, Any] | None) -> dict[str, Any] | None:
    """The control group's global model test if it failed with residuals larger than its sigmas, else None."""
    t = (tests or {}).get("groups", {}).get("control")
    return t if t is not None and t.get("passed") is False and t.get("direction") == "high" else None


def control_warnings(results: Results, tests: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Warnings about the control: a likely systematic error, control kept to hold the datum.

    A systematic error is likely when two or more control points, or more
    than a quarter of them, were flagged, or when the control as a whole
    fails its global model test (``tests``, :func:`ads40tri.quality.model_test.model_tests`)
    with residuals larger than its sigmas: a family-wise threshold may leave
    every single point in while together they disagree with the images and
    the GPS.
    """
    block = results.problem.block
    ctrl = block.control
    used = ctrl.kind != "check"
    n = int(used.sum())
    out: list[dict[str, Any]] = []
    if n == 0:
        return out
    run = results.blunders
    kept = run.kept_control if run is not None and run.kept_control is not None else np.zeros((len(ctrl), 3), bool)
    flagged = (results.flagged("control") | np.any(kept, axis=1)) & used
    ids = [str(v) for v in block.point_ids[ctrl.point[flagged]]]
    misfit = control_misfit(tests)
    if len(ids) >= SYSTEMATIC_COUNT or len(ids) > SYSTEMATIC_SHARE * n:
        out.append(warning(
            "systematic_error_likely",
            f"{len(ids)} of {n} control points were flagged ({', '.join(ids)}): a systematic error is more likely "
            f"than blunders; usual causes: {SYSTEMATIC_CAUSES}", ids))
    elif misfit is not None:
        out.append(warning(
            "systematic_error_likely",
            f"the control points disagree with the block as a whole (global model test of the control: sigma "
            f"factor {misfit['sigma_factor_tested']:.3f}, p = {misfit['p_value']:.2g}) although "
            f"{'none' if not ids else 'only ' + ', '.join(ids)} of {n} was flagged on its own: a systematic error is "
            f"more likely than blunders; usual causes: {SYSTEMATIC_CAUSES}", "control"))
    if kept.any():
        held = [str(v) for v in block.point_ids[ctrl.point[np.any(kept, axis=1)]]]
        parts = [f"{pid} ({'plan' if k[0] else ''}{' and ' if k[0] and k[2] else ''}{'height' if k[2] else ''})"
                 for pid, k in zip(held, kept[np.any(kept, axis=1)])]
        out.append(warning(
            "datum_control_kept",
            f"control kept in although its test failed, because it holds a datum component GPS does not hold: "
            f"{', '.join(parts)}; check these points", held))
    return out


def model_test_warnings(tests: dict[str, Any]) -> list[dict[str, Any]]:
    """A warning for every observation group whose global model test failed."""
    out = []
    alpha = tests["alpha"]
    for name, t in tests["groups"].items():
        if t.get("passed") is False:
            word = "larger" if t["direction"] == "high" else "smaller"
            out.append(warning(
                "model_test_failed",
                f"the global model test of group {name} failed: sigma factor {t['sigma_factor_tested']:.3f} on "
                f"{t['redundancy']:.1f} redundancy (p = {t['p_value']:.2g} < {alpha:g}); its residuals are {word} "
                "than the a priori sigmas say", name))
    return out


def collect(results: Results, summary: dict[str, Any]) -> list[dict[str, Any]]:
    """All warnings of an adjustment, from the results and their summary."""
    out: list[dict[str, Any]] = []
    if not summary.get("converged", True):
        out.append(warning("not_converged", f"the adjustment did not converge ({summary.get('stop_reason')})",
                           "adjustment"))
    tests = summary.get("model_test")
    out += control_warnings(results, tests)
    out += [warning("suspect_input", p.detail, p.path or "input") for p in control_problems(results.problem.block)]
    if tests:
        out += model_test_warnings(tests)
    for w in summary.get("calibration_correlations", {}).get("warnings", []):
        out.append(warning("calibration_correlation",
                           f"{w['a']} and {w['b']} correlate with rho = {w['rho']:+.3f} (weakly determined)",
                           [w["a"], w["b"]]))
    return out


__all__ = ["SYSTEMATIC_COUNT", "SYSTEMATIC_SHARE", "collect", "control_misfit", "control_warnings", "model_test_warnings",
           "warning"]
