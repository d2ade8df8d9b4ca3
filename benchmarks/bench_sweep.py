"""Sweep throughput: 50 cells x 5 seeds of the ``small`` preset, 1 and 2 workers.

The grid: 5 fix spacings (0.5x-2x the short base) x GPS/IMU standard and
twice as noisy x 5 image noise levels = 50 cells, each over seeds 1-5:
250 simulations and adjustments with covariances. The whole sweep runs
once in a pool of 1 process and once in a pool of 2 (both from scratch,
into separate CSVs), and the script checks that the two CSVs agree (but
for run times), that 2 workers take at most 10 minutes, and reports the
speed-up.

    python benchmarks/bench_sweep.py [--workers 1 2] [--seeds 5] [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ads40tri.sweep import run_sweep
from ads40tri.sweepconfig import config_from_dict

GRID = {"fix_spacing": [0.5, 0.75, 1.0, 1.5, 2.0], "gps_imu": ["standard", 2.0],
        "image_sigma_px": [0.15, 0.25, 0.35, 0.5, 0.75]}  # 50 cells
LIMIT_S = 600.0  # the target: 250 adjustments in at most 10 minutes
SPEEDUP_TARGET = 1.7  # 2 workers at least this much faster than 1


def timed_sweep(out: Path, workers: int, seeds: int) -> tuple[float, list]:
    cfg = config_from_dict({"preset": "small", "seeds": seeds, "workers": workers, "plot": False,
                            "output": f"bench_{workers}.csv", "grid": GRID}, "bench_sweep", out)
    cfg.output.unlink(missing_ok=True)
    t0 = time.perf_counter()
    rows = run_sweep(cfg, progress=True, executor="processes")
    return time.perf_counter() - t0, rows


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=None, help="folder for the CSVs (default: a temporary one)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        times, tables = {}, {}
        for w in args.workers:
            times[w], rows = timed_sweep(out, w, args.seeds)
            tables[w] = [{k: v for k, v in r.items() if k != "run_time_s"} for r in rows]
            ok = sum(r["status"] == "ok" for r in rows)
            print(f"{w} worker(s): {len(rows)} adjustments in {times[w]:.1f} s "
                  f"({times[w] / len(rows):.3f} s each, {ok} ok)")
    first = args.workers[0]
    same = all(tables[w] == tables[first] for w in args.workers)
    print(f"CSVs identical across worker counts (but run times): {same}")
    result = {"seconds": times, "identical": same}
    if 2 in times:
        print(f"2 workers: {times[2]:.1f} s, limit {LIMIT_S:.0f} s: {'PASS' if times[2] <= LIMIT_S else 'FAIL'}")
    if 1 in times and 2 in times:
        speedup = times[1] / times[2]
        result["speedup"] = speedup
        print(f"speed-up 1 -> 2 workers: {speedup:.2f}x, target {SPEEDUP_TARGET}x: "
              f"{'PASS' if speedup >= SPEEDUP_TARGET else 'FAIL'}")
    return result


if __name__ == "__main__":
    main()
