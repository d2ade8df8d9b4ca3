"""A block from an ISIS control network and its images' CSM ISDs (``ads40tri import isis``).

The images make the block as :mod:`ads40tri.io.csm_block` does (a strip and a camera each, in the body's
frame); the network (:func:`~ads40tri.io.isis_network.read_isis_network`) gives the measurements:

* **Measures** -> image observations of the strip of the image their serial number names (serial numbers from
  the labels beside the ISDs, or ``SERIAL=PATH``; :func:`~ads40tri.io.isis_labels.serial_numbers_of_images`):
  ``row`` = ISIS line, ``col`` = ISIS sample (the centre of the first pixel at 1, as the strips count), their
  sigma the measure's own larger one where given, else the block's default. A measure whose serial number
  matches no image is an error.
* **Points**: ``Fixed`` -> full control points at their a priori coordinates, held by :data:`FIXED_SIGMA_M`;
  ``Constrained`` -> full control with their a priori sigmas (the covariance's north, east and radial
  sigmas); ``Free`` -> tie points. Ignored points and ignored measures are left out and counted, and so are
  points left with fewer than two measures (no control, or ignored ones) and unused images.
* **Heights held** (``height_sigma_m``, jigsaw's ``radius=no``): each free point gets a vertical control point
  at its a priori height with that sigma; the report says so. The a priori is the network's where it has one;
  else where the point's rays meet best (ISIS takes it from the image's shape model, a DEM that is not part of
  the network or the ISDs), less the height bias that the control points' rays show there
  (:func:`control_height_bias`): rays that meet at a small angle (0.09 degrees for LRO NAC-L and NAC-R) meet
  a kilometre off for every line of relative offset between the images, and Fixed points measure it. The
  vertical is the local frame's ``z`` (at 50 km from the origin it leans by 1.6 degrees on the Moon against the
  point's radius; with rays this steep that moves a held point by millimetres).
* **Lidar points** (``lidar``, ``lidar_as``): ISIS lidar data's points after the network's, as check points or
  control (:mod:`ads40tri.io.isis_lidar`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.frames import LocalFrame
from ads40tri.io.csm_block import SCHEME, CsmImport, body_frame, image_name, write_import
from ads40tri.io.csm_observations import grouped_block, prepare_images, strips_of_images
from ads40tri.io.isis_labels import LABEL_SUFFIXES, serial_numbers_of_images
from ads40tri.io.isis_lidar import with_lidar
from ads40tri.io.isis_network import ControlNetwork, read_isis_network
from ads40tri.model.block import ControlPoints, ImageObservations
from ads40tri.model.csm_linescan import LinescanModel
from ads40tri.settings import StochasticModel

FIXED_SIGMA_M = 0.001        # a Fixed point's coordinates are held: this prior
ISD_SUFFIXES = (".isd", ".json")


def _isd_of(path: str) -> str:
    """The ISD of an image given as an ISD or as a label (the ISD of the same name beside it)."""
    p = Path(path)
    if p.suffix.lower() not in LABEL_SUFFIXES:
        return path
    for suffix in ISD_SUFFIXES:
        if p.with_suffix(suffix).is_file():
            return str(p.with_suffix(suffix))
    raise InputError(f"no ISD beside the label ({', '.join(p.with_suffix(s).name for s in ISD_SUFFIXES)}); "
                     "expected the image's CSM ISD", path)


def triangulate(net: ControlNetwork, image: np.ndarray, use: np.ndarray, models: Sequence[LinescanModel]
                ) -> np.ndarray:
    """Body-fixed points (p, 3), m, where each point's used rays meet best (least squares); NaN below two rays."""
    m = net.measures
    line, sample = m.csm_line_sample()
    origin, direction = np.zeros((line.size, 3)), np.zeros((line.size, 3))
    for k, model in enumerate(models):
        sel = image == k
        origin[sel], direction[sel] = model.ray(line[sel], sample[sel])
    projector = (np.eye(3) - direction[:, :, None] * direction[:, None, :]) * use[:, None, None]
    lhs, rhs = np.zeros((net.point_ids.size, 3, 3)), np.zeros((net.point_ids.size, 3))
    np.add.at(lhs, m.point_index, projector)
    np.add.at(rhs, m.point_index, np.einsum("mij,mj->mi", projector, origin))
    enough = np.bincount(m.point_index[use], minlength=net.point_ids.size) >= 2
    out = np.full((net.point_ids.size, 3), np.nan)
    out[enough] = np.linalg.solve(lhs[enough], rhs[enough][..., None])[..., 0]
    return out


def control_height_bias(net: ControlNetwork, image: np.ndarray, use: np.ndarray, meet: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """How far above their a priori coordinates the rays of the control points meet, and that bias at every point.

    ``meet`` are the points where each point's rays meet (:func:`triangulate`). The bias of a Fixed or Constrained
    point with a priori coordinates and two rays is the radius where they meet less its a priori radius, m; at
    the other points it is interpolated linearly in the line of the point's measure in the first image that sees
    it, among the control points of that image (their mean if it has none; constant beyond the first and last).
    Returns the biases of the control points used (c,) and the bias at every point (p,), NaN without control.
    """
    m = net.measures
    control = np.isin(net.point_types, ("Fixed", "Constrained")) & np.all(np.isfinite(net.apriori_xyz_m), axis=1) \
        & np.all(np.isfinite(meet), axis=1) & ~net.point_ignored
    bias_of = np.linalg.norm(meet, axis=1) - np.linalg.norm(net.apriori_xyz_m, axis=1)
    out = np.full(net.point_ids.size, np.nan)
    if not np.any(control):
        return np.zeros(0), out
    first = np.full(net.point_ids.size, np.iinfo(np.int64).max)
    np.minimum.at(first, m.point_index[use], image[use])
    line = np.full(net.point_ids.size, np.nan)
    sel = use & (image == first[m.point_index])
    line[m.point_index[sel]] = m.line[sel]
    for k in np.unique(first[first < np.iinfo(np.int64).max]):
        here, known = first == k, control & (first == k)
        if np.any(known):
            order = np.argsort(line[known])
            out[here] = np.interp(line[here], line[known][order], bias_of[known][order])
        else:
            out[here] = float(np.mean(bias_of[control]))
    return bias_of[control], out


def network_measurements(net: ControlNetwork, image: np.ndarray, models: Sequence[LinescanModel],
                         height_sigma_m: float | None, frame: LocalFrame, image_sigma_px: float,
                         bias_from_control: bool = True) -> tuple[np.ndarray, ImageObservations, ControlPoints, dict]:
    """Point ids, image observations and control of a network whose measures' images are ``image``.

    ``models`` are the images' sensor models (to triangulate free points without a priori coordinates when their
    heights are held), ``frame`` the block's; the returned dict holds the counts. With ``bias_from_control``,
    heights held where a point's rays meet are moved down by the bias the control points show there
    (:func:`control_height_bias`): the rays of images taken at nearly the same angle meet a kilometre higher or
    lower for every line of relative offset between the images, and the control points measure it.
    """
    m = net.measures
    keep_point = ~net.point_ignored
    use = ~m.ignored & keep_point[m.point_index]
    count = np.bincount(m.point_index[use], minlength=net.point_ids.size)
    control_type = np.isin(net.point_types, ("Fixed", "Constrained"))
    few = keep_point & (count < 2) & ~control_type
    keep_point &= ~few
    use &= keep_point[m.point_index]
    kept = np.flatnonzero(keep_point)
    renumber = np.full(net.point_ids.size, -1)
    renumber[kept] = np.arange(kept.size)
    sigma = np.fmax(m.sample_sigma_px, m.line_sigma_px)[use]
    sigma = np.where(np.isfinite(sigma) & (sigma > 0), sigma, image_sigma_px)
    rows = np.flatnonzero(use)
    zeros = np.zeros(rows.size, dtype=np.int64)
    obs = ImageObservations(renumber[m.point_index[use]], image[use].astype(np.int64), zeros, m.line[use].astype(float),
                            m.sample[use].astype(float), sigma, rows + 1)
    rows_of_control: list[tuple[int, np.ndarray, np.ndarray, str]] = []
    sigmas = net.apriori_sigmas_m()                          # north, east, radial
    a_priori_of = net.apriori_xyz_m.copy()
    missing = ~np.all(np.isfinite(a_priori_of), axis=1)
    biases = np.zeros(0)
    if height_sigma_m is not None and np.any(missing):
        meet = triangulate(net, image, use, models)
        if bias_from_control:
            biases, bias = control_height_bias(net, image, use, meet)
            if biases.size:
                up = meet / np.linalg.norm(meet, axis=1, keepdims=True)
                meet = meet - np.nan_to_num(bias)[:, None] * up
        a_priori_of[missing] = meet[missing]
    for i in kept:
        where = f"point {net.point_ids[i]!r}"
        a_priori = net.apriori_xyz_m[i]
        if net.point_types[i] in ("Fixed", "Constrained"):
            if not np.all(np.isfinite(a_priori)):
                raise InputError(f"{where} is {net.point_types[i]} without a priori coordinates; expected "
                                 "AprioriX, AprioriY, AprioriZ", net.path)
            s = np.full(3, FIXED_SIGMA_M) if net.point_types[i] == "Fixed" else sigmas[i][[1, 0, 2]]
            if not np.all(np.isfinite(s) & (s > 0)):
                raise InputError(f"{where} is Constrained without a priori sigmas; expected AprioriCovarianceMatrix",
                                 net.path)
            rows_of_control.append((renumber[i], a_priori, s, "full"))
        elif height_sigma_m is not None and np.all(np.isfinite(a_priori_of[i])):
            rows_of_control.append((renumber[i], a_priori_of[i], np.array([0.0, 0.0, height_sigma_m]), "vertical"))
    ctrl_pts, xyz, sig, kind = ([r[j] for r in rows_of_control] for j in range(4))
    local = frame.ecef_to_local(np.array(xyz).reshape(-1, 3))
    control = ControlPoints(np.array(ctrl_pts, dtype=np.int64), local, np.array(sig, dtype=float).reshape(-1, 3),
                            np.array(kind, dtype=object))
    used_images = np.unique(image[use])
    n_images = len(models)
    counts = {"points": int(net.point_ids.size), "points_used": int(kept.size),
              "fixed": int(np.sum(net.point_types[kept] == "Fixed")),
              "constrained": int(np.sum(net.point_types[kept] == "Constrained")),
              "free": int(np.sum(net.point_types[kept] == "Free")),
              "points_ignored": int(net.point_ignored.sum()), "points_too_few_measures": int(few.sum()),
              "measures": int(m.ignored.size), "measures_used": int(use.sum()),
              "measures_ignored": int(m.ignored.sum()),
              "measures_of_ignored_points": int(np.sum(~m.ignored & net.point_ignored[m.point_index])),
              "heights_held": kind.count("vertical"),
              "heights_triangulated": int(np.sum(missing & keep_point & (net.point_types == "Free")))
              if height_sigma_m is not None else 0,
              "images_without_measures": int(n_images - used_images.size),
              "control_height_bias_m": [float(b) for b in biases]}
    return net.point_ids[kept].astype(object), obs, control, counts


def import_isis(network: str | os.PathLike[str], images: Sequence[str], folder: str | os.PathLike[str],
                step_s: float = 0.01, force: bool = False, height_sigma_m: float | None = None,
                lidar: str | os.PathLike[str] | None = None, lidar_as: str = "check", camera_models: bool = True,
                separate_images: bool = False, height_bias_from_control: bool = True) -> CsmImport:
    """Read an ISIS control network and its images' ISDs and write the block folder, completely or not at all.

    Parameters
    ----------
    network : path
        The network (PVL Version 5 or binary Version 2).
    images : sequence of str
        The images: ISDs (the label of the same name beside each gives the serial number), labels (the ISD of the
        same name beside each) or ``SERIAL=ISD``.
    folder : path
        The block folder to write (must not exist unless ``force``, and then only one an import wrote).
    step_s : float
        As for :func:`ads40tri.io.csm_block.csm_block`.
    force : bool
        Replace a block folder written by an earlier import.
    height_sigma_m : float, optional
        Hold the free points' heights at their a priori ones with this sigma, m (jigsaw's ``radius=no``).
    lidar : path, optional
        ISIS lidar data (``lidarData.json``) whose points are added in the role ``lidar_as``, ``check`` or
        ``control`` (:mod:`ads40tri.io.isis_lidar`).
    camera_models : bool
        Apply ISIS's camera model to ISDs of an older form that lack part of it (:mod:`ads40tri.io.lro_nac`);
        reported either way.
    separate_images : bool
        Keep images taken together (LRO NAC-L and NAC-R of one observation) as strips of their own instead of
        one strip with a multi-line camera (:mod:`ads40tri.io.csm_observations`).
    height_bias_from_control : bool
        With ``height_sigma_m``: hold the heights where the rays meet less the bias the control points show
        (:func:`control_height_bias`); false: where the rays meet.

    Raises
    ------
    InputError
        For a problem of the network, a label or an ISD (one line naming the file and the element), or a measure
        whose serial number matches no image; checked before anything is written.
    """
    if height_sigma_m is not None and not height_sigma_m > 0:
        raise SettingsError(f"the height sigma (--hold-heights) {height_sigma_m!r} m must be positive")
    net = read_isis_network(network)
    serials = serial_numbers_of_images(images)
    isd_paths = [_isd_of(p.rpartition("=")[2] if "=" in p and not Path(p).exists() else p) for p in serials.values()]
    names = [image_name(p) for p in isd_paths]
    prepared = prepare_images(isd_paths, names, camera_models, separate_images)
    isds = prepared.isds
    image = net.image_index(serials)
    frame = body_frame(isds)
    sigma_px = StochasticModel().image_sigma_px
    models = [isd.model(SCHEME) for isd in isds]
    point_ids, obs, control, counts = network_measurements(net, image, models, height_sigma_m, frame, sigma_px,
                                                           height_bias_from_control)
    bias = counts["control_height_bias_m"]
    lidar_lines: list[str] = []
    if lidar is not None:
        point_ids, obs, control, lidar_counts, lidar_lines = with_lidar(lidar, lidar_as, serials, frame, sigma_px,
                                                                        point_ids, obs, control)
        counts = {**counts, **lidar_counts}
    strip_of, line_of = strips_of_images(prepared.groups, len(isds))
    obs = replace(obs, strip=strip_of[obs.strip], line=line_of[obs.strip])
    block = grouped_block(isds, prepared.groups, names, step_s, point_ids, obs, control, image_name(network))
    block.check_consistency()
    lines = [*prepared.report,
             f"network {net.network_id or Path(network).name} (version {net.version}, target "
             f"{net.target_name or 'not named'}): {counts['points']} points, {counts['measures']} measures",
             f"read: {counts['points_used']} points ({counts['fixed']} fixed and {counts['constrained']} constrained "
             f"as control, {counts['free']} free as tie points), {counts['measures_used']} measures",
             f"left out: {counts['points_ignored']} ignored points, {counts['measures_ignored']} ignored measures, "
             f"{counts['measures_of_ignored_points']} measures of ignored points, {counts['points_too_few_measures']} "
             f"points with fewer than two measures, {counts['images_without_measures']} images without measures"]
    if height_sigma_m is not None:
        lines.append(f"heights held: {counts['heights_held']} free points at their a priori heights with a sigma of "
                     f"{height_sigma_m:g} m (jigsaw's radius=no); {counts['heights_triangulated']} of them without a "
                     "priori coordinates in the network, held where their rays meet"
                     + (f", less the bias of the control points' rays there ({', '.join(f'{b:.0f}' for b in bias)} m "
                        "above their a priori coordinates, interpolated along the image)" if bias else ""))
    else:
        lines.append("heights not held: the free points' heights are adjusted (--hold-heights holds them)")
    lines += lidar_lines
    serial_of = {name: serial for serial, name in serials.items()}
    record = {"reader": "ISIS control network and CSM line-scan ISDs", "network": str(Path(network).resolve()),
              "serial_numbers": {image_name(p): serial_of[img] for p, img in zip(isd_paths, serials.values())},
              "step_s": step_s, "height_sigma_m": height_sigma_m, "heights_held": height_sigma_m is not None,
              "counts": counts, **prepared.record(names),
              **({"lidar": str(Path(lidar).resolve()), "lidar_as": lidar_as} if lidar is not None else {})}
    extra = {"network": str(network), "target": net.target_name, "counts": counts,
             "height_sigma_m": height_sigma_m, "serial_numbers": record["serial_numbers"], "report": lines}
    return write_import(block, isds, folder, force, record, extra, names, tuple(int(k) for k in strip_of))


__all__ = ["FIXED_SIGMA_M", "import_isis", "network_measurements"]
