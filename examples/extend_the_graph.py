"""Extend the graph: factors and a variable of your own, solved on the package's fast path.

The model is a ``gtsam.NonlinearFactorGraph`` under the project's keys
(:mod:`ads40tri.model.keys`). Three extensions a GTSAM user would write:

1. **Heights from a reference DEM with an unknown vertical offset.** A DEM
   (the simulated terrain on a 5 m grid, every post with a random error) whose
   vertical datum is off by ``DEM_OFFSET_M``. One variable of our own, the
   offset ``o0`` (a ``Vector1``), and one ``gtsam.CustomFactor`` per tie point,
   ``e = z - (h_DEM(x, y) - o)``, with the post error propagated through the
   bilinear interpolation as its sigma. ``ads40tri.adjust(block,
   extra_factors=graph, extra_values=values)`` estimates the offset with
   its sigma, and the DEM sharpens the tie points' heights.
2. **A between-strip constraint**: a ``gtsam.BetweenFactorPose3`` between a
   fix of each strip (their relative pose, known from elsewhere to 2 cm and
   0.002 degrees), which sharpens both fixes.
3. **The same with GTSAM's own optimizer**: the model's graph of
   CustomFactors plus the DEM factors, optimised by
   ``gtsam.LevenbergMarquardtOptimizer``, lands on the same solution (on a
   small block: every model factor calls back into Python there).
"""

from __future__ import annotations

from typing import NamedTuple

import gtsam
import numpy as np

import ads40tri
from ads40tri.model import keys as K

SEED = 1
SIM = dict(strip_length_m=1500.0, tie_across=4, n_check=2)  # a small block (seconds)
DEM_OFFSET_M = 1.5  # the DEM's vertical offset planted, metres
DEM_POST_SIGMA_M = 0.3  # random error of each DEM post, metres
DEM_POST_M = 5.0  # DEM grid spacing, metres
BETWEEN_SIGMAS = np.array([np.radians(0.002)] * 3 + [0.02] * 3)  # between-strip pose: rad (w), metres (v)
OFFSET = gtsam.symbol("o", 0)  # the DEM offset: a letter outside the key alphabet
AGREE_M = 1e-3  # GTSAM's optimizer and ads40tri.adjust agree on every point to 1 mm


class Dem(NamedTuple):
    """A regular grid of heights (metres), bilinearly interpolated; ``heights[i, j]`` at ``(x0 + i d, y0 + j d)``."""

    x0: float
    y0: float
    d: float
    heights: np.ndarray
    post_sigma_m: float

    def at(self, x: float, y: float) -> tuple[float, float, float, float]:
        """Height, its gradient (dh/dx, dh/dy) and its sigma at world (x, y), metres."""
        u, v = (x - self.x0) / self.d, (y - self.y0) / self.d
        i, j = int(np.floor(u)), int(np.floor(v))
        u, v = u - i, v - j
        h00, h10 = self.heights[i, j], self.heights[i + 1, j]
        h01, h11 = self.heights[i, j + 1], self.heights[i + 1, j + 1]
        w = np.array([(1 - u) * (1 - v), u * (1 - v), (1 - u) * v, u * v])
        h = float(w @ [h00, h10, h01, h11])
        dx = ((1 - v) * (h10 - h00) + v * (h11 - h01)) / self.d
        dy = ((1 - u) * (h01 - h00) + u * (h11 - h10)) / self.d
        return h, dx, dy, self.post_sigma_m * float(np.sqrt(w @ w))  # independent post errors, interpolated


def simulate_dem(truth, offset_m: float, rng: np.random.Generator) -> Dem:
    """The true terrain on a grid around the points, shifted by ``offset_m``, each post with a random error."""
    lo = truth.points_m[:, :2].min(axis=0) - 50.0
    hi = truth.points_m[:, :2].max(axis=0) + 50.0
    gx = np.arange(lo[0], hi[0] + DEM_POST_M, DEM_POST_M)
    gy = np.arange(lo[1], hi[1] + DEM_POST_M, DEM_POST_M)
    terrain = truth.terrain.height(*np.meshgrid(gx, gy, indexing="ij"))
    posts = terrain + offset_m + rng.normal(0.0, DEM_POST_SIGMA_M, terrain.shape)
    return Dem(float(gx[0]), float(gy[0]), DEM_POST_M, posts, DEM_POST_SIGMA_M)


def dem_factor(point_key: int, dem: Dem, sigma_m: float) -> gtsam.CustomFactor:
    """``e = z - (h_DEM(x, y) - o)`` (metres) on a point and the DEM offset ``o`` (DEM minus ground), with Jacobians."""

    def error(this, values, jacobians):
        x, y, z = np.asarray(values.atPoint3(this.keys()[0]))
        offset = values.atVector(this.keys()[1])[0]
        h, dx, dy, _ = dem.at(x, y)
        if jacobians is not None:
            jacobians[0] = np.array([[-dx, -dy, 1.0]])
            jacobians[1] = np.array([[1.0]])
        return np.array([z - h + offset])

    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, sigma_m), [point_key, OFFSET], error)


def tie_points(block) -> np.ndarray:
    """Indices of the tie points (no control, no check points)."""
    return np.setdiff1d(np.arange(block.n_points), block.control.point)


def dem_graph(block, problem, dem: Dem) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """A DEM factor on every tie point, and the offset's initial value (0)."""
    graph = gtsam.NonlinearFactorGraph()
    for i in tie_points(block):
        x, y, _ = problem.initial.points_m[i]
        graph.add(dem_factor(K.point_key(int(i)), dem, dem.at(x, y)[3]))
    values = gtsam.Values()
    values.insert(OFFSET, np.zeros(1))
    return graph, values


def dem_offset(seed: int, sim: dict | None = None) -> dict:
    """Simulate a block and a DEM with the planted offset, adjust with the DEM factors; the offset's estimate."""
    block, truth = ads40tri.simulate(ads40tri.preset("small", seed=seed, **(SIM if sim is None else sim)))
    problem = ads40tri.prepare(block)
    dem = simulate_dem(truth, DEM_OFFSET_M, np.random.default_rng(1000 + seed))
    graph, values = dem_graph(block, problem, dem)
    plain = ads40tri.QualitySettings(blunder_detection=False)
    results = ads40tri.adjust(problem, extra_factors=graph, extra_values=values, quality=plain)
    estimate = float(results.values().atVector(OFFSET)[0])
    sigma = float(np.sqrt(results.marginal_covariance(OFFSET)[0, 0]))
    return {"block": block, "truth": truth, "problem": problem, "graph": graph, "values": values, "results": results,
            "estimate_m": estimate, "sigma_m": sigma, "z": (estimate - DEM_OFFSET_M) / sigma}


def between_strips(problem, truth) -> gtsam.NonlinearFactorGraph:
    """A BetweenFactorPose3 between the middle fixes of the first two strips: their true relative pose."""
    fixes = [int(np.flatnonzero(problem.fix_strip == s)[np.sum(problem.fix_strip == s) // 2]) for s in (0, 1)]
    poses = []
    for k in fixes:
        rot, centre = truth.flights[problem.fix_strip[k]].poses(np.array([problem.fix_time_s[k]]))
        poses.append(gtsam.Pose3(gtsam.Rot3(rot[0]), centre[0]))
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.BetweenFactorPose3(K.fix_key(fixes[0]), K.fix_key(fixes[1]), poses[0].between(poses[1]),
                                       gtsam.noiseModel.Diagonal.Sigmas(BETWEEN_SIGMAS)))
    return graph


def gtsam_optimum(problem, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.Values:
    """GTSAM's Levenberg-Marquardt on the model's CustomFactor graph plus ``graph`` (and the initial ``values``)."""
    full, initial = ads40tri.factor_graph(problem.block)[:2]
    full.push_back(graph)
    initial.insert(values)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-8)
    return gtsam.LevenbergMarquardtOptimizer(full, initial, params).optimize()


def main() -> dict:
    # 1. the DEM with an unknown vertical offset
    run = dem_offset(SEED)
    block, truth, problem, with_dem = run["block"], run["truth"], run["problem"], run["results"]
    print(f"{block.n_points} points, {run['graph'].size()} DEM factors, one variable of our own "
          f"({K.label(OFFSET)}, a Vector1)")
    print(f"DEM offset: {run['estimate_m']:.3f} +- {run['sigma_m']:.3f} m (planted {DEM_OFFSET_M} m, "
          f"{run['z']:+.2f} sigma)")
    without = ads40tri.adjust(problem, quality=ads40tri.QualitySettings(blunder_detection=False))
    tie = tie_points(block)
    sz0, sz1 = without.point_sigmas()[tie, 2].mean(), with_dem.point_sigmas()[tie, 2].mean()
    e0 = without.solution.state.points_m[tie, 2] - truth.points_m[tie, 2]
    e1 = with_dem.solution.state.points_m[tie, 2] - truth.points_m[tie, 2]
    print(f"tie-point heights: mean sigma z {sz0:.3f} m without the DEM, {sz1:.3f} m with it; "
          f"RMSE {np.sqrt(np.mean(e0**2)):.3f} -> {np.sqrt(np.mean(e1**2)):.3f} m")
    print(f"summary.json holds it as user_variables: {with_dem.summary()['user_variables']}")

    # 2. a between-strip constraint on two fixes
    between = between_strips(problem, truth)
    a, b = (gtsam.Symbol(k).index() for k in between.keyVector())
    tied = ads40tri.adjust(problem, extra_factors=between, quality=ads40tri.QualitySettings(blunder_detection=False))
    s_free = np.sqrt(np.diag(without.covariances.fix_position_world[a]))
    s_tied = np.sqrt(np.diag(tied.covariances.fix_position_world[a]))
    rel = [K.fix_key(a), K.fix_key(b)]
    print(f"between {problem.keymap.name(rel[0])} and {problem.keymap.name(rel[1])}: position sigmas of the first "
          f"{np.round(s_free * 100, 2)} cm -> {np.round(s_tied * 100, 2)} cm; joint covariance "
          f"{tied.joint_marginal_covariance(rel).shape}")

    # 3. GTSAM's own optimizer on the whole graph agrees
    theirs = gtsam_optimum(problem, run["graph"], run["values"])
    ours = with_dem.values()
    gap = max(float(np.max(np.abs(ours.atPoint3(k) - theirs.atPoint3(k)))) for k in K.point_keys(np.arange(block.n_points)))
    offset_gap = abs(float(theirs.atVector(OFFSET)[0]) - run["estimate_m"])
    print(f"GTSAM's LevenbergMarquardtOptimizer: largest point difference {gap * 1e6:.2f} micrometres, "
          f"offset difference {offset_gap * 1e6:.2f} micrometres")
    if gap > AGREE_M:
        raise RuntimeError(f"the two optimisers disagree by {gap:.4f} m")
    return {"offset_m": run["estimate_m"], "offset_sigma_m": run["sigma_m"], "offset_z": run["z"],
            "sz_before_m": float(sz0), "sz_after_m": float(sz1), "fix_sigma_free_m": s_free.tolist(),
            "fix_sigma_tied_m": s_tied.tolist(), "difference_m": gap + offset_gap}


if __name__ == "__main__":
    main()
