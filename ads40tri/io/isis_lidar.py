"""Reader of ISIS lidar data (``lidarData.json``, as ISIS's ``lrolola2isis`` and ``jigsaw`` write it) and its rows
in a block.

ISIS keeps laser altimeter points (LOLA's, for the LRO NAC) beside a control network in a JSON file of its own
(``LidarData``): one object ``points``, each point with

* ``id``; ``latitude`` and ``longitude`` (planetocentric, positive east, degrees) and ``radius`` (km): the shot's
  ground point, read here into body-fixed ``X, Y, Z`` in metres on the sphere of that radius;
* ``aprioriMatrix`` (optional): the upper triangle ``(lat lat, lat lon, lat r, lon lon, lon r, r r)`` of its
  covariance in ISIS's spherical units, radians for the angles and metres for the radius (``SurfacePoint``'s
  spherical matrix in metres, as ``LidarData::write`` writes it); its sigmas as distances are
  ``r sigma_lat`` (north), ``r cos(lat) sigma_lon`` (east) and ``sigma_r`` (radial), in metres;
* ``range`` (km), ``sigmaRange`` (m) and ``time`` (ephemeris seconds past J2000) of the shot, and
  ``simultaneousImages``: the serial numbers of the images taken at the shot's time (jigsaw's range constraint
  between the spacecraft and the point);
* ``measures``: ``serialNumber``, ``sample`` and ``line`` in each image (ISIS's image coordinates, the first pixel's
  centre at 1.0). ``lrolola2isis`` makes them by projecting the ground point into each image through the camera
  model of the time (they are image measurements only after registration, e.g. with ``pointreg``).

The adjusted coordinates ``jigsaw`` adds (``adjustedLatitude`` ...) are not read. A file that is not JSON text, or
a point or measure with a missing or malformed element, raises an :class:`~ads40tri.errors.InputError` naming the
file, the point (and measure) and what was expected.

In a block (:func:`lidar_rows`, ``ads40tri import isis --lidar``) the points become control points of a role:
``check`` (their coordinates compared, not used; their measures tie the images as any point's do) or ``control``
(``full`` control at their coordinates with the sigmas of their ``aprioriMatrix``, as jigsaw's lidar constraint
holds them).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ads40tri.errors import InputError
from ads40tri.geometry.frames import LocalFrame
from ads40tri.model.block import ControlPoints, ImageObservations

LIDAR_ROLES = ("check", "control")
KM = 1000.0


@dataclass(frozen=True)
class LidarMeasures:
    """All measures of the lidar points, one row each, in file order.

    Parameters
    ----------
    point_index : numpy.ndarray (m,) of int
        Row of the measure's point in :class:`LidarData`'s point arrays.
    serial_numbers : numpy.ndarray (m,) of str
    sample, line : numpy.ndarray (m,)
        ISIS image coordinates, pixels (first pixel's centre at 1.0).
    """

    point_index: np.ndarray
    serial_numbers: np.ndarray
    sample: np.ndarray
    line: np.ndarray


@dataclass(frozen=True)
class LidarData:
    """ISIS lidar points as arrays.

    Parameters
    ----------
    path : str
    point_ids : numpy.ndarray (p,) of str
    latitude_deg, longitude_deg : numpy.ndarray (p,)
        Planetocentric latitude, longitude positive east, degrees.
    radius_m : numpy.ndarray (p,)
        Distance from the body's centre, metres.
    covariance : numpy.ndarray (p, 3, 3)
        ISIS's spherical covariance (latitude and longitude in radians, radius in metres); NaN where absent.
    range_m, range_sigma_m : numpy.ndarray (p,)
        The shot's range and its sigma, metres; NaN where absent (ISIS's 0).
    time_s : numpy.ndarray (p,)
        The shot's time, ephemeris seconds past J2000 (NaN where absent).
    simultaneous : tuple of tuple of str
        Per point, the serial numbers of the images taken at the shot's time.
    measures : LidarMeasures
    """

    path: str
    point_ids: np.ndarray
    latitude_deg: np.ndarray
    longitude_deg: np.ndarray
    radius_m: np.ndarray
    covariance: np.ndarray
    range_m: np.ndarray
    range_sigma_m: np.ndarray
    time_s: np.ndarray
    simultaneous: tuple[tuple[str, ...], ...]
    measures: LidarMeasures

    @property
    def xyz_m(self) -> np.ndarray:
        """Body-fixed coordinates (p, 3), metres."""
        lat, lon = np.radians(self.latitude_deg), np.radians(self.longitude_deg)
        r = self.radius_m
        return np.column_stack([r * np.cos(lat) * np.cos(lon), r * np.cos(lat) * np.sin(lon), r * np.sin(lat)])

    def sigmas_m(self) -> np.ndarray:
        """Sigmas (p, 3), metres, along the local north, east and radial directions (NaN where absent)."""
        var = np.diagonal(self.covariance, axis1=1, axis2=2)
        lat = np.radians(self.latitude_deg)
        scale = np.column_stack([self.radius_m, self.radius_m * np.cos(lat), np.ones_like(lat)])
        return np.sqrt(var) * scale

    def image_index(self, images: Mapping[str, object]) -> np.ndarray:
        """Per measure, the position in ``images`` (serial number -> image, in its order) of its image; -1 for a
        measure whose serial number matches none."""
        order = {serial: k for k, serial in enumerate(images)}
        return np.array([order.get(str(s), -1) for s in self.measures.serial_numbers], dtype=int)


def _number(value: Any, where: str, name: str, path: str, unit: str, required: bool = True) -> float:
    if value is None and not required:
        return float("nan")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputError(f"{where}: expected {name!r} a number ({unit}), got {value!r}", path)
    return float(value)


def _point(p: Any, k: int, path: str, rows: dict[str, list]) -> None:
    where = f"points[{k}]"
    if not isinstance(p, dict):
        raise InputError(f"{where}: expected an object, got {type(p).__name__}", path)
    pid = p.get("id")
    if not isinstance(pid, str) or not pid:
        raise InputError(f"{where}: expected 'id' a non-empty string, got {pid!r}", path)
    where = f"point {pid!r}"
    lat = _number(p.get("latitude"), where, "latitude", path, "degrees")
    lon = _number(p.get("longitude"), where, "longitude", path, "degrees")
    radius = _number(p.get("radius"), where, "radius", path, "km")
    if not (abs(lat) <= 90.0 and radius > 0.0):
        raise InputError(f"{where}: expected a latitude within +-90 degrees and a positive radius (km), got "
                         f"{lat!r}, {radius!r}", path)
    cov = np.full((3, 3), np.nan)
    matrix = p.get("aprioriMatrix")
    if matrix is not None:
        if not isinstance(matrix, list) or len(matrix) != 6:
            raise InputError(f"{where}: expected 'aprioriMatrix' a list of 6 numbers (the upper triangle of the "
                             "latitude, longitude, radius covariance), got "
                             f"{len(matrix) if isinstance(matrix, list) else type(matrix).__name__}", path)
        c = [_number(v, where, "aprioriMatrix", path, "rad^2, rad m, m^2") for v in matrix]
        cov = np.array([[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]])
        if not np.all(np.diag(cov) >= 0):
            raise InputError(f"{where}: expected 'aprioriMatrix' with variances >= 0 on its diagonal, got {matrix}",
                             path)
    rng = _number(p.get("range"), where, "range", path, "km", required=False)
    sigma_range = _number(p.get("sigmaRange"), where, "sigmaRange", path, "m", required=False)
    time = _number(p.get("time"), where, "time", path, "s", required=False)
    simultaneous = p.get("simultaneousImages", [])
    if not isinstance(simultaneous, list) or not all(isinstance(s, str) for s in simultaneous):
        raise InputError(f"{where}: expected 'simultaneousImages' a list of serial numbers", path)
    measures = p.get("measures", [])
    if not isinstance(measures, list):
        raise InputError(f"{where}: expected 'measures' a list", path)
    for j, m in enumerate(measures):
        at = f"{where}, measures[{j}]"
        if not isinstance(m, dict):
            raise InputError(f"{at}: expected an object, got {type(m).__name__}", path)
        serial = m.get("serialNumber")
        if not isinstance(serial, str) or not serial:
            raise InputError(f"{at}: expected 'serialNumber' a non-empty string, got {serial!r}", path)
        rows["measures"].append((k, serial, _number(m.get("sample"), at, "sample", path, "px"),
                                 _number(m.get("line"), at, "line", path, "px")))
    nan = float("nan")
    rows["points"].append((pid, lat, lon, radius * KM, cov, rng * KM if rng > 0 else nan,
                           sigma_range if sigma_range > 0 else nan, time, tuple(simultaneous)))


def read_isis_lidar(path: str | PathLike[str]) -> LidarData:
    """Read ISIS lidar data (``lidarData.json``; see the module notes).

    Raises
    ------
    InputError
        For a file that is not JSON text (ISIS's binary form is not read: write it with ``olidarformat=json``),
        without points, with repeated point ids, or a point or measure with a missing or malformed element.
    """
    name = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
        data = json.loads(text)
    except OSError as exc:
        raise InputError(f"cannot be read: {exc.strerror or exc}", name) from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not JSON text ({exc}); expected ISIS lidar data in JSON form (jigsaw's or lrolola2isis's "
                         "olidarformat/outputtype json)", name) from None
    points = data.get("points") if isinstance(data, dict) else None
    if not isinstance(points, list) or not points:
        raise InputError("expected an object with a non-empty list 'points' (ISIS lidar data)", name)
    rows: dict[str, list] = {"points": [], "measures": []}
    for k, p in enumerate(points):
        _point(p, k, name, rows)
    ids, lat, lon, radius, cov, rng, sigma_range, time, simultaneous = zip(*rows["points"])
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise InputError(f"point {dup!r}: expected unique ids, this one is repeated", name)
    m: list[tuple[Any, ...]] = list(zip(*rows["measures"])) if rows["measures"] else [()] * 4
    measures = LidarMeasures(np.asarray(m[0], dtype=int), np.asarray(m[1], dtype=str), np.asarray(m[2], dtype=float),
                             np.asarray(m[3], dtype=float))
    return LidarData(name, np.asarray(ids, dtype=str), np.asarray(lat), np.asarray(lon), np.asarray(radius),
                     np.stack(cov), np.asarray(rng), np.asarray(sigma_range), np.asarray(time), tuple(simultaneous),
                     measures)


def lidar_rows(lidar: LidarData, images: Mapping[str, object], role: str, frame: LocalFrame, image_sigma_px: float,
               first_point: int, taken_ids: set[str]) -> tuple[np.ndarray, ImageObservations, ControlPoints, dict]:
    """The lidar points of a block: their ids, image observations and control rows (see the module notes).

    Parameters
    ----------
    lidar : LidarData
    images : mapping
        Serial number -> image, in the block's strip order.
    role : str
        ``check`` or ``control`` (:data:`LIDAR_ROLES`).
    frame : LocalFrame
        The block's frame (body-fixed coordinates to its world frame).
    image_sigma_px : float
        The measures' sigma (the lidar data give none).
    first_point : int
        The block's index of the first lidar point (the network's points come first).
    taken_ids : set of str
        The network's point ids; a lidar id among them is an error.

    Returns
    -------
    point_ids, observations, control, counts
        Points measured in fewer than two of the images are left out (a ``control`` point needs one) and counted;
        measures in other images are left out and counted.

    Raises
    ------
    InputError
        An unknown role, a lidar point id the network also has, or a ``control`` point without ``aprioriMatrix``.
    """
    if role not in LIDAR_ROLES:
        raise InputError(f"lidar role {role!r}; expected one of {', '.join(LIDAR_ROLES)}", lidar.path)
    clash = sorted(set(lidar.point_ids.tolist()) & taken_ids)
    if clash:
        raise InputError(f"point {clash[0]!r} is also a point of the network; expected lidar point ids of their own",
                         lidar.path)
    m = lidar.measures
    image = lidar.image_index(images)
    seen = image >= 0
    rays = np.bincount(m.point_index[seen], minlength=lidar.point_ids.size)
    keep = rays >= (1 if role == "control" else 2)
    sigmas = lidar.sigmas_m()
    if role == "control":
        bad = keep & ~np.all(np.isfinite(sigmas) & (sigmas > 0), axis=1)
        if np.any(bad):
            raise InputError(f"point {str(lidar.point_ids[np.argmax(bad)])!r}: expected 'aprioriMatrix' with positive "
                             "variances to hold it as control", lidar.path)
    kept = np.flatnonzero(keep)
    renumber = np.full(lidar.point_ids.size, -1)
    renumber[kept] = first_point + np.arange(kept.size)
    use = seen & keep[m.point_index]
    rows = np.flatnonzero(use)
    obs = ImageObservations(renumber[m.point_index[use]], image[use].astype(np.int64), np.zeros(rows.size, np.int64),
                            m.line[use].astype(float), m.sample[use].astype(float), np.full(rows.size, image_sigma_px),
                            rows + 1)
    sig = sigmas[kept][:, [1, 0, 2]]                               # east, north, radial -> the world's x, y, z
    control = ControlPoints(renumber[kept].astype(np.int64), frame.ecef_to_local(lidar.xyz_m[kept]),
                            np.where(np.isfinite(sig), sig, 0.0),
                            np.full(kept.size, "check" if role == "check" else "full", dtype=object))
    counts = {"lidar_points": int(lidar.point_ids.size), "lidar_points_used": int(kept.size),
              "lidar_role": role, "lidar_measures": int(m.line.size), "lidar_measures_used": int(use.sum()),
              "lidar_measures_other_images": int(np.sum(~seen)),
              "lidar_points_too_few_measures": int(np.sum(~keep))}
    return lidar.point_ids[kept].astype(object), obs, control, counts


def with_lidar(path: str | PathLike[str], role: str, images: Mapping[str, object], frame: LocalFrame,
               image_sigma_px: float, point_ids: np.ndarray, observations: ImageObservations,
               control: ControlPoints) -> tuple[np.ndarray, ImageObservations, ControlPoints, dict, list[str]]:
    """A network's measurements with the lidar points of ``path`` added after its points, in ``role``.

    Returns the point ids, observations, control, the counts (:func:`lidar_rows`) and the import report's lines.
    """
    lidar = read_isis_lidar(path)
    ids, obs, ctrl, counts = lidar_rows(lidar, images, role, frame, image_sigma_px, int(point_ids.size),
                                        set(map(str, point_ids)))
    joined = ImageObservations(*(np.concatenate([getattr(observations, f), getattr(obs, f)])
                                 for f in ("point", "strip", "line", "row", "col", "sigma_px", "source_row")))
    both = ControlPoints(np.concatenate([control.point, ctrl.point]),
                         np.concatenate([control.xyz_m.reshape(-1, 3), ctrl.xyz_m]),
                         np.concatenate([control.sigma_m.reshape(-1, 3), ctrl.sigma_m]),
                         np.concatenate([control.kind, ctrl.kind]).astype(object))
    how = ("check points (their coordinates compared, not used; their measures tie the images)" if role == "check"
           else "full control at their coordinates with the sigmas of their aprioriMatrix")
    lines = [f"lidar {Path(path).name}: {counts['lidar_points']} points, {counts['lidar_measures']} measures; "
             f"{counts['lidar_points_used']} points as {how}, {counts['lidar_measures_used']} measures; left out: "
             f"{counts['lidar_points_too_few_measures']} points measured in too few of the images, "
             f"{counts['lidar_measures_other_images']} measures in other images; range constraints not applied"]
    return np.concatenate([point_ids.astype(object), ids]), joined, both, counts, lines


__all__ = ["LIDAR_ROLES", "LidarData", "LidarMeasures", "lidar_rows", "read_isis_lidar", "with_lidar"]
