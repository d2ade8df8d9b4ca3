"""Start-up time: ``ads40tri --help`` and ``import ads40tri`` against importing the libraries themselves.

Each command runs in a fresh interpreter ``--runs`` times (default 5); the
script prints every run and the medians, and checks ``ads40tri --help``
against its target (0.6 s). The reference line imports gtsam, numpy and
scipy.sparse, what any run of the adjustment needs (pyproj only a block with
a mapping CRS).

Usage: ``python benchmarks/bench_startup.py [--runs 5]``
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time

HELP_TARGET_S = 0.6  # ads40tri --help, median

COMMANDS = {
    "ads40tri --help": None,  # filled in main(): the console script next to this interpreter
    "import ads40tri": [sys.executable, "-c", "import ads40tri"],
    "import ads40tri.api (the stages)": [sys.executable, "-c", "import ads40tri.api"],
    "import gtsam, numpy, scipy.sparse": [sys.executable, "-c", "import gtsam, numpy, scipy.sparse"],
}


def wall_s(cmd: list[str]) -> float:
    """Wall time of one run of ``cmd``, seconds (output discarded; a failing command stops the benchmark)."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed: {proc.stderr.strip()}")
    return elapsed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="fresh interpreters per command (default 5)")
    args = parser.parse_args()
    script = shutil.which("ads40tri", path=str(__import__("pathlib").Path(sys.executable).parent))
    COMMANDS["ads40tri --help"] = [script, "--help"] if script else [sys.executable, "-m", "ads40tri.cli", "--help"]
    medians = {}
    for name, cmd in COMMANDS.items():
        wall_s(cmd)  # one warm-up run: file system caches, .pyc files
        runs = [wall_s(cmd) for _ in range(args.runs)]
        medians[name] = statistics.median(runs)
        print(f"{name:45s} median {medians[name]:.3f} s   runs " + " ".join(f"{r:.3f}" for r in runs), flush=True)
    help_s = medians["ads40tri --help"]
    verdict = "met" if help_s <= HELP_TARGET_S else "NOT met"
    print(f"ads40tri --help: {help_s:.3f} s against the target {HELP_TARGET_S} s: {verdict}")
    return 0 if help_s <= HELP_TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
