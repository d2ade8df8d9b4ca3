"""ISIS's LidarNetwork: two LRO NAC-L images of different orbits adjusted with orientation fixes, LOLA points as
check points and as control.

The data (``tests/data/isis_lidar_pair``, ISIS's test data): ``network.pvl`` (311 Free points, each measured in
both images, 622 measures), the images' CSM ISDs and labels, and ``lidarData.json`` (53 LOLA shots with their
image coordinates in both images, as ``lrolola2isis`` made them). The rays of the two images cross at about 15
degrees, so the points' heights are determined by the pair (no heights held).

Rows of the table:

* ``a priori``: the ISDs as read; the network's points where their rays meet best.
* ``network, N s``: the network alone adjusted with orientation fixes every N seconds (the images last 19 s),
  positions held by 1 m at the fixes, attitudes by 0.001 degrees (the import's planetary settings), plain least
  squares (no robust pass, no data snooping, as jigsaw runs by default). The LOLA points are not in it: they are
  checked through the adjusted model.
* ``LOLA as check``: the network and the LOLA points imported with ``--lidar-as check``: the package's check
  points, whose measures tie the images like any point's and whose coordinates are only compared.
* ``LOLA as control``: imported with ``--lidar-as control``: full control at the LOLA coordinates with the sigmas
  of their ``aprioriMatrix`` (10 m in latitude, longitude and radius, as ``lrolola2isis`` was run for this file).
* ``positions 10 m`` and ``100 m``: the same with the positions held more loosely, to show why they are held
  (with 100 m and no control the design is singular: the pair cannot fix its own datum).

Columns: the network's image residuals (the mean and largest of the measures' residual magnitudes, as ISIS
reports them, and the mean absolute line and sample residuals) and how far its rays miss each other; the LOLA
points': their image residuals (measured minus the LOLA point projected through the model), where their measured
rays meet minus the LOLA point (horizontal and radial, m), and the LOLA range residual (the distance from the
simultaneous image's projection centre at the shot's time to the LOLA point minus LOLA's range, m; jigsaw's range
constraint, not applied here).

    python benchmarks/lro_nac_lidar.py [--spacings 19,5,2] [--chosen 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

import ads40tri
from ads40tri.io.block_files import read_block
from ads40tri.io.isis_block import import_isis
from ads40tri.io.isis_labels import serial_numbers_of_images
from ads40tri.io.isis_lidar import read_isis_lidar
from ads40tri.model.sensor_model import SensorModel
from ads40tri.quality.ray_check import check_known_points, intersect, measured_rays

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "isis_lidar_pair"
NETWORK = DATA / "network.pvl"
IMAGES = [DATA / "lidarObservationImage1.isd", DATA / "lidarObservationImage2.isd"]
LIDAR = DATA / "lidarData.json"
PLAIN = ads40tri.QualitySettings(blunder_detection=False, robust_loss="none")


def imported(folder: Path, lidar_as: str | None = None) -> ads40tri.Block:
    """The pair imported into ``folder`` (with the LOLA points in a role, or without them)."""
    import_isis(NETWORK, [str(p) for p in IMAGES], folder, lidar=LIDAR if lidar_as else None,
                lidar_as=lidar_as or "check")
    return read_block(folder)


def with_spacing(block: ads40tri.Block, seconds: float, position_sigma_m: float | None = None) -> ads40tri.Block:
    """The block with orientation fixes every ``seconds``, no covariances (not reported) and, if given, another
    a priori sigma of the positions at the fixes (metres)."""
    st = block.settings
    stochastic = st.stochastic if position_sigma_m is None else \
        replace(st.stochastic, gps_sigma_m=(position_sigma_m,) * 3)
    return replace(block, settings=replace(st, fix_spacing=replace(st.fix_spacing, mode="seconds", value=seconds),
                                           adjustment=replace(st.adjustment, compute_covariances=False),
                                           stochastic=stochastic))


def lola_observations(block: ads40tri.Block) -> dict:
    """The LOLA points' measures as the block's strips see them, their coordinates in its world frame."""
    lidar = read_isis_lidar(LIDAR)
    strip = lidar.image_index(serial_numbers_of_images([str(p) for p in IMAGES]))
    m = lidar.measures
    assert block.frame is not None and np.all(strip >= 0)  # every LOLA measure is in one of the two images
    return {"point": m.point_index, "strip": strip, "line": np.zeros(strip.size, int), "rows": m.line,
            "cols": m.sample, "xyz": block.frame.ecef_to_local(lidar.xyz_m), "lidar": lidar}


def range_residuals(models: list[SensorModel], block: ads40tri.Block, lola: dict) -> np.ndarray:
    """Per simultaneous image of each LOLA shot: model range minus LOLA's, metres."""
    serials = list(serial_numbers_of_images([str(p) for p in IMAGES]))
    lidar, out = lola["lidar"], []
    for p, images in enumerate(lidar.simultaneous):
        for serial in images:
            k = serials.index(serial)
            _, centre = models[k].poses(np.array([lidar.time_s[p] - block.strips[k].epoch_s]))
            out.append(float(np.linalg.norm(centre[0] - lola["xyz"][p])) - lidar.range_m[p])
    return np.array(out)


def evaluate(block: ads40tri.Block, models: list[SensorModel], points_m: np.ndarray | None) -> dict:
    """The network's and the LOLA points' figures through ``models``; the network's points at ``points_m`` (the
    adjusted ones), or where their rays meet (``None``: a priori)."""
    assert block.frame is not None
    lola = lola_observations(block)
    network = ~np.isin(block.point_ids.astype(str), lola["lidar"].point_ids)
    obs = block.observations
    sel = network[obs.point]
    renumber = np.cumsum(network) - 1
    args = (renumber[obs.point[sel]], obs.strip[sel], obs.line[sel], obs.row[sel], obs.col[sel])
    if points_m is None:
        origin, direction = measured_rays(models, *args[1:])
        points_m, _ = intersect(origin, direction, args[0], int(network.sum()))
    else:
        points_m = points_m[network]
    net = check_known_points(models, block.frame, *args, points_m).figures()
    lol = check_known_points(models, block.frame, lola["point"], lola["strip"], lola["line"], lola["rows"],
                             lola["cols"], lola["xyz"]).figures()
    rng = range_residuals(models, block, lola)
    return {"network": net, "lola": lol, "range_mean_m": float(rng.mean()), "range_mean_abs_m": float(np.abs(rng).mean())}


def a_priori(block: ads40tri.Block) -> dict:
    return evaluate(block, [SensorModel.from_block(block, s.name) for s in block.strips], None)


def adjusted(block: ads40tri.Block, seconds: float, position_sigma_m: float | None = None) -> dict:
    results = ads40tri.adjust(with_spacing(block, seconds, position_sigma_m), quality=PLAIN)
    models = [SensorModel.from_results(results, s.name) for s in block.strips]
    out = evaluate(block, models, results.solution.state.points_m)
    out["fixes"] = int(results.problem.n_fixes)
    out["sigma0"] = float(results.summary()["sigma0"])
    return out


def run(spacings: tuple[float, ...] = (19.0, 5.0, 2.0), chosen: float = 5.0) -> list[dict]:
    """Every row of the table (see the module notes)."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        plain = imported(Path(tmp) / "network")
        rows.append({"row": "a priori", **a_priori(plain), "fixes": 0})
        for s in spacings:
            rows.append({"row": f"network, {s:g} s", **adjusted(plain, s)})
        rows.append({"row": f"network, {chosen:g} s, positions 10 m", **adjusted(plain, chosen, 10.0)})
        for role in ("check", "control"):
            block = imported(Path(tmp) / role, role)
            rows.append({"row": f"LOLA as {role}, {chosen:g} s", **adjusted(block, chosen)})
        rows.append({"row": f"LOLA as control, {chosen:g} s, positions 100 m", **adjusted(block, chosen, 100.0)})
    return rows


def table(rows: list[dict]) -> str:
    head = ("| row | fixes | network mean px | max px | abs line px | abs sample px | rays miss m | LOLA mean px | "
            "max px | abs line px | horizontal m | radial m | max 3D m | LOLA rays miss m | range m |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        n, g = r["network"], r["lola"]
        lines.append(f"| {r['row']} | {r['fixes']} | {n['image_mean_px']:.4f} | {n['image_max_px']:.4f} | "
                     f"{n['row_mean_abs_px']:.4f} | {n['col_mean_abs_px']:.4f} | {n['miss_mean_m']:.3f} | "
                     f"{g['image_mean_px']:.4f} | {g['image_max_px']:.4f} | {g['row_mean_abs_px']:.4f} | "
                     f"{g['horizontal_mean_m']:.3f} | {g['radial_mean_m']:+.3f} | {g['ground_max_m']:.3f} | "
                     f"{g['miss_mean_m']:.3f} | {r['range_mean_m']:+.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spacings", default="19,5,2", help="fix spacings of the network's rows, seconds")
    ap.add_argument("--chosen", type=float, default=5.0, help="the fix spacing of the LOLA rows, seconds")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = ap.parse_args()
    rows = run(tuple(float(s) for s in args.spacings.split(",")), args.chosen)
    print(json.dumps(rows, indent=2) if args.json else table(rows))


if __name__ == "__main__":
    main()
