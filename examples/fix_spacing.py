"""How the orientation-fix spacing changes precision and accuracy.

The fixes are the adjustment's pose unknowns; the pose of every line between
two fixes is the GPS/IMU trajectory corrected by corrections interpolated
between them (seed eqs. 3-5). Dense fixes give many unknowns and weak
geometry per fix; sparse fixes cannot follow the slowly varying GPS/IMU
errors. The ``auto`` spacing is the short base of the camera, capped by the
gyro stability (8 s).

The same simulated block is adjusted with several spacings in
``"seconds"`` mode (``dataclasses.replace`` on the block's settings); for
each one we print the number of fixes, sigma0, the RMS of the tie points'
a posteriori sigmas (scaled by sigma0, the default) and the check-point
RMSE, both in GSD. The first row is the block's own ``auto`` spacing.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

import ads40tri

SEED = 1
SPACINGS_S = (2.0, 4.0, 8.0, 16.0, 32.0)  # fix intervals to compare, seconds


def with_fix_spacing(block: ads40tri.Block, seconds: float | None) -> ads40tri.Block:
    """A copy of ``block`` whose fixes are ``seconds`` apart (None: the block as it is)."""
    if seconds is None:
        return block
    spacing = replace(block.settings.fix_spacing, mode="seconds", value=seconds)
    return replace(block, settings=replace(block.settings, fix_spacing=spacing))


def main() -> list:
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=SEED))
    tie = np.ones(block.n_points, dtype=bool)
    tie[block.control.point] = False
    print(f"{block.n_points} points, {len(block.observations)} image observations; "
          f"auto spacing: {block.settings.fix_spacing.gyro_stability_s:.0f} s at most (gyro stability)")
    print("spacing  fixes  sigma0   tie sigma x / y / z (GSD)   check RMSE x / y / z (GSD)")
    rows = []
    for seconds in (None,) + SPACINGS_S:
        label = "auto" if seconds is None else f"{seconds:.1f} s"
        try:
            results = ads40tri.adjust(with_fix_spacing(block, seconds))
        except ads40tri.SingularDesignError as exc:
            print(f"{label:>7s}  not determinable: {exc}")
            continue
        s = results.summary()
        gsd = s["gsd_m"]
        sig = np.sqrt(np.mean(results.point_sigmas()[tie] ** 2, axis=0)) / gsd
        rmse = s["check_points"]["rmse_gsd"]
        print(f"{label:>7s}  {s['n_fixes']:5d}  {s['sigma0']:6.3f}   "
              f"{sig[0]:5.2f} / {sig[1]:5.2f} / {sig[2]:5.2f}          "
              f"{rmse[0]:5.2f} / {rmse[1]:5.2f} / {rmse[2]:5.2f}")
        rows.append({"spacing_s": seconds, "n_fixes": s["n_fixes"], "sigma0": s["sigma0"],
                     "tie_sigma_gsd": sig.tolist(), "check_rmse_gsd": rmse})
    return rows


if __name__ == "__main__":
    main()
