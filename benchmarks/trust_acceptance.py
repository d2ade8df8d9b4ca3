"""Blunder detection's figures for trustworthy results: planted blunders and clean blocks, against the truth.

Planted (default): 2% of the image observations get a blunder of 5-50 pixels, two full control points one of
0.5-2 m in plan. Prints the recall of the blunders of 8 sigma or more, the good observations excluded (false
alarms on points without a blunder; good rays of a point with a blunder, by stage), the control points with
a plan blunder whose height stayed in, and the check-point RMSE against plain least squares on the same block
with the planted blunders deleted. ``--clean``: the good observations excluded on blunder-free blocks.

    python benchmarks/trust_acceptance.py --preset small --seeds 10
    python benchmarks/trust_acceptance.py --preset huge --clean
    python benchmarks/trust_acceptance.py --preset large --alpha 0.001 --readmission-passes 0   (the former defaults)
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
    p.add_argument("--alpha", type=float, default=None, help="a per-row size instead of the family-wise default")
    p.add_argument("--alpha-family", type=float, default=None, help="the family-wise size (default: the library's)")
    p.add_argument("--readmission-passes", type=int, default=None, help="default: the library's")
    p.add_argument("--clean", action="store_true")
    args = p.parse_args()
    q = ads40tri.QualitySettings()
    if args.alpha is not None:
        q = replace(q, alpha=args.alpha, alpha_family=None)
    if args.alpha_family is not None:
        q = replace(q, alpha_family=args.alpha_family)
    if args.readmission_passes is not None:
        q = replace(q, readmission_passes=args.readmission_passes)
    t = dict.fromkeys(("found", "big", "good", "free", "robust", "snooping", "rays", "hk", "hp", "alone", "alone_lost"), 0)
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
        # a good ray whose point keeps fewer than two good rays cannot be tested: its point is not determined
        # without the blunders, and it is lost with them
        good_rays = np.bincount(obs.point[ok], minlength=block.n_points)
        alone = ok & (good_rays[obs.point] < 2)
        t["alone"] += int(alone.sum())
        t["alone_lost"] += int((alone & (stage > 0)).sum())
        for name, k in (("robust", 1), ("snooping", 2), ("rays", 3)):
            t[name] += int((ok & near & ~alone & (stage == k)).sum())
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
    print(f"{args.preset}, {args.seeds} seeds, alpha {q.alpha:g}, alpha_family {q.alpha_family}, readmission passes "
          f"{q.readmission_passes}: "
          f"false alarms on points without a blunder {t['free']} ({100 * t['free'] / good:.4f}% of {t['good']} good)")
    if args.clean:
        return
    lost = t["free"] + t["robust"] + t["snooping"] + t["rays"]
    print(f"recall of blunders >= 8 sigma {t['found']}/{t['big']} ({100 * t['found'] / max(t['big'], 1):.2f}%); "
          f"good rays of points with a blunder excluded: robust {t['robust']}, snooping {t['snooping']}, too few rays "
          f"{t['rays']}; false exclusions in all {lost} ({100 * lost / good:.4f}% of the good); good rays that are "
          f"their point's only one {t['alone']} (lost with its blunders {t['alone_lost']}, "
          f"{100 * (lost + t['alone_lost']) / good:.4f}% of the good with them); heights of the "
          f"control points with a plan blunder kept {t['hk']}/{t['hp']}")
    rd = np.sqrt(np.mean(np.concatenate(e_det) ** 2, axis=0))
    rr = np.sqrt(np.mean(np.concatenate(e_ref) ** 2, axis=0))
    print(f"check-point RMSE x, y, z {np.round(rd, 4)} m; plain least squares without the blunders {np.round(rr, 4)} m; "
          f"ratio {np.round(rd / rr, 3)}")


if __name__ == "__main__":
    main()
