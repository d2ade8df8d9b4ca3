"""What each command does: thin shims over :mod:`ads40tri.api` that print progress to stderr and return
the dictionary ``--json`` prints. Stages are imported by the command that runs them."""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ads40tri.errors import InputError, SettingsError
from ads40tri.settings import FixSpacing, QualitySettings

if TYPE_CHECKING:
    from ads40tri.model.block import Block
    from ads40tri.simulation.settings import SimulationSettings

DEMO_MARKER = "block/truth/calibration.json"  # a demo folder holds the simulated block
STRICT_EXIT = 3  # adjust --strict: the results were written, but with warnings



def say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _parse_set(items: list[str] | None) -> dict:
    from ads40tri.simulation.settings import SimulationSettings

    types = {f.name: f.type for f in fields(SimulationSettings)}
    out = {}
    for item in items or []:
        if "=" not in item:
            raise SettingsError(f"--set needs KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        if key not in types:
            raise SettingsError(f"unknown simulation setting {key!r}; valid: {', '.join(sorted(types))}")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        out[key] = tuple(parsed) if isinstance(parsed, list) else parsed
    return out


def _simulation_settings(args: argparse.Namespace) -> SimulationSettings:
    from ads40tri.simulation.settings import preset

    over = _parse_set(args.set)
    over["seed"] = args.seed
    over["ideal"] = bool(args.ideal)
    if args.image_sigma_px is not None:
        over["image_sigma_px"] = args.image_sigma_px
    if args.strips is not None:
        over["n_strips"] = args.strips
    if args.datum_error:
        over["datum_error"] = True
    if args.strip_gps_error is not None:  # refused by SimulationSettings, listing the valid values
        over["strip_gps_error"] = args.strip_gps_error
    if args.camera_error:
        over["camera_error"] = True
    if args.crs is not None:  # refused here with the option's name if it is unknown or lacks heights
        from ads40tri.geometry.frames import mapping_crs

        mapping_crs(args.crs, args.heights or "", "--crs")
        over.update(crs=args.crs, crs_heights=args.heights or "")
    elif args.heights is not None:
        raise SettingsError("--heights needs --crs (the CRS the heights are added to)")
    return preset(args.preset, **over)


def cmd_simulate(args: argparse.Namespace) -> dict:
    from ads40tri import api

    settings = _simulation_settings(args)
    _check_output(Path(args.out), args.force, api.SIMULATED_MARKER)  # refused before any work
    t0 = time.perf_counter()
    say(f"simulating preset {args.preset!r}, seed {settings.seed}{' (ideal)' if settings.ideal else ''} ...")
    block, truth = api.simulate_to_folder(args.out, settings, args.force)
    info = {"block": str(args.out), "strips": len(block.strips), "points": block.n_points,
            "image_observations": len(block.observations), "gsd_m": truth.gsd_m,
            "seconds": time.perf_counter() - t0}
    if block.frame is not None:
        info.update(crs=block.frame.settings.crs, crs_name=block.frame.crs.name, origin_lat_lon_h=list(block.frame.origin))
        say(f"on the earth in {block.frame.label}, local frame origin at latitude {block.frame.origin[0]:.6f}, "
            f"longitude {block.frame.origin[1]:.6f} degrees")
    say(f"wrote {args.out}: {info['strips']} strips, {info['points']} points, "
        f"{info['image_observations']} image observations")
    return info


def cmd_import(args: argparse.Namespace) -> dict:
    from ads40tri.io.dimap_block import IMPORT_FILE, import_dimap

    out = Path(args.out)
    _check_output(out, args.force, IMPORT_FILE)  # refused before any work (every import writes import.json)
    if args.format != "dimap":
        from ads40tri.io.csm_observations import import_csm_images
        from ads40tri.io.isis_block import import_isis
        models, separate = not args.as_written, args.separate_images
        made = import_csm_images(args.isds, out, args.step, args.force, models, separate) if args.format == "csm" \
            else import_isis(args.network, args.images, out, args.step, args.force, args.hold_heights, args.lidar,
                             args.lidar_as, camera_models=models, separate_images=separate,
                             height_bias_from_control=not args.heights_where_rays_meet)
        say("\n".join(made.lines()))
        return made.summary()
    info = import_dimap(args.product, out, args.crs, args.step, args.force, args.heights or "").summary()
    say(f"read {args.product}: {info['platform'] or 'a product'} ({info['layout']}), {info['rows']} rows x "
        f"{info['cols']} columns from UTC {info['start_s']:.6f} s of {info['epoch_utc'][:10]}, "
        f"{info['ephemeris_points']} ephemeris points, {info['attitude_samples']} attitude samples")
    say(f"wrote {out}: strip {info['strip']} in {info['crs']} ({info['crs_name']}), trajectory in ECEF with "
        f"{info['trajectory_samples']} samples, no measurements yet (add image_points.csv and control_points.csv)")
    return info


def cmd_export(args: argparse.Namespace) -> dict:
    from ads40tri.report.exports import EXPORT_MARKER, export_isd, export_isis_csv

    out = Path(args.out)
    _check_output(out, args.force, EXPORT_MARKER)  # refused before any work
    if args.format == "isd":
        made = export_isd(args.results, out, args.step, args.force)
        for im in made["images"]:
            moved = " (detector centre moved)" if any(im["detector_centre_moved_px"]) else ""
            turned = " (sensor frame turned by the camera's offsets)" if any(im["sensor_frame_turned_urad"]) else ""
            timing = " (line times the block's)" if im["line_times_written"] else ""
            say(f"image {im['image']}: {im['file']}, {im['samples']} samples every {im['step_s']:.6g} s{moved}{turned}"
                f"{timing}; "
                f"read back, within {im['agreement_px']['direct']:.2g} px (direct) and "
                f"{im['agreement_px']['usgscsm']:.2g} px (usgscsm) of the adjusted orientation")
    else:
        made = export_isis_csv(args.results, out, args.force)
        say(f"{made['points']} points, {made['measures']} measures ({made['rejected_measures']} rejected)")
    say(f"wrote {out}")
    return made


def _fix_spacing(text: str, current: FixSpacing) -> FixSpacing:
    if text == "auto":
        return replace(current, mode="auto", value=None)
    unit, modes = text[-1], {"s": "seconds", "m": "metres"}
    try:
        value = float(text[:-1])
    except ValueError:
        value = None
    if unit not in modes or value is None:
        raise SettingsError(f"--fix-spacing {text!r}: expected auto, <seconds>s or <metres>m (e.g. 6s, 400m)")
    return replace(current, mode=modes[unit], value=value)


def _block_with_options(args: argparse.Namespace, block: Block) -> Block:
    """The block with the command line's options on its settings."""
    st = block.settings
    sw = replace(st.switches, use_gps=st.switches.use_gps and not args.no_gps, use_imu=st.switches.use_imu and not args.no_imu)
    # the command line wins over the block file
    models = {k: v for k, v in (("self_calibration", args.self_calibration), ("strip_gps", args.strip_gps)) if v is not None}
    if args.datum or args.no_datum:
        models["estimate_datum"] = bool(args.datum)
    sw = replace(sw, **models)
    fs = _fix_spacing(args.fix_spacing, st.fix_spacing) if args.fix_spacing else st.fix_spacing
    adj = st.adjustment
    changes = {k: v for k, v in (("max_iterations", args.max_iterations),
                                 ("compute_covariances", False if args.no_covariances else None),
                                 ("scale_covariance_by_sigma0", False if args.unscaled_covariances else None)) if v is not None}
    adj = replace(adj, **changes)
    errs = replace(st.gps_imu_errors, model=args.gps_imu_errors) if args.gps_imu_errors else st.gps_imu_errors
    if args.estimate_tau:
        errs = replace(errs, estimate=True)  # GpsImuErrors refuses it without gauss-markov
    return replace(block, settings=replace(st, switches=sw, fix_spacing=fs, adjustment=adj,
                                           quality=_quality_options(args, st.quality), gps_imu_errors=errs))


def _quality_options(args: argparse.Namespace, quality: QualitySettings) -> QualitySettings:
    """The block's quality settings with the command line's options on top."""
    changes: dict[str, Any] = {}
    if args.no_blunder_detection:
        changes["blunder_detection"] = False
    for name in ("robust_loss", "robust_threshold", "alpha", "alpha_family", "power"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    if args.alpha is not None and args.alpha_family is None:  # a per-row size asked for: no family-wise one
        changes["alpha_family"] = None
    if args.reliability_area:
        try:
            changes["reliability_area"] = tuple(float(v) for v in args.reliability_area.split(","))
        except ValueError:
            raise SettingsError(f"--reliability-area {args.reliability_area!r}: expected XMIN,YMIN,XMAX,YMAX in metres") from None
    if args.vce or args.vce_groups:
        changes["variance_components"] = True
    if args.vce_groups:
        changes["vce_groups"] = args.vce_groups  # QualitySettings splits the names
    return replace(quality, **changes) if changes else quality


def _check_output(out: Path, force: bool, marker: str) -> None:
    """Refuse an existing folder (unless ``force`` and it holds ``marker``) and any file in the way."""
    from ads40tri.io.atomic import check_replaceable

    check_replaceable(out, force, marker)
    parent = out.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise InputError(f"is a file, so the results folder {out} cannot be made below it", parent)


def _default_output(block: str) -> Path:
    """``BLOCK_results`` next to the block folder (also for ``.`` or ``..``)."""
    b = Path(block)
    if b.name in ("", ".", ".."):
        b = b.resolve()
    if not b.name:
        raise InputError("the block folder has no name to derive a results folder from; pass -o", block)
    return b.with_name(b.name + "_results")


def cmd_adjust(args: argparse.Namespace) -> dict:
    from ads40tri import api
    from ads40tri.cli.blas_threads import SMALL_FIXES, one_blas_thread
    from ads40tri.report.results import RESULTS_MARKER

    out = Path(args.output) if args.output else _default_output(args.block)
    api.check_results_target(args.block, out)
    _check_output(out, args.force, RESULTS_MARKER)
    block, problems, dropped = api.check(args.block, args.drop_orphans)
    _refuse(problems, dropped)
    assert block is not None  # no problems: it was read
    problem = api.prepare(_block_with_options(args, block))
    block = problem.block
    if block.settings.quality.variance_components:
        from ads40tri.quality import variance_components as vce

        vce.validate_groups(problem, block.settings.quality.vce_groups)
    say(f"adjusting {args.block}: {len(block.observations)} image observations, {block.n_points} points")

    def progress(i: int, cost: float, lam: float) -> None:
        say(f"  iteration {i}: cost {cost:.6g}, damping {lam:.1e}")

    with one_blas_thread(problem.n_fixes < SMALL_FIXES):  # (a small block's matrices: the second thread only waits)
        results = api.adjust(problem, progress=progress, stage=say)
        say(f"writing {out} ...")
        results.write(out, force=args.force, orientation_step=args.orientation_step, large_tables=args.large_tables)
        summary = results.summary()
    summary["results"] = str(out)
    from ads40tri.report.console import summary_text

    say(summary_text(summary))
    for w in summary["warnings"]:
        say(f"ads40tri: warning: {w['message']}")
    if args.strict and summary["warnings"]:
        summary["exit_code"] = STRICT_EXIT
    return summary


def _refuse(problems: list, dropped: list[str]) -> None:
    """Say what --drop-orphans removed; with a problem that stops the adjustment, print every problem, one line
    each, and fail (a lone suspicion is left to the adjustment's warnings)."""
    from ads40tri.model.checks import blocking

    if dropped:
        say(f"dropped {len(dropped)} points with fewer than two rays: {', '.join(dropped)}")
    if blocking(problems) and len(problems) == 1:
        raise problems[0]
    if blocking(problems):
        for p in problems:
            say(f"ads40tri: problem: {p}")
        raise InputError(f"{len(problems)} problems in the block (listed above)", problems[0].path)


def cmd_check(args: argparse.Namespace) -> dict:
    from ads40tri import api
    from ads40tri.model.checks import problem_record

    _, problems, dropped = api.check(args.block, args.drop_orphans, args.write)
    for p in problems:
        say(f"{p}")
    say(f"{len(problems)} problem{'s' if len(problems) != 1 else ''} in {args.block}"
        + (f"; dropped {len(dropped)} points: {', '.join(dropped)}" if dropped else ""))
    return {"block": str(args.block), "problems": [problem_record(p) for p in problems], "dropped": dropped,
            "written": str(args.write) if args.write and not problems else None, "exit_code": 2 if problems else 0}


def cmd_evaluate(args: argparse.Namespace) -> dict:
    from ads40tri.simulation.truth import evaluate_results

    ev = evaluate_results(args.results, args.truth)
    for kind, e in ev["points"].items():
        g = e["rmse_gsd"]
        say(f"{kind:>10} points ({e['count']}): RMSE {g[0]:.2f} / {g[1]:.2f} / {g[2]:.2f} GSD (x / y / z)")
    for key, e in ev.get("calibration", {}).items():
        if key == "additional_parameters":
            if e["count"]:
                say(f"additional parameters ({e['count']}): largest |error/sigma| {e['max_abs_error_over_sigma']:.2f}")
            continue
        say(f"{key}: error/sigma " + ", ".join(f"{v:+.2f}" for v in e["error_over_sigma"]))
    c = ev["consistency"].get("check_points")
    if c:
        lo, hi = c["band_95"]
        say(f"check points: NEES {c['nees']:.1f} for {c['dof']} dof ({'joint' if c['joint'] else 'per axis'}), "
            f"95% band {lo:.1f}..{hi:.1f} ({'inside' if c['inside_band'] else 'OUTSIDE'})")
    for key, z in ev["consistency"].get("calibration", {}).items():
        if z["count"]:
            say(f"z-scores {key} ({z['count']}): mean z^2 {z['mean_z2']:.2f}, max |z| {z['max_abs_z']:.2f}")
    for name, e in ev["orientation"].items():
        say(f"orientation {name}: position RMS {', '.join(f'{v:.3f}' for v in e['position_rms_m'])} m, "
            f"attitude RMS {', '.join(f'{v:.5f}' for v in e['attitude_rms_deg'])} deg")
    return ev


def cmd_report(args: argparse.Namespace) -> dict:
    from ads40tri.report.document import write_report

    for path in (written := write_report(args.results, progress=lambda message: say(f"report: {message}"))):
        say(f"wrote {path}")
    return {"written": [str(p) for p in written]}


def cmd_demo(args: argparse.Namespace) -> dict:
    out = Path(args.out)
    _check_output(out, args.force, DEMO_MARKER)
    out.mkdir(parents=True, exist_ok=True)
    from ads40tri.cli.parser import build_parser

    cmd_simulate(build_parser().parse_args(["simulate", str(out / "block"), "--preset", "demo", "--seed", str(args.seed),
                                            "--force"]))
    adj = build_parser().parse_args(["adjust", str(out / "block"), "-o", str(out / "results"), "--force"])
    summary = cmd_adjust(adj)
    summary["evaluation"] = cmd_evaluate(argparse.Namespace(results=out / "results", truth=out / "block" / "truth"))
    return summary


def cmd_sweep(args: argparse.Namespace) -> dict:
    from ads40tri.studies.sweep import run_sweep_file
    from ads40tri.studies.sweep_config import EXAMPLE

    if args.example:
        print(EXAMPLE, end="")
        return {"example": True}
    if args.config is None:
        raise SettingsError("sweep needs a CONFIG file (ads40tri sweep --example prints one)")
    if args.workers is not None and args.workers < 1:
        raise SettingsError(f"--workers must be at least 1, got {args.workers}")
    try:
        summary = run_sweep_file(args.config, args.output, args.workers, args.scheduler,
                                 False if args.no_plot else None, progress=True)
    except KeyboardInterrupt:
        say("\ninterrupted: the finished tasks are in the CSV; run the same command again to resume")
        raise SystemExit(130) from None
    say(f"{summary['computed']} computed, {summary['skipped']} already in {summary['csv']} "
        f"({summary['not_converged']} not converged, {summary['singular']} singular, {summary['errors']} failed)")
    return summary




__all__ = ["DEMO_MARKER", "STRICT_EXIT", "cmd_adjust", "cmd_check", "cmd_demo", "cmd_evaluate", "cmd_export", "cmd_import",
           "cmd_report", "cmd_simulate", "cmd_sweep", "say"]
