"""The block simulator: realistic ADS40-class blocks with known truth.

A simulated block has N strips of alternating heading (or, with
``headings="same"``, all flown east) with side overlap over
a smooth terrain, aircraft motion (roll, pitch, yaw wobble, speed and height
variations), a true lever arm and misalignment that differ from the a
priori ones, GPS/IMU errors, tie points laid out by a 1-D pattern across
the nadir line repeated at a frequency derived from the short base (seed,
section 4), image noise, control and check points. Every noise level and
the seed are settings; the same settings give identical blocks.

``ideal=True`` plants only errors that the adjustment's stochastic model
describes exactly: GPS/IMU errors white at the fix times and linear in
between (on the manifold, as the fix model interpolates them), image noise
control errors white with the stated sigmas. Otherwise GPS and IMU errors
are slowly varying (sums of sinusoids with periods longer than the fix
interval) plus white noise. Image noise is white in the focal plane in both
cases (points are matched in the rectified Level 1 scenes).

Systematic errors the adjustment may estimate (a datum between the GPS and
the ground frame, strip-wise GPS shifts and drifts, a true camera that
differs from the nominal one) are planted by :mod:`ads40tri.simulation.planted`, each
from a random stream of its own.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ads40tri.errors import SettingsError
from ads40tri.geometry.earth import EarthFlight, placement
from ads40tri.geometry.frames import LocalFrame
from ads40tri.geometry.rotation import exp_so3, log_so3, matrix_to_opk
from ads40tri.model.block import Block, Calibration, ControlPoints, ImageObservations, Strip
from ads40tri.model.camera import Camera, nominal_camera
from ads40tri.model.fixes import fix_times, has_short_base, short_base_m
from ads40tri.model.projection import ground_to_image, image_to_ground
from ads40tri.model.trajectory import Trajectory
from ads40tri.settings import BlockSettings, FixSpacing, StochasticModel
from ads40tri.simulation.epochs import epoch_quality, outage_drift, profile_factor
from ads40tri.simulation.flight import StripFlight, Wobble
from ads40tri.simulation.markov import gauss_markov
from ads40tri.simulation.planted import (
    CAMERA_STREAM,
    SECOND_CAMERA_STREAM,
    noise_seed,
    plant_camera,
    plant_trajectory_errors,
    planted_rng,
)
from ads40tri.simulation.settings import SimulationSettings
from ads40tri.simulation.terrain import Terrain
from ads40tri.simulation.truth import Truth

SECOND_CAMERA_NAMES = ("A", "B")  # the camera names of a block with a second camera
EDGE_MARGIN_PX = 2.0  # noise-free observations keep this far inside the scene, so that image noise cannot push them out

# per strip: the true flight (flat, or placed on the earth), scan duration (s), line period (s), rows, swath (m)
_StripInfo = tuple[StripFlight | EarthFlight, float, float, int, float]


def _flight(rng: np.random.Generator, s: SimulationSettings, i: int, camera: Camera, swath: float,
            z_abs: float) -> tuple[StripFlight, float]:
    tans = np.tan(np.radians(camera.view_angles_deg()))
    h = s.flying_height_m
    backward = s.headings == "alternating" and i % 2 == 1
    heading = np.pi if backward else 0.0
    d = np.array([np.cos(heading), np.sin(heading), 0.0])
    y = i * (1.0 - s.side_overlap) * swath
    ground_start = s.strip_length_m if backward else 0.0
    start = np.array([ground_start, y, z_abs]) - h * tans.max() * d
    scan_length = s.strip_length_m + h * (tans.max() - tans.min())
    deg = np.radians
    flight = StripFlight(
        start_m=start, heading_rad=heading, speed_m_s=s.ground_speed_m_s,
        speed_wobble=Wobble.random(rng, s.speed_variation_m_s, (70.0, 150.0)),
        lateral_wobble=Wobble.random(rng, s.lateral_variation_m, (60.0, 200.0)),
        height_wobble=Wobble.random(rng, s.height_variation_m, (80.0, 240.0)),
        roll=Wobble.random(rng, deg(s.roll_deg), (9.0, 23.0, 41.0)),
        pitch=Wobble.random(rng, deg(s.pitch_deg), (17.0, 37.0)),
        yaw=Wobble.random(rng, deg(s.yaw_deg), (29.0, 67.0)),
    )
    return flight, scan_length / s.ground_speed_m_s


def _along_base_m(s: SimulationSettings, camera: Camera) -> float:
    """The camera's short base (metres), or for one without (a single line) the ground flown in the gyro limit."""
    if has_short_base(camera):
        return short_base_m(camera, s.flying_height_m)
    return FixSpacing().gyro_stability_s * s.ground_speed_m_s


def _pattern_points(rng: np.random.Generator, s: SimulationSettings, camera: Camera, flight: StripFlight | EarthFlight,
                    terrain: Terrain, scan_s: float, period_s: float, strip_i: int) -> np.ndarray:
    """Tie points of one strip: the 1-D pattern on the nadir line, repeated."""
    h = s.flying_height_m
    spacing_m = _along_base_m(s, camera) / s.tie_per_short_base
    tans = np.tan(np.radians(camera.view_angles_deg()))
    nadir = int(np.argmin(np.abs(tans)))
    # times at which the nadir line sees the common ground [0, L] of all lines
    t_first = h * (tans.max() - tans[nadir]) / s.ground_speed_m_s
    n_rep = int(np.floor(s.strip_length_m / spacing_m)) + 1
    times = t_first + (np.arange(n_rep) * spacing_m + 0.5 * (s.strip_length_m - (n_rep - 1) * spacing_m)) / s.ground_speed_m_s
    pixels = camera.lines[nadir].pixels
    cols = np.linspace(0.04, 0.96, s.tie_across) * (pixels - 1)
    tt, cc = np.meshgrid(times, cols, indexing="ij")
    tt = tt.ravel() + rng.uniform(-1, 1, tt.size) * s.tie_jitter_px * period_s
    cc = cc.ravel() + rng.uniform(-1, 1, cc.size) * s.tie_jitter_px
    tt = np.clip(tt, 0.0, scan_s)
    line = np.full(tt.size, nadir)
    return image_to_ground(flight.poses, camera, line, cc, tt, terrain.height, terrain.mean_height_m)


def _control_positions(s: SimulationSettings, swath: float, terrain: Terrain) -> tuple[np.ndarray, list[str], list[str]]:
    """Corner control (full) and a grid of check points on the ground.

    The corner control points sit near the ends of the outermost side
    overlaps, so that each is seen by two strips of opposite heading (good
    practice: a point in one strip only has a direction along its rays that
    the images hardly check, and a blunder there goes unnoticed).
    """
    step = (1.0 - s.side_overlap) * swath
    y0 = -0.5 * swath
    y1 = (s.n_strips - 1) * step + 0.5 * swath
    xs: tuple[float, ...] = (0.06 * s.strip_length_m, 0.94 * s.strip_length_m)
    if s.n_strips >= 2:
        ys = (0.5 * step, (s.n_strips - 1.5) * step) if s.n_strips > 2 else (0.5 * step - 0.2 * s.side_overlap * swath,
                                                                            0.5 * step + 0.2 * s.side_overlap * swath)
    else:
        ys = (y0 + 0.08 * swath, y1 - 0.08 * swath)
    if s.control_layout == "corners+middle":  # two more in the middle of the block's length
        xs = xs[:1] + (0.5 * s.strip_length_m,) + xs[1:]
    elif s.control_layout == "corners+thirds":  # four more at the thirds of the block's length
        xs = (xs[0], s.strip_length_m / 3.0, 2.0 * s.strip_length_m / 3.0, xs[1])
    corners = np.array([[x, y] for x in xs for y in ys]) if s.control_layout != "none" else np.zeros((0, 2))
    n = s.n_check
    if n > 0:
        na = max(1, round(np.sqrt(n * s.strip_length_m / (y1 - y0))))
        nc = int(np.ceil(n / na))
        ga, gc = np.meshgrid(
            np.linspace(0.15, 0.85, na) * s.strip_length_m, np.linspace(y0 + 0.2 * swath, y1 - 0.2 * swath, nc), indexing="ij"
        )
        checks = np.column_stack([ga.ravel(), gc.ravel()])[:n]
    else:
        checks = np.zeros((0, 2))
    xy = np.vstack([corners, checks])
    z = terrain.height(xy[:, 0], xy[:, 1])
    kinds = ["full"] * len(corners) + ["check"] * len(checks)
    ids = [f"C{i + 1}" for i in range(len(corners))] + [f"K{i + 1}" for i in range(len(checks))]
    return np.column_stack([xy, z]), kinds, ids


def _observe(rng: np.random.Generator, s: SimulationSettings, cameras: Sequence[Camera],
             strips_info: Sequence[_StripInfo], points: np.ndarray) -> dict[str, np.ndarray]:
    """All image observations (noise-free time and col, then noisy row and col); ``cameras``: that of each strip."""
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("point", "strip", "line", "row", "col", "rate")}
    for i, (flight, scan_s, period_s, n_rows, swath) in enumerate(strips_info):
        cam = cameras[i]
        d = flight.direction()
        left = np.array([-d[1], d[0], 0.0])
        rel = points - flight.start_m
        lateral = rel @ left
        cand = np.nonzero(np.abs(lateral) < 0.56 * swath)[0]
        for li, ln in enumerate(cam.lines):
            tan_a = ln.x_m / cam.focal_length_m
            along = rel[cand] @ d
            height = flight.start_m[2] - points[cand, 2]
            guess = (along - height * tan_a) / s.ground_speed_m_s
            line = np.full(cand.size, li)
            res = ground_to_image(flight.poses, cam, line, points[cand], guess, (0.0, scan_s))
            row = res.time_s / period_s
            m = EDGE_MARGIN_PX
            ok = res.ok & (row >= m) & (row <= n_rows - 1 - m) & (res.col >= m) & (res.col <= ln.pixels - 1 - m)
            sel = np.nonzero(ok)[0]
            out["point"].append(cand[sel])
            out["strip"].append(np.full(sel.size, i))
            out["line"].append(line[sel])
            out["row"].append(row[sel])
            out["col"].append(res.col[sel])
            out["rate"].append(res.rate[sel])
    return {k: np.concatenate(v) for k, v in out.items()}


def _kept_observations(rng: np.random.Generator, s: SimulationSettings, cameras: Sequence[Camera],
                       strips_info: Sequence[_StripInfo], points: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Observations of the points with at least two rays, ordered by point, strip, line.

    ``cameras`` holds the camera of each strip. Returns the observations
    (``"point"`` still indexes ``points``) and the mask of the points kept.
    """
    obs = _observe(rng, s, cameras, strips_info, points)
    keep = np.bincount(obs["point"], minlength=len(points)) >= 2
    sel = keep[obs["point"]]
    order = np.lexsort((obs["line"][sel], obs["strip"][sel], obs["point"][sel]))
    return {k: v[sel][order] for k, v in obs.items()}, keep


def _image_noise_draws(rng: np.random.Generator, s: SimulationSettings, n: int) -> tuple[np.ndarray, np.ndarray]:
    """White image noise (pixels) along and across the line of ``n`` observations."""
    sigma = s.image_sigma_px * s.true_sigma_factors[0]
    nx = rng.normal(0.0, sigma, n)
    ny = rng.normal(0.0, sigma, n)
    return nx, ny


def _matched_noise(rng: np.random.Generator, s: SimulationSettings, obs: dict[str, np.ndarray],
                   nominal: dict[str, np.ndarray], drawn: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, ...]:
    """Noise of ``obs``: that drawn for the same (point, strip, line) in ``nominal``, fresh from ``rng`` otherwise."""
    def key(o: dict[str, np.ndarray]) -> np.ndarray:
        return (o["point"] * 1000 + o["strip"]) * 100 + o["line"]

    k, k0 = key(obs), key(nominal)
    at = np.clip(np.searchsorted(k0, k), 0, max(k0.size - 1, 0))
    found = (k0[at] == k) if k0.size else np.zeros(k.size, bool)
    fresh = _image_noise_draws(rng, s, k.size)
    return tuple(np.where(found, d[at], f) if k0.size else f for d, f in zip(drawn, fresh))


def _add_image_noise(nxy: tuple[np.ndarray, ...], s: SimulationSettings, cameras: Sequence[Camera],
                     obs: dict[str, np.ndarray], strips_info: Sequence[_StripInfo]) -> tuple[np.ndarray, np.ndarray]:
    """Noisy rows and cols, the noise ``nxy`` (pixels, along and across the line) in the focal plane.

    Points are matched in the rectified Level 1 scenes and referred back to
    Level 0 (seed, section 2.2), so their noise is isotropic in the image
    geometry, not in Level 0 rows, whose ground spacing varies with the
    aircraft's pitch rate and speed. ``cameras`` holds the camera of each strip.
    """
    nx, ny = nxy
    pitch = np.array([c.pixel_pitch_m for c in cameras])[obs["strip"]]
    period = np.array([info[2] for info in strips_info])[obs["strip"]]
    # a time error dt moves the projection along x by rate * dt
    dt = -nx * pitch / obs["rate"]
    row = obs["row"] + dt / period
    col = obs["col"].copy()
    # y at the measured time, so that the y residual is exactly the drawn noise
    for i, info in enumerate(strips_info):
        sel = obs["strip"] == i
        if not np.any(sel):
            continue
        flight, camera = info[0], cameras[i]
        t = row[sel] * info[2]
        rot, centre = flight.poses(t)
        pts = obs["points_m"][obs["point"][sel]]
        p = np.einsum("nji,nj->ni", rot, pts - centre)
        y = -camera.focal_length_m * p[:, 1] / p[:, 2]
        col[sel] = camera.focal_to_col(obs["line"][sel], y - ny[sel] * camera.pixel_pitch_m)
    return row, col


def _trajectory_errors_ideal(rng: np.random.Generator, s: SimulationSettings, sto: StochasticModel, times: np.ndarray,
                             fix_t: np.ndarray, true_R: tuple[np.ndarray, np.ndarray],
                             true_c: tuple[np.ndarray, np.ndarray], cal_true: Calibration,
                             cal_prior: Calibration, epochs: tuple[np.ndarray, np.ndarray] | None = None
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Observed sensor poses whose errors are white at the fixes and linear in between; the errors at the fixes.

    With ``trajectory_errors="gauss-markov"`` the errors at the fixes are
    Gauss-Markov processes of the stochastic model's sigmas and the settings'
    correlation times instead of white: the model of
    ``gps_imu_errors: gauss-markov`` exactly. ``epochs``: the sigma factor
    (K,) and the inertial drift (K, 3) at the fixes
    (:mod:`ads40tri.simulation.epochs`); None: 1 and none.
    """
    fr, fc = true_R[1], true_c[1]  # at the fix times
    m_true, m0 = cal_true.sensor_R_imu, cal_prior.sensor_R_imu
    a_true, a0 = cal_true.lever_arm_m, cal_prior.lever_arm_m
    k = fix_t.size
    tau = (s.gps_tau_s, s.imu_tau_s) if s.trajectory_errors == "gauss-markov" else (0.0, 0.0)
    e_gps = gauss_markov(rng, fix_t, np.asarray(sto.gps_sigma_m), tau[0]) * s.true_sigma_factors[1]
    e_imu = gauss_markov(rng, fix_t, np.radians(np.asarray(sto.imu_sigma_deg)), tau[1]) * s.true_sigma_factors[2]
    if epochs is not None:
        e_gps = e_gps * epochs[0][:, None] + epochs[1]
        e_imu = e_imu * epochs[0][:, None]
    antenna = fc + fr @ a_true + e_gps
    imu = fr @ m_true @ exp_so3(e_imu)
    obs_R = imu @ m0.T
    obs_c = antenna - obs_R @ a0
    phi = log_so3(np.swapaxes(obs_R, -1, -2) @ fr)
    dpos = fc - obs_c
    t = times
    kk = np.clip(np.searchsorted(fix_t, t, side="right") - 1, 0, k - 2)
    c = np.clip((fix_t[kk + 1] - t) / (fix_t[kk + 1] - fix_t[kk]), 0.0, 1.0)[:, None]
    phi_t = c * phi[kk] + (1 - c) * phi[kk + 1]
    d_t = c * dpos[kk] + (1 - c) * dpos[kk + 1]
    r_obs = true_R[0] @ exp_so3(-phi_t)
    c_obs = true_c[0] - d_t
    return c_obs + r_obs @ a0, r_obs @ m0, e_gps, e_imu


def _trajectory_errors_real(rng: np.random.Generator, s: SimulationSettings, times: np.ndarray, true_R: np.ndarray,
                            true_c: np.ndarray, cal_true: Calibration, epochs: tuple[np.ndarray, np.ndarray] | None = None
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """GPS/IMU with slowly varying errors plus white noise; the errors too (world metres, IMU-axis radians).

    ``epochs``: the sigma factor (n,) and the inertial drift (n, 3) at the
    samples (:mod:`ads40tri.simulation.epochs`); None: 1 and none.
    """
    n = times.size
    antenna = true_c + true_R @ cal_true.lever_arm_m
    imu = true_R @ cal_true.sensor_R_imu
    gps_err = np.zeros((n, 3))
    imu_err = np.zeros((n, 3))
    gps_slow = np.sqrt(np.maximum(np.square(s.gps_sigma_m) - s.gps_white_m**2, 0.0))
    imu_slow = np.sqrt(np.maximum(np.square(s.imu_sigma_deg) - s.imu_white_deg**2, 0.0))
    if s.trajectory_errors == "gauss-markov":  # ads40tri.simulation.markov
        gps_err[:] = gauss_markov(rng, times, gps_slow, s.gps_tau_s)
        imu_err[:] = np.radians(gauss_markov(rng, times, imu_slow, s.imu_tau_s))
    else:
        for a in range(3):
            # sqrt(2): a sinusoid of amplitude A has RMS A / sqrt(2)
            gps_err[:, a] = Wobble.random(rng, np.sqrt(2) * gps_slow[a], s.error_periods_s)(times)
            imu_err[:, a] = np.radians(Wobble.random(rng, np.sqrt(2) * imu_slow[a], s.error_periods_s)(times))
    gps_err += rng.normal(0.0, s.gps_white_m, (n, 3))
    imu_err += rng.normal(0.0, np.radians(s.imu_white_deg), (n, 3))
    gps_err *= s.true_sigma_factors[1]
    imu_err *= s.true_sigma_factors[2]
    if epochs is not None:
        gps_err = gps_err * epochs[0][:, None] + epochs[1]
        imu_err = imu_err * epochs[0][:, None]
    return antenna + gps_err, imu @ exp_so3(imu_err), gps_err, imu_err


def _cameras(s: SimulationSettings) -> tuple[list[Camera], list[np.ndarray], list[Camera]]:
    """The nominal cameras the block carries, their planted errors and the cameras that image (A, and B if asked)."""
    angles = {"F": 28.0, "N": 0.0, "B": -14.0}  # the nominal lines (settings.CAMERA_LINES)
    kept = {k: v for k, v in angles.items() if k in s.camera_lines} if s.camera_lines else angles
    nominal = [nominal_camera(view_angles_deg=kept)]  # what the block carries; designs the flights and the tie points
    if s.second_camera:  # the same lines at other angles behind another lens
        second = dict(zip(angles, s.second_camera_angles_deg))
        nominal.append(nominal_camera(focal_length_m=s.second_camera_focal_m,
                                      view_angles_deg={k: second[k] for k in kept}))
    planted = [plant_camera(s, cam, stream) for cam, stream in zip(nominal, (CAMERA_STREAM, SECOND_CAMERA_STREAM))]
    return nominal, [v for v, _ in planted], [c for _, c in planted]  # the cameras that make the observations


def _geometry(s: SimulationSettings, camera: Camera) -> tuple[float, float, float]:
    """GSD (m), line period (s) and swath (m) of a camera at the nominal flying height and speed."""
    gsd = s.flying_height_m * camera.pixel_pitch_m / camera.focal_length_m
    swath = s.flying_height_m * camera.lines[0].pixels * camera.pixel_pitch_m / camera.focal_length_m
    return gsd, gsd / s.ground_speed_m_s, swath


def simulate(s: SimulationSettings) -> tuple[Block, Truth]:
    """Simulate a block; returns the block (what a user has) and the truth."""
    rng = np.random.default_rng(s.seed)  # geometry
    noise = np.random.default_rng([noise_seed(s), 7919, int(s.noise_seed is not None)])
    nominal, camera_values, imaging = _cameras(s)
    camera = nominal[0]
    which = [i % len(nominal) for i in range(s.n_strips)]  # camera of each strip: A, B, A, ... with two
    terrain = Terrain.random(rng, s.terrain_mean_m, s.terrain_relief_m)
    gsd, _period, swath = _geometry(s, camera)  # camera A's: the strips' spacing and the control layout
    z_abs = s.terrain_mean_m + s.flying_height_m
    infos: list[_StripInfo] = []
    for i in range(s.n_strips):
        cam = nominal[which[i]]
        flat, scan_s = _flight(rng, s, i, cam, swath, z_abs)
        _check_unfolded(flat, s, cam)
        _, per, sw = _geometry(s, cam)
        infos.append((flat, scan_s, per, int(np.floor(scan_s / per)) + 1, sw))
    ties = np.vstack([_pattern_points(rng, s, nominal[which[i]], f[0], terrain, f[1], f[2], i)
                      for i, f in enumerate(infos)])
    ctrl_xyz, _ctrl_kind, ctrl_ids = _control_positions(s, swath, terrain)
    points = np.vstack([ctrl_xyz, ties])
    frame: LocalFrame | None = None
    if s.crs:  # the same block on the real earth, in the local frame of the crs (ads40tri.geometry.earth)
        infos, points, frame = _on_earth(s, infos, points, swath)
    ids = ctrl_ids + [f"P{i + 1:05d}" for i in range(len(ties))]
    strip_imaging = [imaging[w] for w in which]
    obs, keep = _kept_observations(rng, s, strip_imaging, infos, points)
    if s.camera_error:  # the noise of the observations the nominal camera would make, from the same stream
        nominal_obs, _ = _kept_observations(rng, s, [nominal[w] for w in which], infos, points)
        drawn = _image_noise_draws(noise, s, nominal_obs["point"].size)
        fresh = planted_rng(noise_seed(s), CAMERA_STREAM + 1)  # observations only the true camera makes
        nxy = _matched_noise(fresh, s, obs, nominal_obs, drawn)
    else:
        nxy = _image_noise_draws(noise, s, obs["point"].size)
    obs["point"] = (np.cumsum(keep) - 1)[obs["point"]]  # kept points renumbered in order
    points = points[keep]
    ids = [pid for pid, k in zip(ids, keep) if k]
    obs["points_m"] = points
    row, col = _add_image_noise(nxy, s, strip_imaging, obs, infos)
    # blunders from a stream of their own: the same block with and without them differs only there
    blunders = np.random.default_rng([noise_seed(s), 104729])
    blunder_px = _image_blunders(blunders, s, row.size)
    angle = blunders.uniform(0.0, 2 * np.pi, row.size)
    row, col = _apply_blunders(row, col, blunder_px * np.cos(angle), blunder_px * np.sin(angle), obs, infos,
                               strip_imaging)
    cal_prior, cal_true = _calibrations(s, noise)
    sto = StochasticModel(
        image_sigma_px=s.image_sigma_px, gps_sigma_m=tuple(s.gps_sigma_m), imu_sigma_deg=tuple(s.imu_sigma_deg),
        lever_arm_sigma_m=tuple(s.lever_arm_sigma_m), misalignment_sigma_deg=tuple(s.misalignment_sigma_deg),
    )
    interval = s.ideal_fix_interval_s or min(_along_base_m(s, camera) / s.ground_speed_m_s, FixSpacing().gyro_stability_s)
    spacing = FixSpacing(mode="seconds", value=interval, cover="scan") if s.ideal else FixSpacing()
    recorded = []  # strips with the GPS/IMU as recorded, before the planted trajectory errors
    markov_errors: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # Gauss-Markov errors per strip, for the truth
    for i, (flight, scan_s, per, n_rows, _) in enumerate(infos):
        t = np.arange(-s.trajectory_margin_s, scan_s + s.trajectory_margin_s, 1.0 / s.trajectory_rate_hz)
        rot, centre = flight.poses(t)
        first_to_last = (n_rows - 1) * per  # the profile's fractions are of the time from the first line to the last
        quality = epoch_quality(s, i, t, first_to_last)  # sigmas per sample and the GPS outage (None: neither)
        factor, drift = profile_factor(s, t, first_to_last), outage_drift(s, i, t)
        if s.ideal:
            ft = fix_times(0.0, (n_rows - 1) * per, interval, (t[0], t[-1]))
            f_rot, f_centre = flight.poses(ft)
            fix_epochs = (np.interp(ft, t, factor), outage_drift(s, i, ft)) if quality is not None else None
            antenna, imu, gps_err, imu_err = _trajectory_errors_ideal(
                noise, s, sto, t, ft, (rot, f_rot), (centre, f_centre), cal_true, cal_prior, fix_epochs
            )
            if s.trajectory_errors == "gauss-markov":
                markov_errors[f"S{i + 1}"] = (ft, gps_err, imu_err)
        else:
            antenna, imu, gps_err, imu_err = _trajectory_errors_real(noise, s, t, rot, centre, cal_true,
                                                                     None if quality is None else (factor, drift))
            if s.trajectory_errors == "gauss-markov":
                markov_errors[f"S{i + 1}"] = (t, gps_err, imu_err)
        name = f"S{i + 1}"
        traj = Trajectory(t, antenna, imu, f"trajectory_{name}.csv", kind=s.trajectory_kind, quality=quality)
        recorded.append(Strip(name, 0.0, 0.0, per, n_rows, traj, camera_index=which[i]))
    strips, datum, strip_gps = plant_trajectory_errors(s, recorded)
    ctrl_sel = np.array([pid[0] in "CK" for pid in ids])
    ctrl_idx = np.nonzero(ctrl_sel)[0]
    kinds = np.array(["full" if ids[j].startswith("C") else "check" for j in ctrl_idx], dtype=object)
    survey = noise.normal(0.0, 1.0, (ctrl_idx.size, 3)) * np.asarray(s.control_sigma_m)
    ctrl_blunder = _control_blunders(blunders, s, kinds)
    direction = blunders.normal(0.0, 1.0, (ctrl_idx.size, 3))
    if s.control_blunder_direction != "3d":  # the same draws, projected onto the plane or the vertical
        direction[:, 2 if s.control_blunder_direction == "horizontal" else slice(0, 2)] = 0.0
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    control = ControlPoints(
        ctrl_idx, points[ctrl_idx] + survey + ctrl_blunder[:, None] * direction,
        np.tile(np.asarray(s.control_sigma_m, float), (ctrl_idx.size, 1)), kinds
    )
    n = row.size
    observations = ImageObservations(
        obs["point"], obs["strip"], obs["line"], row, col, np.full(n, s.image_sigma_px), np.arange(1, n + 1)
    )
    block = Block(
        name=f"simulated-{s.seed}", cameras=tuple(nominal), strips=tuple(strips), calibration=cal_prior,
        point_ids=np.array(ids, dtype=object), observations=observations, control=control,
        settings=BlockSettings(stochastic=sto, fix_spacing=spacing), source="simulated", frame=frame,
        camera_names=SECOND_CAMERA_NAMES if s.second_camera else (),
    )
    truth = Truth(points, cal_true, [info[0] for info in infos], gsd, s, obs["row"].copy(), obs["col"].copy(), terrain,
                  blunder_px, ctrl_blunder, datum, strip_gps, camera_values[0], imaging[0],
                  tuple(zip(camera_values[1:], imaging[1:])), trajectory_errors=markov_errors)
    return block, truth


def _calibrations(s: SimulationSettings, noise: np.random.Generator) -> tuple[Calibration, Calibration]:
    """The a priori and the true lever arm and misalignment (both zero for projection-centre trajectories)."""
    cal_prior = Calibration(np.array(s.lever_arm_prior_m, float), np.array(s.misalignment_prior_deg, float))
    cal_true = Calibration(
        cal_prior.lever_arm_m + noise.normal(0.0, 1.0, 3) * np.asarray(s.lever_arm_sigma_m),
        matrix_to_opk(cal_prior.sensor_R_imu @ exp_so3(noise.normal(0.0, 1.0, 3) * np.radians(s.misalignment_sigma_deg))),
    )
    if s.trajectory_kind == "projection_centre":  # the draws above keep the noise stream as it is
        zero = Calibration(np.zeros(3), np.zeros(3))
        return zero, zero
    return cal_prior, cal_true


def _on_earth(s: SimulationSettings, infos: list[_StripInfo], points: np.ndarray,
              swath: float) -> tuple[list[_StripInfo], np.ndarray, LocalFrame]:
    """Flights and points of the flat design placed on the earth; the block's local frame."""
    centre = (0.5 * s.strip_length_m, 0.5 * (s.n_strips - 1) * (1.0 - s.side_overlap) * swath)
    earth = placement(s.crs, s.crs_heights, tuple(s.earth_centre_deg), centre)
    span = (-s.trajectory_margin_s, s.trajectory_margin_s)
    infos = [(earth.flight(f[0], span[0], f[1] + span[1]), *f[1:]) for f in infos]
    return infos, earth.points(points), earth.frame


def _image_blunders(rng: np.random.Generator, s: SimulationSettings, n: int) -> np.ndarray:
    """Blunder sizes (pixels) of ``n`` image observations, 0 for most."""
    size = np.zeros(n)
    k = round(s.image_blunder_fraction * n)
    if k:
        idx = rng.choice(n, size=k, replace=False)
        size[idx] = rng.uniform(*s.image_blunder_px, k)
    return size


def _apply_blunders(row: np.ndarray, col: np.ndarray, d_row: np.ndarray, d_col: np.ndarray, obs: dict[str, np.ndarray],
                    infos: Sequence[_StripInfo], cameras: Sequence[Camera]) -> tuple[np.ndarray, np.ndarray]:
    """Add blunders to rows and cols, flipping a component that would leave the scene (``cameras``: of each strip)."""
    n_rows = np.array([info[3] for info in infos])[obs["strip"]]
    table = np.zeros((len(infos), max(len(c.lines) for c in cameras)), dtype=np.int64)  # pixels per strip and line
    for i, cam in enumerate(cameras):
        table[i, : len(cam.lines)] = [ln.pixels for ln in cam.lines]
    pixels = table[obs["strip"], obs["line"]]
    r, c = row + d_row, col + d_col
    r = np.where((r < 0) | (r > n_rows - 1), row - d_row, r)
    c = np.where((c < 0) | (c > pixels - 1), col - d_col, c)
    return r, c


def _control_blunders(rng: np.random.Generator, s: SimulationSettings, kinds: np.ndarray) -> np.ndarray:
    """Blunder sizes (metres) of the control points (only full ones get one)."""
    size = np.zeros(kinds.size)
    full = np.nonzero(kinds == "full")[0]
    k = min(s.control_blunders, full.size)
    if k:
        idx = rng.choice(full, size=k, replace=False)
        size[idx] = rng.uniform(*s.control_blunder_m, k)
    return size


def _check_unfolded(flight: StripFlight, s: SimulationSettings, camera: Camera) -> None:
    """Refuse motion so strong that a point could be imaged twice by one line."""
    tans = np.tan(np.radians(camera.view_angles_deg()))
    cos2 = 1.0 / (1.0 + tans.max() ** 2)
    image_rate = (s.ground_speed_m_s - flight.speed_wobble.amplitudes.sum()) * cos2 / s.flying_height_m
    if flight.pitch.max_rate() >= 0.8 * image_rate:
        raise SettingsError(
            f"pitch wobble of {s.pitch_deg} deg is too fast for this speed and height: lines would "
            "image some points twice; lower pitch_deg"
        )


__all__ = ["EDGE_MARGIN_PX", "SECOND_CAMERA_NAMES", "simulate"]
