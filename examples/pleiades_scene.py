"""A real Pleiades 1B scene: import its physical model, check it against its RPC, adjust a perturbed attitude.

1. import the product's DIMAP metadata into a block folder
   (``ads40tri import dimap PHRDIMAP_....XML -o scene``): one strip in ECEF
   with the product's ephemeris, attitude and line dating, a look table at
   every column, rows and columns as the product counts them;
2. print the scene's footprint on the ellipsoid and project the RPC's own
   grid both ways (ground to image, image to ground) against the RPC;
3. make a block from the real geometry: control points where the product's
   model puts them (heights over the RPC's range, 0.3 px image noise,
   0.25 m survey noise) and the attitude turned by a few tens of
   microradians (tens of metres on the ground); a single line in a single
   strip has one ray per point, so every point is a full control point;
4. adjust it and print the constant attitude bias (the misalignment) it
   recovers, with its sigma, and how far the model is from the true one
   over the whole scene before and after.

Run it with ``python examples/pleiades_scene.py``; the files go to a
temporary folder that is removed at the end. The product is one of the two in
``tests/data/pleiades`` (CNES shareloc, Apache-2.0).
"""

from __future__ import annotations

import tempfile
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

import ads40tri
from ads40tri.geometry.geodesy import Ellipsoid, geodetic_to_ecef
from ads40tri.geometry.rotation import exp_so3, log_so3
from ads40tri.model.fixes import FixIntervalNote

PRODUCT = Path(__file__).resolve().parents[1] / "tests" / "data" / "pleiades" / "PHRDIMAP_P1BP--2018122638935449CP.XML"
BIAS_URAD = np.array([40.0, -25.0, 60.0])  # the attitude error planted about the sensor's x, y, z, microradians
N_CONTROL = 20
IMAGE_SIGMA_PX, CONTROL_SIGMA_M = 0.3, 0.25
SEED = 7
WGS84 = Ellipsoid.from_inverse_flattening(6378137.0, 298.257223563, "WGS 84")


def footprint(model: ads40tri.SensorModel, rows: int, cols: int, height_m: float) -> np.ndarray:
    """Latitude and longitude (degrees) of the image border on the surface of ``height_m``, (n, 2)."""
    t = np.linspace(0.0, 1.0, 9)
    border_r = np.concatenate([np.ones(9), 1 + (rows - 1) * t, np.full(9, rows), rows - (rows - 1) * t])
    border_c = np.concatenate([1 + (cols - 1) * t, np.full(9, cols), cols - (cols - 1) * t, np.ones(9)])
    ground = model.image_to_ground(border_r, border_c, height=height_m, crs="EPSG:4979")
    return ground[:, :2]


def against_the_rpc(model: ads40tri.SensorModel, rpc) -> dict:
    """The package's model against the product's RPC on 21 x 21 image positions x 5 heights."""
    r0, c0, r1, c1 = rpc.image_domain
    rows, cols, h = (g.ravel() for g in np.meshgrid(np.linspace(r0, r1, 21), np.linspace(c0, c1, 21),
                                                     np.linspace(*rpc.height_range, 5)))
    lat, lon = rpc.direct(rows, cols, h)
    got_r, got_c = model.ground_to_image(np.column_stack([lat, lon, h]), crs="EPSG:4979")
    px = np.hypot(got_r - rows, got_c - cols)
    ecef = model.image_to_ground(rows, cols, height=h, crs="EPSG:4978")
    m = np.linalg.norm(ecef - geodetic_to_ecef(lat, lon, h, WGS84), axis=1)
    return {"ground_to_image_rms_px": float(np.sqrt(np.mean(px**2))), "ground_to_image_max_px": float(px.max()),
            "image_to_ground_rms_m": float(np.sqrt(np.mean(m**2)))}


def measurements(model: ads40tri.SensorModel, product, folder: Path, rng: np.random.Generator) -> np.ndarray:
    """Write image_points.csv and control_points.csv of points the true model sees; their true lat, lon, h."""
    n = N_CONTROL
    rows = rng.uniform(1.0, product.rows, n)
    cols = rng.uniform(1.0, product.cols, n)
    heights = rng.uniform(*product.rpc.height_range, n)
    truth = model.image_to_ground(rows, cols, height=heights, crs="EPSG:4979")  # lat, lon, h
    strip, line = model.strip.name, model.camera.lines[0].name
    obs_r = rows + rng.normal(0.0, IMAGE_SIGMA_PX, n)
    obs_c = cols + rng.normal(0.0, IMAGE_SIGMA_PX, n)
    with open(folder / "image_points.csv", "w", encoding="utf-8") as f:
        f.write("point_id,strip,line,row,col\n")
        f.writelines(f"P{i},{strip},{line},{float(obs_r[i])!r},{float(obs_c[i])!r}\n" for i in range(n))
    # surveyed coordinates: metres of noise turned into degrees (x longitude, y latitude, z height)
    north, east, up = (rng.normal(0.0, CONTROL_SIGMA_M, n) for _ in range(3))
    lat = truth[:, 0] + np.degrees(north / WGS84.a_m)
    lon = truth[:, 1] + np.degrees(east / (WGS84.a_m * np.cos(np.radians(truth[:, 0]))))
    with open(folder / "control_points.csv", "w", encoding="utf-8") as f:
        f.write("point_id,x,y,z,sx,sy,sz,kind\n")
        s = CONTROL_SIGMA_M
        for i in range(n):
            f.write(f"P{i},{float(lon[i])!r},{float(lat[i])!r},{float(truth[i, 2] + up[i])!r},{s},{s},{s},full\n")
    return truth


def model_error_px(model: ads40tri.SensorModel, true_model: ads40tri.SensorModel, rpc) -> float:
    """RMS image distance (pixels) between a model and the true one over a 21 x 21 x 3 grid of the scene."""
    r0, c0, r1, c1 = rpc.image_domain
    rows, cols, h = (g.ravel() for g in np.meshgrid(np.linspace(r0, r1, 21), np.linspace(c0, c1, 21),
                                                     np.linspace(*rpc.height_range, 3)))
    ground = true_model.image_to_ground(rows, cols, height=h, crs="EPSG:4979")
    got_r, got_c = model.ground_to_image(ground, crs="EPSG:4979")
    return float(np.sqrt(np.nanmean((got_r - rows) ** 2 + (got_c - cols) ** 2)))


def main() -> dict:
    """Import, check against the RPC, adjust the perturbed attitude; return the figures."""
    product = ads40tri.read_dimap(PRODUCT)
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "scene"
        imported = ads40tri.import_dimap(PRODUCT, scene)
        info = imported.summary()
        print(f"{info['platform']} scene of {info['epoch_utc'][:10]}: {info['rows']} rows x {info['cols']} columns, "
              f"{info['ephemeris_points']} ephemeris points, {info['attitude_samples']} attitude samples")
        true_model = ads40tri.SensorModel.from_block(scene, info["strip"])
        corners = footprint(true_model, product.rows, product.cols, 0.0)
        print("footprint on the ellipsoid (lat, lon):",
              "; ".join(f"{a:.4f}, {b:.4f}" for a, b in corners[[0, 8, 17, 26]]))
        out["rpc"] = against_the_rpc(true_model, product.rpc)
        print("against the product's RPC (21 x 21 x 5): ground to image {ground_to_image_rms_px:.4f} px rms, "
              "{ground_to_image_max_px:.4f} px max; image to ground {image_to_ground_rms_m:.4f} m rms"
              .format(**out["rpc"]))

        # the same scene with its attitude turned by BIAS_URAD, and measurements made with the true geometry
        block = ads40tri.read_block(scene)
        st = block.strips[0]
        turned = replace(st.trajectory, world_R_imu=st.trajectory.world_R_imu @ exp_so3(BIAS_URAD * 1e-6))
        perturbed = Path(tmp) / "perturbed"
        perturbed.mkdir()
        ads40tri.write_block(replace(block, strips=(replace(st, trajectory=turned),)), perturbed)
        measurements(true_model, product, perturbed, np.random.default_rng(SEED))
        before = ads40tri.SensorModel.from_block(perturbed, info["strip"])
        out["error_before_px"] = model_error_px(before, true_model, product.rpc)

        with warnings.catch_warnings():  # the note is in the summary; printed below
            warnings.simplefilter("ignore", FixIntervalNote)
            results = ads40tri.adjust(perturbed)
        print(f"fixes: {results.summary()['fix_interval_note']}")
        state = results.solution.state
        out["recovered_urad"] = log_so3(state.sensor_R_imu) * 1e6  # sensor_R_imu = Exp(bias)
        out["sigma_urad"] = np.radians(results.summary()["misalignment_deg"]["sigmas"]) * 1e6  # small angles
        after = ads40tri.SensorModel.from_results(results, info["strip"])
        out["error_after_px"] = model_error_px(after, true_model, product.rpc)
        out["bias_urad"] = BIAS_URAD
        out["sigma0"] = results.solution.sigma0
    print(f"planted attitude bias {BIAS_URAD.round(1).tolist()} urad; recovered "
          f"{np.round(out['recovered_urad'], 1).tolist()} +- {np.round(out['sigma_urad'], 1).tolist()} urad "
          f"(sigma0 {out['sigma0']:.2f})")
    print(f"the model against the true one over the scene: {out['error_before_px']:.1f} px rms before, "
          f"{out['error_after_px']:.3f} px after the adjustment")
    return out


if __name__ == "__main__":
    main()
