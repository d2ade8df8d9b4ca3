"""The ``truth/`` folder of a simulated block, and evaluation against it.

``truth/points.csv`` (``point_id, x, y, z``), ``truth/calibration.json``
(lever arm, misalignment, and the planted systematic errors of
:mod:`ads40tri.simulation.planted`, identity or zeros when none was planted:
``"datum"``, ``"strip_gps"`` per strip, ``"camera"``), ``truth/trajectory_<strip>.csv`` (true sensor
poses: ``time_s, x, y, z, omega_deg, phi_deg, kappa_deg``) and
``truth/image_points_noise_free.csv`` (the exact rows and columns).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import InputError
from ads40tri.geometry.rotation import log_so3, matrix_to_opk, opk_to_matrix
from ads40tri.io.tables import BINARY_SUFFIX, FLOAT64, MAYBE_FLOAT, read_binary_table, read_table, write_table
from ads40tri.model.block import Block, Calibration
from ads40tri.model.camera import Camera
from ads40tri.model.trajectory import Trajectory
from ads40tri.simulation.epochs import epochs_truth
from ads40tri.simulation.planted import Datum, StripGpsError, camera_parameters
from ads40tri.simulation.settings import SimulationSettings
from ads40tri.simulation.terrain import Terrain

TRAJECTORY_TRUTH_RATE_HZ = 100.0  # sample rate of the true trajectory written to truth/


@dataclass
class Truth:
    """What the simulator knows and the adjustment never reads."""

    points_m: np.ndarray  # (P, 3) true point coordinates
    calibration: Calibration  # true lever arm and misalignment
    flights: list  # StripFlight per strip
    gsd_m: float  # nominal GSD
    settings: SimulationSettings = field(default_factory=SimulationSettings)
    row_noise_free: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) exact rows
    col_noise_free: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) exact cols
    terrain: Terrain | None = None  # the true ground surface
    image_blunder_px: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) planted blunder size, 0 = none
    control_blunder_m: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (C,) planted blunder size, 0 = none
    datum: Datum = field(default_factory=Datum.identity)  # planted ground -> GPS similarity (identity: none)
    strip_gps: dict = field(default_factory=dict)  # strip name -> planted StripGpsError (zeros: none)
    camera_values: np.ndarray = field(default_factory=lambda: np.zeros(0))  # planted selfcal.ALL values (zeros: none)
    camera: Camera | None = None  # the true camera that made the observations
    # the block's further cameras (a block of several): (planted selfcal.ALL values, true camera) of each
    other_cameras: tuple = ()
    # strip name -> (times (n,), GPS errors (n, 3) world metres, IMU errors (n, 3) radians about the IMU axes) of the
    # Gauss-Markov GPS/IMU errors at the trajectory samples (empty: the errors were not drawn so)
    trajectory_errors: dict = field(default_factory=dict)



def write_truth(block: Block, truth: Truth, folder: Path) -> None:
    """Write the truth of a simulated block into ``folder`` (created)."""
    folder.mkdir(parents=True, exist_ok=True)
    p = truth.points_m
    write_table(folder / "points.csv", {"point_id": block.point_ids, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2]},
                {"x": "%.6f", "y": "%.6f", "z": "%.6f"})
    cal = {"lever_arm_m": [float(v) for v in truth.calibration.lever_arm_m],
           "misalignment_deg": [float(v) for v in truth.calibration.misalignment_deg],
           "gsd_m": truth.gsd_m, "seed": truth.settings.seed, "ideal": truth.settings.ideal}
    cal.update(_planted_truth(block, truth))
    cal.update(epochs_truth(truth.settings, block.strip_names))  # the sigma profile and the GPS outage, if any
    if truth.trajectory_errors:
        cal["gps_imu_errors"] = _markov_truth(block, truth, folder)
    (folder / "calibration.json").write_text(json.dumps(cal, indent=2) + "\n", encoding="utf-8")
    for st, flight in zip(block.strips, truth.flights):
        t0, t1 = st.trajectory.span
        t = np.arange(t0, t1, 1.0 / TRAJECTORY_TRUTH_RATE_HZ)
        rot, centre = flight.poses(t)
        opk = matrix_to_opk(rot)
        write_table(folder / f"trajectory_{st.name}.csv",
                    {"time_s": t, "x": centre[:, 0], "y": centre[:, 1], "z": centre[:, 2],
                     "omega_deg": opk[:, 0], "phi_deg": opk[:, 1], "kappa_deg": opk[:, 2]},
                    {"time_s": FLOAT64, "x": "%.6f", "y": "%.6f", "z": "%.6f",
                     "omega_deg": "%.10f", "phi_deg": "%.10f", "kappa_deg": "%.10f"})
    obs = block.observations
    write_table(folder / "image_points_noise_free.csv",
                {"point_id": block.point_ids[obs.point], "strip": np.array(block.strip_names, dtype=object)[obs.strip],
                 "line": block.observation_line_names(),
                 "row": truth.row_noise_free, "col": truth.col_noise_free},
                {"row": "%.9f", "col": "%.9f"})


def _planted_truth(block: Block, truth: Truth) -> dict:
    """The planted systematic errors as written to ``calibration.json`` (identity / zeros when none).

    The camera's as ``"camera"``; with several cameras each by its name in ``"cameras"``.
    """
    planted = [truth.camera_values] + [v for v, _ in truth.other_cameras]
    cameras = {}
    for name, cam, values in zip(block.camera_names, block.cameras, planted):
        params = camera_parameters(cam)
        cameras[name] = params.as_dict(values if values.size == params.size else np.zeros(params.size))
    strip_gps = {}
    for st in block.strips:
        err = truth.strip_gps.get(st.name) or StripGpsError(np.zeros(3), np.zeros(3), st.mid_scan_time_s())
        strip_gps[st.name] = err.as_dict()
    out = {"datum": truth.datum.as_dict(), "strip_gps": strip_gps}
    if block.n_cameras == 1:
        return {**out, "camera": cameras[block.camera_names[0]]}
    return {**out, "cameras": cameras}


def _markov_truth(block: Block, truth: Truth, folder: Path) -> dict:
    """Write ``gps_imu_errors_<strip>.csv`` (the drawn errors); their sigmas and correlation times."""
    s = truth.settings
    for st in block.strips:
        t, gps, imu = truth.trajectory_errors[st.name]
        deg = np.degrees(imu)
        write_table(folder / f"gps_imu_errors_{st.name}.csv",
                    {"time_s": t, "gps_x_m": gps[:, 0], "gps_y_m": gps[:, 1], "gps_z_m": gps[:, 2],
                     "imu_x_deg": deg[:, 0], "imu_y_deg": deg[:, 1], "imu_z_deg": deg[:, 2]},
                    {"time_s": FLOAT64, **{f"gps_{a}_m": "%.7f" for a in "xyz"},
                     **{f"imu_{a}_deg": "%.9f" for a in "xyz"}})
    white = (0.0, 0.0) if s.ideal else (s.gps_white_m, s.imu_white_deg)  # ideal: the process at the fixes alone
    slow = np.sqrt(np.maximum(np.square(s.gps_sigma_m) - white[0]**2, 0.0))
    slow_imu = np.sqrt(np.maximum(np.square(s.imu_sigma_deg) - white[1]**2, 0.0))
    f = s.true_sigma_factors
    return {"model": "gauss-markov", "gps_sigma_m": [float(v) * f[1] for v in slow], "gps_tau_s": s.gps_tau_s,
            "gps_white_m": white[0] * f[1], "imu_sigma_deg": [float(v) * f[2] for v in slow_imu],
            "imu_tau_s": s.imu_tau_s, "imu_white_deg": white[1] * f[2],
            "files": [f"gps_imu_errors_{st.name}.csv" for st in block.strips]}


def _truth_folder(path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    if (path / "points.csv").is_file() and (path / "calibration.json").is_file():
        return path
    if (path / "truth" / "points.csv").is_file():
        return path / "truth"
    raise InputError("no truth here: expected points.csv and calibration.json (or a block folder with truth/)", path)


def _rmse(err: np.ndarray) -> list[float | None]:
    return [float(v) for v in np.sqrt(np.mean(err**2, axis=0))] if err.size else [None] * 3


def evaluate_results(results_folder: str | os.PathLike[str], truth_folder: str | os.PathLike[str]) -> dict:
    """Errors of an adjustment against the simulated truth.

    Returns a dict with point errors (tie, check, control; RMSE in metres and
    GSD), calibration errors, and the per-line orientation errors against the
    true trajectory (RMS of position in metres and attitude in degrees).
    """
    results_folder = Path(results_folder)
    truth = _truth_folder(truth_folder)
    res = read_table(results_folder / "points.csv", {"point_id": str, "x": float, "y": float, "z": float, "kind": str},
                     {"sx": MAYBE_FLOAT, "sy": MAYBE_FLOAT, "sz": MAYBE_FLOAT})
    tru = read_table(truth / "points.csv", {"point_id": str, "x": float, "y": float, "z": float})
    lookup = {pid: i for i, pid in enumerate(tru["point_id"])}
    missing = [pid for pid in res["point_id"] if pid not in lookup]
    if missing:
        raise InputError(f"point {missing[0]} is not in the truth", truth / "points.csv")
    idx = np.array([lookup[p] for p in res["point_id"]], dtype=np.int64)
    est = np.column_stack([res["x"], res["y"], res["z"]])
    true = np.column_stack([tru["x"], tru["y"], tru["z"]])[idx]
    err = est - true
    cal = json.loads((truth / "calibration.json").read_text(encoding="utf-8"))
    gsd = float(cal["gsd_m"])
    points: dict[str, dict] = {}
    out: dict[str, object] = {"gsd_m": gsd, "points": points}
    for kind in ("tie", "check", "full", "horizontal", "vertical"):
        sel = res["kind"] == kind
        if np.any(sel):
            rm = _rmse(err[sel])
            entry = {"count": int(sel.sum()), "rmse_m": rm, "rmse_gsd": [None if v is None else v / gsd for v in rm]}
            if "sx" in res and np.all(np.isfinite(res["sx"][sel])):
                sig = np.column_stack([res["sx"], res["sy"], res["sz"]])[sel]
                entry["mean_normalised_error_squared"] = [float(v) for v in np.mean((err[sel] / sig) ** 2, axis=0)]
            points[kind] = entry
    summary_path = results_folder / "summary.json"
    consistency: dict[str, object] = {}
    out["consistency"] = consistency
    scaled = None
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        calibration = _calibration_errors(summary, cal)
        out["calibration"] = calibration
        consistency["calibration"] = calibration_z_scores(calibration)
        scaled = summary.get("covariances_scaled_by_sigma0")
    check = res["kind"] == "check"
    if np.any(check) and "sx" in res and np.all(np.isfinite(res["sx"][check])):
        ids = [str(v) for v in np.asarray(res["point_id"])[check]]
        sig = np.column_stack([res["sx"], res["sy"], res["sz"]])[check]
        joint = _check_covariance(results_folder, ids)
        consistency["check_points"] = {**nees(err[check], sig, joint), "covariances_scaled_by_sigma0": scaled}
    out["orientation"] = _orientation_errors(results_folder, truth)
    return out


def nees(errors: np.ndarray, sigmas: np.ndarray, joint: np.ndarray | None) -> dict[str, object]:
    """Normalised estimation error squared of points: ``e^T C^-1 e`` with its dof and two-sided 95% chi-square band.

    ``errors`` and ``sigmas`` (n, 3), metres; ``joint`` the (3n, 3n)
    covariance of the points in that order (None: the sigmas alone, points
    and axes taken as uncorrelated).
    """
    from scipy.special import chdtri  # scipy.special, not scipy.stats: the latter takes 0.4 s to import

    e = np.asarray(errors, float).ravel()
    value = float(e @ np.linalg.solve(joint, e)) if joint is not None else float(np.sum((e / np.ravel(sigmas)) ** 2))
    lo, hi = (float(v) for v in chdtri(e.size, [0.975, 0.025]))
    return {"nees": value, "dof": int(e.size), "band_95": [lo, hi], "inside_band": bool(lo <= value <= hi),
            "joint": joint is not None,
            "mean_normalised_error_squared": [float(v) for v in np.mean((errors / sigmas) ** 2, axis=0)]}


def calibration_z_scores(calibration: dict) -> dict[str, object]:
    """Mean z^2 and largest |z| of the estimated calibration parameters against the truth, per group and pooled.

    ``z = error / sigma`` of every parameter with a sigma (``error_over_sigma``
    in :func:`evaluate_results`'s ``calibration``).
    """
    def collect(node: object, into: list[float]) -> list[float]:
        if isinstance(node, dict):
            if "error_over_sigma" in node:
                into.extend(v for v in node["error_over_sigma"] if np.isfinite(v))
            else:
                for v in node.values():
                    collect(v, into)
        return into

    def stats_of(z: list[float]) -> dict[str, object]:
        a = np.asarray(z, float)
        return {"count": int(a.size), "mean_z2": float(np.mean(a**2)) if a.size else None,
                "max_abs_z": float(np.max(np.abs(a))) if a.size else None}

    groups = {k: stats_of(collect(v, [])) for k, v in calibration.items()}
    return {"all": stats_of(collect(calibration, [])), **groups}


def _check_covariance(results_folder: Path, ids: list[str]) -> np.ndarray | None:
    """The check points' joint covariance from ``check_covariance.csv`` in the order of ``ids``; None without the file."""
    from ads40tri.report.results import CHECK_COVARIANCE

    path = results_folder / CHECK_COVARIANCE
    if not path.is_file():
        return None
    t = read_table(path, {"point_i": str, "axis_i": str, "point_j": str, "axis_j": str, "covariance_m2": float})
    where = {pid: k for k, pid in enumerate(ids)}
    axis = {"x": 0, "y": 1, "z": 2}
    cov = np.full((3 * len(ids), 3 * len(ids)), np.nan)
    for row, (pi, ai, pj, aj, v) in enumerate(zip(t["point_i"], t["axis_i"], t["point_j"], t["axis_j"], t["covariance_m2"])):
        if pi not in where or pj not in where or ai not in axis or aj not in axis:
            raise InputError(f"row {row + 2}: expected a check point of points.csv and an axis x, y or z", path)
        a, b = 3 * where[pi] + axis[ai], 3 * where[pj] + axis[aj]
        cov[a, b] = cov[b, a] = v
    if np.isnan(cov).any():
        raise InputError("expected an entry for every pair of check points and axes", path)
    return cov


def _calibration_errors(summary: dict, cal: dict) -> dict:
    out = {}
    for key in ("lever_arm_m", "misalignment_deg"):
        est = summary.get(key, {})
        out[key] = _pair({"values": est.get("values", [np.nan] * 3), "sigmas": est.get("sigmas", [None] * 3)}, cal[key])
    extra = summary.get("additional_parameters")
    if extra:
        out["additional_parameters"] = _additional_errors(extra, cal)
    return out


def _pair(est: dict[str, Any], truth: ArrayLike) -> dict:
    """Error, sigma and their ratio of an estimate with ``values``/``sigmas`` (or ``value``/``sigma``)."""
    values: Any = est.get("values", est.get("value"))  # JSON: a number or a list of them
    sigmas: Any = est.get("sigmas", est.get("sigma"))  # JSON: as the values, None for a sigma not known
    vals = np.atleast_1d(np.array(values, float))
    sig = np.atleast_1d(np.array([np.nan if v is None else v for v in np.atleast_1d(sigmas)], float))
    e = vals - np.atleast_1d(np.asarray(truth, float))
    return {"error": [float(v) for v in e], "sigma": [float(v) for v in sig], "error_over_sigma": [float(v) for v in e / sig]}


def _camera_errors(cam: dict, t: dict) -> dict:
    """Errors of one camera's estimated parameters (``summary.json``) against the planted ones (``t``)."""
    entry = {n: _pair(v, t.get(n, 0.0)) for n, v in cam.items() if n != "lines"}

    def true_value(line: str, name: str) -> float:
        own = t.get("lines", {}).get(line, {})
        if name == "focal_per_line":  # a line's whole focal correction: the common one and its own
            return float(t.get("focal", 0.0)) + float(own.get("focal_per_line", 0.0))
        return float(own.get(name, 0.0))

    entry["lines"] = {ln: {n: _pair(v, true_value(ln, n)) for n, v in params.items()}
                      for ln, params in cam.get("lines", {}).items()}
    return entry


def _additional_errors(extra: dict, cal: dict) -> dict:
    """Errors of the estimated datum, strip GPS and camera parameters against the planted ones."""
    out: dict[str, object] = {}
    if "datum" in extra and "datum" in cal:
        d, t = extra["datum"], cal["datum"]
        out["datum"] = {"rotation_rad": _pair(d["rotation_rad"], t["rotation_rad"]),
                        "shift_m": _pair(d["shift_m"], t["shift_m"]),
                        "scale_ppm": _pair(d["scale_ppm"], t["scale_ppm"])}
    if "strip_gps" in extra and "strip_gps" in cal:
        strip_gps: dict[str, dict] = {}
        out["strip_gps"] = strip_gps
        for name, e in extra["strip_gps"].items():
            t = cal["strip_gps"].get(name, {})
            strip_gps[name] = {k: _pair(e[k], t.get(k, [0.0, 0.0, 0.0])) for k in ("shift_m", "drift_m_s") if k in e}
    if "camera" in extra and "camera" in cal:
        out["camera"] = _camera_errors(extra["camera"], cal["camera"])
    if "cameras" in extra and "cameras" in cal:  # several cameras, each against its own planted error
        out["cameras"] = {name: _camera_errors(cam, cal["cameras"].get(name, {})) for name, cam in extra["cameras"].items()}
    z: dict[str, Any] = calibration_z_scores(out)["all"]  # type: ignore[assignment]
    out["max_abs_error_over_sigma"], out["count"] = z["max_abs_z"], z["count"]
    return out


def _orientation_errors(results_folder: Path, truth: Path) -> dict:
    out = {}
    paths = {p.stem: p for p in sorted(results_folder.glob(f"orientation_*{BINARY_SUFFIX}"))}
    paths.update((p.stem, p) for p in sorted(results_folder.glob("orientation_*.csv")))  # the binary form, or CSV
    for stem, path in sorted(paths.items()):
        name = stem[len("orientation_"):]
        tpath = truth / f"trajectory_{name}.csv"
        if not tpath.is_file():
            continue
        cols = ("time_s", "x", "y", "z", "omega_deg", "phi_deg", "kappa_deg")
        est = (read_binary_table(path, cols) if path.suffix == BINARY_SUFFIX
               else read_table(path, dict.fromkeys(cols, float)))
        tru = read_table(tpath, dict.fromkeys(cols, float))
        t = est["time_s"]
        true_traj = Trajectory(tru["time_s"], np.column_stack([tru[c] for c in ("x", "y", "z")]),
                               opk_to_matrix(np.column_stack([tru[c] for c in cols[4:]])), str(tpath))
        ok = (t >= tru["time_s"][0]) & (t <= tru["time_s"][-1])
        pos_t, rot_t = true_traj.interpolate(t[ok])
        pos_e = np.column_stack([est[c][ok] for c in ("x", "y", "z")])
        rot_e = opk_to_matrix(np.column_stack([est[c][ok] for c in cols[4:]]))
        rot_err = log_so3(np.swapaxes(rot_t, -1, -2) @ rot_e)
        out[name] = {"lines": int(ok.sum()), "position_rms_m": _rmse(pos_e - pos_t),
                     "attitude_rms_deg": [float(np.degrees(v)) for v in np.sqrt(np.mean(rot_err**2, axis=0))]}
    return out


def without_planted(block: Block, truth: Truth) -> Block:
    """The block with its planted image blunders and blundered control entries deleted (points left with too few
    rays dropped): the reference a blunder detection is held against."""
    from ads40tri.model.checks import drop_orphans

    obs, ctrl = block.observations, block.control
    keep, kc = truth.image_blunder_px == 0, truth.control_blunder_m == 0
    o = replace(obs, **{f.name: getattr(obs, f.name)[keep] for f in fields(obs)})
    c = replace(ctrl, **{f.name: getattr(ctrl, f.name)[kc] for f in fields(ctrl)})
    return drop_orphans(replace(block, observations=o, control=c))[0]


__all__ = ["TRAJECTORY_TRUTH_RATE_HZ", "Truth", "calibration_z_scores", "evaluate_results", "nees", "without_planted",
           "write_truth"]
