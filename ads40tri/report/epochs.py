"""The GPS/IMU quality per epoch in the results: sigmas per fix and GPS outages.

``summary.json`` carries ``gps_imu_epochs`` when a trajectory gives sigmas
per sample or GPS outages (:mod:`ads40tri.model.epoch_quality`): the range
of the sigmas at the fixes, and for every outage its strip, first and last
flagged sample time, the fixes it leaves without GPS and the a posteriori
sigma of those fixes' positions (world x, y, z, from the covariances) beside
the median of the strip's fixes with GPS. The report and the command line
state the outages from it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ads40tri.model.epoch_quality import outage_table

if TYPE_CHECKING:
    from ads40tri.report.results import Results


def _range(v: np.ndarray) -> dict[str, list[float] | None]:
    """Per axis minimum and maximum of (n, 3) values (None when there are none)."""
    if not v.size:
        return {"min": None, "max": None}
    return {"min": [float(x) for x in v.min(axis=0)], "max": [float(x) for x in v.max(axis=0)]}


def epochs_section(results: Results) -> dict[str, Any]:
    """``gps_imu_epochs`` of ``summary.json`` (absent when no trajectory has per-sample quality)."""
    prob = results.problem
    q = prob.quality
    if q is None:
        return {}
    block = prob.block
    with_gps = ~q.gps_outage
    outages = outage_table([s.trajectory for s in block.strips], block.strip_names, prob.fix_strip,
                           prob.fix_time_s, q.gps_outage)
    cov = results.covariances
    sd = None if cov is None else np.sqrt(np.diagonal(cov.fix_position_world, axis1=1, axis2=2))
    for entry in outages:
        entry["fix_position_sigma_m"] = entry["median_sigma_with_gps_m"] = None
        if sd is None:
            continue
        strip = prob.fix_strip == block.strip_names.index(entry["strip"])
        inside = strip & q.gps_outage & (prob.fix_time_s >= entry["start_s"] - prob.fix_interval_s.max()) \
            & (prob.fix_time_s <= entry["end_s"] + prob.fix_interval_s.max())
        if np.any(inside):
            entry["fix_position_sigma_m"] = [float(x) for x in sd[inside].max(axis=0)]
        if np.any(strip & with_gps):
            entry["median_sigma_with_gps_m"] = [float(x) for x in np.median(sd[strip & with_gps], axis=0)]
    return {"gps_imu_epochs": {
        "per_epoch_sigmas": bool(q.per_epoch),
        "gps_sigma_m": _range(q.gps_sigma_m[with_gps]),
        "imu_sigma_deg": _range(q.imu_sigma_deg),
        "n_fixes_without_gps": int(np.count_nonzero(q.gps_outage)),
        "gps_outages": outages,
    }}


def epoch_lines(summary: dict[str, Any]) -> list[str]:
    """Sentences on the sigmas per fix and the GPS outages of a summary (none without ``gps_imu_epochs``)."""
    ep = summary.get("gps_imu_epochs")
    if not ep:
        return []
    lines = []
    if ep["per_epoch_sigmas"]:
        g, i = ep["gps_sigma_m"], ep["imu_sigma_deg"]

        def span(r: dict, fmt: str) -> str:
            if r["min"] is None:
                return "none"
            return " / ".join(f"{a:{fmt}}..{b:{fmt}}" for a, b in zip(r["min"], r["max"]))

        lines.append(f"GPS/IMU sigmas per fix from the trajectories: GPS {span(g, '.3f')} m (x / y / z), "
                     f"IMU {span(i, '.4f')} deg (omega / phi / kappa).")
    for o in ep["gps_outages"]:
        text = (f"GPS outage on strip {o['strip']}, {o['start_s']:.2f} .. {o['end_s']:.2f} s: "
                f"{o['n_fixes_without_gps']} fixes without GPS")
        if o.get("fix_position_sigma_m") is not None and o.get("median_sigma_with_gps_m") is not None:
            inside = " / ".join(f"{v:.3f}" for v in o["fix_position_sigma_m"])
            outside = " / ".join(f"{v:.3f}" for v in o["median_sigma_with_gps_m"])
            text += f", their position sigma up to {inside} m (x / y / z; the strip's fixes with GPS: {outside} m)"
        lines.append(text + ".")
    return lines


__all__ = ["epoch_lines", "epochs_section"]
