"""A block from CSM line-scan ISDs: each image a strip with its own camera, in the body's frame.

:func:`csm_block` turns ISDs (:func:`~ads40tri.io.csm_isd.read_csm_isd`) into a
:class:`~ads40tri.model.block.Block` of several cameras, one per image; :func:`import_csm` writes it as a block
folder (``ads40tri import csm``), without measurements. :mod:`ads40tri.io.isis_block` adds an ISIS control
network's measures and points (``ads40tri import isis``).

What the block holds
--------------------
* **Frame.** The body's geographic CRS (:meth:`~ads40tri.io.csm_isd.CsmIsd.geographic_crs`: IAU_2015
  ``<naif id>00``, e.g. ``IAU_2015:30100`` for the Moon, with ellipsoidal heights; else one made from the
  ISD's radii) for control points and results; the local frame's origin on the body where the middle pixel of
  the first image sees it. Every image must be of the same body (radii within 1 m).
* **Trajectory.** Per image, a projection-centre trajectory (``trajectory_kind = "projection_centre"``: no lever
  arm, no misalignment) in the body-fixed Cartesian frame of that CRS (``file_frame = "ecef"``): the ISD's
  positions and attitudes read by the reader's ``"direct"`` scheme (the tables themselves at each time, as ISIS
  reads them; usgscsm's resampling differs from it by up to 0.15 px on the LRO NAC ISDs, and ISIS's networks
  and jigsaw's figures are made with ISIS's reading), sampled every ``step_s`` on whole steps from the ISD's
  centre time and interpolated by Lagrange 8 and the cubic curve on SO(3). Rows whose times lie outside the
  ISD's tables get what the reader gives there (its extrapolation), with a note.
* **Sensor frame.** ``body_R_sensor = body_R_csm @ sensor_R_csm(isd).T``: the ISD's sensor frame (its ray of a pixel
  ``s (u, v, f)``) turned into the package's (the lens looking down ``-z``, ``x`` forward)
  by the axis permutation :func:`sensor_R_csm` finds from the camera and the motion (``x`` forward).
* **Camera.** Per image one CCD line with a look table at every image sample: the reader's look directions
  (focal length, ``focal2pixel``, detector centre, summing and distortion) taken to the package's focal plane
  at the ISD's focal length; the pixel pitch the ISD's (``1 / focal2pixel`` times the summing).
* **Rows and columns** are ISIS's: ``row`` = line, ``col`` = sample, the centre of the first pixel at 1
  (``first_row = first_col = 1``; CSM's coordinates are these minus 0.5). Strip times are seconds from the ISD's
  ``center_ephemeris_time`` (``epoch_s``, TDB seconds past J2000).
* **Settings.** Positions held by a prior of :data:`POSITION_SIGMA_M` at the fixes, attitudes
  :data:`ATTITUDE_SIGMA_DEG`; the lever arm and misalignment not estimated (projection-centre trajectories).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.frames import FrameSettings, LocalFrame, local_frame, mapping_crs
from ads40tri.geometry.geodesy import ecef_to_geodetic
from ads40tri.io.atomic import atomic_folder
from ads40tri.io.block_files import write_block
from ads40tri.io.csm_isd import CsmIsd, read_csm_isd
from ads40tri.io.trajectory_files import ECEF
from ads40tri.model.block import Block, Calibration, ControlPoints, ImageObservations, Strip
from ads40tri.model.camera import Camera, CcdLine
from ads40tri.model.csm_linescan import LinescanModel
from ads40tri.model.trajectory import PROJECTION_CENTRE, Trajectory
from ads40tri.settings import BlockSettings, ModelSwitches, StochasticModel, TrajectoryInterpolation

SCHEME = "direct"            # the reader's interpolation the block follows (ISIS's reading of the tables)
DEFAULT_STEP_S = 0.01        # trajectory samples
LAGRANGE_ORDER = 8
MARGIN_STEPS = 4             # samples beyond the first and last row, for the Lagrange window
LINE_NAME = "CCD"            # the one CCD line of each image's camera
SAME_BODY_M = 1.0            # images of one block: radii within this
IMPORT_FILE = "import.json"
POSITION_SIGMA_M = 1.0
ATTITUDE_SIGMA_DEG = 1e-3    # 17 urad, about 1.7 LRO NAC pixels
PLANETARY_STOCHASTIC = StochasticModel(gps_sigma_m=(POSITION_SIGMA_M,) * 3, imu_sigma_deg=(ATTITUDE_SIGMA_DEG,) * 3)


def sensor_R_csm(isd: CsmIsd) -> np.ndarray:
    """The axes of the package's sensor frame in the ISD's (rows): an axis permutation with signs.

    ``z`` against the ISD's boresight (the lens looks down ``-z``), ``x`` forward: along the focal-plane axis
    across the image's samples, on the side the sensor moves to at the image's middle line (so that a ground point
    passes the line from ``+x`` to ``-x``, as the package's line condition expects), ``y = z x x``. The image's
    columns then increase towards ``+y`` or, for an image mirrored against that, towards ``-y``.
    """
    cam = isd.camera
    z = np.array([0.0, 0.0, -cam.boresight_sign])
    ends = cam.look_direction(np.array([0.5, isd.samples - 0.5]))
    delta = ends[1] - ends[0]
    across = int(np.argmax(np.abs(delta[:2])))
    if not abs(delta[across]) > 0.0:
        raise InputError("the look directions do not change across the image's samples; expected a line scanner's "
                         "line of pixels", isd.path)
    trajectory = isd.trajectory(SCHEME)
    t = float(isd.line_scan_rate.time(0.5 * isd.lines))
    dt = float(isd.line_scan_rate.line_durations_s[0])
    motion = trajectory.position(np.array(t + dt)) - trajectory.position(np.array(t - dt))
    forward = trajectory.body_R_sensor(np.array(t)).T @ motion
    x = np.zeros(3)
    x[1 - across] = 1.0 if forward[1 - across] >= 0 else -1.0
    return np.array([x, np.cross(z, x), z])


def isd_camera(isd: CsmIsd) -> Camera:
    """One CCD line with a look table at every image sample (columns ``1 .. samples``; see the module notes)."""
    cam = isd.camera
    cols = np.arange(1, isd.samples + 1, dtype=float)
    d = cam.look_direction(cols - 0.5) @ sensor_R_csm(isd).T       # rows: the rays in the package's sensor frame
    f = cam.focal_length_m
    x, y = -f * d[:, 0] / d[:, 2], -f * d[:, 1] / d[:, 2]
    if not (np.all(np.diff(y) > 0) or np.all(np.diff(y) < 0)):
        raise InputError("optical_distortion: the look directions across the image are not monotonic; expected one "
                         "line of pixels", isd.path)
    pitch = cam.sample_summing * 1e-3 / float(np.hypot(*cam.focal2pixel_samples[1:]))
    order = np.argsort(y)
    principal = float(np.interp(0.0, y[order], cols[order]))
    line = CcdLine(LINE_NAME, float(np.interp(principal, cols, x)), isd.samples, principal, 0.0, cols, x, y, 1)
    return Camera(f, pitch, (line,))


def _times(isd: CsmIsd) -> tuple[float, float, np.ndarray | None]:
    """Time of row 1 and the line period (s from the centre time), and a per-row table if there are segments."""
    rate = isd.line_scan_rate
    t1 = float(rate.time(0.5))
    period = float(rate.line_durations_s[0])
    if rate.start_lines.size == 1:
        return t1, period, None
    return t1, period, rate.time(np.arange(isd.lines) + 0.5)


def isd_strip(isd: CsmIsd, name: str, frame: LocalFrame, camera_index: int, step_s: float = DEFAULT_STEP_S,
              model: LinescanModel | None = None) -> Strip:
    """The strip of one image: the ISD's line times and its projection-centre trajectory in ``frame``."""
    model = model or isd.model(SCHEME)
    t1, period, table = _times(isd)
    first, last = float(isd.line_scan_rate.time(0.0)), float(isd.line_scan_rate.time(float(isd.lines)))
    k = np.arange(np.floor(first / step_s) - MARGIN_STEPS, np.ceil(last / step_s) + MARGIN_STEPS + 1)
    t = step_s * k
    position = model.trajectory.position(t)
    body_R_sensor = model.trajectory.body_R_sensor(t) @ sensor_R_csm(isd).T
    how = TrajectoryInterpolation("lagrange", LAGRANGE_ORDER, "cubic")
    traj = Trajectory(t, frame.ecef_to_local(position), frame.ecef_to_local_rotation(body_R_sensor),
                      f"trajectory_{name}.csv", None, how, ECEF, PROJECTION_CENTRE)
    return Strip(name, isd.center_ephemeris_time_s, t1, period, isd.lines, traj, table, 1, camera_index)


def outside_tables(isd: CsmIsd) -> tuple[int, int]:
    """Rows of the image before the start and after the end of the ISD's position and pointing tables."""
    t = isd.line_scan_rate.time(np.arange(isd.lines) + 0.5)
    start = max(isd.instrument_position.times_s[0], isd.instrument_pointing.times_s[0])
    end = min(isd.instrument_position.times_s[-1], isd.instrument_pointing.times_s[-1])
    return int(np.sum(t < start)), int(np.sum(t > end))


def body_frame(isds: Sequence[CsmIsd]) -> LocalFrame:
    """The body's geographic CRS with ellipsoidal heights, the origin where the first image's middle pixel
    meets the body (see the module notes).

    Raises
    ------
    InputError
        If the images are of different bodies, or the middle pixel's ray misses the body.
    """
    first = isds[0]
    for isd in isds[1:]:
        if abs(isd.semi_major_m - first.semi_major_m) > SAME_BODY_M \
                or abs(isd.semi_minor_m - first.semi_minor_m) > SAME_BODY_M:
            raise InputError(f"radii: {isd.semi_major_m:.1f}, {isd.semi_minor_m:.1f} m, but {first.path} has "
                             f"{first.semi_major_m:.1f}, {first.semi_minor_m:.1f} m; expected images of one body",
                             isd.path)
    crs = first.geographic_crs()
    authority = crs.to_authority()
    text = f"{authority[0]}:{authority[1]}" if authority else crs.to_wkt()
    heights = "ellipsoidal" if len(crs.axis_info) == 2 else ""
    settings = FrameSettings(crs=text, heights=heights, origin=(0.0, 0.0, 0.0))
    probe = local_frame(settings)
    model = first.model(SCHEME)
    ground, hits = model.image_to_ground(0.5 * first.lines, 0.5 * first.samples)
    if not bool(hits):
        raise InputError("the middle pixel's ray misses the body; expected a view of the ground", first.path)
    lat, lon, _ = ecef_to_geodetic(ground, probe.ellipsoid)
    return local_frame(replace(settings, origin=(float(lat), float(lon), 0.0)))


def image_name(path: str | os.PathLike[str]) -> str:
    """A strip and camera name from a file name (its stem, as far as a file name allows)."""
    out = "".join(c if c.isalnum() or c in "_.-" else "_" for c in Path(path).stem)
    return out or "image"


def images_frame(isds: Sequence[CsmIsd], names: Sequence[str], step_s: float) -> LocalFrame:
    """The body frame of a block of ``isds`` named ``names``, once the names and the trajectory step are checked.

    Raises
    ------
    InputError, SettingsError
        For images of different bodies, repeated names or ``step_s`` out of range (0.0005 .. 0.1 s).
    """
    if not 5e-4 <= step_s <= 0.1:
        raise SettingsError(f"the trajectory step (--step) {step_s!r} s is out of range; expected 0.0005 .. 0.1 s")
    if len(set(names)) != len(names):
        raise InputError(f"images {list(names)} have repeated names; expected one name per image", isds[0].path)
    frame = body_frame(isds)
    mapping_crs(frame.settings.crs, frame.settings.heights, "crs")
    return frame


def csm_block(isds: Sequence[CsmIsd], names: Sequence[str] | None = None, step_s: float = DEFAULT_STEP_S,
              point_ids: np.ndarray | None = None, observations: ImageObservations | None = None,
              control: ControlPoints | None = None, name: str = "block") -> Block:
    """The block of CSM line-scan images, one strip and one camera each (see the module notes).

    Parameters
    ----------
    isds : sequence of CsmIsd
        The images.
    names : sequence of str, optional
        Strip and camera names (default: the files' stems).
    step_s : float
        Time between trajectory samples, seconds (0.0005 .. 0.1).
    point_ids, observations, control
        Measurements (default none; :mod:`ads40tri.io.isis_block` gives a network's).
    name : str
        The block's name.

    Raises
    ------
    InputError, SettingsError
        For images of different bodies, repeated names or ``step_s`` out of range.
    """
    if not isds:
        raise InputError("no images given; expected one or more ISDs")
    names = list(names) if names is not None else [image_name(i.path) for i in isds]
    frame = images_frame(isds, names, step_s)
    cameras = tuple(isd_camera(isd) for isd in isds)
    strips = tuple(isd_strip(isd, n, frame, k, step_s) for k, (isd, n) in enumerate(zip(isds, names)))
    obs = observations if observations is not None else ImageObservations.empty()
    ctrl = control if control is not None else ControlPoints.empty()
    ids = point_ids if point_ids is not None else np.zeros(0, dtype=object)
    settings = BlockSettings(stochastic=PLANETARY_STOCHASTIC,
                             switches=ModelSwitches(estimate_lever_arm=False, estimate_misalignment=False))
    return Block(name, cameras, strips, Calibration(np.zeros(3), np.zeros(3)), ids, obs, ctrl, settings,
                 isds[0].path, frame, tuple(names))


@dataclass(frozen=True)
class CsmImport:
    """What an import read and wrote (the command line prints :meth:`lines`).

    Attributes
    ----------
    block : Block
        The block as written.
    isds : tuple of CsmIsd
        The images read, in the block's strip order.
    folder : str
        The block folder.
    extra : dict
        What the network import adds to :meth:`summary` (counts, held heights).
    image_strips : tuple of int
        The strip of each image (default: one strip per image, in order).
    """

    block: Block
    isds: tuple
    folder: str
    extra: dict
    image_strips: tuple = ()

    def summary(self) -> dict:
        """Images, body, frame and notes, for messages and ``--json``."""
        frame = self.block.frame
        assert frame is not None  # csm_block always names the body's CRS
        images = []
        strips = self.image_strips or tuple(range(len(self.isds)))
        for k, isd in zip(strips, self.isds):
            st = self.block.strips[k]
            before, after = outside_tables(isd)
            images.append({"image": image_name(isd.path), "strip": st.name, "isd": isd.path, "sensor": isd.sensor,
                           "platform": isd.platform,
                           "lines": isd.lines, "samples": isd.samples, "line_period_s": st.line_period_s,
                           "trajectory_samples": int(st.trajectory.time_s.size),
                           "rows_outside_tables": [before, after], "notes": list(isd.notes)})
        return {"block": self.folder, "images": images,
                "body": {"radii_m": [self.isds[0].semi_major_m, self.isds[0].semi_minor_m],
                         "naif_id": self.isds[0].body_naif_id},
                "crs": frame.settings.crs, "crs_name": frame.crs.name, "origin_lat_lon_h": list(frame.origin),
                "trajectory": f"projection centre, body-fixed Cartesian, the ISDs read by the {SCHEME!r} scheme",
                "image_coordinates": "ISIS sample (col) and line (row), the centre of the first pixel at 1",
                **self.extra}

    def lines(self) -> list[str]:
        """The import's report, one line per item."""
        info = self.summary()
        out = []
        for im in info["images"]:
            before, after = im["rows_outside_tables"]
            outside = f"; rows outside the ISD's tables: {before} before, {after} after (as the reader extrapolates)" \
                if before or after else ""
            strip = f" in strip {im['strip']}" if im["strip"] != im["image"] else ""
            out.append(f"image {im['image']}{strip} ({im['sensor'] or 'a line scanner'}): {im['lines']} lines x "
                       f"{im['samples']} samples, line period {im['line_period_s'] * 1e3:.6f} ms, "
                       f"{im['trajectory_samples']} trajectory samples{outside}")
            out.extend(f"  note: {n}" for n in im["notes"])
        r = info["body"]["radii_m"]
        out.append(f"body: radii {r[0] / 1e3:.4f}, {r[1] / 1e3:.4f} km, CRS {info['crs']} ({info['crs_name']}), "
                   f"local frame origin at latitude {info['origin_lat_lon_h'][0]:.6f}, longitude "
                   f"{info['origin_lat_lon_h'][1]:.6f} degrees; trajectories body-fixed")
        out.extend(self.extra.get("report", []))
        b = self.block
        out.append(f"wrote {self.folder}: {len(b.strips)} strips, {b.n_points} points, {len(b.observations)} image "
                   f"observations, {len(b.control)} control points")
        return out


def write_import(block: Block, isds: Sequence[CsmIsd], folder: str | os.PathLike[str], force: bool,
                 record: dict, extra: dict, image_names: Sequence[str] | None = None,
                 image_strips: Sequence[int] = ()) -> CsmImport:
    """Write ``block`` and ``import.json`` (``record`` plus the images), completely or not at all.

    ``image_names`` name the images' notes (default: the cameras' names, one camera per image) and
    ``image_strips`` give each image's strip (default: one strip per image).
    """
    names = list(image_names) if image_names is not None else list(block.camera_names)
    with atomic_folder(folder, force, IMPORT_FILE) as tmp:
        write_block(block, tmp)
        record = {**record, "images": [str(Path(i.path).resolve()) for i in isds], "interpolation": SCHEME,
                  "trajectory": "projection centre (lever arm 0, misalignment 0), body-fixed",
                  "image_coordinates": "ISIS sample and line, the centre of the first pixel at 1",
                  "notes": {name: list(i.notes) for name, i in zip(names, isds)}}
        (tmp / IMPORT_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return CsmImport(replace(block, source=str(folder)), tuple(isds), str(folder), extra, tuple(image_strips))


def import_csm(paths: Sequence[str | os.PathLike[str]], folder: str | os.PathLike[str],
               step_s: float = DEFAULT_STEP_S, force: bool = False) -> CsmImport:
    """Read CSM line-scan ISDs and write their block folder (no measurements), completely or not at all.

    Raises
    ------
    InputError
        For a problem of an ISD (one line naming the file and the element), checked before anything is written.
    """
    isds = [read_csm_isd(p) for p in paths]
    block = csm_block(isds, step_s=step_s, name=image_name(paths[0]))
    return write_import(block, isds, folder, force, {"reader": "CSM line-scan ISD", "step_s": step_s}, {})


__all__ = ["ATTITUDE_SIGMA_DEG", "DEFAULT_STEP_S", "IMPORT_FILE", "LINE_NAME", "POSITION_SIGMA_M", "SCHEME",
           "CsmImport", "body_frame", "csm_block", "image_name", "images_frame", "import_csm", "isd_camera", "isd_strip",
           "outside_tables", "sensor_R_csm", "write_import"]
