"""Images taken together, as one strip with a multi-line camera: LRO NAC-L and NAC-R of one observation.

The two LRO NACs expose their lines at the same times through the same spacecraft pointing: their ISDs hold
the same line times and the same spacecraft positions, and their pointings differ by the fixed mounting of
the cameras on the spacecraft (about 2.8 degrees across the track and a half turn about the boresight). That
is a multi-line camera with one trajectory, the package's model of a three-line camera (jigsaw's
``observations=yes`` would share the pointing of the images of one observation, but ISIS's serial-number rule
for the NAC makes each image an observation of its own). So images taken together make one strip here:

* **Grouping** (:func:`observation_groups`): images of one platform whose line times agree within
  :data:`SAME_TIME_LINES` over the whole image (the same start, line period and number of lines) and whose
  spacecraft positions agree within :data:`SAME_POSITION_M` over it, e.g. NAC-L and NAC-R with the same
  spacecraft clock start. Each image is a group of its own when told to keep them separate.
* **Strip**: the first image's (its line times and its trajectory, as :func:`~ads40tri.io.csm_block.isd_strip`
  makes it).
* **Camera**: one CCD line per image, named as the image, with a look table at every sample: each image's
  rays (:meth:`~ads40tri.model.csm_linescan.CsmCamera.look_direction`) turned into the first image's sensor
  frame by their relative orientation at the middle line, ``first_R_other = body_R_first(t).T @
  body_R_other(t)``, then to the package's focal plane as for one image.
* **What the ISDs disagree on**: the relative orientation at other lines (the NACs' frames come from their
  own CK, and the ISDs' tables are sampled apart) and the positions are compared with the middle line's; the
  largest differences (microradians and pixels; metres) are reported, as they are what the shared trajectory
  leaves out.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ads40tri.errors import InputError
from ads40tri.io.csm_block import (
    PLANETARY_STOCHASTIC,
    SCHEME,
    CsmImport,
    image_name,
    images_frame,
    isd_camera,
    isd_strip,
    sensor_R_csm,
    write_import,
)
from ads40tri.io.csm_isd import CsmIsd, read_csm_isd
from ads40tri.io.isis_labels import label_beside, read_label
from ads40tri.io.lro_nac import apply_camera_models
from ads40tri.model.block import Block, Calibration, ControlPoints, ImageObservations
from ads40tri.model.camera import Camera, CcdLine
from ads40tri.settings import BlockSettings, ModelSwitches

SAME_TIME_LINES = 0.01       # images taken together: line times within this many lines over the image
SAME_POSITION_M = 1.0        # and spacecraft positions within this over it
CHECK_LINES = 9              # lines over the image at which the images' poses are compared


@dataclass(frozen=True)
class Group:
    """Images taken together: their indices (the first gives the strip) and how well their poses agree.

    Attributes
    ----------
    images : tuple of int
        Indices into the images given, the first the reference.
    rotation_urad, rotation_px : float
        Largest change over the image of an image's orientation relative to the first's, from the middle line's
        (microradians; and in pixels of the first image's instantaneous field of view).
    position_m : float
        Largest distance between an image's and the first's spacecraft positions over the image.
    """

    images: tuple[int, ...]
    rotation_urad: float = 0.0
    rotation_px: float = 0.0
    position_m: float = 0.0


def _check_lines(isd: CsmIsd) -> np.ndarray:
    return np.linspace(0.5, isd.lines - 0.5, CHECK_LINES)


def _same_times(a: CsmIsd, b: CsmIsd) -> bool:
    if a.lines != b.lines or a.platform != b.platform:
        return False
    ta = a.line_scan_rate.time(_check_lines(a)) + a.center_ephemeris_time_s
    tb = b.line_scan_rate.time(_check_lines(a)) + b.center_ephemeris_time_s
    period = float(a.line_scan_rate.line_durations_s[0])
    return bool(np.abs(ta - tb).max() <= SAME_TIME_LINES * period)


def _pose_differences(first: CsmIsd, other: CsmIsd) -> tuple[float, float, np.ndarray]:
    """Largest change of ``other``'s orientation relative to ``first``'s (rad) and of their positions (m) over the
    image, and the relative orientation ``first_R_other`` (CSM sensor frames) at the middle line."""
    mf, mo = first.model(SCHEME), other.model(SCHEME)
    lines = _check_lines(first)
    t_first = first.line_scan_rate.time(lines)
    t_other = t_first + first.center_ephemeris_time_s - other.center_ephemeris_time_s
    rel = np.swapaxes(mf.trajectory.body_R_sensor(t_first), -1, -2) @ mo.trajectory.body_R_sensor(t_other)
    middle = rel[CHECK_LINES // 2]
    change = np.swapaxes(rel, -1, -2) @ middle
    angle = np.arccos(np.clip((np.trace(change, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0))
    distance = np.linalg.norm(mf.trajectory.position(t_first) - mo.trajectory.position(t_other), axis=-1)
    return float(angle.max()), float(distance.max()), middle


def observation_groups(isds: Sequence[CsmIsd], separate: bool = False) -> list[Group]:
    """The images in groups of images taken together (see the module notes), in the order of their first image."""
    groups: list[list[int]] = []
    for k, isd in enumerate(isds):
        for g in groups if not separate else ():
            first = isds[g[0]]
            if _same_times(first, isd) and _pose_differences(first, isd)[1] <= SAME_POSITION_M:
                g.append(k)
                break
        else:
            groups.append([k])
    out = []
    for g in groups:
        rotation, position = 0.0, 0.0
        for k in g[1:]:
            r, p, _ = _pose_differences(isds[g[0]], isds[k])
            rotation, position = max(rotation, r), max(position, p)
        ifov = isds[g[0]].camera.sample_summing * 1e-3 / float(np.hypot(*isds[g[0]].camera.focal2pixel_samples[1:])) \
            / isds[g[0]].camera.focal_length_m
        out.append(Group(tuple(g), rotation * 1e6, rotation / ifov, position))
    return out


def _look_line(isd: CsmIsd, name: str, package_R_csm: np.ndarray, focal_length_m: float) -> CcdLine:
    """A CCD line with a look table at every sample of ``isd``, its rays turned by ``package_R_csm``."""
    cols = np.arange(1, isd.samples + 1, dtype=float)
    d = isd.camera.look_direction(cols - 0.5) @ package_R_csm.T
    if np.any(d[:, 2] >= 0.0):
        raise InputError("the look directions of the image point away from the first image's; expected images "
                         "taken together", isd.path)
    x, y = -focal_length_m * d[:, 0] / d[:, 2], -focal_length_m * d[:, 1] / d[:, 2]
    if not (np.all(np.diff(y) > 0) or np.all(np.diff(y) < 0)):
        raise InputError("optical_distortion: the look directions across the image are not monotonic; expected one "
                         "line of pixels", isd.path)
    order = np.argsort(y)
    crosses = y[order][0] <= 0.0 <= y[order][-1]
    principal = float(np.interp(0.0, y[order], cols[order])) if crosses else float(cols[np.argmin(np.abs(y))])
    x_m = float(np.interp(principal, cols, x)) if crosses else float(np.mean(x))
    return CcdLine(name, x_m, isd.samples, principal, 0.0, cols, x, y, 1)


def group_camera(isds: Sequence[CsmIsd], names: Sequence[str]) -> Camera:
    """The camera of images taken together: one CCD line per image in the first image's sensor frame."""
    first = isds[0]
    package_R_first = sensor_R_csm(first)
    f = first.camera.focal_length_m
    lines = []
    for isd, name in zip(isds, names):
        first_R_other = np.eye(3) if isd is first else _pose_differences(first, isd)[2]
        lines.append(_look_line(isd, name, package_R_first @ first_R_other, f))
    pitch = first.camera.sample_summing * 1e-3 / float(np.hypot(*first.camera.focal2pixel_samples[1:]))
    return Camera(f, pitch, tuple(lines))


def group_name(names: Sequence[str]) -> str:
    """The strip and camera name of a group: its images' names joined by ``-``."""
    return "-".join(names)


def strips_of_images(groups: Sequence[Group], n_images: int) -> tuple[np.ndarray, np.ndarray]:
    """Per image (in the order given): the index of its strip and of its CCD line in the strip's camera."""
    strip, line = np.zeros(n_images, dtype=np.int64), np.zeros(n_images, dtype=np.int64)
    for k, g in enumerate(groups):
        strip[list(g.images)] = k
        line[list(g.images)] = np.arange(len(g.images))
    return strip, line


def grouped_block(isds: Sequence[CsmIsd], groups: Sequence[Group], names: Sequence[str], step_s: float,
                  point_ids: np.ndarray, observations: ImageObservations, control: ControlPoints,
                  name: str = "block") -> Block:
    """The block of CSM line-scan images in ``groups``: one strip and one camera per group (a line per image).

    A group of one image is the strip of :func:`~ads40tri.io.csm_block.csm_block`; ``observations`` name their
    strips and lines by group (:func:`strips_of_images`).

    Raises
    ------
    InputError, SettingsError
        For images of different bodies, repeated names or ``step_s`` out of range.
    """
    frame = images_frame(isds, names, step_s)
    cameras, strips, strip_names = [], [], []
    for k, g in enumerate(groups):
        members, member_names = [isds[i] for i in g.images], [names[i] for i in g.images]
        single = len(members) == 1
        cameras.append(isd_camera(members[0]) if single else group_camera(members, member_names))
        strip_names.append(member_names[0] if single else group_name(member_names))
        strips.append(isd_strip(members[0], strip_names[-1], frame, k, step_s))
    settings = BlockSettings(stochastic=PLANETARY_STOCHASTIC,
                             switches=ModelSwitches(estimate_lever_arm=False, estimate_misalignment=False))
    return Block(name, tuple(cameras), tuple(strips), Calibration(np.zeros(3), np.zeros(3)), point_ids,
                 observations, control, settings, isds[0].path, frame, tuple(strip_names))


@dataclass(frozen=True)
class PreparedImages:
    """ISDs read, with ISIS's camera models applied where they lack them, and grouped.

    Attributes
    ----------
    isds : list of CsmIsd
        In the order given.
    groups : list of Group
    camera_models : dict
        Per ISD path, what :func:`~ads40tri.io.lro_nac.apply_camera_models` found and did.
    report : list of str
        Lines for the import's report.
    """

    isds: list
    groups: list
    camera_models: dict
    report: list

    def record(self, names: Sequence[str]) -> dict:
        """What ``import.json`` keeps of the camera models and the groups (``names``: the images')."""
        by_path = {isd.path: name for isd, name in zip(self.isds, names)}
        return {"camera_models": {by_path[p]: r for p, r in self.camera_models.items()},
                "strips_of_images": [{"strip": group_name([names[i] for i in g.images]), "images":
                                      [names[i] for i in g.images], "line_names": [names[i] for i in g.images]
                                      if len(g.images) > 1 else ["CCD"], "rotation_change_urad": g.rotation_urad,
                                      "rotation_change_px": g.rotation_px, "position_difference_m": g.position_m}
                                     for g in self.groups]}


def prepare_images(paths: Sequence[str], names: Sequence[str], camera_models: bool = True,
                   separate: bool = False) -> PreparedImages:
    """Read the ISDs, apply ISIS's camera models where they lack them (the labels beside them help tell), group
    the images taken together (unless ``separate``), and say so in report lines."""
    isds = [read_csm_isd(p) for p in paths]
    labels = []
    for p in paths:
        label = label_beside(Path(p))
        labels.append(None if label is None else read_label(label))
    isds, records = apply_camera_models(isds, labels, camera_models)
    report = []
    for isd, name in zip(isds, names):
        r = records.get(isd.path)
        if r is None:
            continue
        done = "ISIS's camera model applied (--as-written keeps the ISD as written)" if r["corrected"] else \
            "left as written (--as-written)" if r["lacks"] else "used as written"
        report.append(f"camera model of {name}: {r['form']}; {done}")
    groups = observation_groups(isds, separate)
    for g in groups:
        if len(g.images) > 1:
            members = [names[i] for i in g.images]
            report.append(f"images taken together: {', '.join(members)} (the same line times, positions within "
                          f"{g.position_m:.3g} m) make one strip {group_name(members)!r} with a {len(members)}-line "
                          f"camera (--separate-images keeps them apart); their relative orientation changes by up "
                          f"to {g.rotation_urad:.3g} urad ({g.rotation_px:.3g} px) over the image in the ISDs and is "
                          "held at the middle line's")
    return PreparedImages(isds, groups, records, report)


def import_csm_images(paths: Sequence[str], folder: str | os.PathLike[str], step_s: float = 0.01, force: bool = False,
                      camera_models: bool = True, separate_images: bool = False) -> CsmImport:
    """``ads40tri import csm``: the ISDs' block folder (no measurements), camera models applied where lacking and
    images taken together in one strip (as :func:`~ads40tri.io.isis_block.import_isis` does), completely or not
    at all.

    Raises
    ------
    InputError
        For a problem of an ISD (one line naming the file and the element), checked before anything is written.
    """
    names = [image_name(p) for p in paths]
    prepared = prepare_images(paths, names, camera_models, separate_images)
    block = grouped_block(prepared.isds, prepared.groups, names, step_s, np.zeros(0, dtype=object),
                          ImageObservations.empty(), ControlPoints.empty(), names[0])
    strip_of, _ = strips_of_images(prepared.groups, len(names))
    record = {"reader": "CSM line-scan ISD", "step_s": step_s, **prepared.record(names)}
    return write_import(block, prepared.isds, folder, force, record, {"report": prepared.report}, names,
                        tuple(int(k) for k in strip_of))


__all__ = [
    "CHECK_LINES",
    "SAME_POSITION_M",
    "SAME_TIME_LINES",
    "Group",
    "PreparedImages",
    "group_camera",
    "group_name",
    "grouped_block",
    "import_csm_images",
    "observation_groups",
    "prepare_images",
    "strips_of_images",
]
