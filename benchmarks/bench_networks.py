"""Reading ISIS control networks: ads40tri's reader against the general ``pvl`` package (if installed).

For each test network (ISIS's observationPair and LidarNetwork PVL networks, ASP's binary CTX network) the
script reads the file ``--runs`` times (default 5) with ``ads40tri.io.isis_network.read_isis_network`` and,
for the PVL files when the ``pvl`` package is installed, parses it with ``pvl.load`` (parsing only, no
arrays), and prints the medians and their ratio. ``pvl`` is not a dependency of ads40tri; install it to
compare (``python -m pip install pvl``).

Usage: ``python benchmarks/bench_networks.py [--runs 5]``
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from ads40tri.io.isis_network import read_isis_network

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
NETWORKS = [DATA / "isis_observation_pair" / "observationPair.net", DATA / "isis_lidar_pair" / "network.pvl",
            DATA / "asp_ctx_network" / "control.net"]


def median_s(fun, runs: int) -> float:
    """Median wall time of ``runs`` calls of ``fun``, seconds."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fun()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="reads per file and reader (default 5)")
    args = parser.parse_args()
    try:
        import pvl
    except ImportError:
        pvl = None
        print("pvl is not installed: ads40tri's reader only")
    for path in NETWORKS:
        ours = median_s(lambda p=path: read_isis_network(p), args.runs)
        line = f"{path.name:22s} {path.stat().st_size / 1024:7.0f} kB  read_isis_network {ours:.3f} s"
        if pvl is not None and not path.read_bytes().startswith(b"Object = ProtoBuffer"):
            theirs = median_s(lambda p=path: pvl.load(str(p)), args.runs)
            line += f"  pvl.load {theirs:.3f} s  ratio {theirs / ours:.0f}x"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
