"""Benchmark: reading a block folder (``ads40tri.api.load_block``), optionally against another source tree.

Each run is a fresh interpreter that imports ``ads40tri`` first (not timed)
and then times ``load_block`` on the folder, and of it the trajectory files
(``read_trajectory``) and the point tables (``image_points.csv``,
``control_points.csv``). With ``--other DIR`` (a source tree of another
commit, e.g. ``git archive <commit> | tar -x -C DIR``) the runs of this tree
and of that one alternate, so a change of the machine's load touches both
alike; the script prints every run, the medians and their ratio.

    python benchmarks/bench_read.py BLOCK [--runs 3] [--other DIR] [--check]

With ``--check`` the block is first read twice by this tree, with and
without the pyarrow path of ``read_table``, and every array of the two
blocks compared bit for bit (on ``huge``: the whole 10^6 observations,
which the tests do not read).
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


CHECK = r"""
import sys
import ads40tri.api as api
from ads40tri.io import tables
parsed = []
def counted(*args, _inner=tables.read_arrow_table, **kwargs):
    out = _inner(*args, **kwargs)
    parsed.append(out is not None)
    return out
tables.read_arrow_table = counted
fast = api.load_block(sys.argv[1])
tables.read_arrow_table = lambda *args, **kwargs: None
own = api.load_block(sys.argv[1])
def same(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and (a.tolist() == b.tolist() if a.dtype == object
                                                          else a.tobytes() == b.tobytes())
pairs = {f"observations.{f}": (getattr(fast.observations, f), getattr(own.observations, f))
         for f in ("point", "strip", "line", "row", "col", "sigma_px", "source_row")}
pairs["point_ids"] = (fast.point_ids, own.point_ids)
pairs.update({f"control.{f}": (getattr(fast.control, f), getattr(own.control, f))
              for f in ("point", "xyz_m", "sigma_m", "kind")})
for a, b in zip(fast.strips, own.strips):
    pairs.update({f"{a.name}.{f}": (getattr(a.trajectory, f), getattr(b.trajectory, f))
                  for f in ("time_s", "antenna_m", "world_R_imu")})
bad = [name for name, (a, b) in pairs.items() if not same(a, b)]
print(f"{sum(parsed)} of {len(parsed)} tables parsed by pyarrow; {len(pairs)} arrays compared, "
      f"{fast.observations.row.size} observations; different: {bad or 'none'}")
sys.exit(1 if bad or not any(parsed) else 0)
"""


def check(block: str) -> None:
    """Read ``block`` by this tree with and without pyarrow's path and stop unless the arrays are the same bits."""
    env = {**os.environ, "PYTHONPATH": str(HERE)}
    proc = subprocess.run([sys.executable, "-c", CHECK, str(Path(block).resolve())], capture_output=True, text=True,
                          env=env, cwd=HERE)
    print(proc.stdout.strip() or proc.stderr[-3000:], flush=True)
    if proc.returncode != 0:
        sys.exit("the two paths of read_table read the block differently")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("block", help="a block folder")
    parser.add_argument("--runs", type=int, default=3, help="runs per tree (default 3)")
    parser.add_argument("--other", type=Path, help="another source tree to compare with")
    parser.add_argument("--check", action="store_true", help="first compare both reading paths of this tree")
    args = parser.parse_args()
    if args.check:
        check(args.block)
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
