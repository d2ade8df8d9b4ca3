"""What the simulator varies: :class:`SimulationSettings` and the named presets."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ads40tri.errors import SettingsError
from ads40tri.simulation.epochs import check_epoch_settings
from ads40tri.simulation.markov import TRAJECTORY_ERROR_MODELS
from ads40tri.simulation.planted import check_settings

PRESETS = ("demo", "small", "large", "huge")
CONTROL_LAYOUTS = ("corners", "corners+middle", "corners+thirds", "none")  # 4 full control points, 6, 8, or none
HEADINGS = ("alternating", "same")  # strips fly back and forth, or all in the heading of the first
CAMERA_LINES = ("F", "N", "B")  # the nominal ADS40 lines (+28, 0, -14 degrees) a simulated camera may keep
TRAJECTORY_KINDS = ("gps_imu", "projection_centre")  # what the simulated trajectory files hold (model.trajectory)


@dataclass(frozen=True)
class SimulationSettings:
    """Everything the simulator varies (units in the names)."""

    seed: int = 1  # random seed; the same seed gives identical blocks
    ideal: bool = False  # plant only errors the stochastic model describes exactly
    n_strips: int = 3  # number of strips
    headings: str = "alternating"  # "alternating" (east, west, east, ...) or "same" (all east)
    strip_length_m: float = 4000.0  # length of the ground covered by all lines
    flying_height_m: float = 2500.0  # above the mean terrain
    ground_speed_m_s: float = 70.0  # nominal ground speed
    side_overlap: float = 0.3  # fraction of the swath shared by neighbouring strips
    terrain_mean_m: float = 400.0  # mean terrain height
    terrain_relief_m: float = 200.0  # relief, roughly peak to peak
    trajectory_rate_hz: float = 100.0  # GPS/IMU sample rate
    trajectory_margin_s: float = 6.0  # trajectory recorded beyond the scan at each end
    roll_deg: float = 2.5  # amplitude of roll wobble
    pitch_deg: float = 1.0  # amplitude of pitch wobble (bounded to keep the image unfolded)
    yaw_deg: float = 2.0  # amplitude of yaw wobble
    speed_variation_m_s: float = 3.0  # amplitude of ground-speed variation
    height_variation_m: float = 15.0  # amplitude of height variation
    lateral_variation_m: float = 20.0  # amplitude of lateral wander
    tie_across: int = 9  # tie points across the nadir line (the 1-D pattern)
    tie_per_short_base: float = 2.0  # pattern repetitions per short base along the strip
    tie_jitter_px: float = 15.0  # random displacement of pattern points, pixels
    image_sigma_px: float = 0.25  # image noise, pixels
    gps_sigma_m: tuple = (0.05, 0.05, 0.08)  # GPS error at a fix (ideal) or total RMS, metres
    gps_white_m: float = 0.005  # white part of the GPS error (non-ideal), metres
    imu_sigma_deg: tuple = (0.004, 0.004, 0.007)  # IMU error at a fix (ideal) or total RMS, degrees
    imu_white_deg: float = 0.0002  # white part of the IMU error (non-ideal), degrees
    error_periods_s: tuple = (45.0, 110.0, 260.0)  # periods of the slowly varying GPS/IMU errors
    trajectory_errors: str = "sinusoids"  # the slow GPS/IMU errors: sinusoids or gauss-markov (ideal: at the fixes)
    ideal_fix_interval_s: float = 0.0  # ideal: interval of the fixes the errors are drawn at, seconds; 0: short base, <= 8 s
    gps_tau_s: float = 60.0  # gauss-markov: correlation time of the slow GPS error, seconds
    imu_tau_s: float = 60.0  # gauss-markov: correlation time of the slow IMU error, seconds
    lever_arm_prior_m: tuple = (0.10, 0.00, 1.20)  # a priori lever arm (sensor frame)
    lever_arm_sigma_m: tuple = (0.05, 0.05, 0.05)  # prior sigma; truth differs by this much
    misalignment_prior_deg: tuple = (0.0, 0.0, 0.0)  # a priori misalignment (opk)
    misalignment_sigma_deg: tuple = (0.03, 0.03, 0.03)  # prior sigma; truth differs by this much
    n_check: int = 12  # check points
    control_sigma_m: tuple = (0.03, 0.03, 0.05)  # survey sigma of control and check points
    control_layout: str = "corners"  # "corners" (4 full), "corners+middle" (6), "corners+thirds" (8) or "none"
    noise_seed: int | None = None  # seed of all random errors (None: derived from seed); geometry keeps seed
    true_sigma_factors: tuple = (1.0, 1.0, 1.0)  # true / a priori sigma of image, GPS and IMU errors
    image_blunder_fraction: float = 0.0  # fraction of image observations given a blunder
    image_blunder_px: tuple[float, float] = (5.0, 50.0)  # size range of image blunders, pixels (random direction)
    control_blunders: int = 0  # number of full control points given a blunder
    control_blunder_m: tuple[float, float] = (0.5, 2.0)  # size range of control blunders, metres (random direction)
    control_blunder_direction: str = "3d"  # 3d (random direction) | horizontal (random in x, y) | vertical
    crs: str = ""  # mapping CRS (EPSG:CODE or WKT) to simulate the block on the real earth in; "": a flat frame
    crs_heights: str = ""  # "ellipsoidal" adds ellipsoidal heights to a 2D crs
    earth_centre_deg: tuple = ()  # (lat, lon) of the block's centre on the earth; (): the middle of the crs's area
    datum_error: bool = False  # plant a similarity between the GPS and the ground frame (ads40tri.simulation.planted)
    datum_shift_m: tuple = (0.30, 0.20, 0.25)  # magnitudes of the datum's X0 components, metres (random signs)
    datum_rotation_urad: tuple = (30.0, 25.0, 40.0)  # magnitudes of the datum's rotation vector, microradians
    datum_scale_ppm: float = 25.0  # magnitude of the datum's scale error, parts per million
    strip_gps_error: str = ""  # "", "shift" or "shift+drift": strip-wise GPS errors (GPS frame)
    strip_gps_shift_m: float = 0.15  # sigma per axis of the strip-wise GPS shifts, metres
    strip_gps_drift_m_s: float = 0.002  # sigma per axis of the strip-wise GPS drifts, metres per second
    camera_lines: tuple = ()  # the nominal lines the camera keeps, e.g. ("N",) for a single-line scanner; (): all
    camera_error: bool = False  # image with a true camera that differs from the nominal one the block carries
    camera_focal_m: float = 30e-6  # magnitude of the true common focal-length error, metres
    camera_offset_m: tuple[float, float] = (5e-6, 10e-6)  # range of the true per-line offset_x, offset_y magnitudes, metres
    camera_rotation_rad: float = 20e-6  # magnitude of the true per-line rotation in the focal plane, radians
    camera_bending_m: float = 3e-6  # magnitude of the true per-line bending at the line ends, metres
    # a second camera flies the even-numbered strips (S2, S4, ...): camera "B", the first "A"; its own planted error
    second_camera: bool = False
    second_camera_focal_m: float = 0.08  # focal length of the second camera, metres (same pixels and pitch)
    second_camera_angles_deg: tuple = (25.0, 0.0, -16.0)  # view angles of its lines F, N, B (camera_lines applies)
    # "projection_centre": the trajectory files hold the (erroneous) projection centre and world_R_sensor
    # themselves, with no lever arm and no misalignment (both zero, a priori and true)
    trajectory_kind: str = "gps_imu"
    # GPS/IMU quality per epoch (ads40tri.simulation.epochs): pairs (fraction of the scan, factor of the GPS and IMU
    # sigmas), linear in between; (): the nominal sigmas throughout and no sigma columns in the trajectory files
    sigma_profile: tuple = ()
    gps_outage: tuple = ()  # (strip number, start_s, end_s from the strip's first line) without GPS; (): none
    gps_outage_error_m: float = 0.3  # sigma per axis of the inertial drift's amplitude in the outage, metres

    def __post_init__(self) -> None:
        if self.n_strips < 1 or self.tie_across < 2:
            raise SettingsError("n_strips must be >= 1 and tie_across >= 2")
        if not 0.0 <= self.side_overlap < 0.9:
            raise SettingsError(f"side_overlap must be in [0, 0.9), got {self.side_overlap}")
        if self.headings not in HEADINGS:
            raise SettingsError(f"headings {self.headings!r} is unknown; valid: {', '.join(HEADINGS)}")
        if self.control_layout not in CONTROL_LAYOUTS:
            raise SettingsError(f"control_layout {self.control_layout!r} is unknown; valid: {', '.join(CONTROL_LAYOUTS)}")
        for f in ("image_sigma_px", "flying_height_m", "ground_speed_m_s", "strip_length_m"):
            if not getattr(self, f) > 0:
                raise SettingsError(f"{f} must be positive")
        if len(self.true_sigma_factors) != 3 or min(self.true_sigma_factors) <= 0:
            raise SettingsError("true_sigma_factors needs 3 positive factors (image, GPS, IMU)")
        if self.control_blunder_direction not in ("3d", "horizontal", "vertical"):
            raise SettingsError(f"control_blunder_direction must be 3d, horizontal or vertical, "
                                f"got {self.control_blunder_direction!r}")
        if not 0.0 <= self.image_blunder_fraction < 0.5:
            raise SettingsError(f"image_blunder_fraction must be in [0, 0.5), got {self.image_blunder_fraction}")
        lines = tuple(self.camera_lines)
        if any(ln not in CAMERA_LINES for ln in lines) or len(set(lines)) != len(lines):
            raise SettingsError(f"camera_lines {list(lines)} must name distinct lines of {', '.join(CAMERA_LINES)} "
                                "(one or more; empty for all three)")
        object.__setattr__(self, "camera_lines", lines)
        if self.trajectory_errors not in TRAJECTORY_ERROR_MODELS:
            raise SettingsError(f"trajectory_errors {self.trajectory_errors!r} is unknown; "
                                f"valid: {', '.join(TRAJECTORY_ERROR_MODELS)}")
        for f in ("gps_tau_s", "imu_tau_s", "ideal_fix_interval_s"):
            if not getattr(self, f) >= 0:
                raise SettingsError(f"{f} must be >= 0, got {getattr(self, f)}")
        if not math.isfinite(self.ideal_fix_interval_s):
            raise SettingsError(f"ideal_fix_interval_s must be finite, got {self.ideal_fix_interval_s}")
        if self.trajectory_kind not in TRAJECTORY_KINDS:
            raise SettingsError(f"trajectory_kind {self.trajectory_kind!r} is unknown; valid: {', '.join(TRAJECTORY_KINDS)}")
        if len(self.second_camera_angles_deg) != 3 or not self.second_camera_focal_m > 0:
            raise SettingsError("second_camera_angles_deg needs 3 view angles (F, N, B) and second_camera_focal_m "
                                "must be positive")
        object.__setattr__(self, "second_camera_angles_deg", tuple(float(a) for a in self.second_camera_angles_deg))
        check_settings(self)  # the planted errors' fields (ads40tri.simulation.planted)
        profile, outage = check_epoch_settings(self)  # ads40tri.simulation.epochs
        object.__setattr__(self, "sigma_profile", profile)
        object.__setattr__(self, "gps_outage", outage)


def preset(name: str, **overrides) -> SimulationSettings:
    """Settings of a named preset (``demo``, ``small``, ``large``, ``huge``) with overrides."""
    base = {
        "demo": dict(n_strips=3, strip_length_m=4000.0, tie_across=9, n_check=12),
        "small": dict(n_strips=2, strip_length_m=3000.0, tie_across=7, n_check=8),
        "large": dict(n_strips=8, strip_length_m=12000.0, tie_across=25, tie_per_short_base=6.0, n_check=40),
        # dense matching: about 2.3e5 tie points and 1.0e6 image observations
        "huge": dict(n_strips=10, strip_length_m=20000.0, tie_across=60, tie_per_short_base=12.0, n_check=40),
    }
    if name not in base:
        raise SettingsError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)}")
    valid = {f.name for f in fields(SimulationSettings)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise SettingsError(f"unknown simulation setting {unknown[0]!r}; valid: {', '.join(sorted(valid))}")
    return SimulationSettings(**{**base[name], **overrides})


__all__ = ["CAMERA_LINES", "CONTROL_LAYOUTS", "HEADINGS", "PRESETS", "TRAJECTORY_KINDS", "SimulationSettings", "preset"]
