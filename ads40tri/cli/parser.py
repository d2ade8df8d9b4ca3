"""The command line's arguments: one sub-parser per command, each bound to its function in
:mod:`ads40tri.cli.commands`."""

from __future__ import annotations

import argparse
from pathlib import Path

from ads40tri.cli.commands import (
    cmd_adjust,
    cmd_check,
    cmd_demo,
    cmd_evaluate,
    cmd_export,
    cmd_import,
    cmd_report,
    cmd_simulate,
    cmd_sweep,
)


def _version() -> str:
    from ads40tri import __version__

    return __version__


def positive_int(text: str) -> int:
    """An argparse type: a whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return value


COMMANDS = {  # command -> its one-line help (the list of 'ads40tri --help')
    "simulate": "simulate a block folder with its truth/",
    "adjust": "adjust a block folder into a results folder",
    "check": "read and validate a block; list every problem",
    "import": "make a block folder from a sensor product",
    "export": "write a results folder in other tools' formats",
    "report": "write report.html and report.txt into a results folder",
    "evaluate": "compare results with the simulated truth",
    "demo": "simulate the demo block, adjust it and print a summary",
    "sweep": "run a grid of simulated adjustments into a CSV",
}


def _simulate_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The arguments of ``ads40tri simulate``."""
    from ads40tri.settings import HEIGHT_CHOICES
    from ads40tri.simulation.settings import PRESETS

    s = sub.add_parser("simulate", parents=[common], help=COMMANDS["simulate"],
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


def _adjust_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The arguments of ``ads40tri adjust``."""
    from ads40tri.model.selfcal import PARAMETER_NAMES
    from ads40tri.settings import GPS_IMU_ERROR_MODELS, ROBUST_CHOICES, STRIP_GPS_MODELS

    a = sub.add_parser("adjust", parents=[common], help=COMMANDS["adjust"],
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
    a.add_argument("--estimate-tau", action="store_true", help="with gauss-markov: estimate the sigma factor and the "
                   "correlation time of the GPS and of the IMU errors (restricted maximum likelihood) before adjusting")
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
    a.add_argument("--orientation-step", type=positive_int, default=1, metavar="N",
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
                   help="a per-row size of the two-sided w-test of data snooping instead of the family-wise one, "
                   "between 0 and 1 (0.001: critical value 3.29)")
    a.add_argument("--alpha-family", type=float, metavar="A",
                   help="family-wise size of data snooping, between 0 and 1: the critical value of A / n for the "
                   "n observation rows tested (Bonferroni), so that a blunder-free block of any size has A false "
                   "alarms expected (default: the block file's quality.alpha_family, 0.05)")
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


def _check_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The arguments of ``ads40tri check``."""
    c = sub.add_parser("check", parents=[common], help=COMMANDS["check"],
                       description="Read and validate a whole block and list every problem at once, one line each "
                       "(file, row, what is wrong, what was expected); exit code 2 if there is any. adjust runs the "
                       "same checks first.")
    c.add_argument("block", help="the block folder (holds block.json)")
    c.add_argument("--drop-orphans", action="store_true",
                   help="remove points left with fewer than two rays (and their control entries) and say which")
    c.add_argument("--write", metavar="FOLDER", help="write the checked block (after --drop-orphans) to this new folder")
    c.set_defaults(func=cmd_check)


def _import_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The arguments of ``ads40tri import``."""
    from ads40tri.settings import HEIGHT_CHOICES

    im = sub.add_parser("import", help=COMMANDS["import"],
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
    planetary.add_argument("--as-written", action="store_true",
                           help="use the ISDs as written: no camera-model corrections of ISDs of an older form (LRO "
                           "NAC: the 1024-line preroll, the 0.45%% line-time correction, the detector centre)")
    planetary.add_argument("--separate-images", action="store_true",
                           help="a strip per image, also for images taken together (LRO NAC-L and NAC-R of one "
                           "observation), which are otherwise one strip with a camera of a line per image")
    what = ("each image a strip with its own camera and a body-fixed projection-centre trajectory, images taken "
            "together (LRO NAC-L and NAC-R) one strip with a line per image")
    cs = formats.add_parser("csm", parents=[planetary], help="CSM line-scan ISDs", description=f"CSM ISDs: {what}.")
    cs.add_argument("isds", nargs="+", metavar="ISD", help="the images' ISDs (JSON)")
    ns = formats.add_parser("isis", parents=[planetary], help="an ISIS control network and its images' ISDs",
                            description=f"An ISIS control network and its images: {what}; measures as rows and "
                            "columns counted from 1, Fixed and Constrained points as control, Free as tie points.")
    ns.add_argument("network", type=Path, help="the control network (PVL or binary)")
    ns.add_argument("--images", nargs="+", required=True, metavar="ISD_OR_LABEL", help="ISDs, labels or SERIAL=ISD")
    ns.add_argument("--hold-heights", type=float, metavar="SIGMA_M",
                    help="hold free points' heights (jigsaw's radius=no) at their a priori heights with this sigma, m: "
                    "the network's, else where their rays meet less the height bias the control points' rays show")
    ns.add_argument("--heights-where-rays-meet", action="store_true",
                    help="with --hold-heights: hold them where the rays meet, without the control points' bias")
    ns.add_argument("--lidar", type=Path, metavar="LIDAR_JSON",
                    help="ISIS lidar data (lidarData.json): add its points, measured in the images")
    ns.add_argument("--lidar-as", choices=("check", "control"), default="check",
                    help="the lidar points as check points (coordinates compared, not used) or as control (their "
                    "coordinates with their aprioriMatrix sigmas) (default: check)")
    for fmt in (dm, cs, ns):
        fmt.set_defaults(func=cmd_import)


def _export_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The arguments of ``ads40tri export``."""
    ex = sub.add_parser("export", help=COMMANDS["export"],
                        description="Write the results of an imported block in other tools' formats, into a new "
                        "folder, completely or not at all.")
    exports = ex.add_subparsers(dest="format", required=True, metavar="FORMAT")
    out = argparse.ArgumentParser(add_help=False, parents=[common])
    out.add_argument("results", type=Path, help="the results folder (written by 'ads40tri adjust')")
    out.add_argument("-o", "--out", type=Path, required=True, help="the folder to write (must not exist)")
    out.add_argument("--force", action="store_true", help="replace a folder that an export wrote (export.json)")
    xi = exports.add_parser("isd", parents=[out], help="CSM ISDs of the adjusted images",
                            description="Per image, the CSM line-scan ISD it was imported from with the adjusted "
                            "orientation: positions and quaternions resampled every --step seconds, in J2000 with the "
                            "ISD's own body rotation; the camera and the rest kept, but for the line times and "
                            "detector centre that the import corrected, written as the block holds them. "
                            "Each ISD is read back and held "
                            "against the adjusted orientation (refused beyond 0.01 px).")
    xi.add_argument("--step", type=float, default=0.01, metavar="SECONDS",
                    help="time between the written samples, 0.0001 .. 1 s (default: 0.01)")
    exports.add_parser("isis-csv", parents=[out], help="jigsaw's bundleout_points.csv and residuals.csv",
                       description="The adjusted points (latitude, longitude, radius, corrections, X, Y, Z; no sigmas) "
                       "and the measures' residuals in the columns and units of ISIS jigsaw's CSV files.")
    ex.set_defaults(func=cmd_export)


def _report_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The arguments of ``ads40tri report``."""
    r = sub.add_parser("report", parents=[common], help=COMMANDS["report"],
                       description="Write report.html and report.txt into a results folder, from its files alone; "
                       "existing report files are replaced.")
    r.add_argument("results", type=Path, help="the results folder (written by 'ads40tri adjust')")
    r.set_defaults(func=cmd_report)


def _evaluate_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The arguments of ``ads40tri evaluate``."""
    e = sub.add_parser("evaluate", parents=[common], help=COMMANDS["evaluate"],
                       description="Compare a results folder with the truth of a simulated block: point errors in "
                       "metres and GSD, calibration errors against their sigmas, per-line orientation errors.")
    e.add_argument("results", type=Path, help="the results folder (written by 'ads40tri adjust')")
    e.add_argument("truth", type=Path, help="the truth/ folder of the simulated block, or the block folder holding it")
    e.set_defaults(func=cmd_evaluate)


def _demo_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The arguments of ``ads40tri demo``."""
    d = sub.add_parser("demo", parents=[common], help=COMMANDS["demo"],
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


def _sweep_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """The arguments of ``ads40tri sweep``."""
    w = sub.add_parser("sweep", parents=[common], help=COMMANDS["sweep"],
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


_ARGUMENTS = {  # command -> what adds its arguments
    "simulate": _simulate_parser,
    "adjust": _adjust_parser,
    "check": _check_parser,
    "import": _import_parser,
    "export": _export_parser,
    "report": _report_parser,
    "evaluate": _evaluate_parser,
    "demo": _demo_parser,
    "sweep": _sweep_parser,
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or with ``command`` (a name of :data:`COMMANDS`) the parser whose sub-parser
    of that command alone has its arguments: the others are listed with their help, as in ``ads40tri --help``,
    without being built (nor what their choices import)."""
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

    for name, add in _ARGUMENTS.items():
        if command is None or name == command:
            add(sub, common)
        else:
            sub.add_parser(name, help=COMMANDS[name])
    return p


def command_of(argv: list[str]) -> str | None:
    """The command that ``argv`` runs (its first word that is not an option), if it is one of :data:`COMMANDS`.

    The options before a command (``--json``, ``--version``, ``--help``) take no value.
    """
    word = next((a for a in argv if not a.startswith("-")), None)
    return word if word in COMMANDS else None


__all__ = ["COMMANDS", "build_parser", "command_of", "positive_int"]
