"""ISIS's observationPair network (LRO NAC-L and NAC-R of one orbit) adjusted with orientation fixes, beside jigsaw.

ISIS's functional test ``FunctionalTestJigsawCamSolveAll`` (``isis/tests/FunctionalTestsJigsaw.cpp``) adjusts
this network with ``observations=yes camsolve=all cksolvedegree=3 twist=no spsolve=none radius=no``: one cubic
pointing polynomial in two angles for the pair (8 unknowns), positions and radii held. This script imports the
network as ``ads40tri import isis ... --hold-heights 0.01`` does (ISIS's NAC camera model applied to the older
ISDs, NAC-L and NAC-R one strip with a two-line camera, the 2 Fixed points as control, the 44 free points'
heights held at 1 cm), holds the positions at the fixes by 1 cm and gives the attitudes 0.02 degrees a priori,
and adjusts with 2, 3 and 4 fixes, without and with per-line offsets (self-calibration ``offset_x,offset_y``
of each CCD line), plain least squares. It prints the residuals as ISIS computes them (the mean and the
largest of the measures' residual magnitudes, px), the valid points and the mean, standard deviation, minimum
and maximum of the adjusted body-fixed X, Y, Z (km) beside jigsaw's published figures; then the variants that
show what each step of the import does.

Usage: ``python benchmarks/lro_nac_pair.py [--markdown]``
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
from pathlib import Path

import numpy as np

from ads40tri.cli import main as cli_main
from ads40tri.io.block_files import read_block

DATA = Path(__file__).resolve().parent.parent / "tests" / "data" / "isis_observation_pair"
NETWORK = DATA / "observationPair.net"
IMAGES = [DATA / "observationImageL.isd", DATA / "observationImageR.isd"]
HEIGHT_SIGMA_M = 0.01        # heights held (jigsaw's radius=no)
POSITION_SIGMA_M = 0.01      # positions held at the fixes (jigsaw's spsolve=none)
ATTITUDE_SIGMA_DEG = 0.02    # a priori attitude sigma at the fixes
SPACINGS = {2: "60s", 3: "25s", 4: "17s"}   # fix spacing giving 2, 3 and 4 fixes over the 51.7 s image
OFFSETS = "offset_x,offset_y"
# FunctionalTestJigsawCamSolveAll: residuals (px) and adjusted X, Y, Z (km): mean, std, min, max
# unknowns: a cubic in 2 angles per image; ISIS's LRO NAC serial-number rule (LroNacSerialNumber.trn,
# ObservationKeys = 3 of its 3 keywords) makes each image its own observation, so observations=yes joins nothing
JIGSAW = {"mean_px": 0.123064, "max_px": 0.381344, "points": 46, "unknowns": 16,
          "X": (1556.7584771783206, 10.631498543565199, 1540.4317622465978, 1574.5901321194606),
          "Y": (98.208738223507225, 1.3673015631587004, 96.619628964863949, 100.0030959760862),
          "Z": (762.82251432110763, 19.729497110253373, 728.96119308965888, 793.97047228191013)}


def run(args: list) -> None:
    """Run the command line quietly; raise if it fails."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli_main([str(a) for a in args])
    if code != 0:
        raise RuntimeError(f"ads40tri {' '.join(map(str, args[:2]))} failed ({code}): {err.getvalue()[-2000:]}")


def import_pair(folder: Path, extra: tuple = (), fixed_as_ties: bool = False) -> Path:
    """Import the pair (heights held), hold the positions and set the attitude prior; optionally the Fixed points
    as tie points (their control left out)."""
    run(["import", "isis", NETWORK, "--images", *IMAGES, "-o", folder, "--hold-heights", HEIGHT_SIGMA_M, *extra])
    data = json.loads((folder / "block.json").read_text())
    data["stochastic"].update(gps_sigma_m=[POSITION_SIGMA_M] * 3, imu_sigma_deg=[ATTITUDE_SIGMA_DEG] * 3)
    (folder / "block.json").write_text(json.dumps(data))
    if fixed_as_ties:
        rows = (folder / "control_points.csv").read_text().splitlines()
        (folder / "control_points.csv").write_text("\n".join(r for r in rows if not r.endswith(",full")) + "\n")
    return folder


def adjust(folder: Path, fixes: int, offsets: bool) -> dict:
    """Adjust with ``fixes`` fixes per strip (and per-line offsets); the residuals and point statistics."""
    out = folder.parent / f"{folder.name}_{fixes}{'_offsets' if offsets else ''}"
    run(["adjust", folder, "-o", out, "--force", "--fix-spacing", SPACINGS[fixes], "--no-blunder-detection",
         "--robust-loss", "none", "--self-calibration", OFFSETS if offsets else "none"])
    summary = json.loads((out / "summary.json").read_text())
    table = np.genfromtxt(out / "residuals.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    size = np.hypot(table["vx_px"], table["vy_px"])
    points = np.genfromtxt(out / "points.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    block = read_block(folder)
    xyz = block.frame.local_to_ecef(np.stack([points["x"], points["y"], points["z"]], axis=1)) / 1e3
    valid = np.all(np.isfinite(xyz), axis=1)
    n_lines = sum(len(c.lines) for c in block.cameras)
    fixes_total = int(summary["n_fixes"])
    stats = {axis: (float(xyz[valid, i].mean()), float(xyz[valid, i].std(ddof=1)), float(xyz[valid, i].min()),
                    float(xyz[valid, i].max())) for i, axis in enumerate("XYZ")}
    return {"fixes": fixes_total // len(block.strips), "strips": len(block.strips),
            "unknowns": 3 * fixes_total + (2 * n_lines if offsets else 0), "mean_px": float(size.mean()),
            "max_px": float(size.max()), "measures": int(size.size), "points": int(valid.sum()), **stats,
            "sigma0": float(summary["sigma0"]), "heights_held": summary.get("heights_held")}


def table(rows: list[tuple[str, dict]]) -> list[str]:
    """Markdown rows: name, unknowns, mean and max residual, valid points, X/Y/Z mean, std, min, max (km)."""
    out = ["| run | orientation + calibration unknowns | mean (px) | max (px) | points | X mean / std / min / max (km) "
           "| Y mean / std / min / max (km) | Z mean / std / min / max (km) |", "|" + " --- |" * 8]
    for name, r in rows:
        cells = [" / ".join(f"{v:.4f}" for v in r[a]) for a in "XYZ"]
        out.append(f"| {name} | {r['unknowns']} | {r['mean_px']:.4f} | {r['max_px']:.4f} | {r['points']} | "
                   + " | ".join(cells) + " |")
    return out


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        pair = import_pair(root / "pair")
        rows = [("jigsaw (a cubic pointing in 2 angles per image)", JIGSAW)]
        for fixes in (2, 3, 4):
            for offsets in (False, True):
                r = adjust(pair, fixes, offsets)
                assert r["fixes"] == fixes, r
                rows.append((f"{fixes} fixes{', per-line offsets' if offsets else ''}", r))
        print("observationPair: NAC-L and NAC-R one strip, ISIS's NAC model applied, 2 Fixed points as control, "
              "44 heights held (1 cm), positions held (1 cm)\n")
        print("\n".join(table(rows)))
        variants = [
            ("ISDs as written, a strip per image, Fixed points as ties", ("--as-written", "--separate-images"), True, 4,
             True),
            ("NAC model applied, a strip per image, Fixed points as ties", ("--separate-images",), True, 4, True),
            ("NAC model applied, one strip, Fixed points as ties", (), True, 4, True),
            ("NAC model applied, one strip, Fixed as control, heights where the rays meet",
             ("--heights-where-rays-meet",), False, 4, True),
            ("NAC model applied, a strip per image (as jigsaw), Fixed as control, 2 fixes each, no offsets",
             ("--separate-images",), False, 2, False),
        ]
        out = []
        for k, (name, extra, ties, fixes, offsets) in enumerate(variants):
            out.append((name, adjust(import_pair(root / f"variant{k}", extra, ties), fixes, offsets)))
        print("\nvariants (4 fixes and per-line offsets unless said):\n")
        print("\n".join(table(out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
