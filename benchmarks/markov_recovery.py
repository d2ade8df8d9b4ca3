"""Recovery of the sigma and correlation time of simulated Gauss-Markov GPS/IMU errors.

For each seed of a preset: simulate with the slow GPS/IMU errors drawn as
first-order Gauss-Markov processes of correlation time ``--tau`` (GPS and IMU
alike) and no white part, so that the block's stochastic sigmas are the
processes' steady-state sigmas. Then:

- tau: adjust with ``gps_imu_errors = gauss-markov`` at each correlation time
  of a grid around the truth (0.4 .. 2.5 times it), take the restricted
  likelihood (``consistency.restricted_likelihood``) and its minimum,
  refined by a parabola in log tau through the best grid point and its
  neighbours;
- sigma: at that tau, variance components of the groups ``gps`` and ``imu``
  (the factors scale the steady-state sigmas).

Prints per seed the estimates and, pooled, how many seeds have tau within
30% and both sigma factors within 15% of the truth.

    python benchmarks/markov_recovery.py [--preset small] [--seeds 20] [--tau 20] [--sigma-factor 1.0]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

import ads40tri
from ads40tri.quality.variance_components import estimate
from ads40tri.settings import GpsImuErrors, QualitySettings
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem

sys.path.insert(0, str(Path(__file__).parent))
from consistency import restricted_likelihood  # the benchmarks folder is not a package

GRID = np.array([0.4, 0.5, 0.63, 0.8, 1.0, 1.25, 1.6, 2.0, 2.5])  # times the true tau


def with_tau(block, tau: float):
    return replace(block, settings=replace(block.settings, gps_imu_errors=GpsImuErrors("gauss-markov", (tau,) * 3,
                                                                                        (tau,) * 3)))


def estimate_tau(block, taus: np.ndarray) -> float:
    reml = []
    for tau in taus:
        problem = build_problem(with_tau(block, float(tau)))
        reml.append(restricted_likelihood(problem, solve(problem)))
    i = int(np.argmin(reml))
    if i in (0, taus.size - 1):
        return float(taus[i])
    x, y = np.log(taus[i - 1 : i + 2]), np.array(reml[i - 1 : i + 2])
    a, b, _ = np.polyfit(x, y, 2)
    return float(np.exp(np.clip(-b / (2 * a), x[0], x[2])))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="small")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--tau", type=float, default=20.0, help="true correlation time, seconds")
    p.add_argument("--sigma-factor", type=float, default=1.0, help="true over a priori sigma of GPS and IMU")
    args = p.parse_args()
    ok_tau = ok_sigma = 0
    taus, factors = [], []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        s = ads40tri.preset(args.preset, seed=seed, trajectory_errors="gauss-markov", gps_tau_s=args.tau,
                            imu_tau_s=args.tau, gps_white_m=0.0, imu_white_deg=0.0,
                            true_sigma_factors=(1.0, args.sigma_factor, args.sigma_factor))
        block, _ = ads40tri.simulate(s)
        tau = estimate_tau(block, args.tau * GRID)
        problem = build_problem(with_tau(block, tau))
        _, vc = estimate(problem, solve(problem), QualitySettings(variance_components=True, vce_groups=("gps", "imu")))
        f = np.sqrt(vc.factors) / args.sigma_factor  # estimated over true sigma, per group
        good_tau = abs(tau / args.tau - 1) <= 0.3
        good_sigma = bool(np.all(np.abs(f - 1) <= 0.15))
        ok_tau += good_tau
        ok_sigma += good_sigma
        taus.append(tau)
        factors.append(f)
        print(f"seed {seed:2d}: tau {tau:6.1f} s ({tau / args.tau:.2f} of the truth); sigma over truth "
              f"gps {f[0]:.3f} imu {f[1]:.3f}", flush=True)
    t = np.array(taus) / args.tau
    fa = np.array(factors)
    print(f"{args.preset}, true tau {args.tau:g} s, sigma factor {args.sigma_factor:g}, {args.seeds} seeds: tau within "
          f"30% on {ok_tau}, both sigmas within 15% on {ok_sigma}; tau / truth median {np.median(t):.2f} "
          f"[{t.min():.2f}, {t.max():.2f}]; sigma / truth gps median {np.median(fa[:, 0]):.3f}, "
          f"imu median {np.median(fa[:, 1]):.3f}")


if __name__ == "__main__":
    main()
