"""The seed's minimal configuration (section 3.3, figure 10) as a block.

One straight, level strip; 8 tie points (4 across the strip, 2 along it),
each seen in the forward, nadir and backward scene; fixes spread so that
exactly ``n_fixes`` of them cover the observed lines; no GPS/IMU, no
control. The observations are noise-free: the block is for the design
analysis (:func:`ads40tri.studies.design.analyse_design`), not for statistics.

World frame: x along the flight, y to the left, z up, metres; the terrain
is a tilted plane with a bump so that the points are not coplanar.
"""

from __future__ import annotations

import numpy as np

from ads40tri.errors import SettingsError
from ads40tri.model.block import Block, Calibration, ControlPoints, ImageObservations, Strip
from ads40tri.model.camera import nominal_camera
from ads40tri.model.fixes import short_base_m
from ads40tri.model.projection import ground_to_image
from ads40tri.model.trajectory import Trajectory
from ads40tri.settings import BlockSettings, FixSpacing, ModelSwitches
from ads40tri.simulation.flight import StripFlight, Wobble

ADS40_ANGLES_DEG = {"F": 28.0, "N": 0.0, "B": -14.0}  # forward-nadir about twice the short base
SYMMETRIC_ANGLES_DEG = {"F": 14.0, "N": 0.0, "B": -14.0}  # forward-nadir equal to nadir-backward
ACROSS_M = (-700.0, -250.0, 250.0, 700.0)  # across-track positions of the tie points, metres
TRAJECTORY_RATE_HZ = 50.0  # samples of the (error-free) trajectory per second
MARGIN_S = 4.0  # trajectory recorded before the first and after the last line


def _still() -> Wobble:
    return Wobble(np.zeros(1), np.ones(1), np.zeros(1))


def seed_block(view_angles_deg: dict | None = None, n_fixes: int = 4, along_fraction: float = 0.5,
               flying_height_m: float = 2500.0, ground_speed_m_s: float = 70.0) -> Block:
    """The seed's configuration of figure 10 as a block.

    Parameters
    ----------
    view_angles_deg : dict of str to float, optional
        CCD line name -> along-track view angle, degrees (positive forward);
        default :data:`ADS40_ANGLES_DEG`.
    n_fixes : int
        Number of fixes covering the observed lines (the seed: 4).
    along_fraction : float
        Along-track distance of the two rows of points, in short bases.
    flying_height_m, ground_speed_m_s : float
        Flying height above the mean terrain and ground speed.

    Returns
    -------
    Block
        One strip ``S1``, 8 points ``T1..T8``, 24 image observations, GPS
        and IMU switched off, fix spacing in seconds.
    """
    if n_fixes < 2:
        raise SettingsError(f"n_fixes must be at least 2, got {n_fixes}")
    camera = nominal_camera(view_angles_deg=dict(view_angles_deg or ADS40_ANGLES_DEG))
    tans = np.tan(np.radians(camera.view_angles_deg()))
    h, v = flying_height_m, ground_speed_m_s
    short_base = short_base_m(camera, h)
    along = np.array([0.0, along_fraction * short_base])
    xy = np.array([(a, c) for a in along for c in ACROSS_M])
    z = 0.02 * xy[:, 0] + 0.03 * xy[:, 1] + 40.0 * np.cos(xy[:, 1] / 400.0)
    points = np.column_stack([xy, z])
    start = np.array([-h * tans.max() - MARGIN_S * v, 0.0, h])
    flight = StripFlight(start, 0.0, v, _still(), _still(), _still(), _still(), _still(), _still())
    line = np.repeat(np.arange(tans.size), points.shape[0])
    pts = np.tile(points, (tans.size, 1))
    guess = (pts[:, 0] - start[0] - h * tans[line]) / v
    t_end = guess.max() + 2 * MARGIN_S
    res = ground_to_image(flight.poses, camera, line, pts, guess, (0.0, t_end))
    if not np.all(res.ok):
        raise SettingsError("a tie point of the seed configuration falls outside a scene")
    gsd = h * camera.pixel_pitch_m / camera.focal_length_m
    period = gsd / v
    t = np.arange(0.0, t_end, 1.0 / TRAJECTORY_RATE_HZ)
    rot, centre = flight.poses(t)
    traj = Trajectory(t, centre, rot, "trajectory_S1.csv")  # the antenna at the projection centre: no lever arm
    strip = Strip("S1", 0.0, 0.0, period, int(np.floor(t_end / period)), traj)
    n = line.size
    point = np.tile(np.arange(points.shape[0]), tans.size)
    order = np.lexsort((line, point))
    obs = ImageObservations(point[order], np.zeros(n, np.int64), line[order], (res.time_s / period)[order],
                            res.col[order], np.full(n, 0.3), np.arange(1, n + 1))
    span = res.time_s.max() - res.time_s.min()
    spacing = FixSpacing(mode="seconds", value=span / (n_fixes - 1) * (1.0 + 1e-9))
    switches = ModelSwitches(use_gps=False, use_imu=False, estimate_lever_arm=False, estimate_misalignment=False)
    none = ControlPoints(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=object))
    return Block(name="seed-figure-10", cameras=camera, strips=(strip,), calibration=Calibration(np.zeros(3), np.zeros(3)),
                 point_ids=np.array([f"T{i + 1}" for i in range(points.shape[0])], dtype=object),
                 observations=obs, control=none,
                 settings=BlockSettings(fix_spacing=spacing, switches=switches), source="simulated")


__all__ = ["ADS40_ANGLES_DEG", "SYMMETRIC_ANGLES_DEG", "seed_block"]
