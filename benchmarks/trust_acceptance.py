"""Blunder detection's figures for trustworthy results: planted blunders and clean blocks, against the truth.

Planted (default): 2% of the image observations get a blunder of 5-50 pixels, two full control points one of
0.5-2 m in plan. Prints the recall of the blunders of 8 sigma or more, the good observations excluded (false
alarms on points without a blunder; good rays of a point with a blunder, by stage), the control points with
a plan blunder whose height stayed in, and the check-point RMSE against plain least squares on the same block
with the planted blunders deleted. ``--clean``: the good observations excluded on blunder-free blocks.

    python benchmarks/trust_acceptance.py --preset small --seeds 10 --alpha-family 0.05
    python benchmarks/trust_acceptance.py --preset huge --clean --alpha-family 0.05
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

import ads40tri
from ads40tri.simulation.truth import without_planted

PLANT = dict(image_blunder_fraction=0.02, control_blunders=2, control_blunder_direction="horizontal")



def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="small")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--alpha", type=float, default=0.001)
    p.add_argument("--alpha-family", type=float, default=None)
    p.add_argument("--clean", action="store_true")
    args = p.parse_args()
    q = ads40tri.QualitySettings(alpha=args.alpha, alpha_family=args.alpha_family)
    t = dict.fromkeys(("found", "big", "good", "free", "robust", "snooping", "rays", "hk", "hp"), 0)
    e_det, e_ref = [], []
    for seed in range(1, args.seeds + 1):
        block, truth = ads40tri.simulate(ads40tri.preset(args.preset, seed=seed, **({} if args.clean else PLANT)))
        res = ads40tri.adjust(block, quality=q)
        obs = block.observations
        ok = truth.image_blunder_px == 0
        stage = res.blunders.flagged_by["image"]
        hit = np.zeros(block.n_points, bool)
        hit[obs.point[~ok]] = True
        near = hit[obs.point]
        big = truth.image_blunder_px / obs.sigma_px >= 8
        t["found"] += int((res.flagged("image") & big).sum())
        t["big"] += int(big.sum())
        t["good"] += int(ok.sum())
        t["free"] += int((ok & ~near & (stage > 0)).sum())
        for name, k in (("robust", 1), ("snooping", 2), ("rays", 3)):
            t[name] += int((ok & near & (stage == k)).sum())
        planted = truth.control_blunder_m > 0
        rows = res.solution.weights.control_rows()
        t["hk"] += int((rows[planted, 2] > 0).sum())
        t["hp"] += int(planted.sum())
        if not args.clean:
            e_det.append(res.check_point_errors())
            ref = ads40tri.adjust(without_planted(block, truth), quality=replace(q, blunder_detection=False))
            e_ref.append(ref.check_point_errors())
        s = res.summary()["snooping"]
        print(f"seed {seed}: critical value {s['critical_value']:.2f}, expected false alarms "
              f"{s['expected_false_alarms']:.3g}, excluded {int(res.flagged('image').sum())} image observations",
              flush=True)
    good = max(t["good"], 1)
    print(f"{args.preset}, {args.seeds} seeds, alpha {args.alpha:g}, alpha_family {args.alpha_family}: "
          f"false alarms on points without a blunder {t['free']} ({100 * t['free'] / good:.4f}% of {t['good']} good)")
    if args.clean:
        return
    print(f"recall of blunders >= 8 sigma {t['found']}/{t['big']} ({100 * t['found'] / max(t['big'], 1):.2f}%); "
          f"good rays of points with a blunder excluded: robust {t['robust']}, snooping {t['snooping']}, too few rays "
          f"{t['rays']} ({100 * (t['robust'] + t['snooping'] + t['rays']) / good:.3f}% of the good); heights of the "
          f"control points with a plan blunder kept {t['hk']}/{t['hp']}")
    rd = np.sqrt(np.mean(np.concatenate(e_det) ** 2, axis=0))
    rr = np.sqrt(np.mean(np.concatenate(e_ref) ** 2, axis=0))
    print(f"check-point RMSE x, y, z {np.round(rd, 4)} m; plain least squares without the blunders {np.round(rr, 4)} m; "
          f"ratio {np.round(rd / rr, 3)}")


if __name__ == "__main__":
    main()
