"""Simulate a block to a folder, adjust it from the files, write and evaluate the results.

The same steps as ``ads40tri simulate``, ``ads40tri adjust`` and
``ads40tri evaluate``, from Python:

1. simulate the seeded ``small`` preset into ``<tmp>/block`` (with ``truth/``);
2. read the block back from its files and adjust it;
3. write the results folder ``<tmp>/results``;
4. compare the results with the simulated truth.

Run it with ``python examples/simulate_and_adjust.py``; everything goes to
a temporary folder that is removed at the end.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import ads40tri

SEED = 1  # the same seed gives the same block


def main() -> dict:
    """Run the whole chain and return the evaluation against the truth."""
    settings = ads40tri.preset("small", seed=SEED)
    with tempfile.TemporaryDirectory(prefix="ads40tri-example-") as tmp:
        block_folder = Path(tmp) / "block"
        ads40tri.simulate_to_folder(block_folder, settings)
        print(f"block written to {block_folder}: {sorted(p.name for p in block_folder.iterdir())}")

        block = ads40tri.read_block(block_folder)
        results = ads40tri.adjust(block)
        summary = results.summary()
        cp = summary["check_points"]
        print(f"sigma0 {summary['sigma0']:.3f}, converged {summary['converged']} "
              f"after {summary['iterations']} iterations, GSD {summary['gsd_m']:.3f} m")
        print("check points ({}): RMSE x / y / z = {:.2f} / {:.2f} / {:.2f} GSD".format(cp["count"], *cp["rmse_gsd"]))

        results_folder = results.write(Path(tmp) / "results")
        print(f"results written to {results_folder}: {sorted(p.name for p in results_folder.iterdir())}")

        evaluation = ads40tri.evaluate_results(results_folder, block_folder / "truth")
        for kind, e in evaluation["points"].items():
            print("{:>6} points ({:3d}): true error RMSE x / y / z = {:.2f} / {:.2f} / {:.2f} GSD".format(
                kind, e["count"], *e["rmse_gsd"]))
        for key, e in evaluation["calibration"].items():
            print(f"{key}: error / sigma = " + ", ".join(f"{v:+.2f}" for v in e["error_over_sigma"]))
    return evaluation


if __name__ == "__main__":
    main()
