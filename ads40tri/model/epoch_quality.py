"""The quality of a trajectory per sample: GPS and IMU sigmas per epoch, and GPS outages (numpy only).

GPS/IMU post-processing (POSPac, Inertial Explorer) exports, beside each
sample's position and attitude, their standard deviations; they vary along a
strip (worse under bank, after an outage). An :class:`EpochQuality` holds them
per sample of a :class:`~ads40tri.model.trajectory.Trajectory`, with the
samples where the GPS had no solution (an outage: the position there is the
inertial navigation's, good in shape but not in absolute terms).

At an orientation fix:

- the GPS sigma (world x, y, z, metres) and the IMU sigma (about the IMU
  x, y, z axes, degrees) are the samples' sigmas interpolated linearly at the
  fix time (:func:`interpolate_sigmas`); without them the block-wide sigmas
  of the stochastic model apply;
- the fix is in an outage when a sample its GPS position is interpolated
  from is in one: a fix time inside the interval of two samples of which
  either is flagged (:func:`outage_at`); such a fix takes no GPS
  observation (its IMU attitude still counts).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ads40tri.errors import InputError

if TYPE_CHECKING:
    from ads40tri.model.trajectory import Trajectory


@dataclass(frozen=True)
class EpochQuality:
    """Per-sample sigmas and GPS outage flags of a trajectory (each part optional).

    Parameters
    ----------
    position_sigma_m : numpy.ndarray, shape (S, 3), or None
        GPS antenna position sigma along the world x, y, z axes, metres.
    attitude_sigma_deg : numpy.ndarray, shape (S, 3), or None
        IMU attitude sigma about the IMU x, y, z axes (omega, phi, kappa), degrees.
    gps_outage : numpy.ndarray, shape (S,), bool, or None
        True where the GPS had no solution.
    """

    position_sigma_m: np.ndarray | None = None
    attitude_sigma_deg: np.ndarray | None = None
    gps_outage: np.ndarray | None = None

    def check(self, n_samples: int, source: str) -> None:
        """Raise :class:`InputError` unless every part has one entry per sample and the sigmas are positive and finite."""
        for name in ("position_sigma_m", "attitude_sigma_deg"):
            v = getattr(self, name)
            if v is None:
                continue
            if np.shape(v) != (n_samples, 3):
                raise InputError(f"{name} must have shape ({n_samples}, 3), got {np.shape(v)}", source)
            bad = np.nonzero(~np.all(np.isfinite(v) & (v > 0), axis=1))[0]
            if bad.size:
                raise InputError(f"{name} of sample {int(bad[0]) + 1} is {v[bad[0]].tolist()}; expected positive "
                                 "finite sigmas", source)
        if self.gps_outage is not None and np.shape(self.gps_outage) != (n_samples,):
            raise InputError(f"gps_outage must have {n_samples} flags, got shape {np.shape(self.gps_outage)}", source)

    @property
    def has_outage(self) -> bool:
        """True if any sample is in a GPS outage."""
        return self.gps_outage is not None and bool(np.any(self.gps_outage))


def interpolate_sigmas(sample_time_s: np.ndarray, sigma: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Sigmas (N, 3) at times ``t`` (N,), linear between the samples' sigmas (S, 3), clamped at the ends."""
    t = np.asarray(t, dtype=float)
    return np.column_stack([np.interp(t, sample_time_s, sigma[:, j]) for j in range(3)])


def outage_at(sample_time_s: np.ndarray, gps_outage: np.ndarray, t: np.ndarray) -> np.ndarray:
    """True (N,) where a time's GPS position is interpolated from a sample in an outage.

    A time on a sample takes that sample's flag; a time between two samples
    is in an outage if either of them is.
    """
    t = np.asarray(t, dtype=float)
    flags = np.asarray(gps_outage, dtype=bool)
    n = sample_time_s.size
    i = np.clip(np.searchsorted(sample_time_s, t, side="right") - 1, 0, n - 2)
    on_lower = t <= sample_time_s[i]
    on_upper = t >= sample_time_s[i + 1]
    between = flags[i] | flags[i + 1]
    return np.where(on_lower, flags[i], np.where(on_upper, flags[i + 1], between))


def outage_spans(sample_time_s: np.ndarray, gps_outage: np.ndarray) -> list[tuple[float, float]]:
    """The outages as (first, last) flagged sample time, seconds, in order."""
    flags = np.asarray(gps_outage, dtype=bool).astype(np.int8)
    edges = np.diff(np.concatenate([[0], flags, [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    return [(float(sample_time_s[a]), float(sample_time_s[b])) for a, b in zip(starts, ends)]


@dataclass(frozen=True)
class FixQuality:
    """The GPS/IMU stochastic model at every orientation fix (K fixes, all strips).

    Attributes
    ----------
    gps_sigma_m : numpy.ndarray, shape (K, 3)
        GPS antenna sigma along world x, y, z, metres.
    imu_sigma_deg : numpy.ndarray, shape (K, 3)
        IMU attitude sigma about the IMU x, y, z axes, degrees.
    gps_outage : numpy.ndarray, shape (K,), bool
        True where the fix is in a GPS outage (no GPS observation).
    per_epoch : bool
        True if any strip's trajectory gives sigmas per sample.
    """

    gps_sigma_m: np.ndarray
    imu_sigma_deg: np.ndarray
    gps_outage: np.ndarray
    per_epoch: bool = False


def fix_quality(trajectories: Sequence[Trajectory], fix_strip: np.ndarray, fix_time_s: np.ndarray,
                gps_sigma_m: tuple[float, ...], imu_sigma_deg: tuple[float, ...]) -> FixQuality:
    """The sigmas and outage flags at the fixes from each strip's trajectory (block-wide sigmas where it has none).

    Parameters
    ----------
    trajectories : list of Trajectory
        One per strip, in strip order.
    fix_strip, fix_time_s : numpy.ndarray, shape (K,)
        Strip index and time (seconds from the strip epoch) of each fix.
    gps_sigma_m, imu_sigma_deg : tuple of float
        The block-wide sigmas (metres; degrees).
    """
    k = fix_time_s.size
    gps = np.tile(np.asarray(gps_sigma_m, float), (k, 1))
    imu = np.tile(np.asarray(imu_sigma_deg, float), (k, 1))
    outage = np.zeros(k, bool)
    per_epoch = False
    for i, tr in enumerate(trajectories):
        q = tr.quality
        sel = fix_strip == i
        if q is None or not np.any(sel):
            continue
        if q.position_sigma_m is not None:
            gps[sel] = interpolate_sigmas(tr.time_s, q.position_sigma_m, fix_time_s[sel])
            per_epoch = True
        if q.attitude_sigma_deg is not None:
            imu[sel] = interpolate_sigmas(tr.time_s, q.attitude_sigma_deg, fix_time_s[sel])
            per_epoch = True
        if q.gps_outage is not None:
            outage[sel] = outage_at(tr.time_s, q.gps_outage, fix_time_s[sel])
    return FixQuality(gps, imu, outage, per_epoch)


def outage_table(trajectories: Sequence[Trajectory], strip_names: list[str] | tuple[str, ...], fix_strip: np.ndarray,
                 fix_time_s: np.ndarray, fix_outage: np.ndarray) -> list[dict]:
    """Every GPS outage: strip, first and last flagged sample time (s), and the fixes without GPS it leaves.

    ``n_fixes_without_gps`` counts the fixes (``fix_outage``) whose time lies
    between the valid samples around the outage.
    """
    out = []
    for i, tr in enumerate(trajectories):
        q = tr.quality
        if q is None or q.gps_outage is None:
            continue
        for t0, t1 in outage_spans(tr.time_s, q.gps_outage):
            lo = tr.time_s[max(int(np.searchsorted(tr.time_s, t0)) - 1, 0)]
            hi = tr.time_s[min(int(np.searchsorted(tr.time_s, t1)) + 1, tr.time_s.size - 1)]
            sel = (fix_strip == i) & fix_outage & (fix_time_s > lo) & (fix_time_s < hi)
            out.append({"strip": str(strip_names[i]), "start_s": t0, "end_s": t1,
                        "n_fixes_without_gps": int(np.count_nonzero(sel))})
    return out


__all__ = ["EpochQuality", "FixQuality", "fix_quality", "interpolate_sigmas", "outage_at", "outage_spans",
           "outage_table"]
