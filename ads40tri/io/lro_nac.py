"""ISIS's LRO NAC camera model, applied to ALE ISDs of an older form that leave part of it out.

ISIS's ``LroNarrowAngleCamera`` (``isis/src/lro/objs/LroNarrowAngleCamera/``) times the lines of an LRO NAC
image (NAC-L, NAIF instrument ``-85600``; NAC-R, ``-85610``) from the instrument kernel's constants (kept in
the ISD's ``naif_keywords`` as ``INS<code>_...``) and the label:

* line period ``d = LineExposureDuration (1 + MULTIPLI_LINE_ERROR) + ADDITIVE_LINE_ERROR`` (the kernel's
  ``MULTIPLI_LINE_ERROR`` is 0.0045: 0.45 % longer than the label says);
* start time ``ET(SpacecraftClockPrerollCount) + CONSTANT_TIME_OFFSET + ADDITIONAL_PREROLL d``
  (``ADDITIONAL_PREROLL`` is 1024 lines, about 1.01 s at 0.99 ms per line);
* the focal plane's origin at detector sample ``BORESIGHT_SAMPLE`` of ISIS's detector coordinates, whose first
  pixel's centre is 1; in CSM's (centre 0.5) that is ``BORESIGHT_SAMPLE - 0.5``;
* distortion ``y_undistorted = y / (1 + OD_K y^2)`` across the line only, one scalar ``OD_K``, which the
  ISD's ``lrolrocnac`` model reads the same way (``csm_distortion``).

ALE's LRO drivers write exactly this (``ephemeris_start_time``, ``exposure_duration``,
``detector_center_sample`` of ``ale/drivers/lro_drivers.py``), e.g. the ISDs of ISIS's ``LidarNetwork`` test.
ISDs written before (ISIS's ``observationPair`` test data) give the label's line period, the preroll count's
time as the start and ``BORESIGHT_SAMPLE`` as the centre; their tables (made by ISIS's ``spiceinit``) start
at ISIS's start time, 1024 lines after theirs. Through such an ISD the ground lies 1024 lines plus 0.45 % of
the line from where ISIS sees it, and half a pixel across.

:func:`nac_form` tells, from the ISD alone, which parts an ISD holds: the start time against the preroll
count's ephemeris time that ISIS keeps in ``naif_keywords`` (``CLOCK_ET_-85_<count>_COMPUTED``, the double's
bytes in hexadecimal, little-endian), the line period against the label's ``LineExposureDuration`` (when a
label is given; else taken to be of the start time's form, said so), the detector centre against
``BORESIGHT_SAMPLE``. :func:`with_nac_model` returns the ISD with the parts it lacks applied and a note for
each; the importers call it unless told not to, and report what they did either way.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ads40tri.io.csm_isd import CsmIsd
from ads40tri.io.pvl_text import PvlBlock
from ads40tri.model.csm_linescan import LineScanRate

NAC_CODES = {-85600: "NACL", -85610: "NACR"}
SCLK_CODE = -85                 # LRO's spacecraft clock
START_TOLERANCE_LINES = 0.01    # a start time is of a form when within this of it, lines
RATE_TOLERANCE = 1e-9           # a line period is of a form when within this of it, relative
CENTRE_TOLERANCE_PX = 1e-6
HALF_PIXEL = 0.5                # ISIS's detector samples minus CSM's
KERNEL_KEYS = ("ADDITIONAL_PREROLL", "MULTIPLI_LINE_ERROR", "ADDITIVE_LINE_ERROR", "CONSTANT_TIME_OFFSET",
               "BORESIGHT_SAMPLE")


@dataclass(frozen=True)
class NacForm:
    """What an LRO NAC ISD holds of ISIS's camera model (``True``: held; ``False``: left out; ``None``: unknown).

    Attributes
    ----------
    instrument : str
        ``"NACL"`` or ``"NACR"``.
    preroll, line_time, centre : bool or None
        The start time with the additional preroll, the corrected line period, the detector centre sample in
        CSM's counting.
    constants : dict
        The kernel's constants (``ADDITIONAL_PREROLL`` lines, ``MULTIPLI_LINE_ERROR``, ``ADDITIVE_LINE_ERROR``
        s, ``CONSTANT_TIME_OFFSET`` s, ``BORESIGHT_SAMPLE`` px).
    preroll_et_s : float or None
        Ephemeris time of the preroll count (TDB seconds past J2000), when the ISD keeps it.
    exposure_s : float or None
        The label's ``LineExposureDuration``, seconds, when a label is given.
    how : tuple of str
        How each part was told.
    """

    instrument: str
    preroll: bool | None
    line_time: bool | None
    centre: bool | None
    constants: dict[str, float]
    preroll_et_s: float | None
    exposure_s: float | None
    how: tuple[str, ...]

    @property
    def complete(self) -> bool:
        """True if the ISD holds all of ISIS's model."""
        return bool(self.preroll and self.line_time and self.centre)


def _nac_code(naif: dict[str, Any]) -> int | None:
    for code in NAC_CODES:
        if all(f"INS{code}_{k}" in naif for k in KERNEL_KEYS):
            return code
    return None


def preroll_ephemeris_time(naif: dict[str, Any], count: str | None = None) -> float | None:
    """The ephemeris time of the preroll clock count that ISIS keeps in ``naif_keywords``, or None.

    ``count`` (the label's ``SpacecraftClockPrerollCount``) picks the key; without it the one
    ``CLOCK_ET_-85_..._COMPUTED`` key there is (None if there are several).
    """
    prefix, suffix = f"CLOCK_ET_{SCLK_CODE}_", "_COMPUTED"
    keys = [k for k in naif if k.startswith(prefix) and k.endswith(suffix)]
    if count is not None:
        keys = [k for k in keys if k[len(prefix):-len(suffix)] == count]
    if len(keys) != 1:
        return None
    try:
        return float(struct.unpack("<d", bytes.fromhex(str(naif[keys[0]])))[0])
    except (ValueError, struct.error):
        return None


def _label_value(label: PvlBlock | None, key: str) -> str | None:
    group = None if label is None else label.child("Instrument")
    value = None if group is None else group.value(key)
    return value if isinstance(value, str) and value else None


def nac_form(isd: CsmIsd, label: PvlBlock | None = None) -> NacForm | None:
    """Which parts of ISIS's LRO NAC model ``isd`` holds (see the module notes); None for another sensor."""
    code = _nac_code(isd.naif_keywords)
    if code is None or isd.line_scan_rate.start_lines.size != 1:
        return None
    k = {name: float(isd.naif_keywords[f"INS{code}_{name}"]) for name in KERNEL_KEYS}
    d = float(isd.line_scan_rate.line_durations_s[0])
    how = []
    et = preroll_ephemeris_time(isd.naif_keywords, _label_value(label, "SpacecraftClockPrerollCount"))
    preroll = None
    if et is not None:
        lines = (isd.starting_ephemeris_time_s - et - k["CONSTANT_TIME_OFFSET"]) / d
        preroll = True if abs(lines - k["ADDITIONAL_PREROLL"]) <= START_TOLERANCE_LINES else \
            False if abs(lines) <= START_TOLERANCE_LINES else None
        how.append(f"start time {lines:.4f} lines after the preroll count's time (ISIS: "
                   f"{k['ADDITIONAL_PREROLL']:g})")
    else:
        how.append("start time: the preroll count's time is not in naif_keywords")
    exposure_text = _label_value(label, "LineExposureDuration")
    exposure = None
    try:
        exposure = None if exposure_text is None else float(exposure_text) * 1e-3
    except ValueError:
        exposure = None
    line_time = None
    if exposure is not None:
        corrected = exposure * (1.0 + k["MULTIPLI_LINE_ERROR"]) + k["ADDITIVE_LINE_ERROR"]
        line_time = True if abs(d - corrected) <= RATE_TOLERANCE * d else \
            False if abs(d - exposure) <= RATE_TOLERANCE * d else None
        how.append(f"line period {d * 1e3:.9f} ms against the label's {exposure * 1e3:.6f} ms (ISIS: "
                   f"{corrected * 1e3:.9f} ms)")
    elif preroll is not None:
        line_time = preroll
        how.append("line period: no label to compare with; taken to be of the start time's form")
    centre_isis = k["BORESIGHT_SAMPLE"] - HALF_PIXEL
    sample = isd.camera.detector_center_sample
    centre = True if abs(sample - centre_isis) <= CENTRE_TOLERANCE_PX else \
        False if abs(sample - k["BORESIGHT_SAMPLE"]) <= CENTRE_TOLERANCE_PX else None
    how.append(f"detector centre sample {sample:g} (ISIS's {k['BORESIGHT_SAMPLE']:g} counted from 1: "
               f"{centre_isis:g})")
    return NacForm(NAC_CODES[code], preroll, line_time, centre, k, et, exposure, tuple(how))


def with_nac_model(isd: CsmIsd, form: NacForm) -> tuple[CsmIsd, list[str]]:
    """``isd`` with the parts of ISIS's model that ``form`` says it lacks applied, and a note per change.

    The line period becomes ``d (1 + MULTIPLI_LINE_ERROR) + ADDITIVE_LINE_ERROR`` of the ISD's ``d`` (the
    label's), the start ``ET(preroll) + CONSTANT_TIME_OFFSET + ADDITIONAL_PREROLL d'`` (from the ISD's start
    when the preroll count's time is not known), the detector centre ``BORESIGHT_SAMPLE - 0.5``. Times stay
    counted from the ISD's ``center_ephemeris_time``. Unknown parts are left as they are, with a note.
    """
    k = form.constants
    rate = isd.line_scan_rate
    d = float(rate.line_durations_s[0])
    notes = []
    period = d
    if form.line_time is False:
        period = d * (1.0 + k["MULTIPLI_LINE_ERROR"]) + k["ADDITIVE_LINE_ERROR"]
        notes.append(f"LRO NAC line period {d * 1e3:.6f} ms is the label's: ISIS's {period * 1e3:.9f} ms applied "
                     f"(x (1 + {k['MULTIPLI_LINE_ERROR']:g}) + {k['ADDITIVE_LINE_ERROR']:g} s)")
    start = isd.starting_ephemeris_time_s
    if form.preroll is False or (form.line_time is False and form.preroll and form.preroll_et_s is not None):
        base = form.preroll_et_s if form.preroll_et_s is not None else start
        start = base + k["CONSTANT_TIME_OFFSET"] + k["ADDITIONAL_PREROLL"] * period
        if form.preroll is False:
            notes.append(f"LRO NAC start time lacks the additional preroll: {k['ADDITIONAL_PREROLL']:g} lines "
                         f"({start - isd.starting_ephemeris_time_s:.6f} s) added")
    camera = isd.camera
    if form.centre is False:
        camera = replace(camera, detector_center_sample=k["BORESIGHT_SAMPLE"] - HALF_PIXEL)
        notes.append(f"LRO NAC detector centre sample {isd.camera.detector_center_sample:g} is ISIS's counted from "
                     f"1: {camera.detector_center_sample:g} applied")
    for part, value in (("start time", form.preroll), ("line period", form.line_time), ("detector centre", form.centre)):
        if value is None:
            notes.append(f"LRO NAC {part}: of neither known form; left as the ISD gives it")
    if period == d and start == isd.starting_ephemeris_time_s and camera is isd.camera:
        return (replace(isd, notes=isd.notes + tuple(notes)) if notes else isd), notes
    new_rate = LineScanRate(rate.start_lines.copy(), np.array([start - isd.center_ephemeris_time_s
                                                                + (rate.start_lines[0] - 0.5) * period]),
                            np.array([period]))
    out = replace(isd, line_scan_rate=new_rate, camera=camera, starting_ephemeris_time_s=start,
                  notes=isd.notes + tuple(notes))
    return out, notes


def describe(form: NacForm) -> str:
    """One line: the form of the ISD and how it was told."""
    held = [p for p, v in (("preroll", form.preroll), ("line-time correction", form.line_time),
                           ("detector centre", form.centre)) if v]
    lacks = [p for p, v in (("preroll", form.preroll), ("line-time correction", form.line_time),
                            ("detector centre", form.centre)) if v is False]
    what = "holds ISIS's LRO NAC model" if form.complete else \
        f"an older form: lacks the {', '.join(lacks)}" if lacks else "of a form not told"
    return f"{form.instrument} ISD {what}" + (f" (holds the {', '.join(held)})" if held and lacks else "") + \
        "; " + "; ".join(form.how)


def apply_camera_models(isds: list[CsmIsd], labels: list[PvlBlock | None], apply: bool = True
                        ) -> tuple[list[CsmIsd], dict[str, dict]]:
    """The ISDs with ISIS's LRO NAC model applied where they lack it (``apply``), and a record per NAC image.

    The record (by ISD path) holds ``form`` (:func:`describe`), ``applied`` (the notes of what was changed) and
    ``lacks``; with ``apply`` false the ISDs are returned as read, and an ISD of an older form gets a note that
    it was left so. Images of other sensors are returned as they are, without a record.
    """
    out, records = [], {}
    for isd, label in zip(isds, labels):
        form = nac_form(isd, label)
        if form is None:
            out.append(isd)
            continue
        lacks = [p for p, v in (("preroll", form.preroll), ("line_time", form.line_time), ("centre", form.centre))
                 if v is False]
        notes: list[str] = []
        if apply:
            isd, notes = with_nac_model(isd, form)
        elif lacks:
            note = f"LRO NAC ISD of an older form (lacks {', '.join(lacks)}): left as written (not corrected)"
            isd, notes = replace(isd, notes=isd.notes + (note,)), [note]
        out.append(isd)
        records[isd.path] = {"instrument": form.instrument, "form": describe(form), "lacks": lacks,
                             "corrected": bool(apply and lacks), "notes": notes}
    return out, records


__all__ = ["NAC_CODES", "NacForm", "apply_camera_models", "describe", "nac_form", "preroll_ephemeris_time",
           "with_nac_model"]
