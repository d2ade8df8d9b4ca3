"""A results folder exported for other tools: CSM ISDs of the adjusted images (``ads40tri export isd``).

:func:`export_isd` reads a results folder of a block made by ``ads40tri import csm`` or ``import isis``
(``summary.json`` names the block folder, whose ``import.json`` names the ISD of each strip) and writes, per
strip, the ISD it came from with the adjusted orientation (:func:`ads40tri.io.csm_export.adjusted_isd`):

* **The adjusted orientation** is the results' per-line orientation (``orientation_<strip>.csv`` or ``.npz``:
  the fix model's pose of every line, or every n-th with ``adjust --orientation-step``), taken to the body-fixed
  frame and into the ISD's sensor frame (the inverse of the import's :func:`~ads40tri.io.csm_block.sensor_R_csm`),
  and resampled onto equally spaced times every ``step_s`` over the image's lines (positions by a cubic spline
  through the lines' positions, attitudes by slerp between neighbouring lines).
* **Images taken together** in one strip (``import.json``'s ``strips_of_images``: a camera of a CCD line per
  image) get an ISD each, with the strip's trajectory and each image's sensor frame turned from the first's by
  their relative orientation at the strip's middle line (as the import holds it).
* **The camera** is the ISD's. The block's camera (or the adjusted one, after self-calibration) must see what
  the ISD's sees, or what the ISD's sees with the detector centre moved across the line (an import that
  corrected it) and its sensor frame turned (per-line offsets of the focal plane, self-calibrated; to
  :data:`~ads40tri.io.csm_export.CAMERA_TOLERANCE_PX`): the moved centre and the turned pointing are written;
  anything else (e.g. a self-calibrated focal length) cannot be said in the ISD's terms and is refused.
* **The check.** Each written ISD is read back by :func:`ads40tri.io.csm_isd.parse_csm_isd` and held against
  the per-line orientation on a grid of image positions and heights (9 columns on the first and last line and
  on the lines in the middle of 9 intervals between the samples, the ISD's ``reference_height`` range and 0): a
  ray of the adjusted model at each position meets the surface, the written ISD's model (both of the reader's
  schemes, ``direct`` and ``usgscsm``) takes the point back to the image. The largest difference is reported,
  and an export above :data:`ISD_TOLERANCE_PX` is refused (a smaller step helps).

The folder (``-o``) holds one ``<ISD file name>`` per image and ``export.json`` (what was exported, from
where, the sample step and the agreement per image); it is written completely or not at all.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.geodesy import ray_meets_ellipsoid
from ads40tri.geometry.rotation import exp_so3, opk_to_matrix, slerp
from ads40tri.io.atomic import atomic_folder
from ads40tri.io.block_files import ADJUSTED_CAMERA, read_block, read_camera
from ads40tri.io.csm_block import IMPORT_FILE, SCHEME, image_name, sensor_R_csm
from ads40tri.io.csm_export import (
    CAMERA_TOLERANCE_PX,
    CAMERA_UNCHANGED_PX,
    TIMING_TOLERANCE_S,
    adjusted_isd,
    camera_fit,
    camera_misfit,
    ephemeris_times,
    timing_differs,
)
from ads40tri.io.csm_isd import CsmIsd, parse_csm_isd
from ads40tri.io.isis_block import FIXED_SIGMA_M as ISIS_FIXED_SIGMA_M
from ads40tri.io.isis_csv import points_csv, residuals_csv, spherical
from ads40tri.model.block import Block
from ads40tri.model.camera import Camera
from ads40tri.model.csm_linescan import SCHEMES
from ads40tri.report.folder_tables import BOOL, INT, NUMBER, TEXT, as_kinds, read_results_table
from ads40tri.report.results import RESULTS_MARKER, Results, adjusted_camera_file

EXPORT_MARKER = "export.json"    # a folder with this file was written by an export
DEFAULT_ISD_STEP_S = 0.01        # time between the written samples (LRO NAC pair: 0.02 s 2e-3 px, 0.05 s 0.011)
ISD_STEP_RANGE_S = (1e-4, 1.0)
ISD_TOLERANCE_PX = 0.01          # the written ISD must reproduce the adjusted orientation to this
CHECK_GRID = 9                   # image positions per axis of the check
TURN_NOISE_RAD = 1e-10           # a fitted turn of the sensor frame below this is none (1e-5 LRO NAC pixels)
ORIENTATION_COLUMNS = dict.fromkeys(("row", "time_s", "x", "y", "z", "omega_deg", "phi_deg", "kappa_deg"), NUMBER)


@dataclass(frozen=True)
class ImportedResults:
    """The results of an imported block: the results folder (or the results in memory), the block and the
    block's ``import.json``."""

    folder: Path
    block: Block
    record: dict
    results: Results | None = None


def _import_record(block_folder: Path, need_import: bool) -> dict:
    """The block folder's ``import.json`` (``{}`` if it has none and ``need_import`` is false)."""
    record_path = block_folder / IMPORT_FILE
    try:
        return dict(json.loads(record_path.read_text(encoding="utf-8")))
    except FileNotFoundError:
        if not need_import:
            return {}
        raise InputError(f"no {IMPORT_FILE}; expected a block made by 'ads40tri import csm' or 'import isis'",
                         block_folder) from None
    except (OSError, UnicodeDecodeError, TypeError, ValueError) as e:
        raise InputError(f"cannot read it: {e}", record_path) from None


def imported_results(source: Results | str | os.PathLike[str], need_import: bool = True) -> ImportedResults:
    """Read a results folder and the block (with its ``import.json``) that ``summary.json`` names; or take
    results in memory, whose block's folder (``Block.source``) holds the ``import.json``.

    Without ``need_import``, a block without ``import.json`` is read with an empty record.

    Raises
    ------
    InputError
        For a folder without ``summary.json``, a block folder that is gone or no longer the block adjusted, or a
        block not made by an import.
    """
    if isinstance(source, Results):
        block = source.problem.block
        return ImportedResults(Path(block.source), block, _import_record(Path(block.source), need_import), source)
    folder = Path(source)
    path = folder / RESULTS_MARKER
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"no {RESULTS_MARKER}; expected a results folder written by 'ads40tri adjust'", folder) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"cannot read it: {e}", path) from None
    if not isinstance(summary, dict):
        raise InputError(f"expected a JSON object (the summary of 'ads40tri adjust'), got {type(summary).__name__}",
                         path)
    block_folder = Path(str(summary.get("block", "")))
    if not (block_folder / "block.json").is_file():
        raise InputError(f"element 'block': the block folder {str(block_folder)!r} holds no block.json; expected the "
                         "block the results were adjusted from", path)
    block = read_block(block_folder)
    if (summary.get("n_points"), summary.get("n_image_observations")) != (block.n_points, len(block.observations)):
        raise InputError(f"the block folder {str(block_folder)!r} has {block.n_points} points and "
                         f"{len(block.observations)} image observations, the results {summary.get('n_points')} and "
                         f"{summary.get('n_image_observations')}; expected the block as it was adjusted", path)
    return ImportedResults(folder, block, _import_record(block_folder, need_import))


@dataclass(frozen=True)
class Image:
    """An image of an imported block: its ISD, its strip and CCD line, and its sensor frame in the strip's.

    Attributes
    ----------
    name : str
        The image's name (its file's stem, as the import names it).
    raw : dict
        The ISD's JSON object.
    isd : CsmIsd
        The ISD as read.
    strip, line : int
        Its strip and the CCD line of the strip's camera.
    package_R_csm : numpy.ndarray (3, 3)
        From the ISD's sensor frame to the strip's (the package's) sensor frame.
    """

    name: str
    raw: dict
    isd: CsmIsd
    strip: int
    line: int
    package_R_csm: np.ndarray


def _read_isd(path: str) -> tuple[dict, CsmIsd]:
    try:
        raw = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"cannot read the ISD that {IMPORT_FILE} names: {e}", path) from None
    return raw, parse_csm_isd(raw, path)


def _layout(res: ImportedResults, names: list[str]) -> list[tuple[int, int]]:
    """Per image its strip and CCD line: ``import.json``'s ``strips_of_images`` (images taken together in one strip
    with a line each), else one strip per image."""
    where = Path(res.block.source) / IMPORT_FILE
    groups = res.record.get("strips_of_images")
    if groups is None:
        if len(names) != len(res.block.strips):
            raise InputError(f"element 'images': expected one ISD per strip ({len(res.block.strips)}); this block "
                             "was not made from CSM ISDs", where)
        return [(k, 0) for k in range(len(names))]
    out = {}
    try:
        for g in groups:
            strip = list(res.block.strip_names).index(g["strip"])
            for line, image in enumerate(g["images"]):
                out[image] = (strip, line)
        return [out[n] for n in names]
    except (KeyError, TypeError, ValueError):
        raise InputError("element 'strips_of_images': expected the block's strips and every image of 'images'",
                         where) from None


def _images(res: ImportedResults) -> list[Image]:
    """The images of ``import.json``, each with its ISD, strip, line and sensor frame in the strip's.

    The first image of a strip gives the strip's sensor frame (:func:`~ads40tri.io.csm_block.sensor_R_csm`); an
    image taken together with it is turned from it by their relative orientation at the strip's middle line, as
    the import holds it.
    """
    paths = res.record.get("images")
    if not isinstance(paths, list) or not paths:
        raise InputError("element 'images': expected the ISDs of the block's images; this block was not made from "
                         "CSM ISDs", Path(res.block.source) / IMPORT_FILE)
    names = [image_name(p) for p in paths]
    layout = _layout(res, names)
    read = [_read_isd(p) for p in paths]
    first: dict[int, int] = {}
    out = []
    for k, ((raw, isd), (strip, line)) in enumerate(zip(read, layout)):
        if strip not in first:
            first[strip] = k
        ref = read[first[strip]][1]
        package_R_ref = sensor_R_csm(ref)
        if ref is isd:
            out.append(Image(names[k], raw, isd, strip, line, package_R_ref))
            continue
        st = res.block.strips[strip]
        t_ref = (st.epoch_s - ref.center_ephemeris_time_s) + st.row_to_time(st.first_row + 0.5 * ref.lines)
        t_other = t_ref + ref.center_ephemeris_time_s - isd.center_ephemeris_time_s
        ref_R_other = ref.model(SCHEME).trajectory.body_R_sensor(t_ref).T @ \
            isd.model(SCHEME).trajectory.body_R_sensor(t_other)
        out.append(Image(names[k], raw, isd, strip, line, package_R_ref @ ref_R_other))
    return out


def _camera(res: ImportedResults, strip: int) -> Camera:
    """The camera the strip's adjusted orientation belongs to: the adjusted one after self-calibration."""
    block = res.block
    name = block.camera_names[block.strips[strip].camera_index]
    if res.results is not None:
        adjusted = res.results.adjusted_cameras()
        return adjusted[name] if adjusted else block.cameras[block.strips[strip].camera_index]
    for file in (adjusted_camera_file(name), ADJUSTED_CAMERA if block.n_cameras == 1 else None):
        if file is not None and (res.folder / file).is_file():
            return read_camera({"camera": file}, res.folder, res.folder / file)
    return block.cameras[block.strips[strip].camera_index]


def line_orientation(res: ImportedResults, strip: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(rows, time_s, body-fixed positions (n, 3), body_R_sensor (n, 3, 3))`` of the results' per-line orientation,
    the package's sensor frame."""
    st, frame = res.block.strips[strip], res.block.frame
    assert frame is not None  # an imported block has its body's CRS
    if res.results is not None:
        rows, time_s, world_R, centre, _ = res.results.line_orientation(strip)
        return rows.astype(float), time_s, frame.local_to_ecef(centre), frame.local_to_ecef_rotation(world_R)
    table = read_results_table(res.folder, f"orientation_{st.name}", ORIENTATION_COLUMNS)
    if table["time_s"].size < 2 or np.any(np.diff(table["time_s"]) <= 0):
        raise InputError("expected at least two lines with increasing times", res.folder / f"orientation_{st.name}.csv")
    world_R = opk_to_matrix(np.column_stack([table["omega_deg"], table["phi_deg"], table["kappa_deg"]]))
    centre = np.column_stack([table["x"], table["y"], table["z"]])
    return table["row"], table["time_s"], frame.local_to_ecef(centre), frame.local_to_ecef_rotation(world_R)


def resample(time_s: np.ndarray, positions: np.ndarray, rotations: np.ndarray, step_s: float, epoch_et_s: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses on equally spaced times at most ``step_s`` apart from the first to the last of ``time_s``: positions
    by a cubic spline through ``positions``, rotations by slerp between the neighbouring ``rotations``. Returns
    the ephemeris times (``epoch_et_s`` + the times, as an ISD stores them), positions and rotations."""
    n = int(np.ceil((time_s[-1] - time_s[0]) / step_s - 1e-9)) + 1
    et, t = ephemeris_times(epoch_et_s, np.linspace(time_s[0], time_s[-1], max(n, 2)))
    i = np.clip(np.searchsorted(time_s, t, side="right") - 1, 0, time_s.size - 2)
    s = np.clip((t - time_s[i]) / (time_s[i + 1] - time_s[i]), 0.0, 1.0)
    return et, CubicSpline(time_s, positions, axis=0)(t), slerp(rotations[i], rotations[i + 1], s)


def _rays(camera: Camera, cols: np.ndarray, line_index: int = 0) -> np.ndarray:
    """Unit rays (n, 3) of the camera's line ``line_index`` at ``cols``, the package's sensor frame."""
    x, y = camera.col_to_focal(line_index, cols)
    d = np.stack(np.broadcast_arrays(x, y, -camera.focal_length_m), axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def check_rows(time_s: np.ndarray, sample_times_s: np.ndarray) -> np.ndarray:
    """Indices of the per-line table (times ``time_s``) to check a written ISD at: the first and the last line,
    and the lines nearest the middle of ``CHECK_GRID`` intervals between its samples (``sample_times_s``, the
    same time scale), where interpolating between the samples is worst."""
    gaps = np.unique(np.linspace(0, sample_times_s.size - 2, CHECK_GRID).round().astype(int))
    middle = 0.5 * (sample_times_s[gaps] + sample_times_s[gaps + 1])
    near = np.clip(np.searchsorted(time_s, middle), 1, time_s.size - 1)
    near -= (middle - time_s[near - 1]) < (time_s[near] - middle)
    return np.unique(np.r_[0, near, time_s.size - 1])


def agreement_px(isd: CsmIsd, camera: Camera, line_index: int, rows: np.ndarray, positions: np.ndarray,
                 body_R_sensor: np.ndarray, first_row: int, pick: np.ndarray) -> dict[str, float]:
    """Largest image distance (px) per reader scheme between the per-line orientation and the ISD ``isd``.

    Rays of the camera's line ``line_index`` on the rows ``pick`` of the table (``rows``, ``positions``,
    ``body_R_sensor``, the package's sensor frame; :func:`check_rows`) at ``CHECK_GRID`` columns, meeting the body
    at the ISD's height range and 0, projected by ``isd``'s model.
    """
    first_col = camera.lines[line_index].first_col
    cols = np.unique(np.linspace(first_col, first_col + camera.lines[line_index].pixels - 1, CHECK_GRID).round())
    k, c = (g.ravel() for g in np.meshgrid(pick, cols, indexing="ij"))
    direction = np.einsum("nij,nj->ni", body_R_sensor[k], _rays(camera, c, line_index))
    low, high = isd.height_range_m
    out = {}
    for scheme in SCHEMES:
        model, worst = isd.model(scheme), 0.0
        for h in sorted({low, 0.0, high}):
            ground, hits = ray_meets_ellipsoid(positions[k], direction, isd.semi_major_m + h, isd.semi_minor_m + h)
            line, sample = model.ground_to_image(ground[hits])
            miss = np.hypot(line - (rows[k][hits] - first_row + 0.5), sample - (c[hits] - first_col + 0.5))
            worst = max(worst, float(np.max(miss, initial=0.0)))
        out[scheme] = worst
    return out


def _one_isd(res: ImportedResults, image: Image, step_s: float) -> tuple[dict, dict]:
    """The adjusted ISD of one image and what ``export.json`` says of it."""
    st, isd, line = res.block.strips[image.strip], image.isd, image.line
    camera = _camera(res, image.strip)
    ccd = camera.lines[line]
    cols = np.arange(ccd.first_col, ccd.last_col + 1, dtype=float)
    rays = _rays(camera, cols, line) @ image.package_R_csm          # the block camera's rays in the ISD's frame
    samples = cols - ccd.first_col + 0.5
    shift, rotation = 0.0, np.zeros(3)
    if camera_misfit(isd, samples, rays) > CAMERA_UNCHANGED_PX:
        shift, rotation, misfit = camera_fit(isd, samples, rays)
        rotation = rotation if np.linalg.norm(rotation) > TURN_NOISE_RAD else np.zeros(3)
        if misfit > CAMERA_TOLERANCE_PX:
            raise InputError(f"image {image.name}: the camera of strip {st.name} differs from the ISD's by {misfit:.3g} "
                             "px beyond a moved detector centre and a turned sensor frame (a self-calibrated focal "
                             "length?); expected the ISD's camera, as imported or with per-line offsets", isd.path)
    package_R_csm = image.package_R_csm @ exp_so3(rotation)
    rows, time_s, positions, body_R = line_orientation(res, image.strip)
    et, p, r = resample(time_s, positions, body_R, step_s, st.epoch_s)
    written = adjusted_isd(image.raw, isd, et, p, r @ package_R_csm, st, (0.0, shift))
    back = parse_csm_isd(written, isd.path)
    pick = check_rows(time_s, et - st.epoch_s)
    agreement = agreement_px(back, camera, line, rows, positions, body_R, st.first_row, pick)
    info = {"image": image.name, "strip": st.name, "line": ccd.name, "source": isd.path, "samples": int(et.size),
            "step_s": float(et[1] - et[0]), "agreement_px": agreement, "detector_centre_moved_px": [0.0, shift],
            "sensor_frame_turned_urad": (rotation * 1e6).tolist(),
            "line_times_written": timing_differs(isd, st) > TIMING_TOLERANCE_S,
            "frames": "instrument_position and instrument_pointing in J2000 with the input's body_rotation"}
    return written, info


def export_isd(results: Results | str | os.PathLike[str], out: str | os.PathLike[str], step_s: float = DEFAULT_ISD_STEP_S,
               force: bool = False) -> dict[str, Any]:
    """Write each strip's ISD with the adjusted orientation into the folder ``out``, completely or not at all.

    Parameters
    ----------
    results : Results or path
        The results (or their folder) of a block made by ``ads40tri import csm`` or ``import isis``.
    out : path
        The folder to write (must not exist, unless ``force`` and it holds ``export.json``).
    step_s : float
        Time between the written position and attitude samples, seconds.
    force : bool
        Replace a folder an earlier export wrote.

    Returns
    -------
    dict
        What ``export.json`` holds: per image the file written, its samples and its agreement with the
        adjusted orientation (px, per reader scheme).

    Raises
    ------
    InputError
        For a results folder not of an imported block, an ISD that cannot be read, a camera the ISD cannot
        describe, or an agreement above :data:`ISD_TOLERANCE_PX`; nothing is written.
    """
    if not ISD_STEP_RANGE_S[0] <= step_s <= ISD_STEP_RANGE_S[1]:
        raise SettingsError(f"the sample step (--step) {step_s!r} s is out of range; expected "
                            f"{ISD_STEP_RANGE_S[0]:g} .. {ISD_STEP_RANGE_S[1]:g} s")
    res = imported_results(results)
    files: dict[str, dict] = {}
    images: list[dict] = []
    for image in _images(res):
        written, info = _one_isd(res, image, step_s)
        worst = max(info["agreement_px"].values())
        if worst > ISD_TOLERANCE_PX:
            raise InputError(f"image {info['image']}: the written ISD is {worst:.3g} px from the adjusted orientation "
                             f"(more than {ISD_TOLERANCE_PX} px); expected a smaller --step than {step_s:g} s",
                             res.folder)
        name = Path(info["source"]).name
        if name in files:
            name = f"{info['image']}_{len(files)}_{name}"
        files[name] = written
        images.append({**info, "file": name})
    record = {"export": "CSM ISD", "results": _where(results), "block": res.block.source,
              "step_s": step_s, "tolerance_px": ISD_TOLERANCE_PX, "images": images}
    with atomic_folder(out, force, EXPORT_MARKER) as tmp:
        for name, isd_json in files.items():
            (tmp / name).write_text(json.dumps(isd_json) + "\n", encoding="utf-8")
        (tmp / EXPORT_MARKER).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return {**record, "folder": str(out)}


POINT_COLUMNS = {"point_id": TEXT, "x": NUMBER, "y": NUMBER, "z": NUMBER, "n_rays": INT, "n_active_rays": INT}
RESIDUAL_COLUMNS = {"point_id": TEXT, "strip": TEXT, "line": TEXT, "row": NUMBER, "col": NUMBER, "vx_px": NUMBER, "vy_px": NUMBER,
                    "flagged": BOOL}


def _where(results: Results | str | os.PathLike[str]) -> str:
    """The results' folder, or what the results in memory were adjusted from."""
    if isinstance(results, Results):
        return f"results in memory of {results.problem.block.source}"
    return str(Path(results).resolve())


def _tables(res: ImportedResults) -> tuple[dict, dict, dict]:
    """The points (``points.csv``'s columns), the image residuals (``residuals.csv``'s) and the a priori points
    (point id -> local frame, m: the adjustment's initial values)."""
    from ads40tri.solve.problem import build_problem  # the a priori points: the adjustment's initial values

    block, results = res.block, res.results
    if results is None:
        points = read_results_table(res.folder, "points", POINT_COLUMNS)
        residuals = read_results_table(res.folder, "residuals", RESIDUAL_COLUMNS)
        with warnings.catch_warnings():  # the fix placement's notes were said when the block was adjusted
            warnings.simplefilter("ignore")
            initial = build_problem(block).initial.points_m
        return points, residuals, dict(zip(block.point_ids.tolist(), initial))
    p, obs, v = results.solution.state.points_m, block.observations, results.image_residuals_px()
    points = {"point_id": block.point_ids, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "n_rays": block.rays_per_point(),
              "n_active_rays": results.active_rays()}
    residuals = {"point_id": block.point_ids[obs.point], "strip": np.array(block.strip_names, dtype=object)[obs.strip],
                 "line": block.observation_line_names(), "row": obs.row, "col": obs.col, "vx_px": v[:, 0],
                 "vy_px": v[:, 1], "flagged": results.flagged("image")}
    a_priori = dict(zip(block.point_ids.tolist(), results.problem.initial.points_m))
    return as_kinds(points, POINT_COLUMNS), as_kinds(residuals, RESIDUAL_COLUMNS), a_priori


def _statuses(block: Block, ids: np.ndarray) -> list[str]:
    """jigsaw's status of each point: FIXED, CONSTRAINED (full control) or FREE (tie points, held heights)."""
    ctrl = block.control
    status = dict.fromkeys(ids.tolist(), "FREE")
    for k in np.flatnonzero(ctrl.kind == "full"):
        held = bool(np.all(ctrl.sigma_m[k] <= ISIS_FIXED_SIGMA_M))  # as the import holds Fixed points
        status[block.point_ids[ctrl.point[k]]] = "FIXED" if held else "CONSTRAINED"
    return [status[i] for i in ids.tolist()]


def _point_rows(res: ImportedResults, table: dict, residuals: dict, initial: dict) -> dict[str, Any]:
    """What ``bundleout_points.csv`` needs: body-fixed points, residual RMS and corrections against the a priori
    (a control point's control coordinates, a held height's height, else the adjustment's initial values)."""
    block, frame = res.block, res.block.frame
    if frame is None:
        raise InputError("the block has no CRS; expected a block in a body-fixed frame (made by 'ads40tri import')",
                         block.source)
    ids = table["point_id"]
    local = np.column_stack([table["x"], table["y"], table["z"]])
    xyz = frame.local_to_ecef(local)
    start = np.array([initial.get(i, np.full(3, np.nan)) for i in ids.tolist()])
    ctrl, row = block.control, {p: k for k, p in enumerate(ids.tolist())}
    for k in range(len(ctrl.point)):  # a controlled point's a priori is its control, as in jigsaw
        j = row.get(str(block.point_ids[ctrl.point[k]]))
        if j is None:
            continue
        if ctrl.kind[k] == "full":
            start[j] = ctrl.xyz_m[k]
        elif ctrl.kind[k] == "vertical":  # the height held: the a priori point is the start moved to it
            start[j, 2] = ctrl.xyz_m[k, 2]
    a_priori = frame.local_to_ecef(start)
    lat, lon, radius = spherical(xyz)
    lat0, lon0, radius0 = spherical(a_priori)
    d_lon = np.angle(np.exp(1j * (lon - lon0)))
    corrections = np.column_stack([(lat - lat0) * radius, d_lon * radius * np.cos(lat), radius - radius0])
    use = ~residuals["flagged"]
    v = np.column_stack([residuals["vx_px"], residuals["vy_px"]])
    index = {p: k for k, p in enumerate(ids.tolist())}
    which = np.array([index.get(p, -1) for p in residuals["point_id"].tolist()], dtype=np.int64)
    keep = use & (which >= 0)
    sums = np.bincount(which[keep], weights=np.sum(v[keep] ** 2, axis=1), minlength=ids.size)
    counts = np.bincount(which[keep], minlength=ids.size)
    rms = np.sqrt(sums / np.maximum(2 * counts, 1))
    return {"xyz": xyz, "corrections": corrections, "rms": rms, "statuses": _statuses(block, ids)}


def _measure_images(res: ImportedResults, residuals: dict) -> tuple[np.ndarray, np.ndarray, list[str], list[str]]:
    """Per measure its image's file and serial number, and its undistorted focal-plane position (mm, ISIS's axes
    of the image's ISD; the block camera's without ISDs), from the measure's strip and CCD line."""
    block = res.block
    strip_of = {n: k for k, n in enumerate(block.strip_names)}
    strip = np.array([strip_of.get(n, -1) for n in residuals["strip"].tolist()], dtype=np.int64)
    if np.any(strip < 0):
        raise InputError(f"strip {residuals['strip'][np.argmax(strip < 0)]!r} is not the block's; expected one of "
                         f"{', '.join(block.strip_names)}", res.folder / "residuals.csv")
    col, focal = residuals["col"], np.full((strip.size, 2), np.nan)
    of_strip = [block.cameras[block.strips[k].camera_index].line_names for k in strip.tolist()]
    lines = np.array([ln.index(n) if n in ln else -1 for ln, n in zip(of_strip, residuals["line"].tolist())],
                     dtype=np.int64)
    if np.any(lines < 0):
        bad = int(np.argmax(lines < 0))
        raise InputError(f"row {bad + 1}: line {residuals['line'][bad]!r} is not a line of strip "
                         f"{residuals['strip'][bad]!r}; expected one of {', '.join(of_strip[bad])}",
                         res.folder / "residuals.csv")
    serial_of = res.record.get("serial_numbers", {})
    if not isinstance(res.record.get("images"), list):     # a block of another import: strips name the images
        for k, st in enumerate(block.strips):
            camera = block.cameras[st.camera_index]
            for j in range(len(camera.lines)):
                sel = (strip == k) & (lines == j)
                focal[sel] = np.column_stack(camera.col_to_focal(j, col[sel])) * 1e3
        names = np.array(block.strip_names, dtype=object)[strip]
        return focal, names, names.tolist(), [str(serial_of.get(n, n)) for n in names.tolist()]
    files, serials = np.empty(strip.size, dtype=object), np.empty(strip.size, dtype=object)
    for image in _images(res):
        sel = (strip == image.strip) & (lines == image.line)
        first_col = block.cameras[block.strips[image.strip].camera_index].lines[image.line].first_col
        cam = image.isd.camera
        focal[sel] = np.column_stack(cam.distortion.undistort(*cam.focal_plane(col[sel] - first_col + 0.5))) * 1e3
        files[sel], serials[sel] = Path(image.isd.path).name, str(serial_of.get(image.name, image.name))
    return focal, files, files.tolist(), serials.tolist()


def export_isis_csv(results: Results | str | os.PathLike[str], out: str | os.PathLike[str], force: bool = False
                    ) -> dict[str, Any]:
    """Write the adjusted points and the image residuals as jigsaw's ``bundleout_points.csv`` and ``residuals.csv``
    (:mod:`ads40tri.io.isis_csv`) into the folder ``out``, completely or not at all.

    The images are named by the ISDs and serial numbers of ``import.json`` (else by their strip names); the a
    priori points of the corrections are the adjustment's initial values (the block's points as its a priori
    orientation places them). The points' sigmas are left out (jigsaw's layout without error propagation): the
    folder holds them along the local frame's axes only (``points.csv``), without the correlations that taking them
    to each point's latitude, longitude and radius needs (with heights held by 1 cm and 10 m horizontal sigmas, the
    0.02 rad between the frames would make a 1 cm radius sigma about 0.13 m).

    Raises
    ------
    InputError
        For a results folder whose block names no body or mapping CRS (no latitudes), or unreadable tables;
        nothing is written.
    """
    res = imported_results(results, need_import=False)
    block = res.block
    if block.frame is None:
        raise InputError("the block names no body or mapping CRS, so its points have no latitude and longitude; "
                         "expected a block made by an import or with a mapping section", block.source)
    table, residuals, initial = _tables(res)
    rows = _point_rows(res, table, residuals, initial)
    focal, _, files, serials = _measure_images(res, residuals)
    index = {p: k for k, p in enumerate(table["point_id"].tolist())}
    order = np.argsort([index.get(p, len(index)) for p in residuals["point_id"].tolist()], kind="stable")
    v = -np.column_stack([residuals["vy_px"], residuals["vx_px"]])     # ISIS: measured minus computed, (sample, line)
    texts = {
        "bundleout_points.csv": points_csv(table["point_id"].tolist(), rows["statuses"], table["n_active_rays"],
                                           table["n_rays"] - table["n_active_rays"], rows["rms"], rows["xyz"],
                                           rows["corrections"], None),
        "residuals.csv": residuals_csv(residuals["point_id"][order].tolist(), [files[k] for k in order],
                                       [serials[k] for k in order], focal[order], residuals["col"][order],
                                       residuals["row"][order], v[order], residuals["flagged"][order])}
    record = {"export": "ISIS jigsaw CSV", "results": _where(results), "block": block.source,
              "points": int(table["point_id"].size), "measures": int(order.size),
              "rejected_measures": int(residuals["flagged"].sum()), "files": list(texts),
              "a_priori": "the adjustment's initial values", "sigmas": "points.csv of the results"}
    with atomic_folder(out, force, EXPORT_MARKER) as tmp:
        for name, text in texts.items():
            (tmp / name).write_text(text, encoding="utf-8")
        (tmp / EXPORT_MARKER).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return {**record, "folder": str(out)}


__all__ = ["DEFAULT_ISD_STEP_S", "EXPORT_MARKER", "ISD_TOLERANCE_PX", "ImportedResults", "agreement_px",
           "check_rows", "export_isd", "export_isis_csv", "imported_results", "line_orientation", "resample"]
