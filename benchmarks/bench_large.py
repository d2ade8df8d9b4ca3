"""Benchmark: simulate the ``large`` preset, then adjust it from files.

Each run is a fresh process (so peak memory is that run's own): read the
block, adjust (LM), covariances of all points and fixes, write the results
folder. Prints one line per run and the medians.

    python benchmarks/bench_large.py [--runs 3] [--seed 1]

Targets (issue: end-to-end adjustment): at most 180 s and 4 GiB.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _runs import emit, medians, repeated


def child(block: str, out: str) -> None:
    import ads40tri

    t0 = time.perf_counter()
    blk = ads40tri.read_block(block)
    t1 = time.perf_counter()
    res = ads40tri.adjust(blk)
    t2 = time.perf_counter()
    res.write(out)
    t3 = time.perf_counter()
    emit({
        "read_s": t1 - t0, "adjust_s": t2 - t1, "lm_s": res.solution.seconds, "write_s": t3 - t2,
        "wall_s": t3 - t0, "iterations": len(res.solution.iterations), "sigma0": res.sigma0,
        "observations": len(blk.observations), "points": blk.n_points,
    })


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--child", nargs=2, metavar=("BLOCK", "OUT"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(*args.child)
        return
    import ads40tri

    with tempfile.TemporaryDirectory() as tmp:
        block = Path(tmp) / "large"
        t0 = time.perf_counter()
        blk, _ = ads40tri.simulate_to_folder(block, ads40tri.preset("large", seed=args.seed))
        print(f"simulated large preset in {time.perf_counter() - t0:.1f} s: "
              f"{len(blk.observations)} image observations, {blk.n_points} points", flush=True)
        runs = repeated(__file__, args.runs, lambda i: (block, Path(tmp) / f"results{i}"), lambda r: (
            f"wall {r['wall_s']:.1f} s (read {r['read_s']:.1f}, adjust {r['adjust_s']:.1f} "
            f"of which LM {r['lm_s']:.1f}, write {r['write_s']:.1f}), {r['iterations']} iterations, "
            f"sigma0 {r['sigma0']:.3f}, peak {r['peak_rss_gib']:.2f} GiB"))
        med = medians(runs, ("wall_s", "adjust_s", "lm_s", "peak_rss_gib"))
        print(f"median of {len(runs)}: wall {med['wall_s']:.1f} s, adjust {med['adjust_s']:.1f} s, "
              f"LM {med['lm_s']:.1f} s, peak memory {med['peak_rss_gib']:.2f} GiB "
              f"(targets: 180 s, 4 GiB)")


if __name__ == "__main__":
    main()
