"""Systematic errors the simulator can plant, each with its true value.

Three kinds, each switched on by a :class:`ads40tri.simulation.settings.SimulationSettings`
field and drawn from a random stream of its own (:func:`planted_rng`), so
that the same settings with and without an error give blocks that differ
only by that error:

datum
    The GPS frame relates to the ground frame (the block's local Cartesian
    world frame) by a similarity in the convention of ``gtsam.Similarity3``,
    ``T(p) = s * (R @ p + t)``, i.e. ``X_gps = X0 + s * R @ X_ground`` with
    ``X0 = s * t`` (seed, eq. 18). Every GPS antenna position of the
    trajectories becomes ``T(antenna)`` and every IMU attitude
    ``world_R_imu`` becomes ``R @ world_R_imu``.
strip-wise GPS errors
    Per strip a shift (metres) and optionally a drift (metres per second)
    in the GPS frame: ``antenna(t) += shift + drift * (t - t_ref)``, with
    ``t_ref`` the middle of the strip's scan (seconds, the strip's time
    scale); planted after the datum.
camera
    The true camera is the nominal one with the self-calibration
    parameters :data:`ads40tri.model.selfcal.ALL` set to true values
    (:func:`ads40tri.model.selfcal.adjusted_camera`); it makes the observations,
    while the block carries the nominal camera.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import SettingsError
from ads40tri.geometry.rotation import exp_so3
from ads40tri.model.camera import Camera
from ads40tri.model.selfcal import ALL, CameraParameters, adjusted_camera

if TYPE_CHECKING:
    from ads40tri.model.block import Strip
    from ads40tri.simulation.settings import SimulationSettings

DATUM_STREAM = 15485863  # prime that names the random stream of the datum error
STRIP_GPS_STREAM = 32452843  # prime that names the random stream of the strip-wise GPS errors
CAMERA_STREAM = 49979687  # prime that names the random stream of the camera error
SECOND_CAMERA_STREAM = 67867967  # prime that names the random stream of the second camera's error
STRIP_GPS_ERRORS = ("", "shift", "shift+drift")  # valid values of SimulationSettings.strip_gps_error


def planted_rng(seed: int, stream: int) -> np.random.Generator:
    """The random generator of one planted error: ``seed`` (the noise seed) and the error's prime."""
    return np.random.default_rng([int(seed), int(stream)])


def _signs(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.choice(np.array([-1.0, 1.0]), size=n)


@dataclass(frozen=True)
class Datum:
    """A similarity ``T(p) = scale * (R @ p + translation_m)`` from the ground to the GPS frame.

    Stored as written in the truth (seed, eq. 18: ``X_gps = X0 + lam * R * X_ground``).

    Attributes
    ----------
    shift_m : numpy.ndarray, shape (3,)
        ``X0 = scale * translation_m``: the GPS-frame position of the ground origin, metres.
    rotation_rad : numpy.ndarray, shape (3,)
        Rotation vector of ``R`` (``R = Exp(rotation_rad)``), radians.
    scale_ppm : float
        ``scale - 1`` in parts per million (0 for none).
    """

    shift_m: np.ndarray
    rotation_rad: np.ndarray
    scale_ppm: float

    @classmethod
    def identity(cls) -> Datum:
        """No datum error."""
        return cls(np.zeros(3), np.zeros(3), 0.0)

    @property
    def R(self) -> np.ndarray:
        """Rotation (3, 3) of the ground frame's axes into the GPS frame."""
        return exp_so3(self.rotation_rad)

    @property
    def scale(self) -> float:
        """Scale factor ``s = lam`` (1 for none)."""
        return 1.0 + self.scale_ppm * 1e-6

    def transform(self, p_m: np.ndarray) -> np.ndarray:
        """``T(p)`` of ground-frame positions (..., 3), metres, in the GPS frame."""
        return self.scale * (np.asarray(p_m) @ self.R.T) + self.shift_m

    def as_dict(self) -> dict:
        """``{"shift_m": X0, "rotation_rad": rotvec, "scale_ppm": value}`` for ``truth/calibration.json``."""
        return {"shift_m": [float(v) for v in self.shift_m], "rotation_rad": [float(v) for v in self.rotation_rad],
                "scale_ppm": float(self.scale_ppm)}


def draw_datum(rng: np.random.Generator, shift_m: ArrayLike, rotation_urad: ArrayLike, scale_ppm: float) -> Datum:
    """A datum error of the given magnitudes with random signs.

    Parameters
    ----------
    rng : numpy.random.Generator
        The datum's own stream.
    shift_m : sequence of 3 float
        Magnitudes of the components of ``X0``, metres.
    rotation_urad : sequence of 3 float
        Magnitudes of the components of the rotation vector, microradians.
    scale_ppm : float
        Magnitude of the scale error, parts per million.
    """
    shift = _signs(rng, 3) * np.asarray(shift_m, dtype=float)
    rotvec = _signs(rng, 3) * np.asarray(rotation_urad, dtype=float) * 1e-6
    return Datum(shift, rotvec, float(_signs(rng, 1)[0] * scale_ppm))


@dataclass(frozen=True)
class StripGpsError:
    """A strip's GPS error ``shift_m + drift_m_s * (t - reference_time_s)`` (GPS frame).

    Attributes
    ----------
    shift_m : numpy.ndarray, shape (3,)
        Metres.
    drift_m_s : numpy.ndarray, shape (3,)
        Metres per second.
    reference_time_s : float
        Time of zero drift, seconds from the strip epoch (the middle of the scan).
    """

    shift_m: np.ndarray
    drift_m_s: np.ndarray
    reference_time_s: float

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """The error (..., 3), metres, at times ``t_s`` (seconds from the strip epoch)."""
        dt = np.asarray(t_s, dtype=float) - self.reference_time_s
        return self.shift_m + dt[..., None] * self.drift_m_s

    def as_dict(self) -> dict:
        """``{"shift_m", "drift_m_s", "reference_time_s"}`` for ``truth/calibration.json``."""
        return {"shift_m": [float(v) for v in self.shift_m], "drift_m_s": [float(v) for v in self.drift_m_s],
                "reference_time_s": float(self.reference_time_s)}


def draw_strip_gps(rng: np.random.Generator, strips: Sequence[Strip], kind: str, shift_m: float,
                   drift_m_s: float) -> dict[str, StripGpsError]:
    """Strip-wise GPS errors ``{strip name: StripGpsError}``; zeros for ``kind == ""``.

    Shifts and drifts are drawn ``N(0, sigma)`` per axis (``shift_m``
    metres, ``drift_m_s`` metres per second), both always, so that
    ``"shift"`` and ``"shift+drift"`` plant the same shifts.
    """
    out = {}
    for st in strips:
        shift = rng.normal(0.0, shift_m, 3)
        drift = rng.normal(0.0, drift_m_s, 3)
        out[st.name] = StripGpsError(shift if kind else np.zeros(3), drift if kind == "shift+drift" else np.zeros(3),
                                     st.mid_scan_time_s())
    return out


def with_trajectory_errors(strips: Sequence[Strip], datum: Datum,
                           strip_gps: Mapping[str, StripGpsError]) -> tuple[Strip, ...]:
    """Strips whose trajectories carry the datum, then the strip-wise GPS errors.

    The antenna positions become ``T(antenna) + shift + drift * (t - t_ref)``
    and the IMU attitudes ``R @ world_R_imu``, all in the frame the
    trajectories are in (the block's local frame).
    """
    out = []
    for st in strips:
        tr = st.trajectory
        antenna = datum.transform(tr.antenna_m) + strip_gps[st.name].at(tr.time_s)
        imu = datum.R @ tr.world_R_imu
        out.append(replace(st, trajectory=replace(tr, antenna_m=antenna, world_R_imu=imu)))
    return tuple(out)


def camera_parameters(camera: Camera) -> CameraParameters:
    """The parameters a camera error plants: all of :data:`ads40tri.model.selfcal.ALL` on every line."""
    return CameraParameters(ALL, camera.line_names)


def draw_camera(rng: np.random.Generator, camera: Camera, focal_m: float, offset_m: tuple[float, float], rotation_rad: float,
                bending_m: float) -> np.ndarray:
    """True values of :func:`camera_parameters` with random signs, per line independently.

    Parameters
    ----------
    focal_m : float
        Magnitude of the common focal-length error, metres.
    offset_m : (float, float)
        Range of the magnitudes of ``offset_x`` and ``offset_y`` (uniform), metres (focal plane).
    rotation_rad : float
        Magnitude of each line's rotation in the focal plane, radians.
    bending_m : float
        Magnitude of each line's bending at its ends, metres.
    """
    params = camera_parameters(camera)
    v = np.zeros(params.size)
    v[params.index("focal")] = _signs(rng, 1)[0] * focal_m
    for i in range(len(camera.lines)):
        for name in ("offset_x", "offset_y"):
            v[params.index(name, i)] = _signs(rng, 1)[0] * rng.uniform(*offset_m)
        v[params.index("rotation", i)] = _signs(rng, 1)[0] * rotation_rad
        v[params.index("bending", i)] = _signs(rng, 1)[0] * bending_m
    return v


def true_camera(camera: Camera, values: np.ndarray) -> Camera:
    """The camera that makes the observations: ``camera`` with the planted parameter ``values``."""
    return adjusted_camera(camera, camera_parameters(camera), values)


def noise_seed(s: SimulationSettings) -> int:
    """The seed of the random errors of settings ``s`` (``noise_seed``, else ``seed``)."""
    return s.seed if s.noise_seed is None else s.noise_seed


def plant_camera(s: SimulationSettings, camera: Camera, stream: int = CAMERA_STREAM) -> tuple[np.ndarray, Camera]:
    """True values of the planted camera parameters (zeros: none) and the camera that images.

    ``s`` is a :class:`ads40tri.simulation.settings.SimulationSettings`; ``camera`` the nominal camera;
    ``stream`` the random stream of its error (:data:`SECOND_CAMERA_STREAM` for a second camera).
    """
    rng = planted_rng(noise_seed(s), stream)
    values = draw_camera(rng, camera, s.camera_focal_m, s.camera_offset_m, s.camera_rotation_rad, s.camera_bending_m)
    if not s.camera_error:
        return np.zeros_like(values), camera
    return values, true_camera(camera, values)


def plant_trajectory_errors(s: SimulationSettings,
                            strips: Sequence[Strip]) -> tuple[tuple[Strip, ...], Datum, dict[str, StripGpsError]]:
    """Strips with the datum and strip-wise GPS errors of settings ``s`` in their trajectories.

    Returns the strips (tuple), the :class:`Datum` and the
    ``{strip name: StripGpsError}`` (identity and zeros for none). The
    trajectories are in the block's local frame (also for a block on the
    earth, whose flights the simulator places there before this).
    """
    seed = noise_seed(s)
    datum = Datum.identity()
    if s.datum_error:
        datum = draw_datum(planted_rng(seed, DATUM_STREAM), s.datum_shift_m, s.datum_rotation_urad, s.datum_scale_ppm)
    strip_gps = draw_strip_gps(planted_rng(seed, STRIP_GPS_STREAM), strips, s.strip_gps_error, s.strip_gps_shift_m,
                               s.strip_gps_drift_m_s)
    if not s.datum_error and not s.strip_gps_error:
        return tuple(strips), datum, strip_gps
    return with_trajectory_errors(strips, datum, strip_gps), datum, strip_gps


def check_settings(s: SimulationSettings) -> None:
    """Refuse bad planted-error fields of a :class:`ads40tri.simulation.settings.SimulationSettings`.

    Raises
    ------
    SettingsError
        Naming the field and its valid values.
    """
    if s.strip_gps_error not in STRIP_GPS_ERRORS:
        raise SettingsError(f"strip_gps_error {s.strip_gps_error!r} is unknown; valid: "
                            f"{', '.join(repr(v) for v in STRIP_GPS_ERRORS)}")
    for f in ("datum_shift_m", "datum_rotation_urad"):
        v = getattr(s, f)
        if len(v) != 3 or min(v) < 0:
            raise SettingsError(f"{f} needs 3 magnitudes >= 0, got {list(v)}")
    for f in ("datum_scale_ppm", "strip_gps_shift_m", "strip_gps_drift_m_s", "camera_focal_m",
              "camera_rotation_rad", "camera_bending_m"):
        if not getattr(s, f) >= 0:
            raise SettingsError(f"{f} must be >= 0, got {getattr(s, f)}")
    lo_hi = s.camera_offset_m
    if len(lo_hi) != 2 or not 0 <= lo_hi[0] <= lo_hi[1]:
        raise SettingsError(f"camera_offset_m needs (min, max) with 0 <= min <= max, metres; got {list(lo_hi)}")


__all__ = [
    "SECOND_CAMERA_STREAM",
    "STRIP_GPS_ERRORS",
    "Datum",
    "StripGpsError",
    "camera_parameters",
    "check_settings",
    "draw_camera",
    "draw_datum",
    "draw_strip_gps",
    "noise_seed",
    "plant_camera",
    "plant_trajectory_errors",
    "planted_rng",
    "true_camera",
    "with_trajectory_errors",
]
