"""Benchmark: writing a results folder (CSV), whole columns against blocks of rows, in one process.

Reads and solves a block (plain least squares, no covariances), makes the
quality figures once, writes the folder once to warm up, then writes it
``--runs`` times with each writer in turn: the whole-column writer
(:mod:`ads40tri.io.csv_text`, the default) and the former one, Python's
``%`` operator on blocks of rows (the same module with the whole-column
path turned off). Prints the runs, the medians, their ratio and whether
the files are the same byte for byte (``summary.json`` aside: it holds
timings). The per-line poses of ``orientation_<strip>.csv`` are computed
anew in each write and are part of both.

    python benchmarks/bench_write.py BLOCK_FOLDER [--runs 3]
"""

from __future__ import annotations

import argparse
import filecmp
import os
import statistics
import tempfile
import time

import ads40tri
from ads40tri.io import tables
from ads40tri.report.results import Results
from ads40tri.solve.lm import solve


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("block")
    p.add_argument("--runs", type=int, default=3)
    args = p.parse_args()
    block = ads40tri.read_block(args.block)
    problem = ads40tri.prepare(block)
    results = Results(problem, solve(problem), None)
    results.summary()  # (the quality figures, computed once, are not the writing)
    whole_columns = tables._write_vectorised
    times: dict[str, list[float]] = {"columns": [], "rows": []}
    with tempfile.TemporaryDirectory() as tmp:
        results.write(f"{tmp}/warm-up")
        for i in range(args.runs):
            for name in ("rows", "columns"):
                tables._write_vectorised = whole_columns if name == "columns" else (lambda *a: False)
                t0 = time.perf_counter()
                results.write(f"{tmp}/{name}{i}")
                times[name].append(time.perf_counter() - t0)
        tables._write_vectorised = whole_columns
        same = all(filecmp.cmp(f"{tmp}/rows0/{f}", f"{tmp}/columns0/{f}", shallow=False)
                   for f in os.listdir(f"{tmp}/rows0") if f != "summary.json")
    for name, ts in times.items():
        print(f"{name:8s} runs {' '.join(f'{t:.2f}' for t in ts)} s, median {statistics.median(ts):.2f} s")
    ratio = statistics.median(times["rows"]) / statistics.median(times["columns"])
    print(f"blocks of rows / whole columns: {ratio:.2f}; files the same: {same}; "
          f"{len(block.observations)} observations")


if __name__ == "__main__":
    main()
