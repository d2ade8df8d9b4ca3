"""LRO NAC left and right of one orbit (ISIS's observationPair), adjusted with orientation fixes beside ISIS jigsaw.

1. import the ISIS control network ``observationPair.net`` (46 points, 2 of them Fixed, 92 measures) and the
   two images' CSM ISDs (``ads40tri import isis ... --hold-heights 0.01``): ISIS's NAC camera model applied
   where these older ISDs lack it (the 1024-line preroll, the 0.45% line-time correction, the detector
   centre; the import report says so), NAC-L and NAC-R, exposed together through the same pointing, one strip
   with a CCD line each in the Moon's body-fixed frame, the Fixed points as control, and each free point's
   height held (the two cameras' rays meet at about 0.085 degrees, so the pair cannot tell a point's height;
   jigsaw's ``radius=no`` holds the radius its DEM gave, here it is where the rays meet less the height bias
   the Fixed points' rays show);
2. adjust with a few orientation fixes (``FIX_SPACING_S``: 60 s gives 2 over these 51.7 s images, 17 s gives 4),
   shared by the two lines, and an offset of each CCD line in the focal plane (self-calibration
   ``offset_x,offset_y``), positions held by 1 cm (jigsaw holds them too), attitudes 0.02 degrees a priori,
   plain least squares: 3 attitude unknowns per fix and 2 per line, 10 with 2 fixes and 16 with 4;
3. compare with jigsaw's ``FunctionalTestJigsawCamSolveAll`` (a cubic pointing polynomial in two angles per
   image, 16 unknowns for the pair): its mean residual 0.123064 px and its largest 0.381344 px, computed as
   ISIS does (the mean and the largest of the measures' residual magnitudes);
4. plot the residuals and the fixes' attitude corrections along the image (``figures()``, written as PNG files);
5. export the adjusted images as CSM ISDs (read back and held against the adjusted model) and the points and
   residuals as jigsaw's ``bundleout_points.csv`` and ``residuals.csv``.

Run it with ``python examples/lro_nac_pair.py``; the files go to a temporary folder that is removed at the end.
The data are ISIS's test data (public domain, ``tests/data/isis_observation_pair``).
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

import ads40tri

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "isis_observation_pair"
NETWORK = DATA / "observationPair.net"
IMAGES = [DATA / "observationImageL.isd", DATA / "observationImageR.isd"]
HEIGHT_SIGMA_M = 0.01           # the free points' heights held (jigsaw's radius=no)
POSITION_SIGMA_M = 0.01         # the positions held
ATTITUDE_SIGMA_DEG = 0.02       # the attitudes free to move by a few hundred NAC pixels
FIX_SPACING_S = 60.0            # 2 fixes (17 s: 4)
SELF_CALIBRATION = "offset_x,offset_y"   # an offset of each CCD line in the focal plane
JIGSAW_MEAN_PX, JIGSAW_MAX_PX = 0.123064, 0.381344   # FunctionalTestJigsawCamSolveAll, 46 points


def held_block(folder: Path) -> ads40tri.Block:
    """The imported block with the settings of step 2."""
    block = ads40tri.read_block(folder)
    st = block.settings
    settings = replace(st, stochastic=replace(st.stochastic, gps_sigma_m=(POSITION_SIGMA_M,) * 3,
                                              imu_sigma_deg=(ATTITUDE_SIGMA_DEG,) * 3),
                       fix_spacing=replace(st.fix_spacing, mode="seconds", value=FIX_SPACING_S),
                       quality=replace(st.quality, blunder_detection=False, robust_loss="none"))
    return ads40tri.with_switches(replace(block, settings=settings), self_calibration=SELF_CALIBRATION)


def residual_figures(results: ads40tri.Results) -> dict:
    """What the plots show: per image its measures' rows and residuals (sample, line; px, measured minus
    computed as ISIS counts them) and its strip's fixes' rows and attitude corrections (microradians, sensor
    axes). Images taken together share a strip (a CCD line each) and its fixes."""
    block = results.problem.block
    obs = block.observations
    v = -results.image_residuals_px()[:, ::-1]                   # (sample, line), measured minus computed
    corrections = results.fix_corrections().phi * 1e6
    out = {}
    for k, st in enumerate(block.strips):
        fixes = results.problem.fixes_of_strip(k)
        lines = block.cameras[st.camera_index].lines
        for j, line in enumerate(lines):
            sel = (obs.strip == k) & (obs.line == j)
            out[line.name if len(lines) > 1 else st.name] = {
                "rows": obs.row[sel], "residual_px": v[sel], "fix_rows": st.time_to_row(results.problem.fix_time_s[fixes]),
                "fix_correction_urad": corrections[fixes]}
    return out


def figures(along: dict):
    """Two matplotlib figures: the residuals along each image, and the fixes' attitude corrections."""
    from matplotlib.figure import Figure

    residuals = Figure(figsize=(9, 3.5), layout="constrained")
    axes = residuals.subplots(1, len(along), sharey=True)
    for ax, (name, d) in zip(np.atleast_1d(axes), along.items()):
        ax.plot(d["rows"], d["residual_px"][:, 0], "o", ms=3, label="sample")
        ax.plot(d["rows"], d["residual_px"][:, 1], "s", ms=3, label="line")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set(title=name, xlabel="image line", ylabel="residual (px)")
        ax.legend()
    fixes = Figure(figsize=(9, 3.5), layout="constrained")
    axes = fixes.subplots(1, len(along), sharey=True)
    for ax, (name, d) in zip(np.atleast_1d(axes), along.items()):
        for j, axis in enumerate("xyz"):
            ax.plot(d["fix_rows"], d["fix_correction_urad"][:, j], "o-", label=f"about {axis}")
        ax.set(title=name, xlabel="image line", ylabel="attitude correction (µrad)")
        ax.legend()
    return residuals, fixes


def main() -> dict:
    """Import, adjust, compare with jigsaw, export; return the figures."""
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "pair"
        imported = ads40tri.import_isis(NETWORK, [str(p) for p in IMAGES], folder, height_sigma_m=HEIGHT_SIGMA_M)
        print("\n".join(imported.lines()))
        results = ads40tri.adjust(held_block(folder))
        size = np.hypot(*results.image_residuals_px().T)
        n_points = results.problem.block.n_points
        summary = results.summary()
        lines = sum(len(c.lines) for c in results.problem.block.cameras)
        unknowns = 3 * summary["n_fixes"] + 2 * lines      # attitudes at the fixes (positions held), line offsets
        out.update(mean_px=float(size.mean()), max_px=float(size.max()), points=n_points,
                   fixes=summary["n_fixes"], unknowns=unknowns, sigma0=summary["sigma0"])
        print(f"{summary['n_fixes']} fixes and {lines} line offsets ({unknowns} unknowns), {n_points} points, "
              f"{size.size} measures: residuals {size.mean():.4f} px mean, {size.max():.4f} px largest; jigsaw's "
              f"{JIGSAW_MEAN_PX} and {JIGSAW_MAX_PX} px (16 unknowns)")
        out["along"] = residual_figures(results)
        for name, figure in zip(("residuals", "fix_corrections"), figures(out["along"])):
            figure.savefig(Path(tmp) / f"{name}.png", dpi=80)
            print(f"plotted {name}.png: {', '.join(out['along'])}")
        exported = ads40tri.export_isd(results, Path(tmp) / "isd")
        out["isd_agreement_px"] = max(max(im["agreement_px"].values()) for im in exported["images"])
        for im in exported["images"]:
            print(f"exported {im['file']}: {im['samples']} samples, read back within "
                  f"{max(im['agreement_px'].values()):.2g} px of the adjusted model")
        csv = ads40tri.export_isis_csv(results, Path(tmp) / "csv")
        lines = (Path(tmp) / "csv" / "residuals.csv").read_text().splitlines()[3:]
        out["csv_mean_px"] = float(np.mean([float(ln.split(",")[9]) for ln in lines]))
        print(f"jigsaw's CSV files: {csv['points']} points, {csv['measures']} measures, mean residual "
              f"{out['csv_mean_px']:.4f} px; export.json: {json.dumps(csv['files'])}")
    return out


if __name__ == "__main__":
    main()
