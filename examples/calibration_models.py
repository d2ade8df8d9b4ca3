"""Calibration models: a datum between GPS and ground, and the camera's self-calibration.

1. simulate the ``demo`` preset with a datum error (the GPS frame shifted by
   decimetres, rotated by tens of microradians and scaled by tens of ppm
   against the ground) and eight full control points
   (``ads40tri simulate OUT --datum-error --set control_layout=corners+thirds``);
   adjust it without and with the datum transformation (``--datum``);
2. simulate it with a camera that differs from its laboratory calibration
   (focal length, line offsets, rotations, bending: ``--camera-error``) and
   adjust it without and with self-calibration (``--self-calibration all``);
3. print the check-point RMSE of each, the estimated datum with its sigmas
   and the camera parameters against the truth, and write the adjusted
   camera file a block can use next time.

Run it with ``python examples/calibration_models.py``; the files go to a
temporary folder that is removed at the end.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

import ads40tri

SEED = 2
PLAIN = ads40tri.QualitySettings(blunder_detection=False)


def check_rmse(results) -> float:
    """3D RMSE of the check points, adjusted minus surveyed as summary.json gives it, metres."""
    r = results.summary()["check_points"]["rmse_m"]
    return float(np.sqrt(np.sum(np.square(r))))


def main() -> dict:
    """Adjust a datum-error block and a camera-error block with and without their models; return the RMSEs."""
    out = {}
    block, truth = ads40tri.simulate(ads40tri.preset("demo", seed=SEED, datum_error=True, control_layout="corners+thirds"))
    without = ads40tri.adjust(block, quality=PLAIN)
    with_datum = ads40tri.adjust(ads40tri.with_switches(block, estimate_datum=True), quality=PLAIN)
    datum = with_datum.summary()["additional_parameters"]["datum"]
    print(f"datum error: check-point RMSE {check_rmse(without):.3f} m without the datum, "
          f"{check_rmse(with_datum):.3f} m with it")
    for key, true, unit, k in (("rotation_rad", truth.datum.rotation_rad, "urad", 1e6),
                               ("shift_m", truth.datum.shift_m, "m", 1.0)):
        est = datum[key]
        print(f"  datum {key.split('_')[0]} ({unit}): " + ", ".join(
            f"{v * k:.3f} ± {s * k:.3f} (true {t * k:.3f})" for v, s, t in zip(est["values"], est["sigmas"], true)))
    sc = datum["scale_ppm"]
    print(f"  datum scale: {sc['value']:.1f} ± {sc['sigma']:.1f} ppm (true {truth.datum.scale_ppm:.1f})")
    out["datum"] = (check_rmse(without), check_rmse(with_datum))

    block, truth = ads40tri.simulate(ads40tri.preset("demo", seed=SEED, camera_error=True))
    without = ads40tri.adjust(block, quality=PLAIN)
    with_cal = ads40tri.adjust(ads40tri.with_switches(block, self_calibration="all"), quality=PLAIN)
    print(f"camera error: check-point RMSE {check_rmse(without):.3f} m without self-calibration, "
          f"{check_rmse(with_cal):.3f} m with it")
    params = with_cal.summary()["additional_parameters"]["parameters"]
    for p, t in zip(params, truth.camera_values):
        k, unit = (1e6, "urad") if p["unit"] == "rad" else (1e6, "um")
        print(f"  {p['name']:<24} {p['value'] * k:8.2f} ± {p['sigma'] * k:5.2f} {unit} (true {t * k:7.2f})")
    with tempfile.TemporaryDirectory(prefix="ads40tri-example-") as tmp:
        folder = with_cal.write(Path(tmp) / "results", orientation_step=1000)
        camera = json.loads((folder / "adjusted_camera.json").read_text())["camera"]
        print(f"adjusted_camera.json: focal length {camera['focal_length_m'] * 1e3:.4f} mm, "
              f"table {camera['calibration_table']}")
    out["camera"] = (check_rmse(without), check_rmse(with_cal))
    return out


if __name__ == "__main__":
    main()
