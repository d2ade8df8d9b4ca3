"""An adjusted orientation written back as a CSM line-scan ISD of the schema it was read from.

:func:`adjusted_isd` takes the ISD an image was imported from (its parsed JSON object and its
:class:`~ads40tri.io.csm_isd.CsmIsd`) and the adjusted body-fixed poses of the image's lines, and returns the
same ISD with the orientation replaced; :func:`ads40tri.report.exports.export_isd` makes the poses from a
results folder and writes the files (``ads40tri export isd``).

What is replaced, what is kept
------------------------------
* **Frames as the input had them.** ``instrument_position`` stays in J2000 and ``instrument_pointing`` rotates
  J2000 into the sensor frame, with the input's ``body_rotation`` (J2000 -> body-fixed) kept as it was: the
  adjusted body-fixed poses are taken into J2000 through the input's own body rotation at each sample time, so
  that a reader composing the two (usgscsm, ISIS, ASP, :mod:`ads40tri.model.csm_linescan`) gets the adjusted
  body-fixed poses back, and ``sun_position`` and everything else that refers to J2000 stay valid. The
  pointing's ``constant_rotation`` is kept; the quaternions are its time-dependent part.
* **Samples.** Positions (in the input's ``unit``, km by default) with velocities (central differences of the
  J2000 positions on the sample grid) and quaternions ``(w, x, y, z)`` with ``angular_velocities`` (the
  sensor's, in J2000, rad/s, as ALE writes them) on one grid of equally spaced times over the image's lines.
  ``body_rotation`` is written at the grid's times too (at its first and last only when the input had at most
  two rows: the same rotation, as slerp along one rotation is exact), so that usgscsm's merge of the attitude
  and body-rotation times gives back the grid itself.
* **Kept**: the camera (focal length, detector centre, ``focal2pixel``, summing, distortion), the image size,
  ``naif_keywords``, ``sun_position``, ``radii``, ``reference_height`` and every other element. The line
  times (``line_scan_rate``, ``starting_ephemeris_time``) and the detector centre are kept unless the block's
  own differ from the ISD's (an import that corrected them): then the block's are written (see
  :func:`line_scan_rate_rows` and :func:`camera_fit`), and the export says so. A camera the block calibrated
  (per-line offsets of the focal plane) is written as a turned sensor frame and a moved detector centre.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import numpy as np

from ads40tri.errors import InputError
from ads40tri.geometry.rotation import exp_so3, log_so3, matrix_to_quaternion, quaternion_to_matrix
from ads40tri.io.csm_isd import DEFAULT_POSITION_UNIT, UNITS_M, CsmIsd
from ads40tri.model.block import Strip
from ads40tri.model.csm_linescan import RotationTable, sign_continuous

TIMING_TOLERANCE_S = 1e-9    # the block's line times are the ISD's when they agree to this
CAMERA_UNCHANGED_PX = 1e-5   # the block's camera is the ISD's when it sees the same to this
CAMERA_TOLERANCE_PX = 2e-3   # the ISD's camera, turned and with a moved detector centre, must see the block's to this
SAMPLE_METADATA = {"instrument_position": "spk", "instrument_pointing": "ck", "body_rotation": "ck"}
STALE_STATE_KEYS = ("t0_ephemeris", "dt_ephemeris", "t0_quaternion", "dt_quaternion")


def angular_velocities(times_s: np.ndarray, frame_R_j2000: np.ndarray) -> np.ndarray:
    """Angular velocities (n, 3), rad/s, of the rotating frame in J2000 axes, as ALE writes them beside quaternions.

    ``frame_R_j2000(t + dt) ~ frame_R_j2000(t) Exp(-w dt)``: central differences inside, one-sided at the ends.
    """
    n = times_s.size
    if n < 2:
        return np.zeros((n, 3))
    lo, hi = np.r_[0, np.arange(n - 2), n - 2], np.r_[1, np.arange(2, n), n - 1]
    relative = np.swapaxes(frame_R_j2000[lo], -1, -2) @ frame_R_j2000[hi]
    return -log_so3(relative) / (times_s[hi] - times_s[lo])[:, None]


def _time_dependent(table: RotationTable, matrices: np.ndarray) -> np.ndarray:
    """Quaternions of the time-dependent part of rotations ``constant_rotation @ R(q)`` (sign-continuous)."""
    return sign_continuous(matrix_to_quaternion(table.constant_rotation.T @ matrices))


def _table_dict(original: Any, times_et: np.ndarray, prefix: str) -> dict:
    """A copy of an ISD table's object with its time metadata (``spk_table_start_time`` ...) made the new ones."""
    out = copy.deepcopy(dict(original)) if isinstance(original, Mapping) else {}
    out["ephemeris_times"] = times_et.tolist()
    for key, value in ((f"{prefix}_table_start_time", float(times_et[0])),
                       (f"{prefix}_table_end_time", float(times_et[-1])),
                       (f"{prefix}_table_original_size", int(times_et.size))):
        if key in out:
            out[key] = value
    return out


def ephemeris_times(epoch_et_s: float, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ephemeris times ``epoch + time_s`` as the ISD stores them (doubles, 6e-8 s apart near 3e8 s) and the times
    after ``epoch`` they are exactly: poses sampled at the latter are where the file says they are."""
    et = epoch_et_s + np.asarray(time_s, dtype=float)
    return et, et - epoch_et_s


def line_scan_rate_rows(strip: Strip, center_et_s: float, lines: int) -> list[list[float]]:
    """The ISD's ``line_scan_rate`` rows ``[start line, start time, line duration]`` of the strip's own line times.

    Times are seconds after ``center_et_s``; a segment starts wherever the line period changes (the reader's
    convention, :class:`ads40tri.model.csm_linescan.LineScanRate`: CSM line ``l`` of a segment is exposed at
    ``start time + duration (l - start line + 0.5)``).
    """
    rows = strip.first_row + np.arange(lines, dtype=float)
    t = (strip.epoch_s - center_et_s) + strip.row_to_time(rows)       # ephemeris times keep 6e-8 s only
    if lines < 2:
        return [[0.5, float(t[0] - 0.5 * strip.line_period_s), float(strip.line_period_s)]]
    period = np.diff(t)
    starts = np.r_[0, 1 + np.flatnonzero(np.abs(np.diff(period)) > TIMING_TOLERANCE_S)]
    out = []
    for j in starts:
        duration = float(period[min(j, period.size - 1)])
        out.append([float(j) + 0.5, float(t[j] - 0.5 * duration), duration])
    return out


def timing_differs(isd: CsmIsd, strip: Strip) -> float:
    """Largest difference (s) between the strip's line times and the ISD's, over the image's lines."""
    rows = strip.first_row + np.arange(isd.lines, dtype=float)
    mine = (strip.epoch_s - isd.center_ephemeris_time_s) + strip.row_to_time(rows)
    theirs = isd.line_scan_rate.time(rows - strip.first_row + 0.5)
    return float(np.abs(mine - theirs).max())


def camera_misfit(isd: CsmIsd, samples: np.ndarray, directions: np.ndarray) -> float:
    """Largest image distance (px) between CSM ``(0, samples)`` and where the ISD's camera sees ``directions``
    (n, 3), rays of the block's camera at those samples in the ISD's sensor frame."""
    return float(np.abs(_camera_misfit(isd, samples, directions, np.zeros(4))).max())


def _camera_misfit(isd: CsmIsd, samples: np.ndarray, directions: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Image residuals (2n,) of rays turned by ``exp(p[1:])^T`` and shifted by ``p[0]`` samples against
    ``(0, samples)``."""
    line, sample = isd.camera.image_position(directions @ exp_so3(p[1:]))
    return np.concatenate([line, sample + p[0] - samples])


def camera_fit(isd: CsmIsd, samples: np.ndarray, directions: np.ndarray, iterations: int = 5
               ) -> tuple[float, np.ndarray, float]:
    """A moved detector centre and a turned sensor frame that make the ISD's camera see ``directions`` at
    ``samples``: ``(sample shift, rotation, misfit)``.

    The detector centre moves by the sample shift, image pixels (an offset of the distorted focal plane across
    the line, e.g. an import's corrected centre); the rotation (a rotation vector, rad) turns the ISD's rays as
    ``R @ ray`` (an offset of the undistorted focal plane, e.g. a self-calibrated per-line offset, is almost
    exactly such a rotation for a narrow camera; along the line it stands for a moved detector line as well).
    Gauss-Newton from no change; the misfit is the largest image difference left, px.
    """
    p = np.zeros(4)
    for _ in range(iterations):
        r = _camera_misfit(isd, samples, directions, p)
        jac = np.zeros((r.size, 4))
        for k in range(4):
            step = np.zeros(4)
            step[k] = 1e-6 if k == 0 else 1e-9
            jac[:, k] = (_camera_misfit(isd, samples, directions, p + step)
                         - _camera_misfit(isd, samples, directions, p - step)) / (2 * step[k])
        p = p - np.linalg.lstsq(jac, r, rcond=None)[0]
    misfit = float(np.abs(_camera_misfit(isd, samples, directions, p)).max())
    return float(p[0]), p[1:].copy(), misfit


def _positions(raw: Mapping, isd: CsmIsd, times_et: np.ndarray, body_p: np.ndarray) -> dict:
    """``instrument_position``: the body-fixed positions taken into J2000 by the input's body rotation."""
    t = times_et - isd.center_ephemeris_time_s
    j2000 = np.einsum("nji,nj->ni", isd.body_rotation.matrix(t), body_p)
    velocity = np.gradient(j2000, t, axis=0, edge_order=2 if t.size > 2 else 1) if t.size > 1 else np.zeros((1, 3))
    original = raw.get("instrument_position", {})
    unit = str(original.get("unit", DEFAULT_POSITION_UNIT)).lower() if isinstance(original, Mapping) else "km"
    scale = UNITS_M.get(unit, UNITS_M[DEFAULT_POSITION_UNIT])
    out = _table_dict(original, times_et, SAMPLE_METADATA["instrument_position"])
    out["positions"] = (j2000 / scale).tolist()
    out["velocities"] = (velocity / scale).tolist()
    return out


def _rotation(raw: Mapping, element: str, table: RotationTable, times_et: np.ndarray, matrices: np.ndarray) -> dict:
    """A rotation table (``instrument_pointing`` or ``body_rotation``) at ``times_et`` of ``frame_R_j2000``."""
    out = _table_dict(raw.get(element, {}), times_et, SAMPLE_METADATA[element])
    q = _time_dependent(table, matrices)
    out["quaternions"] = q.tolist()
    had = raw.get(element, {})
    if isinstance(had, Mapping) and had.get("angular_velocities") is not None:
        out["angular_velocities"] = angular_velocities(times_et, quaternion_to_matrix(q)).tolist()
    return out


def adjusted_isd(raw: Mapping[str, Any], isd: CsmIsd, times_et: np.ndarray, positions_m: np.ndarray,
                 body_R_sensor: np.ndarray, strip: Strip | None = None,
                 detector_shift_px: tuple[float, float] = (0.0, 0.0)) -> dict[str, Any]:
    """The ISD ``raw`` (read as ``isd``) with its orientation replaced by adjusted body-fixed poses.

    Parameters
    ----------
    raw : mapping
        The ISD's JSON object as read; not changed.
    isd : CsmIsd
        The same ISD as read by :func:`ads40tri.io.csm_isd.parse_csm_isd`.
    times_et : numpy.ndarray (n,)
        Sample times, ephemeris seconds (TDB past J2000), increasing.
    positions_m : numpy.ndarray (n, 3)
        The sensor's positions, body-fixed, m.
    body_R_sensor : numpy.ndarray (n, 3, 3)
        Rotations from the ISD's sensor frame (the frame of its ``instrument_pointing``) to the body-fixed frame.
    strip : Strip, optional
        The image's strip: its line times are written when they differ from the ISD's.
    detector_shift_px : (float, float)
        Image lines and samples to move the detector centre by (see :func:`camera_fit`).

    Raises
    ------
    InputError
        For sample times that are not increasing or arrays of mismatched shapes.
    """
    times_et = np.asarray(times_et, dtype=float)
    n = times_et.size
    if n < 2 or np.any(np.diff(times_et) <= 0) or positions_m.shape != (n, 3) or body_R_sensor.shape != (n, 3, 3):
        raise InputError(f"expected at least two increasing sample times with a position and a rotation each, got "
                         f"{n} times, positions {positions_m.shape}, rotations {body_R_sensor.shape}", isd.path)
    out = copy.deepcopy(dict(raw))
    t = times_et - isd.center_ephemeris_time_s
    body = isd.body_rotation.matrix(t)                                    # body_R_j2000
    out["instrument_position"] = _positions(raw, isd, times_et, positions_m)
    sensor_R_j2000 = np.swapaxes(body_R_sensor, -1, -2) @ body
    out["instrument_pointing"] = _rotation(raw, "instrument_pointing", isd.instrument_pointing, times_et,
                                           sensor_R_j2000)
    ends = np.array([0, n - 1]) if isd.body_rotation.times_s.size <= 2 else np.arange(n)
    out["body_rotation"] = _rotation(raw, "body_rotation", isd.body_rotation, times_et[ends], body[ends])
    for key in STALE_STATE_KEYS:   # usgscsm's own state of the old tables, where an ISD carries it
        out.pop(key, None)
    if strip is not None and timing_differs(isd, strip) > TIMING_TOLERANCE_S:
        rows = line_scan_rate_rows(strip, isd.center_ephemeris_time_s, isd.lines)
        out["line_scan_rate"] = rows
        out["starting_ephemeris_time"] = isd.center_ephemeris_time_s + rows[0][1]
    d_line, d_sample = detector_shift_px
    if d_line or d_sample:
        centre = copy.deepcopy(dict(out.get("detector_center", {})))
        centre["line"] = isd.camera.detector_center_line + d_line * isd.camera.line_summing
        centre["sample"] = isd.camera.detector_center_sample + d_sample * isd.camera.sample_summing
        out["detector_center"] = centre
    return out


__all__ = ["CAMERA_TOLERANCE_PX", "CAMERA_UNCHANGED_PX", "TIMING_TOLERANCE_S", "adjusted_isd", "angular_velocities",
           "camera_fit", "camera_misfit",
           "ephemeris_times",
           "line_scan_rate_rows", "timing_differs"]
