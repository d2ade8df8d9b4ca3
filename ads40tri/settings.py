"""Typed settings: the stochastic model, fix spacing and the adjustment.

Every sigma has a unit in its name. All settings validate themselves and
raise :class:`~ads40tri.errors.SettingsError` with the field and the valid
values.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import numpy.typing as npt

from ads40tri.errors import SettingsError

HEIGHT_CHOICES = ("ellipsoidal",)  # how heights are added to a 2D mapping CRS (ads40tri.geometry.frames)

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

_SettingsT = TypeVar("_SettingsT", bound="DataclassInstance")

FIX_SPACING_MODES = ("auto", "seconds", "metres")
FIX_COVER_MODES = ("observations", "scan")
STRIP_GPS_MODELS = ("none", "shift", "shift+drift")
GPS_IMU_ERROR_MODELS = ("white", "gauss-markov")  # how the GPS/IMU errors at the fixes are correlated in time
POSITION_INTERPOLATIONS = ("linear", "lagrange", "hermite")  # of a trajectory's antenna positions
ATTITUDE_INTERPOLATIONS = ("slerp", "cubic")  # of a trajectory's IMU attitudes
LAGRANGE_ORDERS = (2, 20)  # smallest and largest number of samples of a Lagrange window
DEFAULT_LAGRANGE_ORDER = 8  # what satellite ephemeris products expect


def _positive(name: str, values: npt.ArrayLike, allow_zero: bool = False) -> None:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    bad = ~np.isfinite(arr) | ((arr < 0) if allow_zero else (arr <= 0))
    if np.any(bad):
        need = "non-negative" if allow_zero else "positive"
        shown = [float(v) for v in arr]
        raise SettingsError(f"{name} must be {need} and finite, got {shown if len(shown) > 1 else shown[0]}")


@dataclass(frozen=True)
class StochasticModel:
    """A priori sigmas of all observation groups."""

    image_sigma_px: float = 0.3  # image coordinate, pixels (row and col alike)
    gps_sigma_m: tuple[float, ...] = (0.05, 0.05, 0.08)  # antenna position at a fix, world x, y, z, metres
    imu_sigma_deg: tuple[float, ...] = (0.005, 0.005, 0.008)  # IMU attitude at a fix about IMU x, y, z, degrees
    lever_arm_sigma_m: tuple[float, ...] = (0.05, 0.05, 0.05)  # prior on the lever arm, sensor x, y, z, metres
    misalignment_sigma_deg: tuple[float, ...] = (0.05, 0.05, 0.05)  # prior on the misalignment, degrees
    datum_shift_sigma_m: tuple[float, ...] = (1.0, 1.0, 1.0)  # prior on the datum shift X0 (eq. 18), world x, y, z, metres
    datum_rotation_sigma_deg: tuple[float, ...] = (0.01, 0.01, 0.01)  # prior on the datum rotation, degrees
    datum_scale_sigma_ppm: float = 100.0  # prior on the datum scale, parts per million
    strip_gps_shift_sigma_m: tuple[float, ...] = (0.5, 0.5, 0.5)  # prior on each strip's GPS shift, metres
    strip_gps_drift_sigma_m_s: tuple[float, ...] = (0.01, 0.01, 0.01)  # prior on each strip's GPS drift, metres per second
    camera_offset_sigma_m: float = 2e-5  # prior on the line offsets (self-calibration), focal-plane metres
    camera_focal_sigma_m: float = 1e-4  # prior on the focal length correction, metres
    camera_rotation_sigma_rad: float = 2e-4  # prior on the line rotation in the focal plane, radians
    camera_bending_sigma_m: float = 2e-5  # prior on the line bending at the line ends, metres

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (list, tuple)) and len(value) != 3:
                raise SettingsError(f"{f.name} needs 3 values, got {len(value)}")
            _positive(f.name, value)
            if isinstance(value, list):
                object.__setattr__(self, f.name, tuple(float(v) for v in value))


@dataclass(frozen=True)
class FixSpacing:
    """How orientation fixes are placed along each strip.

    ``mode`` is ``"auto"`` (the short base of the camera geometry at the
    strip's flying height and speed), ``"seconds"`` or ``"metres"`` (then
    ``value`` gives the spacing). The interval is capped by
    ``gyro_stability_s`` in every mode but ``"seconds"``.
    """

    mode: str = "auto"  # auto | seconds | metres
    value: float | None = None  # spacing in the unit of the mode (unused for auto)
    gyro_stability_s: float = 8.0  # longest interval over which the IMU is trusted, seconds
    short_base_fraction: float = 1.0  # auto mode: spacing as a fraction of the short base
    cover: str = "observations"  # fixes span the observed lines, or the whole scan (all rows)

    def __post_init__(self) -> None:
        if self.mode not in FIX_SPACING_MODES:
            raise SettingsError(
                f"fix spacing mode {self.mode!r} is unknown; valid: {', '.join(FIX_SPACING_MODES)}"
            )
        if self.mode != "auto":
            if self.value is None:
                raise SettingsError(f"fix spacing mode {self.mode!r} needs a value")
            _positive("fix spacing value", self.value)
        if self.cover not in FIX_COVER_MODES:
            raise SettingsError(f"fix cover {self.cover!r} is unknown; valid: {', '.join(FIX_COVER_MODES)}")
        _positive("gyro_stability_s", self.gyro_stability_s)
        _positive("short_base_fraction", self.short_base_fraction)


@dataclass(frozen=True)
class ModelSwitches:
    """Which observation groups and calibration variables enter the adjustment."""

    use_gps: bool = True  # GPS antenna positions at the fixes
    use_imu: bool = True  # IMU attitudes at the fixes
    estimate_lever_arm: bool = True  # lever arm is a variable (with its prior)
    estimate_misalignment: bool = True  # misalignment is a variable (with its prior)
    # shape between fixes from GPS/IMU (eq. 5); else plain eq. 3 (always plain with GPS and IMU off)
    interpolate_with_trajectory: bool = True
    estimate_datum: bool = False  # a similarity between the GPS frame and the ground (eq. 18), with its prior
    strip_gps: str = "none"  # per-strip GPS errors: none | shift | shift+drift (linear in time), with priors
    self_calibration: tuple[str, ...] = ()  # camera parameters to estimate (ads40tri.model.selfcal names), with priors

    def __post_init__(self) -> None:
        from ads40tri.model.selfcal import parse_selection

        if self.strip_gps not in STRIP_GPS_MODELS:
            raise SettingsError(f"strip_gps {self.strip_gps!r} is unknown; valid: {', '.join(STRIP_GPS_MODELS)}")
        object.__setattr__(self, "self_calibration", parse_selection(self.self_calibration))


@dataclass(frozen=True)
class AdjustmentSettings:
    """Levenberg-Marquardt and covariance settings."""

    max_iterations: int = 30  # LM iterations at most
    relative_tolerance: float = 1e-10  # stop when the cost decreases by less than this fraction
    absolute_tolerance: float = 1e-8  # stop when the cost decreases by less than this
    step_tolerance: float = 1e-9  # stop when the largest whitened step is below this
    lambda_initial: float = 1e-4  # initial LM damping (relative to the Hessian diagonal)
    lambda_factor: float = 10.0  # damping multiplier after a rejected step
    lambda_max: float = 1e10  # give up when the damping exceeds this
    scale_covariance_by_sigma0: bool = True  # multiply covariances by sigma0^2
    compute_covariances: bool = True  # marginal covariances of fixes, points, calibration

    def __post_init__(self) -> None:
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 0:
            raise SettingsError(f"max_iterations must be a non-negative integer, got {self.max_iterations}")
        for name in ("relative_tolerance", "absolute_tolerance", "step_tolerance"):
            _positive(name, getattr(self, name), allow_zero=True)
        for name in ("lambda_initial", "lambda_max"):
            _positive(name, getattr(self, name))
        if not self.lambda_factor > 1:
            raise SettingsError(f"lambda_factor must be > 1, got {self.lambda_factor}")


ROBUST_CHOICES = ("huber", "cauchy", "tukey", "welsch", "none")


@dataclass(frozen=True)
class QualitySettings:
    """Blunder detection, variance components and reliability."""

    blunder_detection: bool = True  # robust adjustment, then data snooping with the w-test
    robust_loss: str = "cauchy"  # huber | cauchy | tukey | welsch | none (snooping only)
    robust_threshold: float | None = None  # threshold in sigmas; None: the loss's usual value
    prefilter_sigma: float = 6.0  # after the robust pass, exclude factors whose whitened norm exceeds this
    robust_max_iterations: int = 5  # IRLS steps of the robust pass (it only has to separate the blunders)
    alpha: float = 0.001  # size of the two-sided w-test of each observation row, where alpha_family is None
    # family-wise size: the critical value of alpha_family / n (n rows tested, Bonferroni); None: per row (alpha)
    alpha_family: float | None = 0.05
    model_test_alpha: float = 0.01  # size of the two-sided chi-square test of each observation group
    # a significant model test fails (warns) only with a sigma factor beyond 1 + this or below 1 / (1 + this); 0: always
    model_test_margin: float = 0.05
    power: float = 0.8  # power for the minimal detectable blunder
    max_snooping_rounds: int = 25  # data snooping rounds at most
    # re-test the excluded observations against the final solution, re-admit those that pass, snoop on; 0: never
    readmission_passes: int = 3
    snooping_tolerance: float = 1e-6  # relative cost decrease that ends each least-squares adjustment of snooping
    use_posterior_sigma0: bool = False  # divide w by the estimated sigma0 (tau test) instead of the a priori 1
    variance_components: bool = False  # estimate variance factors of the observation groups
    vce_groups: tuple[str, ...] = ()  # groups to estimate (e.g. "image:N", "gps"); empty: all groups
    vce_max_iterations: int = 12  # variance component iterations at most
    vce_tolerance: float = 0.005  # stop when every factor changes by less than this fraction
    # xmin, ymin, xmax, ymax (world, m): customized external reliability of the points inside; all 0: none
    reliability_area: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.robust_loss not in ROBUST_CHOICES:
            raise SettingsError(f"robust_loss {self.robust_loss!r} is unknown; valid: {', '.join(ROBUST_CHOICES)}")
        if self.robust_threshold is not None:
            _positive("robust_threshold", self.robust_threshold)
        for name in ("max_snooping_rounds", "readmission_passes", "robust_max_iterations", "vce_max_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise SettingsError(f"{name} must be a non-negative whole number, got {value!r}")
        _positive("vce_tolerance", self.vce_tolerance)
        _positive("snooping_tolerance", self.snooping_tolerance)
        _positive("prefilter_sigma", self.prefilter_sigma)
        _positive("model_test_margin", self.model_test_margin, allow_zero=True)
        for name in ("alpha", "power", "model_test_alpha") + (("alpha_family",) if self.alpha_family is not None else ()):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 < value < 1):
                raise SettingsError(f"{name} must lie strictly between 0 and 1, got {value!r}")
        if isinstance(self.vce_groups, str):  # "image:N,gps" as on the command line
            object.__setattr__(self, "vce_groups", tuple(g.strip() for g in self.vce_groups.split(",") if g.strip()))
        if isinstance(self.vce_groups, list):
            object.__setattr__(self, "vce_groups", tuple(self.vce_groups))
        area = tuple(float(v) for v in self.reliability_area)
        if len(area) != 4 or (any(area) and not (area[0] < area[2] and area[1] < area[3])):
            raise SettingsError(f"reliability_area must be xmin, ymin, xmax, ymax with min < max, got {list(area)}")
        object.__setattr__(self, "reliability_area", area)


@dataclass(frozen=True)
class TrajectoryInterpolation:
    """How one strip's trajectory is interpolated between its samples.

    ``position`` is ``"linear"`` (between the two neighbouring samples),
    ``"lagrange"`` (a polynomial through a window of ``order`` samples
    centred on the time, shifted inwards at the ends of the trajectory) or
    ``"hermite"`` (a cubic through the two neighbouring samples and their
    velocities; the trajectory must have velocities). ``attitude`` is
    ``"slerp"`` (geodesic between the two neighbouring samples) or
    ``"cubic"`` (a cubic Hermite curve on SO(3) through the two neighbouring
    samples with angular rates estimated from five samples, continuous in
    attitude and rate). ``order`` applies to ``"lagrange"`` only (default
    :data:`DEFAULT_LAGRANGE_ORDER`) and is ``None`` otherwise.
    """

    position: str = "linear"  # linear | lagrange | hermite
    order: int | None = None  # lagrange: samples in the window (polynomial degree order - 1)
    attitude: str = "slerp"  # slerp | cubic

    def __post_init__(self) -> None:
        if self.position not in POSITION_INTERPOLATIONS:
            raise SettingsError(f"interpolation position {self.position!r} is unknown; "
                                f"valid: {', '.join(POSITION_INTERPOLATIONS)}")
        if self.attitude not in ATTITUDE_INTERPOLATIONS:
            raise SettingsError(f"interpolation attitude {self.attitude!r} is unknown; "
                                f"valid: {', '.join(ATTITUDE_INTERPOLATIONS)}")
        lo, hi = LAGRANGE_ORDERS
        if self.position != "lagrange":
            if self.order is not None:
                raise SettingsError(f"interpolation order applies to position 'lagrange' only, "
                                    f"not {self.position!r}; leave it out")
            return
        order = DEFAULT_LAGRANGE_ORDER if self.order is None else self.order
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not lo <= order <= hi:
            raise SettingsError(f"interpolation order must be a whole number from {lo} to {hi} "
                                f"(samples in the Lagrange window), got {order!r}")
        object.__setattr__(self, "order", int(order))

    @property
    def is_default(self) -> bool:
        """True for linear positions and slerp attitudes (the behaviour of blocks without the setting)."""
        return self.position == "linear" and self.attitude == "slerp"

    def to_json(self) -> dict[str, object]:
        """The ``interpolation`` entry of a strip in ``block.json`` (``order`` only for ``"lagrange"``)."""
        out: dict[str, object] = {"position": self.position}
        if self.order is not None:
            out["order"] = self.order
        out["attitude"] = self.attitude
        return out


@dataclass(frozen=True)
class GpsImuErrors:
    """How the GPS and IMU errors at the fixes are correlated in time.

    ``model`` is ``"white"`` (independent from fix to fix, the seed's model)
    or ``"gauss-markov"``: per strip, each axis of the GPS antenna error and
    of the IMU attitude error is a first-order Gauss-Markov process
    ``e_{k+1} = exp(-dt/tau) e_k + w_k`` with the steady-state sigma of the
    :class:`StochasticModel` (``gps_sigma_m``, ``imu_sigma_deg``) and the
    correlation times here (``docs/model.md``, time-correlated GPS/IMU
    errors). A correlation time of 0 is the white model on that axis. With
    ``estimate`` the adjustment estimates one sigma factor and one
    correlation time per group (GPS, IMU) by restricted maximum likelihood
    first (:mod:`ads40tri.quality.markov_fit`), then tests per group whether
    the correlation is significant (restricted likelihood ratio against
    ``tau -> 0``, of size ``tau_test_size``; :mod:`ads40tri.quality.markov_select`):
    a group whose gain is below the critical value is taken as white (tau 0,
    its sigma factor re-fitted). The block is adjusted with the selected model.
    """

    model: str = "white"  # white | gauss-markov
    gps_tau_s: tuple[float, ...] = (60.0, 60.0, 60.0)  # correlation time of the GPS error, world x, y, z, seconds
    imu_tau_s: tuple[float, ...] = (60.0, 60.0, 60.0)  # correlation time of the IMU error about IMU x, y, z, seconds
    estimate: bool = False  # gauss-markov: estimate sigma and tau per group (ads40tri.quality.markov_fit); the taus start it
    tau_test_size: float = 0.05  # with estimate: size of the per-group test of tau -> 0 (chi2_0:chi2_1 50:50; 0.05: 2.71)

    def __post_init__(self) -> None:
        if self.model not in GPS_IMU_ERROR_MODELS:
            raise SettingsError(f"gps_imu_errors model {self.model!r} is unknown; "
                                f"valid: {', '.join(GPS_IMU_ERROR_MODELS)}")
        for name in ("gps_tau_s", "imu_tau_s"):
            value = getattr(self, name)
            if isinstance(value, (int, float)):
                value = (value, value, value)
            if not isinstance(value, (list, tuple)) or len(value) != 3:
                raise SettingsError(f"{name} needs 3 values, got {value!r}")
            _positive(name, value, allow_zero=True)
            object.__setattr__(self, name, tuple(float(v) for v in value))
        if self.estimate is not False and self.estimate is not True:
            raise SettingsError(f"gps_imu_errors estimate must be true or false, got {self.estimate!r}")
        if self.estimate and not self.correlated:
            raise SettingsError("gps_imu_errors estimate needs the gauss-markov model")
        size = self.tau_test_size
        if isinstance(size, bool) or not isinstance(size, (int, float, np.integer, np.floating)) or not 0.0 < size < 0.5:
            raise SettingsError("gps_imu_errors tau_test_size must be a number greater than 0 and less than 0.5 (the "
                                "size of the likelihood-ratio test of tau -> 0 per group; 0.05: critical value 2.71), "
                                f"got {size!r}")
        object.__setattr__(self, "tau_test_size", float(size))

    @property
    def correlated(self) -> bool:
        """True when the Gauss-Markov model is on."""
        return self.model == "gauss-markov"


@dataclass(frozen=True)
class BlockSettings:
    """All settings a block file carries."""

    stochastic: StochasticModel = field(default_factory=StochasticModel)
    fix_spacing: FixSpacing = field(default_factory=FixSpacing)
    switches: ModelSwitches = field(default_factory=ModelSwitches)
    adjustment: AdjustmentSettings = field(default_factory=AdjustmentSettings)
    quality: QualitySettings = field(default_factory=QualitySettings)
    gps_imu_errors: GpsImuErrors = field(default_factory=GpsImuErrors)


def settings_from_dict(cls: type[_SettingsT], data: object, where: str) -> _SettingsT:
    """Build a settings dataclass from a dict (None: the defaults), naming unknown keys and valid ones."""
    if data is None:
        return cls()
    if not isinstance(data, dict):
        raise SettingsError(f"{where} must be an object")
    valid = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - valid)
    if unknown:
        raise SettingsError(f"{where}: unknown key {unknown[0]!r}; valid: {', '.join(sorted(valid))}")
    try:
        return cls(**data)
    except TypeError as exc:
        raise SettingsError(f"{where}: {exc}") from None


__all__ = [
    "ATTITUDE_INTERPOLATIONS",
    "DEFAULT_LAGRANGE_ORDER",
    "FIX_COVER_MODES",
    "FIX_SPACING_MODES",
    "GPS_IMU_ERROR_MODELS",
    "HEIGHT_CHOICES",
    "LAGRANGE_ORDERS",
    "POSITION_INTERPOLATIONS",
    "ROBUST_CHOICES",
    "STRIP_GPS_MODELS",
    "AdjustmentSettings",
    "BlockSettings",
    "FixSpacing",
    "GpsImuErrors",
    "ModelSwitches",
    "QualitySettings",
    "StochasticModel",
    "TrajectoryInterpolation",
    "settings_from_dict",
]
