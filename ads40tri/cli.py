"""Command line: ``ads40tri simulate | check | adjust | evaluate | report | demo | sweep``.

Thin shims over :mod:`ads40tri.api`. ``--json`` prints one JSON object to
stdout; human messages go to stderr. Errors in the input print one line
``ads40tri: error: ...`` and exit with code 2. ``docs/command-line.md``
describes every command and option.

Importing this module stays cheap: the stages (:mod:`ads40tri.api` and what
it pulls in: GTSAM, scipy, pyproj, matplotlib) are imported by the command
that runs them, not here.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ads40tri.errors import Ads40Error, InputError, SettingsError
from ads40tri.settings import FixSpacing, QualitySettings

if TYPE_CHECKING:
    from ads40tri.model.block import Block
    from ads40tri.simulation.settings import SimulationSettings

DEMO_MARKER = "block/truth/calibration.json"  # a demo folder holds the simulated block
STRICT_EXIT = 3  # adjust --strict: the results were written, but with warnings


def _say(msg: str) -> None:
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
    _say(f"simulating preset {args.preset!r}, seed {settings.seed}{' (ideal)' if settings.ideal else ''} ...")
    block, truth = api.simulate_to_folder(args.out, settings, args.force)
    info = {"block": str(args.out), "strips": len(block.strips), "points": block.n_points,
            "image_observations": len(block.observations), "gsd_m": truth.gsd_m,
            "seconds": time.perf_counter() - t0}
    if block.frame is not None:
        info.update(crs=block.frame.settings.crs, crs_name=block.frame.crs.name, origin_lat_lon_h=list(block.frame.origin))
        _say(f"on the earth in {block.frame.label}, local frame origin at latitude {block.frame.origin[0]:.6f}, "
             f"longitude {block.frame.origin[1]:.6f} degrees")
    _say(f"wrote {args.out}: {info['strips']} strips, {info['points']} points, "
         f"{info['image_observations']} image observations")
    return info


def cmd_import(args: argparse.Namespace) -> dict:
    from ads40tri.io.dimap_block import IMPORT_FILE, import_dimap

    out = Path(args.out)
    _check_output(out, args.force, IMPORT_FILE)  # refused before any work (every import writes import.json)
    if args.format != "dimap":
        from ads40tri.io.csm_block import import_csm
        from ads40tri.io.isis_block import import_isis
        made = import_csm(args.isds, out, args.step, args.force) if args.format == "csm" else \
            import_isis(args.network, args.images, out, args.step, args.force, args.hold_heights)
        _say("\n".join(made.lines()))
        return made.summary()
    info = import_dimap(args.product, out, args.crs, args.step, args.force, args.heights or "").summary()
    _say(f"read {args.product}: {info['platform'] or 'a product'} ({info['layout']}), {info['rows']} rows x "
         f"{info['cols']} columns from UTC {info['start_s']:.6f} s of {info['epoch_utc'][:10]}, "
         f"{info['ephemeris_points']} ephemeris points, {info['attitude_samples']} attitude samples")
    _say(f"wrote {out}: strip {info['strip']} in {info['crs']} ({info['crs_name']}), trajectory in ECEF with "
         f"{info['trajectory_samples']} samples, no measurements yet (add image_points.csv and control_points.csv)")
    return info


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


def _block_with_options(args: argparse.Namespace) -> Block:
    from ads40tri import api

    block = api.load_block(args.block)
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
    from ads40tri.quality import variance_components as vce
    from ads40tri.report.results import RESULTS_MARKER

    out = Path(args.output) if args.output else _default_output(args.block)
    api.check_results_target(args.block, out)
    _check_output(out, args.force, RESULTS_MARKER)
    block, problems, dropped = api.check(_block_with_options(args), args.drop_orphans)
    _refuse(problems, dropped)
    assert block is not None  # no problems: it was read
    problem = api.prepare(block)
    block = problem.block
    if block.settings.quality.variance_components:
        vce.validate_groups(problem, block.settings.quality.vce_groups)
    _say(f"adjusting {args.block}: {len(block.observations)} image observations, {block.n_points} points")

    def progress(i: int, cost: float, lam: float) -> None:
        _say(f"  iteration {i}: cost {cost:.6g}, damping {lam:.1e}")

    results = api.adjust(problem, progress=progress, stage=_say)
    _say(f"writing {out} ...")
    results.write(out, force=args.force, orientation_step=args.orientation_step, large_tables=args.large_tables)
    summary = results.summary()
    summary["results"] = str(out)
    from ads40tri.report.console import summary_text

    _say(summary_text(summary))
    for w in summary["warnings"]:
        _say(f"ads40tri: warning: {w['message']}")
    if args.strict and summary["warnings"]:
        summary["exit_code"] = STRICT_EXIT
    return summary


def _refuse(problems: list, dropped: list[str]) -> None:
    """Say what --drop-orphans removed; with a problem that stops the adjustment, print every problem, one line
    each, and fail (a lone suspicion is left to the adjustment's warnings)."""
    from ads40tri.model.checks import blocking

    if dropped:
        _say(f"dropped {len(dropped)} points with fewer than two rays: {', '.join(dropped)}")
    if blocking(problems) and len(problems) == 1:
        raise problems[0]
    if blocking(problems):
        for p in problems:
            _say(f"ads40tri: problem: {p}")
        raise InputError(f"{len(problems)} problems in the block (listed above)", problems[0].path)


def cmd_check(args: argparse.Namespace) -> dict:
    from ads40tri import api
    from ads40tri.model.checks import problem_record

    _, problems, dropped = api.check(args.block, args.drop_orphans, args.write)
    for p in problems:
        _say(f"{p}")
    _say(f"{len(problems)} problem{'s' if len(problems) != 1 else ''} in {args.block}"
         + (f"; dropped {len(dropped)} points: {', '.join(dropped)}" if dropped else ""))
    return {"block": str(args.block), "problems": [problem_record(p) for p in problems], "dropped": dropped,
            "written": str(args.write) if args.write and not problems else None, "exit_code": 2 if problems else 0}


def cmd_evaluate(args: argparse.Namespace) -> dict:
    from ads40tri.simulation.truth import evaluate_results

    ev = evaluate_results(args.results, args.truth)
    for kind, e in ev["points"].items():
        g = e["rmse_gsd"]
        _say(f"{kind:>10} points ({e['count']}): RMSE {g[0]:.2f} / {g[1]:.2f} / {g[2]:.2f} GSD (x / y / z)")
    for key, e in ev.get("calibration", {}).items():
        if key == "additional_parameters":
            if e["count"]:
                _say(f"additional parameters ({e['count']}): largest |error/sigma| {e['max_abs_error_over_sigma']:.2f}")
            continue
        _say(f"{key}: error/sigma " + ", ".join(f"{v:+.2f}" for v in e["error_over_sigma"]))
    for name, e in ev["orientation"].items():
        _say(f"orientation {name}: position RMS {', '.join(f'{v:.3f}' for v in e['position_rms_m'])} m, "
             f"attitude RMS {', '.join(f'{v:.5f}' for v in e['attitude_rms_deg'])} deg")
    return ev


def cmd_report(args: argparse.Namespace) -> dict:
    from ads40tri.report.document import write_report

    for path in (written := write_report(args.results, progress=_say)):
        _say(f"wrote {path}")
    return {"written": [str(p) for p in written]}


def cmd_demo(args: argparse.Namespace) -> dict:
    out = Path(args.out)
    _check_output(out, args.force, DEMO_MARKER)
    out.mkdir(parents=True, exist_ok=True)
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
        _say("\ninterrupted: the finished tasks are in the CSV; run the same command again to resume")
        raise SystemExit(130) from None
    _say(f"{summary['computed']} computed, {summary['skipped']} already in {summary['csv']} "
         f"({summary['not_converged']} not converged, {summary['singular']} singular, {summary['errors']} failed)")
    return summary


def _version() -> str:
    from ads40tri import __version__

    return __version__


def _positive_int(text: str) -> int:
    """An argparse type: a whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    from ads40tri.model.selfcal import PARAMETER_NAMES
    from ads40tri.settings import GPS_IMU_ERROR_MODELS, HEIGHT_CHOICES, ROBUST_CHOICES, STRIP_GPS_MODELS
    from ads40tri.simulation.settings import PRESETS

    p = argparse.ArgumentParser(
        prog="ads40tri", description="Bundle adjustment of three-line pushbroom (ADS40-class) imagery with "
        "orientation fixes. Errors in the input print one line 'ads40tri: error: ...' and exit with code 2.",
        epilog="Run 'ads40tri COMMAND --help' for the options of a command; docs/command-line.md describes them all.")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}",
                   help="print the version of ads40tri and exit")
    json_help = ("print one JSON object to stdout (what the command made: counts, summary, files written); "
                 "progress and messages still go to stderr")
    p.add_argument("--json", action="store_true", help=json_help)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=json_help)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("simulate", parents=[common], help="simulate a block folder with its truth/",
                       description="Simulate a block of three-line pushbroom imagery with known truth and write it, "
                       "with its truth/ folder, to a new block folder.")
    s.add_argument("out", type=Path, help="the block folder to write (must not exist, or give --force)")
    s.add_argument("--preset", choices=PRESETS, default="demo",
                   help="size of the block: demo (3 strips of 4 km), small (2 of 3 km), large (8 of 12 km, "
                   "about 1e5 image observations), huge (10 of 20 km, about 1e6); default: demo")
    s.add_argument("--seed", type=int, default=1, metavar="N",
                   help="random seed (whole number) of the geometry and the errors; the same seed gives the "
                   "same block; default: 1")
    s.add_argument("--ideal", action="store_true",
                   help="plant only errors the stochastic model describes exactly: GPS/IMU errors white at the "
                   "fixes and linear in between (default: slowly varying GPS/IMU errors)")
    s.add_argument("--image-sigma-px", type=float, metavar="SIGMA",
                   help="image noise sigma, pixels, > 0 (default: the preset's, 0.25)")
    s.add_argument("--strips", type=int, metavar="N", help="number of strips, at least 1 (default: the preset's)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="set any field of SimulationSettings, the VALUE as JSON (e.g. side_overlap=0.6, "
                   "gps_sigma_m=[0.1,0.1,0.15], image_blunder_fraction=0.02); repeatable")
    s.add_argument("--crs", metavar="EPSG:CODE",
                   help="simulate the block on the real earth in this mapping CRS (EPSG:CODE or WKT) with "
                   "ellipsoidal heights: a 3D CRS, or a 2D one with --heights (default: a flat local frame)")
    s.add_argument("--heights", choices=HEIGHT_CHOICES,
                   help="heights added to a 2D --crs: " + ", ".join(HEIGHT_CHOICES) + " (heights above the "
                   "ellipsoid of the CRS's datum); only with --crs")
    s.add_argument("--datum-error", action="store_true",
                   help="plant a similarity (shift, rotation, scale) between the GPS frame and the ground frame")
    s.add_argument("--strip-gps-error", metavar="shift|shift+drift",
                   help="plant a GPS shift (shift) or a shift and a drift (shift+drift) per strip")
    s.add_argument("--camera-error", action="store_true",
                   help="make the observations with a true camera that differs from the nominal one the block "
                   "carries (all self-calibration parameters set)")
    s.add_argument("--force", action="store_true",
                   help="replace an existing folder, but only one that ads40tri simulated (it holds "
                   "truth/calibration.json)")
    s.set_defaults(func=cmd_simulate)

    a = sub.add_parser("adjust", parents=[common], help="adjust a block folder into a results folder",
                       description="Adjust a block folder (blunder detection, covariances, quality figures) and "
                       "write a results folder. The options override the settings in the block's block.json.")
    a.add_argument("block", help="the block folder (holds block.json)")
    a.add_argument("-o", "--output", metavar="RESULTS",
                   help="the results folder to write (default: BLOCK_results beside the block folder)")
    a.add_argument("--force", action="store_true",
                   help="replace an existing results folder, but only one that ads40tri wrote (it holds "
                   "summary.json)")
    a.add_argument("--no-gps", action="store_true", help="leave out the GPS observations (and the lever arm)")
    a.add_argument("--no-imu", action="store_true", help="leave out the IMU observations (and the misalignment)")
    a.add_argument("--self-calibration", metavar="NAMES|all|none",
                   help="camera parameters to estimate, comma-separated names of " + ", ".join(PARAMETER_NAMES)
                   + "; all (every one but focal_per_line) or none (default: the block file's switches)")
    datum = a.add_mutually_exclusive_group()
    datum.add_argument("--datum", action="store_true",
                       help="estimate a datum transformation (similarity) from the ground to the GPS frame (eq. 18)")
    datum.add_argument("--no-datum", action="store_true", help="no datum transformation, whatever the block file says")
    a.add_argument("--strip-gps", metavar="|".join(STRIP_GPS_MODELS),
                   help="estimate per strip a GPS shift (shift), a shift and a drift (shift+drift), or neither "
                   "(none); only with GPS on (default: the block file's switches)")
    a.add_argument("--gps-imu-errors", metavar="|".join(GPS_IMU_ERROR_MODELS), help="GPS/IMU errors at the fixes "
                   "independent (white) or Gauss-Markov processes per strip and axis with the block file's correlation "
                   "times (gauss-markov) (default: the block file's gps_imu_errors.model, white if it sets none)")
    a.add_argument("--fix-spacing", metavar="auto|<seconds>s|<metres>m",
                   help="spacing of the orientation fixes: auto (the short base), <seconds>s (e.g. 6s) or "
                   "<metres>m along the flight (e.g. 400m); auto and metres are capped by the gyro stability "
                   "(8 s by default) (default: the block file's fix_spacing)")
    a.add_argument("--max-iterations", type=int, metavar="N",
                   help="Levenberg-Marquardt iterations at most, a whole number >= 0 (default: the block file's "
                   "adjustment.max_iterations, 30 if it sets none)")
    a.add_argument("--no-covariances", action="store_true",
                   help="do not compute the marginal covariances (no sigmas, error ellipses or calibration "
                   "correlations; faster)")
    a.add_argument("--unscaled-covariances", action="store_true",
                   help="do not scale the covariances by sigma0^2 (a priori covariances)")
    a.add_argument("--orientation-step", type=_positive_int, default=1, metavar="N",
                   help="write the orientation of every N-th Level 0 line to orientation_<strip>.csv, "
                   "a whole number >= 1 (default: 1, every line)")
    a.add_argument("--large-tables", choices=("csv", "npz"), default="csv", help="orientation_<strip> and residuals "
                   "as csv or npz (NumPy's binary form, unrounded; report and evaluate read either) (default: csv)")
    a.add_argument("--no-blunder-detection", action="store_true",
                   help="plain least squares: no robust pass, no data snooping, nothing flagged")
    a.add_argument("--robust-loss", choices=ROBUST_CHOICES,
                   help="M-estimator of the robust pass before data snooping; none skips the robust pass "
                   "(default: the block file's quality.robust_loss, cauchy if it sets none)")
    a.add_argument("--robust-threshold", type=float, metavar="K",
                   help="threshold of the robust loss, in a priori sigmas, > 0 (default: 2.5 for huber and "
                   "cauchy, 4.685 for tukey, 2.985 for welsch)")
    a.add_argument("--alpha", type=float, metavar="A",
                   help="size of the two-sided w-test of data snooping, between 0 and 1 (default: 0.001, "
                   "critical value 3.29)")
    a.add_argument("--alpha-family", type=float, metavar="A",
                   help="family-wise size of data snooping, between 0 and 1: the critical value of A / n for the "
                   "n observation rows tested (Bonferroni), so that a blunder-free block of any size has A false "
                   "alarms expected; replaces --alpha (default: the block file's quality.alpha_family, none)")
    a.add_argument("--drop-orphans", action="store_true",
                   help="remove points left with fewer than two rays before adjusting, and say which")
    a.add_argument("--strict", action="store_true",
                   help="exit with code 3 if the adjustment warns (the results are written all the same)")
    a.add_argument("--power", type=float, metavar="P",
                   help="power of the test for the minimal detectable blunder, between 0 and 1 (default: 0.8)")
    a.add_argument("--reliability-area", metavar="XMIN,YMIN,XMAX,YMAX",
                   help="customized external reliability of the points inside this rectangle, world frame, "
                   "metres, with XMIN < XMAX and YMIN < YMAX")
    a.add_argument("--vce", action="store_true",
                   help="estimate variance components of the default groups (each CCD line, gps, imu, control)")
    a.add_argument("--vce-groups", metavar="G,G,...",
                   help="estimate variance components of these groups, comma-separated, not overlapping: image, "
                   "image:<line>, image@<strip>, image:<line>@<strip>, gps, gps@<strip>, imu, imu@<strip>, "
                   "control (e.g. image:N,gps,imu); implies --vce")
    a.set_defaults(func=cmd_adjust)

    c = sub.add_parser("check", parents=[common], help="read and validate a block; list every problem",
                       description="Read and validate a whole block and list every problem at once, one line each "
                       "(file, row, what is wrong, what was expected); exit code 2 if there is any. adjust runs the "
                       "same checks first.")
    c.add_argument("block", help="the block folder (holds block.json)")
    c.add_argument("--drop-orphans", action="store_true",
                   help="remove points left with fewer than two rays (and their control entries) and say which")
    c.add_argument("--write", metavar="FOLDER", help="write the checked block (after --drop-orphans) to this new folder")
    c.set_defaults(func=cmd_check)

    im = sub.add_parser("import", help="make a block folder from a sensor product",
                        description="Make a block folder from a product's own sensor model, without measurements.")
    formats = im.add_subparsers(dest="format", required=True, metavar="FORMAT")
    target = argparse.ArgumentParser(add_help=False, parents=[common])
    target.add_argument("-o", "--out", type=Path, required=True, help="the block folder to write (must not exist)")
    target.add_argument("--force", action="store_true", help="replace a folder that an import wrote (import.json)")
    dm = formats.add_parser("dimap", parents=[target], help="a Pleiades DIMAP product (PHRDIMAP_*.XML)",
                            description="One strip in ECEF with the product's ephemeris, attitude and line dating, a "
                            "per-pixel look table from its look angles; rows and columns as the product counts them.")
    dm.add_argument("product", type=Path, help="the product's metadata file (PHRDIMAP_*.XML)")
    dm.add_argument("--crs", default="EPSG:4979", metavar="EPSG:CODE",
                    help="the block's mapping CRS, for control points and results (default: EPSG:4979, WGS 84 "
                    "latitude, longitude, ellipsoidal height; EPSG:4978 for ECEF)")
    dm.add_argument("--heights", choices=HEIGHT_CHOICES,
                    help="heights added to a 2D --crs (a projected CRS such as UTM): " + ", ".join(HEIGHT_CHOICES)
                    + " (heights above the ellipsoid of the CRS's datum)")
    dm.add_argument("--step", type=float, default=0.05, metavar="SECONDS",
                    help="trajectory sample step, 0.001 .. 0.25 s (default: 0.05)")
    planetary = argparse.ArgumentParser(add_help=False, parents=[target])
    planetary.add_argument("--step", type=float, default=0.01, metavar="SECONDS",
                           help="trajectory sample step, 0.0005 .. 0.1 s (default: 0.01)")
    what = "each image a strip with its own camera and a body-fixed projection-centre trajectory"
    cs = formats.add_parser("csm", parents=[planetary], help="CSM line-scan ISDs", description=f"CSM ISDs: {what}.")
    cs.add_argument("isds", nargs="+", metavar="ISD", help="the images' ISDs (JSON)")
    ns = formats.add_parser("isis", parents=[planetary], help="an ISIS control network and its images' ISDs",
                            description=f"An ISIS control network and its images: {what}; measures as rows and "
                            "columns counted from 1, Fixed and Constrained points as control, Free as tie points.")
    ns.add_argument("network", type=Path, help="the control network (PVL or binary)")
    ns.add_argument("--images", nargs="+", required=True, metavar="ISD_OR_LABEL", help="ISDs, labels or SERIAL=ISD")
    ns.add_argument("--hold-heights", type=float, metavar="SIGMA_M", help="hold free points' heights (jigsaw's radius=no)")
    for fmt in (dm, cs, ns):
        fmt.set_defaults(func=cmd_import)

    r = sub.add_parser("report", parents=[common], help="write report.html and report.txt into a results folder",
                       description="Write report.html and report.txt into a results folder, from its files alone; "
                       "existing report files are replaced.")
    r.add_argument("results", type=Path, help="the results folder (written by 'ads40tri adjust')")
    r.set_defaults(func=cmd_report)

    e = sub.add_parser("evaluate", parents=[common], help="compare results with the simulated truth",
                       description="Compare a results folder with the truth of a simulated block: point errors in "
                       "metres and GSD, calibration errors against their sigmas, per-line orientation errors.")
    e.add_argument("results", type=Path, help="the results folder (written by 'ads40tri adjust')")
    e.add_argument("truth", type=Path, help="the truth/ folder of the simulated block, or the block folder holding it")
    e.set_defaults(func=cmd_evaluate)

    d = sub.add_parser("demo", parents=[common], help="simulate the demo block, adjust it and print a summary",
                       description="Simulate the demo preset into OUT/block, adjust it into OUT/results, evaluate "
                       "it against the truth and print a summary.")
    d.add_argument("out", nargs="?", default="ads40tri-demo",
                   help="the folder to write the block and the results into (default: ads40tri-demo)")
    d.add_argument("--seed", type=int, default=1, metavar="N",
                   help="random seed (whole number) of the simulated block; default: 1")
    d.add_argument("--force", action="store_true",
                   help="replace an existing output folder, but only one 'ads40tri demo' wrote (it holds "
                   "block/truth/calibration.json)")
    d.set_defaults(func=cmd_demo)

    w = sub.add_parser("sweep", parents=[common], help="run a grid of simulated adjustments into a CSV",
                       description="Run a sweep: a grid of simulated blocks (fix spacing, tie pattern, GPS/IMU, "
                       "image noise, control, flight), each over several seeds, adjusted into one tidy CSV and a "
                       "plot. A restart skips the rows already in the CSV.")
    w.add_argument("config", nargs="?",
                   help="the sweep config: JSON with # comment lines, or TOML on Python 3.11+ "
                   "('ads40tri sweep --example' prints one)")
    w.add_argument("--example", action="store_true", help="print a commented example config to stdout and exit")
    w.add_argument("-o", "--output", metavar="CSV",
                   help="the CSV file to write, relative to the current folder (default: the config's output, "
                   "relative to the config file)")
    w.add_argument("--workers", type=int, metavar="N",
                   help="processes in parallel, at least 1 (1: in this process; default: the config's workers)")
    w.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask distributed scheduler instead of local processes, e.g. "
                   "tcp://host:8786 (needs the dask extra: pip install 'ads40tri[dask]')")
    w.add_argument("--no-plot", action="store_true", help="do not write the plot (<output stem>.png)")
    w.set_defaults(func=cmd_sweep)
    return p


def _fail(message: str) -> int:
    """Print ``ads40tri: error: message`` as one line to stderr; the exit code 2."""
    print(f"ads40tri: error: {' '.join(message.splitlines())}", file=sys.stderr, flush=True)
    return 2


def _show_note(message: Warning | str, category: type[Warning], filename: str, lineno: int,
               file: object = None, line: str | None = None) -> None:
    """The package's warnings as one line on stderr (``ads40tri: note: ...``), without Python's source line."""
    _say(f"ads40tri: note: {message}")


def main(argv: list[str] | None = None) -> int:
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_note
            result = args.func(args)
    except Ads40Error as exc:
        return _fail(str(exc))
    except OSError as exc:  # e.g. a results folder that cannot be written
        where = f"{exc.filename}: " if exc.filename else ""
        return _fail(f"{where}{exc.strerror or exc}")
    code = result.pop("exit_code", 0) if isinstance(result, dict) else 0
    if args.json:
        from ads40tri.report.results import strict_json

        print(json.dumps(strict_json(result), default=str, allow_nan=False))
    return code


__all__ = ["build_parser", "cmd_adjust", "cmd_check", "cmd_demo", "cmd_evaluate", "cmd_import", "cmd_report",
           "cmd_simulate", "cmd_sweep", "main"]


if __name__ == "__main__":
    sys.exit(main())
