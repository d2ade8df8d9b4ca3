"""What the benchmark scripts share: runs in fresh processes, their records, medians.

Each benchmark runs its measured work in a child process (``script --child
...``), so that the peak memory is that run's own; the child prints one JSON
record as its last line.
"""

from __future__ import annotations

import json
import resource
import statistics
import subprocess
import sys


def peak_rss_gib() -> float:
    """Peak resident memory of this process, GiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def emit(record: dict) -> None:
    """Print a child's record (with its peak memory) as the last line of its output."""
    print(json.dumps({**record, "peak_rss_gib": peak_rss_gib()}))


def run_child(script: str, *args: str) -> dict:
    """Run ``script --child args`` in a fresh interpreter; its record, or exit with its error."""
    proc = subprocess.run([sys.executable, script, "--child", *map(str, args)], capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"a benchmark run ({' '.join(map(str, args))}) failed:\n{proc.stderr.strip()}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def repeated(script: str, runs: int, args_of, describe) -> list[dict]:
    """Run ``script --child args_of(i)`` ``runs`` times; print ``run i: describe(record)`` after each; the records."""
    out = []
    for i in range(runs):
        record = run_child(script, *args_of(i))
        out.append(record)
        print(f"run {i + 1}: {describe(record)}", flush=True)
    return out


def medians(runs: list[dict], keys) -> dict:
    """The median of each of ``keys`` over the records ``runs``."""
    return {k: statistics.median(r[k] for r in runs) for k in keys}
