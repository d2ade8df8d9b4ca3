"""A block from a DIMAP product: one strip in ECEF, the product's line dating and a per-pixel look table.

:func:`dimap_block` turns a :class:`~ads40tri.io.dimap.DimapProduct` (:func:`~ads40tri.io.dimap.read_dimap`)
into a :class:`~ads40tri.model.block.Block` without image observations; :func:`import_dimap` writes it as a
block folder (``ads40tri import dimap``). Control and tie measurements then go in as for any block.

What the block holds
--------------------
* **Frame.** The mapping CRS ``crs`` (default EPSG:4979, WGS 84 latitude, longitude and ellipsoidal height:
  control points then come in degrees and metres; EPSG:4978 for ECEF); the local frame's origin on the
  ellipsoid where the line of sight of the middle pixel meets it. The trajectory file is in ECEF (the product's own
  frame), whatever the mapping CRS.
* **Trajectory.** The exterior orientation of the projection centre itself: zero lever arm, identity
  misalignment (the product's positions are the line-of-sight origins). Samples every ``step_s`` over the
  span of the tabulated attitude: positions by Lagrange interpolation of order 8 through the ephemeris (what the
  product specifies), attitudes from the product's attitude polynomial (its sensor model's own, which its RPC
  fits). The strip interpolates them by Lagrange 8 and by the cubic curve on SO(3): at 0.05 to 0.25 s that
  is within 1e-7 m and 1e-12 rad of the product's own functions (measured in the tests). A row beyond the
  attitude's span gets samples up to one step beyond it, from the polynomial.
* **Sensor frame.** ``world_R_sensor = ecef_R_view @ VIEW_R_SENSOR``: the product's viewing frame (line of
  sight ``(psi_y, -psi_x, 1)``, ``z`` towards the ground, ``x`` along the track) turned by 180 degrees about
  ``x`` into the package's sensor frame (``x`` forward, ``y`` left, the lens looking down ``-z``).
* **Camera.** One CCD line with a table at every product column, the product's look directions taken to the
  focal plane (``x = f psi_y``, ``y = f psi_x``; the table is linear in the psi, as the product's
  polynomials are in the column for Pleiades). The pixel pitch is a nominal 13 um and the focal length the one
  at which a column is one pitch wide in the middle of the line, so image residuals are in product pixels.
* **Rows and columns** are the product's own: ``first_row = 1``, ``first_col = 1``, the centre of the first
  pixel at 1, ``t(row) = START + (row - 1) * period``. Strip times are seconds from START (``epoch_s``:
  START in UTC seconds of the product's day, :attr:`~ads40tri.io.dimap.DimapProduct.epoch_utc`).
* **Settings.** A satellite's stochastic model: positions 1 m, attitudes 10 urad at the fixes; the lever arm
  not estimated (a constant offset of the orbit, not separable from the positions); the misalignment
  estimated with a prior of 0.01 degrees: a constant attitude bias, which control points determine.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.frames import FrameSettings, LocalFrame, frame_ellipsoid, local_frame, mapping_crs
from ads40tri.geometry.geodesy import ecef_to_geodetic, ray_meets_ellipsoid
from ads40tri.geometry.rotation import quaternion_to_matrix
from ads40tri.io.atomic import atomic_folder
from ads40tri.io.block_files import write_block
from ads40tri.io.dimap import (
    ATTITUDE_POLYNOMIAL_ELEMENT,
    ATTITUDE_TABLE_ELEMENT,
    EPHEMERIS_ELEMENT,
    TIME_RANGE_ELEMENT,
    VIEWING_MODEL_ELEMENT,
    DimapProduct,
    read_dimap,
)
from ads40tri.io.trajectory_files import ECEF
from ads40tri.model.block import Block, Calibration, ControlPoints, ImageObservations, Strip
from ads40tri.model.camera import Camera, CcdLine
from ads40tri.model.trajectory import Trajectory
from ads40tri.settings import BlockSettings, ModelSwitches, StochasticModel, TrajectoryInterpolation

VIEW_R_SENSOR = np.diag([1.0, -1.0, -1.0])  # the sensor frame's axes in the product's viewing frame
NOMINAL_PITCH_M = 13e-6  # Pleiades' panchromatic detector pitch, the unit of image residuals
DEFAULT_STEP_S = 0.05  # trajectory samples
DEFAULT_CRS = "EPSG:4979"
LAGRANGE_ORDER = 8
IMPORT_FILE = "import.json"  # what the block was made from, written beside block.json
SATELLITE_STOCHASTIC = StochasticModel(gps_sigma_m=(1.0, 1.0, 1.0), imu_sigma_deg=(5.7e-4, 5.7e-4, 5.7e-4),
                                       misalignment_sigma_deg=(0.01, 0.01, 0.01))


@dataclass(frozen=True)
class DimapImport:
    """What :func:`import_dimap` read and wrote (the command line prints it).

    Attributes
    ----------
    block : Block
        The block as written.
    product : DimapProduct
        The product read.
    folder : str
        The block folder.
    """

    block: Block
    product: DimapProduct
    folder: str

    def summary(self) -> dict:
        """Counts, times and the frame, for messages and ``--json``."""
        st, p = self.block.strips[0], self.product
        frame = self.block.frame
        assert frame is not None  # dimap_block always names a mapping CRS
        return {"block": self.folder, "product": p.path, "platform": p.platform, "layout": p.layout,
                "strip": st.name, "rows": st.n_rows, "cols": self.block.camera.lines[0].pixels,
                "epoch_utc": p.epoch_utc, "start_s": st.epoch_s, "line_period_s": st.line_period_s,
                "ephemeris_points": int(p.ephemeris.times_s.size), "attitude_samples": int(p.attitude.times_s.size),
                "trajectory_samples": int(st.trajectory.time_s.size), "crs": frame.settings.crs,
                "crs_name": frame.crs.name, "origin_lat_lon_h": list(frame.origin)}


def dimap_block(product: DimapProduct, crs: str = DEFAULT_CRS, step_s: float = DEFAULT_STEP_S,
                name: str | None = None, heights: str = "") -> Block:
    """The block of one DIMAP product (see the module docstring for what it holds).

    Parameters
    ----------
    product : DimapProduct
        The product (:func:`ads40tri.io.dimap.read_dimap`).
    crs : str
        The block's mapping CRS (EPSG code or WKT; geographic 3D, projected with heights or geocentric).
    step_s : float
        Time between trajectory samples, seconds (0.001 .. 0.25; the span must hold 8 of them).
    name : str, optional
        The strip's name (default: the product file's stem, as far as a file name allows).
    heights : str
        ``"ellipsoidal"`` to add ellipsoidal heights to a 2D ``crs`` (a projected CRS such as UTM).

    Raises
    ------
    InputError
        If the product has no attitude polynomial, or its image rows lie outside its ephemeris or attitude.
    SettingsError
        For a CRS the package does not take, or ``step_s`` out of range.
    """
    if not 1e-3 <= step_s <= 0.25:
        raise SettingsError(f"the trajectory step (--step) {step_s!r} s is out of range; expected 0.001 .. 0.25 s")
    mapping_crs(crs, heights, "--crs")  # refused before anything is computed, with the option's name
    p, where = product, product.path
    poly = p.attitude.polynomial
    if poly is None:
        raise InputError(f"missing element {ATTITUDE_POLYNOMIAL_ELEMENT}/Polynomial_Models: the block takes the "
                         "sensor model's own attitude polynomial, which its RPC fits", where)
    start = float(p.line_dating.time(1.0))
    first, last = float(p.line_dating.time(0.5)), float(p.line_dating.time(p.rows + 0.5))
    for element, times in ((EPHEMERIS_ELEMENT, p.ephemeris.times_s), (ATTITUDE_TABLE_ELEMENT, p.attitude.times_s)):
        if not (times[0] <= first and last <= times[-1]):
            raise InputError(f"element {TIME_RANGE_ELEMENT}: the image rows (UTC {first:.6f} .. {last:.6f} s of the "
                             f"day) are outside {element}, which covers {times[0]:.6f} .. {times[-1]:.6f} s; "
                             "expected times inside it", where)
    span = (max(p.attitude.times_s[0], p.ephemeris.times_s[0]), min(p.attitude.times_s[-1], p.ephemeris.times_s[-1]))
    # whole steps from START over the attitude's span, and at least one step beyond the rows' first and last
    k0 = min(np.ceil((span[0] - start) / step_s - 1e-9), np.floor((first - start) / step_s))
    k1 = max(np.floor((span[1] - start) / step_s + 1e-9), np.ceil((last - start) / step_s))
    k = np.arange(k0, k1 + 1)
    if k.size < LAGRANGE_ORDER:
        raise InputError(f"the attitude covers {span[1] - span[0]:.3f} s, {k.size} trajectory samples at {step_s} s; "
                         f"expected at least {LAGRANGE_ORDER} (a smaller step)", where)
    t_rel = step_s * k  # seconds from START: row 1 at 0, the samples on whole steps from it
    t_abs = start + t_rel
    orbit = Trajectory(p.ephemeris.times_s, p.ephemeris.positions_m,
                       np.broadcast_to(np.eye(3), (p.ephemeris.times_s.size, 3, 3)), where,
                       interpolation=TrajectoryInterpolation("lagrange", LAGRANGE_ORDER))
    positions, _ = orbit.interpolate(t_abs, "a trajectory sample")
    ecef_R_sensor = quaternion_to_matrix(poly.evaluate(t_abs)) @ VIEW_R_SENSOR

    mid = int(np.argmin(np.abs(t_abs - float(p.line_dating.time(0.5 * (p.rows + 1))))))
    look = p.look_angles[0].line_of_sight(0.5 * (p.cols + 1))
    frame = _frame(p, FrameSettings(crs=crs, heights=heights, origin=(0.0, 0.0, 0.0)), positions[mid],
                   ecef_R_sensor[mid] @ VIEW_R_SENSOR.T @ look)
    how = TrajectoryInterpolation("lagrange", LAGRANGE_ORDER, "cubic")
    strip_name = name or _safe_name(Path(where).stem)
    traj = Trajectory(t_rel, frame.ecef_to_local(positions), frame.ecef_to_local_rotation(ecef_R_sensor),
                      f"trajectory_{strip_name}.csv", None, how, ECEF)
    strip = Strip(strip_name, start, 0.0, p.line_dating.line_period_s, p.rows, traj, None, 1)
    camera = _camera(p)
    obs, control = ImageObservations.empty(), ControlPoints.empty()
    settings = BlockSettings(stochastic=SATELLITE_STOCHASTIC, switches=ModelSwitches(estimate_lever_arm=False))
    return Block(strip_name, camera, (strip,), Calibration(np.zeros(3), np.zeros(3)), np.zeros(0, dtype=object),
                 obs, control, settings, where, frame)


def _frame(p: DimapProduct, settings: FrameSettings, centre_ecef: np.ndarray, look_ecef: np.ndarray) -> LocalFrame:
    """The frame of ``settings`` with its origin where the middle pixel's line of sight meets the ellipsoid."""
    ell = frame_ellipsoid(settings)
    ground, hits = ray_meets_ellipsoid(centre_ecef, look_ecef, ell.a_m, ell.b_m)
    if not bool(hits):
        raise InputError(f"element {VIEWING_MODEL_ELEMENT}: the middle pixel's line of sight misses the earth; "
                         "expected a view of the ground", p.path)
    lat, lon, _ = ecef_to_geodetic(ground, ell)
    return local_frame(replace(settings, origin=(float(lat), float(lon), 0.0)))


def _camera(p: DimapProduct) -> Camera:
    """One CCD line with a look table at every product column (see the module docstring)."""
    look = p.look_angles[0]
    if not (look.first_col <= 1 and p.cols <= look.last_col):
        raise InputError(f"element {VIEWING_MODEL_ELEMENT}: the look angles cover columns {look.first_col} .. "
                         f"{look.last_col}; expected the image's 1 .. {p.cols}", p.path)
    cols = np.arange(1, p.cols + 1, dtype=float)
    d = look.line_of_sight(cols) @ VIEW_R_SENSOR  # rows: VIEW_R_SENSOR.T @ v, the sensor frame
    ifov = abs(float(np.polynomial.polynomial.polyval(0.5 * (p.cols + 1) - look.reference_col,
                                                      np.polynomial.polynomial.polyder(look.psi_x))))
    if not ifov > 0.0:
        raise InputError(f"element {VIEWING_MODEL_ELEMENT}: the look angles do not change across the line; "
                         "expected a pushbroom's line of pixels", p.path)
    f = NOMINAL_PITCH_M / ifov
    x, y = -f * d[:, 0] / d[:, 2], -f * d[:, 1] / d[:, 2]
    if not np.all(np.diff(y) > 0):
        raise InputError(f"element {VIEWING_MODEL_ELEMENT}: the look angles across the line are not monotonic; "
                         "expected one line of pixels", p.path)
    principal = float(np.interp(0.0, y, cols))
    line = CcdLine("P", float(np.interp(principal, cols, x)), p.cols, principal, 0.0, cols, x, y, 1)
    return Camera(f, NOMINAL_PITCH_M, (line,))


def _safe_name(text: str) -> str:
    out = "".join(c if c.isalnum() or c in "_.-" else "_" for c in text)
    return out or "scene"


def import_dimap(path: str | os.PathLike[str], folder: str | os.PathLike[str], crs: str = DEFAULT_CRS,
                 step_s: float = DEFAULT_STEP_S, force: bool = False, heights: str = "") -> DimapImport:
    """Read a DIMAP product and write its block folder, completely or not at all.

    Parameters
    ----------
    path : str or os.PathLike
        The metadata file (``PHRDIMAP_*.XML``).
    folder : str or os.PathLike
        The block folder to write (must not exist unless ``force``, and then only one this function wrote).
    crs, step_s, heights
        As for :func:`dimap_block`.
    force : bool
        Replace a block folder written by an earlier import.

    Raises
    ------
    InputError
        For a problem of the product (one line naming the file and the element), checked before anything is
        written.
    """
    product = read_dimap(Path(path))
    block = dimap_block(product, crs, step_s, heights=heights)
    with atomic_folder(folder, force, IMPORT_FILE) as tmp:
        write_block(block, tmp)
        record = {"imported_from": str(Path(path).resolve()), "reader": "DIMAP_PHR physical model",
                  "layout": product.layout, "platform": product.platform, "epoch_utc": product.epoch_utc,
                  "start_utc_s_of_day": block.strips[0].epoch_s, "tai_minus_utc_s": product.tai_minus_utc_s,
                  "step_s": step_s, "trajectory": "projection centre (lever arm 0, misalignment 0), ECEF",
                  "image_coordinates": "the product's rows and columns, the centre of the first pixel at 1"}
        (tmp / IMPORT_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return DimapImport(replace(block, source=str(folder)), product, str(folder))


__all__ = ["DEFAULT_CRS", "DEFAULT_STEP_S", "IMPORT_FILE", "VIEW_R_SENSOR", "DimapImport", "dimap_block",
           "import_dimap"]
