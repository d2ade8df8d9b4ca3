"""Two cameras in one block, and a trajectory of the projection centre itself.

1. simulate the ``demo`` preset flown with two cameras (strips S1 and S3
   with camera A, f = 62.5 mm; S2 with camera B, f = 80 mm and other line
   angles), each imaging with its own calibration error
   (``ads40tri simulate OUT --camera-error --set second_camera=true``);
   write it and read it back (``cameras`` and ``strips[].camera`` in
   ``block.json``);
2. adjust it with self-calibration of both cameras (each its own
   parameters and prior) and print each camera's estimated focal-length
   correction against the planted one;
3. simulate the ``small`` preset with trajectories of the projection centre
   (``--set trajectory_kind='"projection_centre"'``): the block has no lever
   arm and no misalignment to estimate, and the adjustment says so.

Run it with ``python examples/two_cameras.py``; the files go to a
temporary folder that is removed at the end.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import ads40tri

PLAIN = ads40tri.QualitySettings(blunder_detection=False)


def main() -> dict:
    """Adjust a two-camera block and a projection-centre block; return what each shows."""
    settings = ads40tri.preset("demo", seed=4, second_camera=True, camera_error=True, ideal=True,
                               control_layout="corners+thirds")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "two_cameras"
        block, truth = ads40tri.simulate_to_folder(folder, settings)
        block = ads40tri.read_block(folder)
    print(f"cameras {', '.join(block.camera_names)}; strips "
          + ", ".join(f"{s.name}: {block.camera_names[s.camera_index]}" for s in block.strips))
    results = ads40tri.adjust(ads40tri.with_switches(block, self_calibration="all"), quality=PLAIN)
    cams = results.summary()["additional_parameters"]["cameras"]
    planted = {"A": truth.camera_values[0], "B": truth.other_cameras[0][0][0]}  # the focal correction comes first
    focal = {}
    for name, cam in cams.items():
        est, sig = cam["focal"]["value"], cam["focal"]["sigma"]
        focal[name] = (est, sig, float(planted[name]))
        print(f"camera {name}: focal correction {est * 1e6:+.1f} +- {sig * 1e6:.1f} um (planted "
              f"{planted[name] * 1e6:+.1f} um)")
    pc_block, _ = ads40tri.simulate(ads40tri.preset("small", seed=3, trajectory_kind="projection_centre"))
    with warnings.catch_warnings(record=True) as notes:
        warnings.simplefilter("always")
        pc = ads40tri.adjust(pc_block, quality=PLAIN).summary()
    note = next(str(n.message) for n in notes if "projection centre" in str(n.message))
    print(f"projection-centre block: sigma0 {pc['sigma0']:.3f}; {note}")
    return {"focal": focal, "pc_lever_arm_estimated": pc["lever_arm_m"]["estimated"], "pc_note": note}


if __name__ == "__main__":
    main()
