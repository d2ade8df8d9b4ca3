"""Benchmark: the whole command, from block files to results files, against the scipy baseline doing the same.

For each block size (presets demo, small, large, huge), each run in a fresh
process, in turn (so a change of the machine's load touches all alike):

- ``lsq``: ``ads40tri adjust --no-blunder-detection --no-covariances``:
  plain least squares, the results folder without sigmas;
- ``plain``: ``ads40tri adjust --no-blunder-detection``: with covariances;
- ``default``: ``ads40tri adjust``: blunder detection and covariances;
- ``gm`` (only when asked for in ``--variants``): ``ads40tri adjust
  --gps-imu-errors gauss-markov``, the default with GPS/IMU errors
  correlated in time;
- ``scipy``: the same block files read by ``ads40tri.read_block``, the same
  problem solved by ``scipy.optimize.least_squares`` (trf, LSMR, the exact
  sparse Jacobian, from the same start: ``benchmarks/scipy_baseline.py``),
  and the results it has written with the same formats and writer:
  ``points.csv``, ``fixes.csv``, ``residuals.csv`` (``vx_px, vy_px``) and
  ``orientation_<strip>.csv`` of every Level 0 line; it computes no sigmas
  and no quality figures, so ``lsq`` is the command that does its work. It
  takes the command's BLAS setting (one thread for a block of fewer than
  100 fixes, :mod:`ads40tri.cli.blas_threads`).

The command runs through ``ads40tri.cli.main`` with timers around its stages
(exclusive: a stage called inside another counts for itself only): start-up
(the interpreter and the imports, measured from outside), reading
(``load_block``), solving (``prepare`` and LM), quality (blunder detection,
redundancy numbers and reliability), covariances and writing (the results
folder, less the quality figures it asks for). Peak memory is the child's
own (``wait4``). Prints one line per run, then per size the medians and the
ratios to the scipy baseline, and a Markdown table (``--markdown``).

    python benchmarks/bench_end_to_end.py [--sizes demo,small,large,huge] [--runs 3] [--runs-small N]
        [--blocks DIR] [--variants lsq,plain,default,scipy] [--markdown FILE]

``--runs-small N`` takes N runs of ``demo`` and ``small`` instead of
``--runs``: their runs take about a second, of which the interpreter's
start-up is most, and vary by some 10% from run to run on a quiet machine,
so their medians want more runs than those of ``large`` and ``huge``.

``--blocks DIR`` reuses block folders ``DIR/<preset>`` (simulated with seed 1
if absent) instead of simulating them into a temporary folder. Takes about
15 minutes with huge on a quiet 2-core machine.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
VARIANTS = {"lsq": ["--no-blunder-detection", "--no-covariances"], "plain": ["--no-blunder-detection"], "default": [],
            "gm": ["--gps-imu-errors", "gauss-markov"]}
SMALL_SIZES = frozenset({"demo", "small"})
STAGES = ("startup", "read", "solve", "quality", "covariances", "write")


class Timers:
    """Exclusive wall time per stage: a stage called inside another counts for itself only."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.stack: list[list] = []

    def wrap(self, owner, name: str, stage: str) -> None:
        inner = getattr(owner, name)

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            self.stack.append([stage, 0.0])
            try:
                return inner(*args, **kwargs)
            finally:
                _, nested = self.stack.pop()
                spent = time.perf_counter() - t0
                self.seconds[stage] += spent - nested
                if self.stack:
                    self.stack[-1][1] += spent

        setattr(owner, name, timed)


def child_adjust(out: str, argv: list[str]) -> None:
    t0 = time.perf_counter()
    import ads40tri.cli as cli
    from ads40tri import api
    from ads40tri.quality import reliability
    from ads40tri.report.results import Results

    imported = time.perf_counter()
    timers = Timers()
    for owner, name, stage in ((api, "load_block", "read"), (api, "prepare", "solve"), (api, "solve", "solve"),
                               (api, "detect_blunders", "quality"), (reliability, "observation_quality", "quality"),
                               (api, "covariances", "covariances"), (Results, "write", "write")):
        timers.wrap(owner, name, stage)
    code = cli.main(["adjust", *argv, "-o", out])
    if code:
        sys.exit(code)
    end = time.perf_counter()
    summary = json.loads((Path(out) / "summary.json").read_text(encoding="utf-8"))
    if not summary["converged"]:  # (as the baseline: a run that did not converge is no result)
        sys.exit(f"ads40tri adjust did not converge: {summary['stop_reason']}")
    print(json.dumps({**timers.seconds, "imports": imported - t0, "in_process": end - imported,
                      "sigma0": summary["sigma0"], "observations": summary["n_image_observations"]}))


def child_scipy(block: str, out: str) -> None:
    t0 = time.perf_counter()
    import numpy as np
    from scipy_baseline import converged, solve_baseline

    import ads40tri
    from ads40tri.cli.blas_threads import SMALL_FIXES, one_blas_thread
    from ads40tri.geometry.rotation import matrix_to_opk
    from ads40tri.io.tables import FLOAT64, write_table
    from ads40tri.report.orientation import line_poses
    from ads40tri.solve.problem import build_problem
    from ads40tri.solve.residuals import evaluate

    imported = time.perf_counter()
    blk = ads40tri.read_block(block)
    t_read = time.perf_counter()
    problem = build_problem(blk)
    held = contextlib.ExitStack()  # the command's BLAS setting for a small block, here too (to the end of this function)
    held.enter_context(one_blas_thread(problem.n_fixes < SMALL_FIXES))
    result, base = solve_baseline(problem)
    if not converged(result):
        sys.exit(f"scipy did not converge: {result.message}")
    state = base.state(result.x)
    t_solve = time.perf_counter()
    folder = Path(out)
    folder.mkdir()
    pts = state.points_m
    write_table(folder / "points.csv", {"point_id": blk.point_ids, "x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]},
                dict.fromkeys("xyz", "%.4f"))
    opk, c = matrix_to_opk(state.world_R_fix), state.fix_centre_m
    write_table(folder / "fixes.csv",
                {"strip": np.array(blk.strip_names, dtype=object)[problem.fix_strip], "index": problem.fix_local,
                 "time_s": problem.fix_time_s, "x": c[:, 0], "y": c[:, 1], "z": c[:, 2], "omega_deg": opk[:, 0],
                 "phi_deg": opk[:, 1], "kappa_deg": opk[:, 2]},
                {"time_s": FLOAT64, **dict.fromkeys("xyz", "%.4f"), **dict.fromkeys(("omega_deg", "phi_deg",
                                                                                      "kappa_deg"), "%.8f")})
    obs = blk.observations
    v = evaluate(problem, state).image_r * obs.sigma_px[:, None]
    write_table(folder / "residuals.csv",
                {"point_id": blk.point_ids[obs.point], "strip": np.array(blk.strip_names, dtype=object)[obs.strip],
                 "line": np.array(blk.camera.line_names, dtype=object)[obs.line], "row": obs.row, "col": obs.col,
                 "vx_px": v[:, 0], "vy_px": v[:, 1]},
                {"row": "%.4f", "col": "%.4f", "vx_px": "%.5f", "vy_px": "%.5f"})
    for i, st in enumerate(blk.strips):
        rows = np.arange(st.n_rows)
        t0_, t1_ = st.trajectory.span
        times = st.row_to_time(rows)
        rows = rows[(times >= t0_) & (times <= t1_)]
        t, rot, centre, extra = line_poses(problem, state, i, rows)
        a = matrix_to_opk(rot)
        write_table(folder / f"orientation_{st.name}.csv",
                    {"strip": np.full(rows.size, st.name, dtype=object), "row": rows, "time_s": t,
                     "x": centre[:, 0], "y": centre[:, 1], "z": centre[:, 2], "omega_deg": a[:, 0],
                     "phi_deg": a[:, 1], "kappa_deg": a[:, 2], "extrapolated": np.where(extra, "true", "false")},
                    {"time_s": FLOAT64, **dict.fromkeys("xyz", "%.4f"),
                     **dict.fromkeys(("omega_deg", "phi_deg", "kappa_deg"), "%.8f")})
    end = time.perf_counter()
    sigma0 = float(np.sqrt(2 * result.cost / max(result.fun.size - result.x.size, 1)))
    print(json.dumps({"read": t_read - imported, "solve": t_solve - t_read, "quality": 0.0, "covariances": 0.0,
                      "write": end - t_solve, "imports": imported - t0, "in_process": end - imported,
                      "sigma0": sigma0, "observations": len(obs)}))


def run_with_rusage(args: list[str]) -> dict:
    """Run this script as a child; its record with wall time, start-up and its own peak memory (GiB, ``wait4``)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, __file__, "--child", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env={**os.environ, "PYTHONPATH": str(HERE)})
    out = bytearray()
    assert proc.stdout is not None and proc.stderr is not None
    err = proc.stderr
    while chunk := proc.stdout.read(65536):
        out += chunk
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        sys.exit(f"a benchmark run ({' '.join(args)}) failed:\n{err.read().decode()[-3000:]}")
    record = json.loads(out.decode().strip().splitlines()[-1])
    record.update(wall=wall, startup=wall - record["in_process"], peak_gib=usage.ru_maxrss / 2**20)
    return record


def block_folder(root: Path, preset: str) -> Path:
    folder = root / preset
    if not (folder / "block.json").is_file():
        import ads40tri

        t0 = time.perf_counter()
        ads40tri.simulate_to_folder(folder, ads40tri.preset(preset, seed=1))
        print(f"simulated {preset} in {time.perf_counter() - t0:.1f} s", flush=True)
    return folder


def describe(variant: str, r: dict) -> str:
    split = ", ".join(f"{s} {r[s]:.2f}" for s in STAGES)
    return f"{variant:>8}: wall {r['wall']:6.2f} s ({split}), sigma0 {r['sigma0']:.4f}, peak {r['peak_gib']:.2f} GiB"


def table(results: dict[str, dict[str, list[dict]]]) -> str:
    lines = ["| block | observations | run | wall (s) | vs scipy | start-up | reading | solving | quality | "
             "covariances | writing | peak memory (GiB) | kB per observation |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for size, by_variant in results.items():
        peer = statistics.median(r["wall"] for r in by_variant["scipy"]) if "scipy" in by_variant else None
        for variant, runs in by_variant.items():
            med = {k: statistics.median(r[k] for r in runs) for k in ("wall", *STAGES, "peak_gib")}
            n = runs[0]["observations"]
            ratio = f"{med['wall'] / peer:.2f}" if peer else "-"
            lines.append(f"| {size} | {n:,} | {variant} | {med['wall']:.2f} | {ratio} | "
                         + " | ".join(f"{med[s]:.2f}" for s in STAGES)
                         + f" | {med['peak_gib']:.2f} | {med['peak_gib'] * 2**30 / n / 1e3:.1f} |")
    return "\n".join(lines)


def main() -> None:
    if sys.argv[1:2] == ["--child"]:  # a run: nothing imported here that the run does not import itself
        kind, block, out = sys.argv[2:5]
        if kind == "scipy":
            child_scipy(block, out)
        else:
            child_adjust(out, [block, *VARIANTS[kind]])
        return
    from ads40tri.cli.parser import positive_int

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="demo,small,large,huge")
    p.add_argument("--runs", type=positive_int, default=3)
    p.add_argument("--runs-small", type=positive_int, help="runs of demo and small (default: --runs)")
    p.add_argument("--variants", default="lsq,plain,default,scipy")
    p.add_argument("--blocks", type=Path, help="reuse (or simulate once into) DIR/<preset>")
    p.add_argument("--markdown", type=Path, help="also write the table to this file")
    args = p.parse_args()
    variants = args.variants.split(",")
    results: dict[str, dict[str, list[dict]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = args.blocks or Path(tmp)
        for size in args.sizes.split(","):
            block = block_folder(root, size)
            results[size] = {v: [] for v in variants}
            runs = args.runs_small if args.runs_small and size in SMALL_SIZES else args.runs
            for i in range(runs):
                for variant in variants:
                    out = Path(tmp) / f"{size}-{variant}-{i}"
                    record = run_with_rusage([variant, str(block), str(out)])
                    results[size][variant].append(record)
                    print(f"{size} run {i + 1} {describe(variant, record)}", flush=True)
            print(table({size: results[size]}), flush=True)
    text = table(results)
    small_sizes = [size for size in results if size in SMALL_SIZES]
    small = f", {args.runs_small} of {'/'.join(small_sizes)}" if args.runs_small and small_sizes else ""
    print(f"\nmedians of {args.runs}{small} (OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, "
          f"ADS40TRI_THREADS={os.environ.get('ADS40TRI_THREADS')})")
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
