"""Benchmark: the passes over all observations on one thread and on two (``ADS40TRI_THREADS``).

Reads a block, linearizes it at its initial values and times, in one
process and taking turns (so a change of the machine's load touches all
alike), the sensor model with Jacobians (``pushbroom_residuals``), the
normal equations (``normal_equations``) and the Schur products
(``ChunkPlan.products``) with ``ADS40TRI_THREADS=1`` and ``2``; with
``--other DIR`` (the source tree of another commit, ``git archive <commit> |
tar -x -C DIR``) also that tree's ``sensor.py`` and ``normal_equations.py``,
loaded under other names. Prints the fastest and the median run of each, the
median of the quiet runs (other processes used under a quarter of a core
meanwhile, from ``/proc/stat``: on a shared machine the second thread gains
only when a second core is free), the load average,
whether one and two threads gave the same arrays bit for bit, and the
speed-up a pure CPU loop got on two threads at the start.

    python benchmarks/bench_threads.py BLOCK_FOLDER [--runs 5] [--other DIR]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

import ads40tri
from ads40tri.model import parallel
from ads40tri.model import sensor as this_sensor
from ads40tri.model.sensor import fix_corrections
from ads40tri.solve import normal_equations as this_ne
from ads40tri.solve.layout import Layout
from ads40tri.solve.problem import build_problem
from ads40tri.solve.residuals import evaluate

QUIET_CORES = 0.25  # cores used by other processes below which a run counts as quiet


def cpu_loop_speedup() -> float:
    """Two threads of cache-resident numpy work against the same work twice in one thread."""
    a = np.linspace(0.0, 1.0, 16384)

    def work() -> None:
        z = np.empty_like(a)
        for _ in range(3000):
            np.sin(a, out=z)

    t0 = time.perf_counter()
    work()
    work()
    serial = time.perf_counter() - t0
    threads = [threading.Thread(target=work) for _ in range(2)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return serial / (time.perf_counter() - t0)


def busy_jiffies() -> int:
    """CPU time of every process (``/proc/stat``: user, nice, system, irq, softirq), in ticks.

    Niced processes count too: with the scheduler's autogroups, those of
    other sessions take their share of the cores all the same.
    """
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    user, nice, system, _idle, _iowait, irq, softirq = (int(v) for v in fields[:7])
    return user + nice + system + irq + softirq


def timed(fn) -> tuple[float, float, object]:
    """(wall seconds, cores used by other processes meanwhile, result) of one call."""
    ticks = os.sysconf("SC_CLK_TCK")
    b0, c0, t0 = busy_jiffies(), sum(os.times()[:2]), time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    own = sum(os.times()[:2]) - c0
    return wall, max(0.0, (busy_jiffies() - b0) / ticks - own) / wall, out


def load_module(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("block")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--other", type=Path, help="source tree of another commit, timed alongside (one thread)")
    args = p.parse_args()
    speedup = cpu_loop_speedup()
    problem = build_problem(ads40tri.read_block(args.block))
    layout = Layout.of(problem)
    lin = evaluate(problem, problem.initial, True)
    st = problem.initial
    corr = fix_corrections(st.world_R_fix, st.fix_centre_m, problem.fix_ref_R, problem.fix_ref_centre)
    sensor_args = (problem.obs_xy_m, problem.obs_focal_m, problem.obs_R, problem.obs_centre, problem.obs_c, corr,
                   problem.obs_k, st.points_m[problem.block.observations.point])
    scale = 1.0 / problem.obs_sigma_m
    ne = this_ne.normal_equations(problem, lin, layout)
    hpp_inv = np.linalg.inv(ne.hpp)
    pf = ne.point_fix_blocks()
    trees = {"this": (this_sensor, this_ne)}
    if args.other is not None:
        trees["other"] = (load_module("other_sensor", args.other / "ads40tri/model/sensor.py"),
                          load_module("other_normal_equations", args.other / "ads40tri/solve/normal_equations.py"))

    def parts(sensor, ne_module):
        plan = ne_module.ChunkPlan(pf.point, pf.col, pf.n_points, pf.n_blocks)
        return {"sensor": lambda: sensor.pushbroom_residuals(*sensor_args, True, row_scale=scale)[1].fix_k,
                "normal_equations": lambda: ne_module.normal_equations(problem, lin, layout).hff,
                "Schur products": lambda: plan.products(pf.blocks, hpp_inv)}

    variants = {("this", "1"): parts(*trees["this"]), ("this", "2"): parts(*trees["this"])}
    if "other" in trees:
        variants["other", "1"] = parts(*trees["other"])
    times: dict[tuple, list[float]] = {}
    busy: dict[tuple, list[float]] = {}  # cores used by other processes during each run
    results: dict[tuple, np.ndarray] = {}
    loads = []
    order = list(variants)
    for run in range(args.runs):
        loads.append(os.getloadavg()[0])
        for part in variants["this", "1"]:
            # each run in another order: the first variant after another part finds the memory in another state
            for tree, threads in order[run % len(order) :] + order[: run % len(order)]:
                fns = variants[tree, threads]
                os.environ[parallel.THREADS_ENV] = threads
                wall, others, results[part, tree, threads] = timed(fns[part])
                times.setdefault((part, tree, threads), []).append(wall)
                busy.setdefault((part, tree, threads), []).append(others)
    os.environ.pop(parallel.THREADS_ENV)
    print(f"{args.block}: {len(problem.block.observations)} image observations; {args.runs} runs taking turns, "
          f"load average {min(loads):.2f}-{max(loads):.2f}, a CPU loop on 2 threads {speedup:.2f}x")
    print(f"fastest / median (s), in brackets the median of the runs with others using under {QUIET_CORES} core\n"
          "                          " + "   ".join(f"{tree} {threads} thread(s)" for tree, threads in variants))
    for part in variants["this", "1"]:
        cells = [f"{min(times[(part, *v)]):.3f} / {statistics.median(times[(part, *v)]):.3f} "
                 f"({quiet_median(times[(part, *v)], busy[(part, *v)])})" for v in variants]
        same = all(np.array_equal(results[(part, *v)], results[part, "this", "1"]) for v in variants)
        print(f"  {part:22s} " + "   ".join(f"{c:>24s}" for c in cells) + f"   identical: {same}")


def quiet_median(times: list[float], busy: list[float]) -> str:
    """The median time of the runs during which other processes used under QUIET_CORES, and how many."""
    quiet = [t for t, b in zip(times, busy, strict=True) if b < QUIET_CORES]
    return f"{statistics.median(quiet):.3f}, {len(quiet)} runs" if quiet else "none"


if __name__ == "__main__":
    main()
