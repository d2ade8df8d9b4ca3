"""Benchmark: writing a results folder by this code and by a former version, in fresh processes taking turns.

Solves the block once (plain least squares, no covariances) and makes its
observation quality, keeps both in a temporary folder (pickle), then
``--runs`` times, in turn, one child process per version: it loads them,
times ``Results.write`` (the summary less the observation quality, the
tables and the orientation files: the "writing" of ``bench_end_to_end.py``)
and the folders of the two versions are compared byte for byte. Prints the
runs, the medians, their ratio and the load average.

    python benchmarks/bench_write_versions.py BLOCK_FOLDER --former DIR [--runs 3]

``DIR`` holds the former package, e.g. ``git archive <commit> ads40tri | tar
-x -C DIR``; the children import ``ads40tri`` from ``DIR`` or from this
checkout (``PYTHONPATH``).
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
FIELDS = ("residual", "weight", "aqa", "point_shift_per_sigma", "row_weight")  # of a RowQuality, in order
KINDS = ("image", "gps", "imu", "control")


def prepare(block_dir: str, state: Path) -> None:
    """Solve the block, make its observation quality and pickle both (the quality as plain arrays)."""
    import ads40tri
    from ads40tri.report.results import Results
    from ads40tri.solve.lm import solve

    problem = ads40tri.prepare(ads40tri.read_block(block_dir))
    solution = solve(problem)
    q = Results(problem, solution, None).observation_quality()
    rows = {k: None if getattr(q, k) is None else tuple(getattr(getattr(q, k), f) for f in FIELDS) for k in KINDS}
    with open(state, "wb") as fh:
        pickle.dump((problem, solution, rows, q.priors, q.system), fh, protocol=5)


def child(state: str, out: str) -> None:
    """One timed ``Results.write`` by the ``ads40tri`` on ``PYTHONPATH``."""
    import ads40tri
    from ads40tri.quality.reliability import Quality, RowQuality
    from ads40tri.report.results import Results

    with open(state, "rb") as fh:
        problem, solution, rows, priors, system = pickle.load(fh)
    rq = {k: None if rows[k] is None else RowQuality(*rows[k]) for k in KINDS}
    results = Results(problem, solution, None)
    results.known_quality = Quality(rq["image"], rq["gps"], rq["imu"], rq["control"], priors, system)
    t0 = time.perf_counter()
    results.write(out)
    print(json.dumps({"code": ads40tri.__file__, "write": time.perf_counter() - t0, "load": os.getloadavg()[0]}))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("block")
    p.add_argument("--former", required=True, help="folder holding the former ads40tri package")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(*args.child)
        return
    codes = {"former": str(Path(args.former).resolve()), "current": str(HERE.parent)}
    times: dict[str, list[float]] = {name: [] for name in codes}
    loads = []
    with tempfile.TemporaryDirectory() as tmp:
        state = Path(tmp) / "state.pkl"
        prepare(args.block, state)
        for i in range(args.runs):
            for name, path in codes.items():
                env = dict(os.environ, PYTHONPATH=path, OPENBLAS_NUM_THREADS="1")
                run = subprocess.run([sys.executable, __file__, args.block, "--former", args.former, "--child",
                                      str(state), f"{tmp}/{name}{i}"], env=env, capture_output=True, text=True,
                                     check=True)
                got = json.loads(run.stdout.strip().splitlines()[-1])
                if not got["code"].startswith(path):
                    sys.exit(f"{name}: ads40tri imported from {got['code']}, not from {path}")
                times[name].append(got["write"])
                loads.append(got["load"])
                print(f"{name:8s} run {i}: {got['write']:.2f} s (load {got['load']:.1f})", flush=True)
        differ = [f for f in sorted(os.listdir(f"{tmp}/former0"))
                  if not filecmp.cmp(f"{tmp}/former0/{f}", f"{tmp}/current0/{f}", shallow=False)]
    former, current = statistics.median(times["former"]), statistics.median(times["current"])
    print(f"medians: former {former:.2f} s, current {current:.2f} s, ratio {former / current:.2f}; "
          f"load average {min(loads):.1f}-{max(loads):.1f}; files that differ: {differ or 'none'}")


if __name__ == "__main__":
    main()
