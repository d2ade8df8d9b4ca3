"""A block on the curved earth against the same block in a flat frame.

For each seed, the ``demo`` design stretched to ``--length-m`` (40 km by
default) is simulated twice: once in a flat local frame, once on the real
earth in ``--crs`` (geographic trajectories with roll, pitch, heading
against each sample's local level, control in the CRS, written to files
and read back). The earth block is then adjusted a third time as read with
the diagnostic ``mapping.local_level_rotation = false`` (attitudes taken
against the block's frame instead of their own local level). All three are
adjusted by plain least squares (no blunder detection). Printed per seed
and pooled over the seeds: the check-point RMSE (x, y, z and 3D, metres)
against the surveyed coordinates (as ``summary.json`` reports it) and
against the truth, the RMSE of all points against the truth, and sigma0;
then the ratios earth / flat and rotation-off / flat.

    python benchmarks/earth_curvature.py [--seeds 5] [--length-m 40000] [--crs EPSG:25832 --heights ellipsoidal]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

import ads40tri

PLAIN = ads40tri.QualitySettings(blunder_detection=False)


def errors(block, truth, truth_ids) -> dict:
    """Squared errors of one adjustment: check points (surveyed, truth), all points (truth)."""
    res = ads40tri.adjust(block, quality=PLAIN)
    lookup = {pid: i for i, pid in enumerate(truth_ids)}  # a block read from files orders its points by id
    true = truth.points_m[[lookup[pid] for pid in block.point_ids]]
    pts = res.solution.state.points_m
    check = block.control.point[block.control.kind == "check"]
    return {"check_surveyed": res.check_point_errors() ** 2, "check_truth": (pts[check] - true[check]) ** 2,
            "all_truth": (pts - true) ** 2, "sigma0": res.sigma0}


def earth_blocks(settings, folder: Path):
    """The earth block written to ``folder`` and read back, with and without the local-level rotation."""
    simulated, truth = ads40tri.simulate_to_folder(folder / "on", settings)
    shutil.copytree(folder / "on", folder / "off")
    path = folder / "off" / "block.json"
    data = json.loads(path.read_text(encoding="utf-8"))
    data["mapping"]["local_level_rotation"] = False
    path.write_text(json.dumps(data, indent=2), encoding="utf-8")
    return ads40tri.read_block(folder / "on"), ads40tri.read_block(folder / "off"), truth, simulated.point_ids


def rmse(sq: list) -> list:
    """RMSE per coordinate and 3D of pooled squared errors."""
    e = np.concatenate(sq)
    per = np.sqrt(e.mean(axis=0))
    return [float(v) for v in per] + [float(np.sqrt(e.sum(axis=1).mean()))]


def run(args) -> dict:
    cases = {"flat": [], "earth": [], "earth_no_rotation": []}
    for seed in range(1, args.seeds + 1):
        common = dict(seed=seed, strip_length_m=args.length_m, n_check=args.n_check, n_strips=args.strips)
        flat, flat_truth = ads40tri.simulate(ads40tri.preset("demo", **common))
        earth = ads40tri.preset("demo", **common, crs=args.crs, crs_heights=args.heights)
        with tempfile.TemporaryDirectory() as tmp:
            on, off, truth, ids = earth_blocks(earth, Path(tmp))
            runs = {"flat": errors(flat, flat_truth, flat.point_ids), "earth": errors(on, truth, ids),
                    "earth_no_rotation": errors(off, truth, ids)}
        for name, r in runs.items():
            cases[name].append(r)
            print(f"seed {seed} {name:>17}: check RMSE {fmt(rmse([r['check_surveyed']]))} m (surveyed), "
                  f"{fmt(rmse([r['check_truth']]))} m (truth); sigma0 {r['sigma0']:.3f}", flush=True)
    return {name: {key: rmse([r[key] for r in rs]) for key in ("check_surveyed", "check_truth", "all_truth")}
            | {"sigma0": [r["sigma0"] for r in rs]} for name, rs in cases.items()}


def fmt(values: list) -> str:
    return " / ".join(f"{v:.3f}" for v in values)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--length-m", type=float, default=40000.0, help="strip length (block extent along the strips)")
    p.add_argument("--strips", type=int, default=3)
    p.add_argument("--n-check", type=int, default=100, help="check points per block")
    p.add_argument("--crs", default="EPSG:25832")
    p.add_argument("--heights", default="ellipsoidal")
    p.add_argument("--json", help="also write the pooled figures to this file")
    args = p.parse_args()
    pooled = run(args)
    print(f"pooled over {args.seeds} seeds, RMSE x / y / z / 3D in metres:")
    for name, r in pooled.items():
        print(f"{name:>17}: check (surveyed) {fmt(r['check_surveyed'])}, check (truth) {fmt(r['check_truth'])}, "
              f"all points (truth) {fmt(r['all_truth'])}; sigma0 {np.mean(r['sigma0']):.3f}")
    for name in ("earth", "earth_no_rotation"):
        for key in ("check_surveyed", "check_truth", "all_truth"):
            ratio = np.array(pooled[name][key]) / np.array(pooled["flat"][key])
            print(f"{name} / flat, {key}: {fmt(list(ratio))} (x / y / z / 3D)")
    if args.json:
        Path(args.json).write_text(json.dumps(pooled, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
