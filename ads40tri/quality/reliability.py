"""Redundancy numbers, standardised residuals and reliability of every observation.

All quantities refer to the final least-squares system at the solution
(static weights applied, no robust reweighting). With ``a`` a whitened
Jacobian row and ``Q`` the cofactor matrix of the unknowns:

- redundancy number ``r = 1 - s^2 a Q a^T`` (``s`` the row's weight; the
  numbers of all active rows sum to ``n - u``);
- standardised residual ``w = s v / sqrt(r)`` (``v`` whitened with the a
  priori sigma); for an excluded row (``s = 0``) the prediction test
  ``w = v / sqrt(1 + a Q a^T)``;
- estimated blunder ``v / r`` (excluded rows: ``v``), in sigmas;
- internal reliability: the minimal detectable blunder
  ``MDB = delta0 / sqrt(r)`` sigmas, ``delta0 = z(1 - alpha/2) + z(power)``;
- external reliability: ``delta0 * sqrt((1 - r) / r)`` (Baarda's bound, in
  sigmas of any function of the unknowns) and the shift of the
  observation's own point (metres) caused by an undetected MDB.

Rows: image ``(N, 2)`` (x along, y across), GPS ``(K, 3)``, IMU ``(K, 3)``,
control ``(C, 3)`` (NaN where a coordinate is not observed).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from functools import cached_property, partial
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ads40tri.errors import SettingsError
from ads40tri.model.parallel import chunk_slices, run_jobs
from ads40tri.solve.covariances import solution_system
from ads40tri.solve.elimination import SchurSystem
from ads40tri.solve.layout import Layout
from ads40tri.solve.normal_equations import fix_rows, prior_rows
from ads40tri.solve.problem import Problem
from ads40tri.solve.residuals import Linearization, apply_factor_scales, evaluate, exclude_control_axes, reweighted
from ads40tri.solve.weights import ObservationWeights

if TYPE_CHECKING:
    from ads40tri.solve.lm import Solution

CHUNK_OBSERVATIONS = 20000  # observations per vectorised block
CHUNK_CUSTOM = 1000  # observations per block of the customized reliability (memory ~ 3 s x 3 u doubles)
MAX_CUSTOM_POINTS = 2000  # largest set of points for the customized external reliability


def noncentrality(alpha: float, power: float) -> float:
    """``delta0`` of a two-sided test of size ``alpha`` with the given power."""
    from scipy.special import ndtri  # scipy.special, not scipy.stats: the latter takes 0.4 s to import

    if not (0 < alpha < 1 and 0 < power < 1):
        raise SettingsError(f"alpha and power must lie in (0, 1), got {alpha}, {power}")
    return float(ndtri(1 - alpha / 2) + ndtri(power))


@dataclass
class RowQuality:
    """Per-row quality of one factor kind (arrays of shape (n, d)).

    The derived arrays (``rows``, ``redundancy``, ``standardised``, ...)
    are computed once and read-only: the summary, the tables and the tests
    ask for them many times, and the fields are not changed once made.
    """

    residual: np.ndarray  # whitened residual v (a priori sigma, weights not applied)
    weight: np.ndarray  # (n,) the static weight s of each factor
    aqa: np.ndarray  # a Q a^T of the unweighted whitened row
    point_shift_per_sigma: np.ndarray | None = None  # (n, d, 3) shift of the own point per sigma of blunder
    row_weight: np.ndarray | None = None  # (n, d) weight of each row, where rows of a factor are excluded on their own
    _by_delta0: dict[tuple[str, float], np.ndarray] = field(default_factory=dict, init=False, repr=False,
                                                           compare=False)  # mdb and external, per delta0

    @property
    def active(self) -> np.ndarray:
        """Whether each factor takes part (weight above 0)."""
        return self.weight > 0

    @cached_property
    def rows(self) -> np.ndarray:
        """The weight of every row, (n, d)."""
        return _read_only(self.weight[:, None] * np.ones(self.residual.shape[1]) if self.row_weight is None
                          else self.row_weight.copy())

    @cached_property
    def active_rows(self) -> np.ndarray:
        """Whether each row takes part, (n, d)."""
        return _read_only(self.rows > 0)

    @cached_property
    def redundancy(self) -> np.ndarray:
        """Redundancy numbers (excluded rows: NaN)."""
        return _read_only(np.where(self.active_rows, 1.0 - self.rows**2 * self.aqa, np.nan))

    @cached_property
    def standardised(self) -> np.ndarray:
        """Standardised residuals (prediction test for excluded rows)."""
        s = self.rows
        r = np.clip(1.0 - s**2 * self.aqa, 1e-12, None)
        predicted = np.clip(1.0 + self.aqa, 1.0, None)  # a Q a^T >= 0; rounding may push it below
        return _read_only(np.where(self.active_rows, s * self.residual / np.sqrt(r),
                                   self.residual / np.sqrt(predicted)))

    @cached_property
    def blunder_estimate(self) -> np.ndarray:
        """Estimated blunder in a priori sigmas."""
        r = np.clip(self.redundancy, 1e-12, None)
        return _read_only(np.where(self.active_rows, self.residual / r, self.residual))

    def mdb(self, delta0: float) -> np.ndarray:
        """Minimal detectable blunder in a priori sigmas (NaN where r is about 0)."""
        key = ("mdb", float(delta0))
        if key not in self._by_delta0:
            r = self.redundancy
            with np.errstate(divide="ignore", invalid="ignore"):
                self._by_delta0[key] = _read_only(np.where(r > 1e-9, delta0 / (self.rows * np.sqrt(r)), np.nan))
        return self._by_delta0[key]

    def external(self, delta0: float) -> np.ndarray:
        """Baarda's external reliability ``delta0 sqrt((1 - r) / r)`` (sigmas of the unknowns)."""
        key = ("external", float(delta0))
        if key not in self._by_delta0:
            r = self.redundancy
            with np.errstate(divide="ignore", invalid="ignore"):
                self._by_delta0[key] = _read_only(
                    np.where(r > 1e-9, delta0 * np.sqrt(np.clip(1 - r, 0, None) / r), np.nan))
        return self._by_delta0[key]


def _read_only(values: np.ndarray) -> np.ndarray:
    """``values``, no longer writeable (an array shared by every caller)."""
    values.flags.writeable = False
    return values


@dataclass
class Quality:
    """Quality of all observations at a solution (see module docstring)."""

    image: RowQuality
    gps: RowQuality | None
    imu: RowQuality | None
    control: RowQuality | None
    priors: np.ndarray  # redundancy numbers of the calibration priors (lever, misalignment rows)
    system: SchurSystem

    def total_redundancy(self) -> float:
        """Sum of the redundancy numbers of all active rows."""
        total = float(np.nansum(self.priors))
        for q in (self.image, self.gps, self.imu, self.control):
            if q is not None:
                total += float(np.nansum(q.redundancy))
        return total


def image_row_columns(problem: Problem, lin: Linearization, layout: Layout,
                      sel: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
    """Reduced columns (n, c) and whitened Jacobian (n, 2, c) of image rows ``sel`` on fixes and calibration.

    Fixes k and k + 1 of each row, and the camera parameters of its CCD
    line when they are estimated.
    """
    assert lin.image_jk is not None and lin.image_jk1 is not None, "a linearization with Jacobians"
    cols = 6 * problem.obs_k[sel][:, None] + np.arange(12)
    a_f = np.concatenate([lin.image_jk[sel], lin.image_jk1[sel]], axis=2)
    if lin.image_jx is not None:
        assert lin.image_xcols is not None, "the columns come with the Jacobian"
        cols = np.concatenate([cols, layout.extra_offset - layout.fix_offset + lin.image_xcols[sel]], axis=1)
        a_f = np.concatenate([a_f, lin.image_jx[sel]], axis=2)
    return cols, a_f


def _pattern_positions(keys: np.ndarray, pts: np.ndarray, cols: np.ndarray, f: int, m: int) -> np.ndarray:
    """Positions (n, c) of each row's reduced columns ``cols`` in its point's pattern (``keys``: the patterns, flat).

    The first 12 columns are the whole blocks of fixes k and k + 1, held
    side by side in the pattern: only their first columns are searched for.
    """
    base = pts[:, None] * (f + 1)
    first = np.searchsorted(keys, base + cols[:, [0, 6]]) - pts[:, None] * m  # (n, 2)
    pos = np.empty(cols.shape, dtype=np.int64)
    pos[:, :12] = (first[:, :, None] + np.arange(6)).reshape(-1, 12)
    if cols.shape[1] > 12:  # the camera columns, anywhere in the pattern
        pos[:, 12:] = np.searchsorted(keys, base + cols[:, 12:]) - pts[:, None] * m
    return pos


def _image_rows(problem: Problem, lin_plain: Linearization, system: SchurSystem,
                weights: ObservationWeights) -> RowQuality:
    """a Q a^T of every image row and the shift of its point per unit blunder."""
    jp = lin_plain.image_jp
    assert jp is not None, "a linearization with Jacobians"
    obs = problem.block.observations
    n = len(obs)
    q_pp = system.point_covariances()
    aqa = np.empty((n, 2))
    shift = np.empty((n, 2, 3))
    pidx, f = system.point_patterns()
    m = pidx.shape[1]
    products = system.point_products()  # (P, 3, m): W_i S^-1 on each point's own columns
    keys = (np.arange(pidx.shape[0])[:, None] * (f + 1) + pidx).ravel()  # sorted (rows of pidx are sorted)
    cam = lin_plain.image_jx is not None
    q_fix_pairs = None
    if not cam and problem.n_fixes > 1:  # Q_ff on the 12 columns of fixes k, k + 1, once per earlier fix k
        n_k = problem.n_fixes
        blocks = np.lib.stride_tricks.sliding_window_view(system.s_inv[: 6 * n_k, : 6 * n_k], (12, 12))
        q_fix_pairs = np.ascontiguousarray(blocks[np.arange(n_k - 1) * 6, np.arange(n_k - 1) * 6])

    def rows_of(sel: np.ndarray) -> None:  # one chunk of rows: writes their own rows of aqa and shift
        pts = obs.point[sel]
        k = problem.obs_k[sel]
        cols, a_f = image_row_columns(problem, lin_plain, system.layout, sel)  # all in the point's pattern
        pos = _pattern_positions(keys, pts, cols, f, m)
        # Q_pf = -W S^-1 on the row's reduced columns; Q_ff on those columns
        q_pf = -products[pts[:, None, None], np.arange(3)[:, None], pos[:, None, :]]  # (no copy of whole rows)
        if q_fix_pairs is None:
            q_ff = system.s_inv[cols[:, :, None], cols[:, None, :]]
        else:
            q_ff = q_fix_pairs[k]
        a_p = jp[sel]
        # Q_{p,local} a^T: shift of the point per unit whitened blunder
        qa = np.einsum("nij,nrj->nri", q_pp[pts], a_p) + np.einsum("nic,nrc->nri", q_pf, a_f)
        fa = np.einsum("nci,nrc->nri", q_pf, a_p) + np.einsum("ncd,nrd->nrc", q_ff, a_f)
        aqa[sel] = np.einsum("nri,nri->nr", a_p, qa) + np.einsum("nrc,nrc->nr", a_f, fa)
        shift[sel] = qa

    run_jobs([partial(rows_of, np.arange(sl.start, sl.stop)) for sl in chunk_slices(n, CHUNK_OBSERVATIONS)])
    # (a copy: the linearization's arrays may start the next adjustment, which writes its changed rows in place)
    return RowQuality(lin_plain.image_r.copy(), weights.image, aqa, shift)


def _fix_rows(cols: np.ndarray, a: np.ndarray, r: np.ndarray, system: SchurSystem, weight: np.ndarray) -> RowQuality:
    """Rows of GPS or IMU factors on their reduced columns ``cols`` (fix k and the calibration they touch)."""
    q = system.s_inv[cols[:, :, None], cols[:, None, :]]
    aqa = np.einsum("nrc,ncd,nrd->nr", a, q, a)
    return RowQuality(r, weight, aqa)


def _control_rows(problem: Problem, lin_plain: Linearization, system: SchurSystem,
                  weights: ObservationWeights) -> RowQuality:
    ctrl = problem.block.control
    q_pp = system.point_covariances()[ctrl.point]
    w = lin_plain.ctrl_w
    assert w is not None and lin_plain.ctrl_r is not None, "a linearization with control points"
    aqa = np.einsum("ni,nii->ni", w**2, q_pp)
    aqa = np.where(w > 0, aqa, np.nan)
    res = np.where(w > 0, lin_plain.ctrl_r, np.nan)
    shift = np.einsum("nij,nj->nji", q_pp, w)[:, :, :]
    return RowQuality(res, weights.control, aqa, shift, None if weights.control_axes is None else weights.control_rows())


def _weighted(solution: Solution, lin: Linearization, weights: ObservationWeights) -> Linearization:
    """``lin`` with the weights applied: the solver's own linearization at the solution where it is the same.

    The solver weights the image rows in the whitening (``row_scale``);
    with weights of 0 and 1 only that gives the same numbers as scaling the
    whitened rows here.
    """
    kept = solution.solution_linearization()
    if kept is not None and bool(np.all((weights.image == 0) | (weights.image == 1))):
        return kept
    lin_w = copy.copy(lin)  # the same linearization with the weights applied (new arrays, lin untouched)
    apply_factor_scales(lin_w, weights.image, weights.gps, weights.imu, weights.control)
    exclude_control_axes(lin_w, weights.control_axes)
    return lin_w


def observation_quality(problem: Problem, solution: Solution, system: SchurSystem | None = None) -> Quality:
    """Redundancy numbers and the pieces of reliability for every observation row.

    ``system``, the factored system at ``solution`` with every point
    eliminated by its own block (e.g. that of the covariances,
    :func:`ads40tri.solve.covariances.shared_system`), is used instead of
    factoring again. Without weights the solver's linearization at the
    solution is used too (:meth:`ads40tri.solve.lm.Solution.solution_linearization`).
    """
    layout = Layout.of(problem)
    weights = solution.weights or ObservationWeights.ones(problem)
    kept = solution.solution_linearization()
    if kept is None:
        lin = evaluate(problem, solution.state, True)
    elif solution.weights is None:  # unweighted: the same rows
        lin = kept
    else:  # the rows without their weights: those with a weight other than one evaluated anew
        lin = reweighted(problem, solution.state, kept, solution.weights, None)
    del kept
    if system is None:
        lin_w = _weighted(solution, lin, weights)
        system = solution_system(problem, solution, lin_w, points_eliminated=True)  # with the added factors (if any)
        del lin_w
    image = _image_rows(problem, lin, system, weights)
    rows = iter(fix_rows(lin, layout))
    no_gps = problem.gps_outage()  # fixes in a GPS outage have no GPS row: as if excluded
    gps = _fix_rows(*next(rows), system, np.where(no_gps, 0.0, weights.gps)) if lin.gps_r is not None else None
    imu = _fix_rows(*next(rows), system, weights.imu) if lin.imu_r is not None else None
    control = _control_rows(problem, lin, system, weights) if lin.ctrl_r is not None else None
    priors = [1.0 - np.einsum("ri,ij,rj->r", j, system.s_inv[off : off + j.shape[1], off : off + j.shape[1]], j)
              for off, j, _ in prior_rows(lin, layout)]
    return Quality(image, gps, imu, control, np.concatenate(priors) if priors else np.zeros(0), system)


__all__ = ["Quality", "RowQuality", "customized_external_reliability", "noncentrality", "observation_quality"]


@dataclass
class CustomReliability:
    """Effect of an undetected MDB of every image row on a chosen set of points.

    ``shift_m`` (N, 2): the largest shift (metres) of any chosen point's
    coordinates caused by an MDB in the row's x or y coordinate; ``point``
    (N, 2): which chosen point (index into the block's points); ``shift_sigma``
    (N, 2): the same shift in units of that point's own sigma (the norm of
    the shift in the metric of the point's 3x3 covariance, unscaled).
    """

    points: np.ndarray
    shift_m: np.ndarray
    point: np.ndarray
    shift_sigma: np.ndarray

    def summary(self, problem: Problem) -> dict[str, dict[str, float | None]]:
        """Median and maximum per strip."""
        obs = problem.block.observations
        out: dict[str, dict[str, float | None]] = {}
        for i, name in enumerate(problem.block.strip_names):
            v = self.shift_m[obs.strip == i].ravel()
            v = v[np.isfinite(v)]
            out[name] = {"max_shift_m": float(v.max()) if v.size else None,
                         "median_shift_m": float(np.median(v)) if v.size else None}
        return out


def customized_external_reliability(problem: Problem, solution: Solution, points: npt.ArrayLike,
                                    quality: Quality | None = None,
                                    alpha: float = 0.001, power: float = 0.8) -> CustomReliability:
    """External reliability of every image observation on a user-given set of points.

    ``Delta x = s^2 Q a^T nabla`` with ``nabla`` the observation's MDB; only
    the rows of ``Q`` of the chosen points are formed
    (``Q_{S,p_i} = delta + W_S S^-1 W_i^T``, ``Q_{S,f} = -W_S S^-1``).

    Parameters
    ----------
    points : array of int
        Indices of the chosen points (e.g. the ground points of the mapping area).
    """
    q = quality or observation_quality(problem, solution)
    system = q.system
    pts = np.unique(np.asarray(points, dtype=np.int64))
    if pts.size == 0:
        raise SettingsError("customized external reliability needs at least one point")
    if pts.min() < 0 or pts.max() >= problem.block.n_points:
        raise SettingsError(f"point indices must lie in 0 .. {problem.block.n_points - 1}")
    if pts.size > MAX_CUSTOM_POINTS:
        raise SettingsError(f"customized external reliability of {pts.size} points; at most {MAX_CUSTOM_POINTS} "
                            "(choose a smaller area)")
    rows = (3 * pts[:, None] + np.arange(3)).ravel()
    ws_sinv = system.w[rows].toarray() @ system.s_inv  # (3s, F): W_S S^-1
    q_sf = -ws_sinv
    slot = np.full(problem.block.n_points, -1)
    slot[pts] = np.arange(pts.size)
    lin = evaluate(problem, solution.state, True)
    assert lin.image_jp is not None, "a linearization with Jacobians"
    obs = problem.block.observations
    cols_f, a_f = image_row_columns(problem, lin, system.layout, slice(None))
    factor = (q.image.weight**2)[:, None] * q.image.mdb(noncentrality(alpha, power))  # Delta x = s^2 MDB Q a^T
    n = len(obs)
    shift = np.full((n, 2), np.nan)
    which = np.zeros((n, 2), np.int64)
    in_sigma = np.full((n, 2), np.nan)
    q_pts_inv = np.linalg.inv(system.point_covariances()[pts])
    for start in range(0, n, CHUNK_CUSTOM):
        sel = slice(start, min(n, start + CHUNK_CUSTOM))
        own, local = np.unique(obs.point[sel], return_inverse=True)
        w_own = system.w[(3 * own[:, None] + np.arange(3)).ravel()].toarray()  # (3u, F)
        q_su = (ws_sinv @ w_own.T).reshape(rows.size, own.size, 3)  # Q_{S, p_u} = W_S S^-1 W_u^T (+ own block)
        hit = slot[own] >= 0
        for u in np.nonzero(hit)[0]:
            q_su[3 * slot[own[u]] : 3 * slot[own[u]] + 3, u, :] += system.hpp_inv[own[u]]
        eff = np.einsum("snc,nrc->snr", q_su[:, local, :], lin.image_jp[sel])
        eff += np.einsum("snc,nrc->snr", q_sf[:, cols_f[sel]], a_f[sel])
        eff = (eff * factor[sel][None]).reshape(pts.size, 3, -1, 2)
        norm = np.linalg.norm(eff, axis=1)  # (s, n, 2)
        best = np.argmax(np.nan_to_num(norm, nan=-1.0), axis=0)  # (n, 2)
        shift[sel] = np.take_along_axis(norm, best[None], axis=0)[0]
        which[sel] = pts[best]
        e_best = np.take_along_axis(eff, best[None, None], axis=0)[0]  # (3, n, 2)
        in_sigma[sel] = np.sqrt(np.einsum("inr,nrij,jnr->nr", e_best, q_pts_inv[best], e_best))
    inactive = ~q.image.active
    shift[inactive] = np.nan
    in_sigma[inactive] = np.nan
    return CustomReliability(pts, shift, which, in_sigma)
