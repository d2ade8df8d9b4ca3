"""The simulator's GPS/IMU quality per epoch: a sigma profile along each strip and a GPS outage.

``sigma_profile`` (:class:`~ads40tri.simulation.settings.SimulationSettings`)
gives pairs ``(fraction, factor)``: at the fraction of a strip's scan time
(0 its first line, 1 its last; clamped outside) the GPS and IMU sigmas are
the nominal ones (``gps_sigma_m``, ``imu_sigma_deg``) times the factor,
linear in between. The drawn GPS/IMU errors follow the profile and the
trajectory files carry the sigmas per sample
(:mod:`ads40tri.io.trajectory_sigmas`).

``gps_outage`` gives ``(strip, start_s, end_s)``: strip number (1 for S1)
and the span in seconds from the strip's first line in which the GPS has no
solution. The samples there are flagged; their positions carry an inertial
drift on top of the profile's errors, ``d sin(pi (t - start) / (end -
start))`` with ``d`` per axis drawn at ``gps_outage_error_m`` (zero at the
outage's ends, as when the GPS re-acquires), and their position sigmas grow
by as much.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ads40tri.errors import SettingsError
from ads40tri.model.epoch_quality import EpochQuality
from ads40tri.simulation.planted import noise_seed, planted_rng

if TYPE_CHECKING:
    from ads40tri.simulation.settings import SimulationSettings

OUTAGE_STREAM = 86028121  # prime that names the random stream of the inertial drift in a GPS outage


def check_epoch_settings(s: SimulationSettings) -> tuple[tuple[tuple[float, float], ...], tuple[float, ...]]:
    """``sigma_profile`` and ``gps_outage`` as tuples of floats, checked.

    Raises
    ------
    SettingsError
        A profile that is not pairs of increasing fractions in [0, 1] and
        positive factors, or an outage that is not (strip, start, end) with
        ``1 <= strip <= n_strips`` and ``start < end``.
    """
    try:
        profile = tuple((float(f), float(v)) for f, v in s.sigma_profile)
        outage = tuple(float(v) for v in s.gps_outage)
    except (TypeError, ValueError):
        raise SettingsError("sigma_profile must be pairs [fraction, factor] and gps_outage [strip, start_s, end_s], "
                            f"got {list(s.sigma_profile)!r} and {list(s.gps_outage)!r}") from None
    fractions = np.array([f for f, _ in profile])
    if profile and (np.any(np.diff(fractions) <= 0) or fractions.min() < 0 or fractions.max() > 1
                    or not all(np.isfinite(v) and v > 0 for _, v in profile)):
        raise SettingsError(f"sigma_profile {[list(p) for p in profile]} needs strictly increasing fractions in "
                            "[0, 1] and positive factors, e.g. [[0, 1], [0.5, 5], [1, 1]]")
    if outage and (len(outage) != 3 or not 1 <= outage[0] <= s.n_strips or outage[0] != int(outage[0])
                   or not outage[1] < outage[2]):
        raise SettingsError(f"gps_outage {list(outage)} needs [strip, start_s, end_s]: a strip number 1 .. "
                            f"{s.n_strips} and start_s < end_s (seconds from the strip's first line)")
    if not s.gps_outage_error_m >= 0:
        raise SettingsError(f"gps_outage_error_m must be >= 0, got {s.gps_outage_error_m}")
    return profile, outage


def profile_factor(s: SimulationSettings, t: np.ndarray, scan_s: float) -> np.ndarray:
    """The sigma factor (n,) at times ``t`` of a strip whose scan lasts ``scan_s`` seconds (ones without a profile)."""
    if not s.sigma_profile:
        return np.ones(np.shape(t))
    fractions = np.array([p[0] for p in s.sigma_profile])
    factors = np.array([p[1] for p in s.sigma_profile])
    return np.interp(np.clip(np.asarray(t) / scan_s, 0.0, 1.0), fractions, factors)


def outage_flags(s: SimulationSettings, strip: int, t: np.ndarray) -> np.ndarray | None:
    """True (n,) at the samples of strip ``strip`` (0-based) in the GPS outage; None if the strip has none."""
    if not s.gps_outage or int(s.gps_outage[0]) != strip + 1:
        return None
    return (t >= s.gps_outage[1]) & (t <= s.gps_outage[2])


def outage_amplitude(s: SimulationSettings) -> np.ndarray:
    """The drift's amplitude (3,), world metres, drawn once per block from its own stream."""
    return planted_rng(noise_seed(s), OUTAGE_STREAM).normal(0.0, s.gps_outage_error_m, 3)


def _outage_shape(s: SimulationSettings, t: np.ndarray) -> np.ndarray:
    """The drift's shape (n,): a half sine over the outage, 0 outside it."""
    _, t0, t1 = s.gps_outage
    inside = (t > t0) & (t < t1)
    return np.where(inside, np.sin(np.pi * (np.clip(t, t0, t1) - t0) / (t1 - t0)), 0.0)


def outage_drift(s: SimulationSettings, strip: int, t: np.ndarray) -> np.ndarray:
    """The inertial drift (n, 3) of the antenna position at times ``t`` of a strip, world metres (zeros outside the outage)."""
    if outage_flags(s, strip, t) is None:
        return np.zeros((np.size(t), 3))
    return _outage_shape(s, t)[:, None] * outage_amplitude(s)


def epoch_quality(s: SimulationSettings, strip: int, t: np.ndarray, scan_s: float) -> EpochQuality | None:
    """What the trajectory file of a strip carries: sigmas per sample (with a profile) and outage flags (None: neither)."""
    flags = outage_flags(s, strip, t)
    if not s.sigma_profile and flags is None:
        return None
    factor = profile_factor(s, t, scan_s)[:, None]
    position = None if not s.sigma_profile else np.asarray(s.gps_sigma_m, float) * factor
    attitude = None if not s.sigma_profile else np.asarray(s.imu_sigma_deg, float) * factor
    if position is not None and flags is not None:  # the inertial drift's expected size on top, in the outage
        position = np.hypot(position, s.gps_outage_error_m * _outage_shape(s, t)[:, None])
    return EpochQuality(position, attitude, flags)


def epochs_truth(s: SimulationSettings, strip_names: tuple[str, ...]) -> dict:
    """The sigma profile and the GPS outage as ``calibration.json`` of the truth gives them (empty: neither)."""
    out: dict = {}
    if s.sigma_profile:
        out["sigma_profile"] = [[float(f), float(v)] for f, v in s.sigma_profile]
    if s.gps_outage:
        strip = int(s.gps_outage[0]) - 1
        amplitude = outage_amplitude(s)
        out["gps_outage"] = {"strip": strip_names[strip], "start_s": float(s.gps_outage[1]),
                             "end_s": float(s.gps_outage[2]), "drift_amplitude_m": [float(v) for v in amplitude]}
    return out


__all__ = ["OUTAGE_STREAM", "check_epoch_settings", "epoch_quality", "epochs_truth", "outage_amplitude", "outage_drift",
           "outage_flags", "profile_factor"]
