"""Benchmark: the full quality run against the plain adjustment on the ``large`` preset.

Full run: robust pass, data snooping, redundancy numbers and reliability for
every observation, point and fix covariances, all result tables. Plain run:
least squares and covariances only. Each run is a fresh process; the block
has 2% image blunders and 2 control blunders.

    python benchmarks/bench_quality.py [--runs 3]

Target: full run at most 3 times the plain one.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _runs import emit, medians, run_child


def child(block: str, out: str, mode: str) -> None:
    import ads40tri

    blk = ads40tri.read_block(block)
    t0 = time.perf_counter()
    quality = ads40tri.QualitySettings(blunder_detection=(mode == "full"))
    res = ads40tri.adjust(blk, quality=quality)
    if mode == "full":
        res.observation_quality()
    t1 = time.perf_counter()
    res.write(out, orientation_step=100)
    t2 = time.perf_counter()
    emit({"adjust_s": t1 - t0, "write_s": t2 - t1, "total_s": t2 - t0, "sigma0": res.sigma0,
          "flagged": int(res.summary()["blunders_flagged"])})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(*args.child)
        return
    import ads40tri

    with tempfile.TemporaryDirectory() as tmp:
        block = Path(tmp) / "large"
        settings = ads40tri.preset("large", seed=1, image_blunder_fraction=0.02, control_blunders=2)
        blk, _ = ads40tri.simulate_to_folder(block, settings)
        print(f"large preset: {len(blk.observations)} image observations, {blk.n_points} points", flush=True)
        runs = {"plain": [], "full": []}
        for i in range(args.runs):
            for mode in ("plain", "full"):
                r = run_child(__file__, block, Path(tmp) / f"{mode}{i}", mode)
                runs[mode].append(r)
                print(f"run {i + 1} {mode:>5}: {r['total_s']:.1f} s (adjust {r['adjust_s']:.1f}, write {r['write_s']:.1f}), "
                      f"sigma0 {r['sigma0']:.3f}, flagged {r['flagged']}, peak {r['peak_rss_gib']:.2f} GiB", flush=True)
        med = {mode: medians(rs, ("total_s", "adjust_s", "peak_rss_gib")) for mode, rs in runs.items()}
        plain, full = med["plain"]["total_s"], med["full"]["total_s"]
        pa, fa = med["plain"]["adjust_s"], med["full"]["adjust_s"]
        print(f"median of {args.runs}: computing only: plain {pa:.1f} s (least squares, covariances), full quality "
              f"{fa:.1f} s, ratio {fa / pa:.2f} (target <= 3); with all result files written (the plain run then "
              f"computes redundancy numbers for residuals.csv too): plain {plain:.1f} s, full {full:.1f} s, ratio "
              f"{full / plain:.2f}; peak memory plain {med['plain']['peak_rss_gib']:.2f} GiB, "
              f"full {med['full']['peak_rss_gib']:.2f} GiB")


if __name__ == "__main__":
    main()
