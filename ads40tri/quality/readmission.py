"""Re-admission: the excluded observations tested again against the final solution of data snooping.

The robust pre-filter and data snooping exclude observations and never look
back. A good ray excluded while a blunder of its point was still in (the
robust solution of a point of three rays may follow the blunder and reject
a good ray) stays out, and with it often the point's last good rays (a
point left with one ray cannot be determined). Iterative data snooping with
re-admission, as Baarda's practice and CAP-A have it: once no observation
is beyond the critical value, every excluded observation is tested again
against the final solution, those that pass come back, and snooping goes
on from there.

- Image rays: per point, with the fixes and the calibration of the final
  solution held, the point is intersected from all of its rays
  (Gauss-Newton on the whitened rays), and the local w-test
  ``w = v / sqrt(1 - a N^-1 a^T)`` (``N`` the point's 3 x 3 normal matrix,
  ``a`` a whitened Jacobian row) takes out the worst ray while one is
  beyond the critical value. Excluded rays that survive come back if at
  least two rays of the point do. The fixes' own uncertainty is left out of
  this test, which makes it a little more lenient than the global one;
  the snooping rounds that follow test every re-admitted ray again with
  the full redundancy numbers. Points that carry active control take the
  global prediction test instead (below).
- GPS and IMU fixes, control components and the rays of control points:
  the prediction test at the final solution, ``w = v / sqrt(1 + a Q a^T)``
  (:attr:`ads40tri.quality.reliability.RowQuality.standardised`).

An observation that was re-admitted once and excluded again stays out, so
that the rounds end.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ads40tri.quality.reliability import Quality
from ads40tri.solve.problem import Problem, State
from ads40tri.solve.residuals import image_rows
from ads40tri.solve.weights import ObservationWeights

INTERSECTION_PASSES = 2  # Gauss-Newton linearizations of the local intersection (the start may be metres off)
SINGULAR_PIVOT = 1e-12  # a point's normal matrix with a determinant below this (whitened units) is not intersected


@dataclass
class Readmission:
    """What one re-admission pass brought back.

    Attributes
    ----------
    state : State
        The start of the next adjustment: the points of re-admitted rays
        at their local intersection.
    masks : dict of str to numpy.ndarray
        Per kind the re-admitted factors; ``control_axes`` (C, 3) the
        re-admitted control coordinates.
    """

    state: State
    masks: dict[str, np.ndarray]

    def count(self) -> int:
        """Re-admitted factors (a control component counts once)."""
        n = sum(int(m.sum()) for k, m in self.masks.items() if k != "control_axes")
        axes = self.masks.get("control_axes")
        return n + (0 if axes is None else int(axes[:, [0, 2]].sum()))


def controlled_points(problem: Problem, weights: ObservationWeights) -> np.ndarray:
    """Points with at least one active control coordinate, (P,) boolean."""
    ctrl = problem.block.control
    out = np.zeros(problem.block.n_points, bool)
    active = np.any(weights.control_rows() * ctrl.mask() > 0, axis=1) & (ctrl.kind != "check")
    out[ctrl.point[active]] = True
    return out


def padded_rays(point: np.ndarray, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rays ``rays`` (indices) grouped by ``point[rays]``: points (P,), ray table (P, M), filled (P, M)."""
    order = rays[np.argsort(point[rays], kind="stable")]
    pts, start, counts = np.unique(point[order], return_index=True, return_counts=True)
    m = int(counts.max()) if counts.size else 0
    col = np.arange(order.size) - np.repeat(start, counts)
    row = np.repeat(np.arange(pts.size), counts)
    table = np.zeros((pts.size, m), dtype=np.int64)
    filled = np.zeros((pts.size, m), bool)
    table[row, col] = order
    filled[row, col] = True
    return pts, table, filled


def local_snooping(r: np.ndarray, j: np.ndarray, active: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Intersect points from their rays and exclude the worst ray while one fails the local w-test.

    Parameters
    ----------
    r : numpy.ndarray, shape (P, M, 2)
        Whitened residuals of each point's rays at the linearization point.
    j : numpy.ndarray, shape (P, M, 2, 3)
        Their whitened Jacobians on the point (world, per metre).
    active : numpy.ndarray, shape (P, M)
        The rays taking part at the start (padding False).
    limit : float
        Critical value of |w|.

    Returns
    -------
    active : numpy.ndarray, shape (P, M)
        The rays that pass; a point with fewer than two has none.
    step : numpy.ndarray, shape (P, 3)
        The point's correction (world, metres) from its passing rays (0 where none).
    """
    active = active.copy()
    step = np.zeros((r.shape[0], 3))
    for _ in range(r.shape[1] + 1):
        live = active.sum(axis=1) >= 2
        s = active[..., None, None] * j
        n = np.einsum("pmki,pmkj->pij", s, s)
        ok = live & (np.abs(np.linalg.det(n)) > SINGULAR_PIVOT)
        active[~ok] = False
        if not ok.any():
            break
        n_inv = np.linalg.inv(np.where(ok[:, None, None], n, np.eye(3)))
        dx = -np.einsum("pij,pmkj,pmk->pi", n_inv, s, r)
        step = np.where(ok[:, None], dx, 0.0)
        v = r + np.einsum("pmki,pi->pmk", j, step)
        red = 1.0 - np.einsum("pmki,pij,pmkj->pmk", j, n_inv, j)
        w = np.abs(v) / np.sqrt(np.clip(red, 1e-12, None))
        # detected by the rows' w-test, identified by the ray's norm of w: with one redundancy along the
        # strip the rows in x of a point's three rays share the same |w|, the row across tells the blunder
        failing = np.any(active & (np.max(w, axis=2) > limit), axis=1)
        worst = np.argmax(np.where(active, np.sum(w**2, axis=2), -1.0), axis=1)
        bad = ok & failing
        if not bad.any():
            break
        active[np.nonzero(bad)[0], worst[bad]] = False
    active[active.sum(axis=1) < 2] = False
    kept: np.ndarray = np.any(active, axis=1)
    return active, np.where(kept[:, None], step, 0.0)


def _image(problem: Problem, state: State, q: Quality, weights: ObservationWeights, candidates: np.ndarray,
           limit: float) -> tuple[np.ndarray, State]:
    """Excluded image rays that pass again, and the state with their points intersected anew."""
    obs = problem.block.observations
    held = controlled_points(problem, weights)
    back = candidates & held[obs.point] & (np.nanmax(np.abs(q.image.standardised), axis=1) < limit)
    lost = candidates & ~held[obs.point]
    if not lost.any():
        return back, state
    touched = np.zeros(problem.block.n_points, bool)
    touched[obs.point[lost]] = True
    usable = (weights.image > 0) | candidates  # rays excluded for good (re-admitted before) stay out
    pts, table, filled = padded_rays(obs.point, np.nonzero(usable & touched[obs.point])[0])
    points = state.points_m.copy()
    passing = filled
    rows, at = np.unique(table, return_inverse=True)  # only these points' rays are linearized
    at = at.reshape(table.shape)
    for _ in range(INTERSECTION_PASSES):
        r, jp = image_rows(problem, replace(state, points_m=points), rows)
        passing, step = local_snooping(r[at], jp[at], filled, limit)
        points[pts] += step
    ok = np.zeros(obs.point.size, bool)
    ok[table[passing]] = True
    return back | (lost & ok), replace(state, points_m=points)


def readmit(problem: Problem, state: State, q: Quality, weights: ObservationWeights, limit: float,
            final: dict[str, np.ndarray], busy: np.ndarray | None = None) -> Readmission:
    """One re-admission pass at the snooping solution ``state`` (``q`` its quality).

    ``final``: per kind the factors (``control_axes``: coordinates) that were
    re-admitted once already; excluded again, they stay out. ``busy`` (P,):
    points left alone (an observation of theirs goes out in the same round).
    """
    masks: dict[str, np.ndarray] = {}
    free = np.ones(problem.block.n_points, bool) if busy is None else ~busy
    obs, ctrl = problem.block.observations, problem.block.control
    image, start = _image(problem, state, q, weights, (weights.image == 0) & ~final["image"] & free[obs.point], limit)
    masks["image"] = image
    for kind in ("gps", "imu"):
        rq = getattr(q, kind)
        w = getattr(weights, kind)
        if rq is None:
            masks[kind] = np.zeros(w.size, bool)
            continue
        score = np.nanmax(np.abs(rq.standardised), axis=1)
        masks[kind] = (w == 0) & ~final[kind] & (score < limit)
    axes = np.zeros((len(problem.block.control), 3), bool)
    if q.control is not None:
        out = (weights.control_rows() == 0) & ctrl.mask() & ~ctrl.fixed() & ~final["control_axes"]
        out &= free[ctrl.point][:, None]
        w = np.abs(np.nan_to_num(q.control.standardised, nan=np.inf))
        for cols in (slice(0, 2), slice(2, 3)):
            sel = np.all(out[:, cols] | ~ctrl.mask()[:, cols], axis=1) & np.any(out[:, cols], axis=1)
            good = sel & np.all(np.where(out[:, cols], w[:, cols], 0.0) < limit, axis=1)
            axes[:, cols] = out[:, cols] & good[:, None]
    masks["control_axes"] = axes
    return Readmission(start, masks)


def admitted(weights: ObservationWeights, masks: dict[str, np.ndarray]) -> ObservationWeights:
    """``weights`` with the factors and control coordinates of ``masks`` (:attr:`Readmission.masks`) back at 1."""
    new = replace(weights, **{k: np.where(masks[k], 1.0, getattr(weights, k)) for k in ("image", "gps", "imu")})
    axes = masks["control_axes"]
    if axes.any():
        assert new.control_axes is not None, "control coordinates were excluded on their own"
        new = replace(new, control_axes=np.where(axes, 1.0, new.control_axes))
    return new


__all__ = ["INTERSECTION_PASSES", "SINGULAR_PIVOT", "Readmission", "admitted", "controlled_points", "local_snooping",
           "padded_rays", "readmit"]
