"""Benchmark: reading a block folder (``ads40tri.api.load_block``), optionally against another source tree.

Each run is a fresh interpreter that imports ``ads40tri`` first (not timed)
and then times ``load_block`` on the folder, and of it the trajectory files
(``read_trajectory``) and the point tables (``image_points.csv``,
``control_points.csv``). With ``--other DIR`` (a source tree of another
commit, e.g. ``git archive <commit> | tar -x -C DIR``) the runs of this tree
and of that one alternate, so a change of the machine's load touches both
alike; the script prints every run, the medians and their ratio.

    python benchmarks/bench_read.py BLOCK [--runs 3] [--other DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
import ads40tri.api as api
from ads40tri.io import block_files
try:
    from ads40tri.io import block_points as points
except ImportError:  # a tree that reads the point tables in block_files
    points = block_files
seconds = {"trajectories": 0.0, "points": 0.0}
def timed(owner, name, part):
    inner = getattr(owner, name)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            seconds[part] += time.perf_counter() - t0
    setattr(owner, name, wrapper)
timed(block_files, "read_trajectory", "trajectories")
for name in ("read_observations", "read_control", "_observations", "_control"):
    if hasattr(points, name):
        timed(points, name, "points")
    if points is not block_files and hasattr(block_files, name):
        setattr(block_files, name, getattr(points, name))
t0 = time.perf_counter()
api.load_block(sys.argv[1])
print(json.dumps({"read": time.perf_counter() - t0, **seconds, "package": api.__file__}))
"""


def run(tree: Path, block: str) -> dict[str, float]:
    """One reading of ``block`` by the source tree ``tree`` in a fresh interpreter (seconds per part)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    # run in the tree: "python -c" puts the working directory first on sys.path, before PYTHONPATH
    proc = subprocess.run([sys.executable, "-c", CHILD, str(Path(block).resolve())], capture_output=True, text=True,
                          env=env, cwd=tree)
    if proc.returncode != 0:
        sys.exit(f"reading {block} with {tree} failed:\n{proc.stderr[-3000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if not Path(out.pop("package")).resolve().is_relative_to(tree):
        sys.exit(f"the run meant for {tree} imported ads40tri from elsewhere")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("block", help="a block folder")
    parser.add_argument("--runs", type=int, default=3, help="runs per tree (default 3)")
    parser.add_argument("--other", type=Path, help="another source tree to compare with")
    args = parser.parse_args()
    trees = {"this": HERE, **({"other": args.other.resolve()} if args.other else {})}
    results: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
    for i in range(args.runs):
        for name, tree in trees.items():
            r = run(tree, args.block)
            results[name].append(r)
            print(f"run {i + 1} {name:>5}: read {r['read']:6.2f} s (trajectories {r['trajectories']:.2f}, "
                  f"point tables {r['points']:.2f})", flush=True)
    medians = {name: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for name, rs in results.items()}
    print(f"\nmedians of {args.runs}:")
    for name, m in medians.items():
        print(f"{name:>5}: read {m['read']:.2f} s (trajectories {m['trajectories']:.2f}, point tables {m['points']:.2f})")
    if "other" in medians:
        print(f"ratio other / this: {medians['other']['read'] / medians['this']['read']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
