"""Additional parameters: camera self-calibration, datum transformation, strip GPS errors.

These variables sit after the lever arm and misalignment in the stacked
tangent vector (:class:`ads40tri.solve.layout.Layout`), in this order:

``camera`` (``selfcal.CameraParameters.size``)
    Corrections of the focal plane (:mod:`ads40tri.model.selfcal`), metres or
    radians; they enter every image observation. A block of several cameras
    has the parameters of each camera, camera after camera (the image
    observations of a strip depend on its camera's only).
``datum`` (7)
    The similarity ``T(p) = s (R p + t)`` from the ground (world) frame to
    the GPS frame (seed eq. 18: ``X_gps = X0 + lambda R X_ground`` with
    ``lambda = s``, ``X0 = s t``). Tangent ``[w, u, l]`` as
    ``gtsam.Similarity3``: ``R Exp(w)``, and to first order ``s t`` moves by
    ``s R u`` and ``log s`` by ``l``. It enters the GPS observations
    (``T(X_k + R_k a)``) and the IMU observations (``R R_k M``): the GPS/IMU
    system delivers position and attitude in its own frame.
``strip GPS`` (3 or 6 per strip)
    A shift (metres) and optionally a drift (metres per second) of each
    strip's GPS positions in the GPS frame: the GPS observation of fix ``k``
    becomes ``T(X_k + R_k a) + shift + drift (t_k - t_ref)``, with ``t_ref``
    the middle of the strip's scan.

All have Gaussian priors at zero correction (identity datum) whose sigmas
are in :class:`ads40tri.settings.StochasticModel`. Residuals and Jacobians
here are whitened and vectorised like those of :mod:`ads40tri.solve.residuals`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ads40tri.geometry.rotation import exp_so3, log_so3, right_jacobian_inverse, skew
from ads40tri.model.camera import Camera
from ads40tri.model.selfcal import UNITS, CameraParameters, Corrections, block_parameters, corrections, focal_lengths_m

if TYPE_CHECKING:
    from ads40tri.model.block import Block
    from ads40tri.settings import StochasticModel

DATUM_SIZE = 7
DATUM_LABELS = ("datum rotation x", "datum rotation y", "datum rotation z",
                "datum shift x", "datum shift y", "datum shift z", "datum scale")


@dataclass(frozen=True)
class AdditionalParameters:
    """Which additional parameters a block estimates and where their columns are.

    Column positions are relative to the start of the group in the layout.
    """

    camera: CameraParameters
    datum: bool
    strip_gps: str  # none | shift | shift+drift
    strip_names: tuple
    strip_ref_time_s: np.ndarray  # (S,) reference time of each strip's drift, seconds from the strip epoch

    @classmethod
    def of(cls, block: Block) -> AdditionalParameters:
        sw = block.settings.switches
        names = tuple(sw.self_calibration)
        ref = np.array([s.mid_scan_time_s() for s in block.strips])
        strip_gps = sw.strip_gps if sw.use_gps else "none"
        datum = bool(sw.estimate_datum and (sw.use_gps or sw.use_imu))
        camera = block_parameters(names, block.cameras, block.camera_names)
        return cls(camera, datum, strip_gps, tuple(block.strip_names), ref)

    @property
    def n_camera(self) -> int:
        return self.camera.size

    @property
    def datum_offset(self) -> int:
        return self.n_camera

    @property
    def strip_offset(self) -> int:
        return self.datum_offset + (DATUM_SIZE if self.datum else 0)

    @property
    def per_strip(self) -> int:
        return {"none": 0, "shift": 3, "shift+drift": 6}[self.strip_gps]

    @property
    def size(self) -> int:
        return self.strip_offset + self.per_strip * len(self.strip_names)

    def strip_columns(self, strip: np.ndarray) -> np.ndarray:
        """Columns (n, per_strip) of the GPS parameters of each given strip."""
        return self.strip_offset + np.asarray(strip)[:, None] * self.per_strip + np.arange(self.per_strip)

    def labels(self) -> list[str]:
        """One readable name per column."""
        out = self.camera.labels()
        if self.datum:
            out += list(DATUM_LABELS)
        parts = ("shift x", "shift y", "shift z", "drift x", "drift y", "drift z")[: self.per_strip]
        for name in self.strip_names:
            out += [f"GPS {p} of strip {name}" for p in parts]
        return out

    def units(self) -> list[str]:
        """The unit of each column's value (the datum scale as its logarithm, as the prior sees it)."""
        out = _per_camera(self.camera, UNITS)
        if self.datum:
            out += ["rad"] * 3 + ["m"] * 3 + ["log scale"]
        out += (["m"] * 3 + ["m/s"] * 3)[: self.per_strip] * len(self.strip_names)
        return out

    def prior_sigmas(self, sto: StochasticModel) -> np.ndarray:
        """A priori sigma of each column (datum: rotation rad, shift m, log scale)."""
        cam = {"offset_x": sto.camera_offset_sigma_m, "offset_y": sto.camera_offset_sigma_m,
               "focal": sto.camera_focal_sigma_m, "focal_per_line": sto.camera_focal_sigma_m,
               "rotation": sto.camera_rotation_sigma_rad, "bending": sto.camera_bending_sigma_m}
        out = _per_camera(self.camera, cam)
        if self.datum:
            out += list(np.radians(sto.datum_rotation_sigma_deg)) + list(sto.datum_shift_sigma_m)
            out += [sto.datum_scale_sigma_ppm * 1e-6]
        strip = list(sto.strip_gps_shift_sigma_m) + list(sto.strip_gps_drift_sigma_m_s)
        out += strip[: self.per_strip] * len(self.strip_names)
        return np.asarray(out, dtype=float)


def _per_camera(params: CameraParameters, table: dict) -> list:
    """``table[name]`` for every element of the camera parameter vector, in its order."""
    out = []
    for n_lines in np.bincount(params.line_cameras(), minlength=params.n_cameras):
        out += [table[n] for n in params.common]
        out += [table[n] for n in params.per_line] * int(n_lines)
    return out


def display_unit(label: str, unit: str) -> tuple[str, float]:
    """The unit a parameter is shown in (reports, determinability) and the factor from its stored unit.

    Camera parameters in micrometres (microradians), rotations in
    microradians, the datum scale (a logarithm) in ppm, the rest as stored.
    """
    if label.startswith("camera"):
        return ("urad", 1e6) if unit == "rad" else ("um", 1e6)
    if unit == "rad":
        return "urad", 1e6
    if unit == "log scale":
        return "ppm", 1e6
    return unit, 1.0


@dataclass(frozen=True)
class Values:
    """Values of the additional parameters.

    ``camera`` (n_camera,) as :mod:`ads40tri.model.selfcal`; ``datum_R``,
    ``datum_t``, ``datum_scale`` the similarity ``T(p) = s (R p + t)``;
    ``strip`` (S, per_strip) shift (m) then drift (m/s) per strip.
    """

    camera: np.ndarray
    datum_R: np.ndarray
    datum_t: np.ndarray
    datum_scale: float
    strip: np.ndarray

    @classmethod
    def zero(cls, params: AdditionalParameters) -> Values:
        return cls(np.zeros(params.n_camera), np.eye(3), np.zeros(3), 1.0,
                   np.zeros((len(params.strip_names), params.per_strip)))

    def retract(self, params: AdditionalParameters, d: np.ndarray | None) -> Values:
        """Apply a tangent step (see the module docstring for the datum's chart)."""
        if d is None or d.size == 0:
            return self
        cam = self.camera + d[: params.n_camera]
        r, t, s = self.datum_R, self.datum_t, self.datum_scale
        if params.datum:
            o = params.datum_offset
            w, u, lam = d[o : o + 3], d[o + 3 : o + 6], d[o + 6]
            r, t, s = r @ exp_so3(w), np.exp(-lam) * (t + r @ u), s * float(np.exp(lam))
        strip = self.strip + d[params.strip_offset :].reshape(self.strip.shape)
        return Values(cam, r, t, s, strip)

    def datum_shift_m(self) -> np.ndarray:
        """``X0 = s t`` of eq. 18, metres."""
        return self.datum_scale * self.datum_t

    def datum_vector(self) -> np.ndarray:
        """``[Log(R) (rad), X0 (m), log s]``: the datum as its prior sees it."""
        return np.concatenate([log_so3(self.datum_R), self.datum_shift_m(), [np.log(self.datum_scale)]])


def image_terms(params: AdditionalParameters, values: Values, camera: Camera | Sequence[Camera], line: np.ndarray,
                xy0: np.ndarray) -> tuple[np.ndarray, float | np.ndarray, Corrections | None]:
    """Corrected measured coordinates (N, 2) and focal lengths (N,) of the image observations.

    ``camera`` is the block's camera, or its cameras (then ``line`` indexes
    the lines of all of them, :meth:`ads40tri.model.block.Block.observation_lines`).
    Returns ``(measured, focal, corrections)``; without camera parameters
    the a priori values and ``None``.
    """
    if params.n_camera == 0:
        if isinstance(camera, Camera):
            return xy0, camera.focal_length_m, None
        return xy0, focal_lengths_m(camera)[np.asarray(line)], None
    c = corrections(params.camera, values.camera, camera, line, xy0[:, 1])
    return xy0 + np.column_stack([c.dx, c.dy]), c.focal_m, c


def image_jacobian(c: Corrections, residual_w: np.ndarray, measured: np.ndarray, row_scale: np.ndarray) -> np.ndarray:
    """Whitened ``d r / d camera`` (N, 2, p) on ``c.cols`` from whitened residuals ``projected - measured``."""
    jac = -c.jac * row_scale[:, None, None]
    if c.focal_col >= 0:  # projected = -f p_xy / p_z scales with f
        jac[:, :, c.focal_col] = (residual_w + measured * row_scale[:, None]) / c.focal_m[:, None]
    return jac


def gps_terms(params: AdditionalParameters, values: Values, q: np.ndarray, j_fix: np.ndarray | None,
              j_lever: np.ndarray | None, antenna: np.ndarray, fix_strip: np.ndarray, fix_time: np.ndarray,
              jacobians: bool = False) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None,
                                                np.ndarray | None]:
    """The GPS model's datum and strip terms on top of the antenna positions ``q = X_k + R_k a`` (K, 3).

    ``q``, ``j_fix``, ``j_lever`` are :func:`ads40tri.solve.residuals.gps_residuals`
    with a zero antenna. Returns the residuals ``T(q) + shift + drift dt -
    antenna`` and the Jacobians ``(r, j_fix (K,3,6), j_lever (K,3,3), j_add
    (K,3,p), cols (K,p))``; without ``jacobians`` those are None (and
    ``j_fix``, ``j_lever`` may be None).
    """
    sr = values.datum_scale * values.datum_R
    r = q @ sr.T + values.datum_shift_m() - antenna
    dt = fix_time - params.strip_ref_time_s[fix_strip]
    if params.per_strip:
        r = r + values.strip[fix_strip, :3]
        if params.per_strip == 6:
            r = r + values.strip[fix_strip, 3:] * dt[:, None]
    if not jacobians:
        return r, None, None, None, None
    assert j_fix is not None and j_lever is not None  # given with jacobians
    k = q.shape[0]
    blocks, cols = [], []
    if params.datum:
        jd = np.empty((k, 3, DATUM_SIZE))
        jd[:, :, :3] = -sr @ skew(q)
        jd[:, :, 3:6] = sr
        jd[:, :, 6] = q @ sr.T
        blocks.append(jd)
        cols.append(np.broadcast_to(params.datum_offset + np.arange(DATUM_SIZE), (k, DATUM_SIZE)))
    if params.per_strip:
        js = np.zeros((k, 3, params.per_strip))
        js[:, :, :3] = np.eye(3)
        if params.per_strip == 6:
            js[:, :, 3:] = np.eye(3) * dt[:, None, None]
        blocks.append(js)
        cols.append(params.strip_columns(fix_strip))
    j_add = np.concatenate(blocks, axis=2) if blocks else np.zeros((k, 3, 0))
    c = np.concatenate(cols, axis=1) if cols else np.zeros((k, 0), np.int64)
    return r, sr @ j_fix, sr @ j_lever, j_add, c


def imu_in_ground(values: Values, imu_R: np.ndarray) -> np.ndarray:
    """IMU attitudes (K, 3, 3) taken into the ground frame, ``R_d^T R_imu``: the IMU model then reads
    ``Log(R_imu^T R_d R_k M)`` (:func:`ads40tri.solve.residuals.imu_residuals` on these)."""
    return values.datum_R.T @ imu_R


def imu_datum_jacobian(params: AdditionalParameters, j_mis: np.ndarray, world_R_fix: np.ndarray,
                       sensor_R_imu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``d r / d datum`` (K, 3, 3) on the datum's rotation columns, from the IMU model's ``Jr^-1(r)`` (its ``j_mis``)."""
    k = j_mis.shape[0]
    if not params.datum:
        return np.zeros((k, 3, 0)), np.zeros((k, 0), np.int64)
    body = world_R_fix @ sensor_R_imu
    return j_mis @ np.swapaxes(body, -1, -2), np.broadcast_to(params.datum_offset + np.arange(3), (k, 3))


def datum_prior(values: Values, jacobians: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """The datum as its prior sees it, ``[Log R, X0, log s]`` (7,), and its Jacobian (7, 7) in the datum's tangent."""
    v = values.datum_vector()
    if not jacobians:
        return v, None
    j = np.eye(DATUM_SIZE)
    j[:3, :3] = right_jacobian_inverse(v[:3])
    j[3:6, 3:6] = values.datum_scale * values.datum_R
    return v, j


def prior_terms(params: AdditionalParameters, values: Values, sto: StochasticModel,
                jacobians: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Whitened prior residuals (q,) and Jacobian (q, q) of all additional parameters."""
    sig = params.prior_sigmas(sto)
    q = params.size
    r = np.empty(q)
    r[: params.n_camera] = values.camera
    j = np.eye(q) if jacobians else None
    if params.datum:
        o = params.datum_offset
        r[o : o + 7], jd = datum_prior(values, jacobians)
        if j is not None:
            j[o : o + 7, o : o + 7] = jd
    r[params.strip_offset :] = values.strip.ravel()
    r = r / sig
    if j is not None:
        j = j / sig[:, None]
    return r, j


def reported(params: AdditionalParameters, values: Values,
             cov: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Values (q,) and covariance (q, q) in reported terms: the datum as ``[Log R, X0, log s]``.

    The other parameters are reported as they are estimated. ``cov`` is the
    covariance in the tangent space (``Covariances.extra``) or None.
    """
    v = np.concatenate([values.camera, values.datum_vector() if params.datum else np.zeros(0), values.strip.ravel()])
    if cov is None:
        return v, None
    j = np.eye(params.size)
    if params.datum:
        o = params.datum_offset
        j[o : o + 7, o : o + 7] = datum_prior(values, True)[1]
    return v, j @ cov @ j.T


def summary_section(params: AdditionalParameters, values: Values, cov: np.ndarray | None,
                    sto: StochasticModel) -> dict:
    """The ``additional_parameters`` section of ``summary.json``: each parameter with its sigma.

    Camera values in metres (radians for rotations), the datum rotation in
    radians, its shift ``X0`` in metres and its scale in ppm, strip shifts
    in metres and drifts in metres per second. ``parameters`` lists them
    all flat, with the prior sigma and the correlations above 0.9. A block
    of several cameras has ``cameras`` (camera name -> the parameters of
    that camera) in place of ``camera``.
    """
    v, c = reported(params, values, cov)
    sig = np.sqrt(np.diag(c)) if c is not None else np.full(v.size, np.nan)
    prior = params.prior_sigmas(sto)
    labels, units = params.labels(), params.units()

    def item(i: int, factor: float = 1.0) -> dict:
        return {"value": float(v[i] * factor), "sigma": float(sig[i] * factor) if np.isfinite(sig[i]) else None}

    out: dict = {}
    if params.n_camera:
        cam = params.camera

        def camera_items(c: int) -> dict:
            entry: dict = {n: item(cam.index(n, camera=c)) for n in cam.common}
            entry["lines"] = {cam.line_names[i]: {n: item(cam.index(n, int(i))) for n in cam.per_line}
                              for i in np.nonzero(cam.line_cameras() == c)[0]}
            return entry

        if cam.camera_names:  # several cameras: each by its name
            out["cameras"] = {name: camera_items(c) for c, name in enumerate(cam.camera_names)}
        else:
            out["camera"] = camera_items(0)
    def items(cols: np.ndarray) -> dict:
        return {"values": [float(x) for x in v[cols]], "sigmas": [float(x) for x in sig[cols]]}

    if params.datum:
        o = params.datum_offset
        out["datum"] = {"rotation_rad": items(np.arange(o, o + 3)), "shift_m": items(np.arange(o + 3, o + 6)),
                        "scale_ppm": {"value": float(np.expm1(v[o + 6]) * 1e6), "sigma": float(sig[o + 6] * 1e6)}}
    if params.per_strip:
        out["strip_gps"] = {}
        for i, name in enumerate(params.strip_names):
            cols = params.strip_columns(np.array([i]))[0]
            entry: dict[str, dict | float] = {"shift_m": items(cols[:3])}
            if params.per_strip == 6:
                entry["drift_m_s"] = items(cols[3:])
            entry["reference_time_s"] = float(params.strip_ref_time_s[i])
            out["strip_gps"][name] = entry
    corr = c / np.outer(sig, sig) if c is not None else None
    flat = []
    for i, name in enumerate(labels):
        high = []
        if corr is not None:
            high = [{"with": labels[j], "correlation": float(corr[i, j])}
                    for j in np.argsort(-np.abs(corr[i])) if j != i and abs(corr[i, j]) > 0.9]
        flat.append({"name": name, "value": float(v[i]), "sigma": float(sig[i]) if np.isfinite(sig[i]) else None,
                     "unit": units[i], "prior_sigma": float(prior[i]),
                     "correlations_above_0.9": high})
    out["parameters"] = flat
    return out


__all__ = [
    "DATUM_LABELS",
    "AdditionalParameters",
    "Values",
    "datum_prior",
    "display_unit",
    "gps_terms",
    "image_jacobian",
    "image_terms",
    "imu_datum_jacobian",
    "imu_in_ground",
    "prior_terms",
    "reported",
    "summary_section",
]
