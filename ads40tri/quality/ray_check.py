"""Points with known coordinates checked through sensor models alone: image residuals and ground differences.

A check that needs no adjustment of its own: for points measured in the images whose ground coordinates are known
(e.g. laser altimeter shots, ``ads40tri.io.isis_lidar``), and for any :class:`~ads40tri.model.sensor_model.SensorModel`
of the strips (a priori: ``SensorModel.from_block``; adjusted: ``SensorModel.from_results``):

* **image residuals**: measured minus the known point projected through the model (rows, columns; pixels);
* **ground differences**: where the point's measured rays meet (least squares; each ray a line through its
  projection centre) minus the known point, along the east, north and radial directions at the known point
  (metres), and how far the rays miss each other (twice the rms distance of the meeting point from its rays:
  for two rays, the length of their common perpendicular).

Points are numbered by the caller; the observations name their point, strip (the position in ``models``), CCD line
(its index in the strip's camera), row and column.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ads40tri.geometry.frames import LocalFrame
from ads40tri.geometry.geodesy import ecef_R_enu
from ads40tri.model.sensor import ray_directions
from ads40tri.model.sensor_model import SensorModel


def measured_rays(models: Sequence[SensorModel], strip: np.ndarray, line: np.ndarray, rows: np.ndarray,
                  cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Projection centres and unit ray directions (n, 3), world frame, of image observations."""
    origin, direction = np.full((rows.size, 3), np.nan), np.full((rows.size, 3), np.nan)
    for k, model in enumerate(models):
        sel = np.flatnonzero(strip == k)
        if not sel.size:
            continue
        rot, centre = model.line_pose(rows[sel])
        x, y = model.camera.col_to_focal(line[sel], cols[sel])
        d = ray_directions(rot, np.column_stack([x, y]), model.camera.focal_length_m)
        origin[sel], direction[sel] = centre, d / np.linalg.norm(d, axis=1, keepdims=True)
    return origin, direction


def intersect(origin: np.ndarray, direction: np.ndarray, point: np.ndarray, n_points: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """Where each point's rays meet best (p, 3) and how far they miss each other (p,), metres; NaN below two rays."""
    projector = np.eye(3) - direction[:, :, None] * direction[:, None, :]
    lhs, rhs = np.zeros((n_points, 3, 3)), np.zeros((n_points, 3))
    np.add.at(lhs, point, projector)
    np.add.at(rhs, point, np.einsum("nij,nj->ni", projector, origin))
    enough = np.bincount(point, minlength=n_points) >= 2
    xyz = np.full((n_points, 3), np.nan)
    xyz[enough] = np.linalg.solve(lhs[enough], rhs[enough][..., None])[..., 0]
    off = np.einsum("nij,nj->ni", projector, xyz[point] - origin)          # from each ray to the meeting point
    sq = np.bincount(point, np.einsum("ni,ni->n", off, off), minlength=n_points)
    count = np.maximum(np.bincount(point, minlength=n_points), 1)
    return xyz, np.where(enough, 2.0 * np.sqrt(sq / count), np.nan)


def project(models: Sequence[SensorModel], strip: np.ndarray, line: np.ndarray, xyz: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns (n,) of world points ``xyz`` (n, 3) in the strips and CCD lines given (NaN where unseen)."""
    rows, cols = np.full(strip.size, np.nan), np.full(strip.size, np.nan)
    for k, model in enumerate(models):
        for li, name in enumerate(model.camera.line_names):
            sel = np.flatnonzero((strip == k) & (line == li))
            if sel.size:
                rows[sel], cols[sel] = model.ground_to_image(xyz[sel], name)
    return rows, cols


@dataclass(frozen=True)
class PointCheck:
    """Known points checked through sensor models (see the module notes).

    Attributes
    ----------
    image_residuals_px : numpy.ndarray (n, 2)
        Per observation, measured minus projected row and column, pixels.
    ground_enu_m : numpy.ndarray (p, 3)
        Per point, where its rays meet minus the known point: east, north, radial, metres (NaN below two rays).
    miss_m : numpy.ndarray (p,)
        How far each point's rays miss each other, metres.
    """

    image_residuals_px: np.ndarray
    ground_enu_m: np.ndarray
    miss_m: np.ndarray

    def figures(self) -> dict[str, float]:
        """Means and largest values: image residual magnitudes (as ISIS reports them) and their rows' and columns'
        mean absolute values, px; horizontal and radial ground differences and their 3D size, m; the rays' miss."""
        v = self.image_residuals_px
        size = np.hypot(v[:, 0], v[:, 1])
        g = self.ground_enu_m[np.all(np.isfinite(self.ground_enu_m), axis=1)]
        horizontal, radial = np.hypot(g[:, 0], g[:, 1]), np.abs(g[:, 2])
        return {"image_mean_px": float(size.mean()), "image_max_px": float(size.max()),
                "row_mean_abs_px": float(np.abs(v[:, 0]).mean()), "col_mean_abs_px": float(np.abs(v[:, 1]).mean()),
                "horizontal_mean_m": float(horizontal.mean()), "radial_mean_abs_m": float(radial.mean()),
                "radial_mean_m": float(g[:, 2].mean()), "ground_max_m": float(np.linalg.norm(g, axis=1).max()),
                "miss_mean_m": float(np.nanmean(self.miss_m))}


def check_known_points(models: Sequence[SensorModel], frame: LocalFrame, point: np.ndarray, strip: np.ndarray,
                       line: np.ndarray, rows: np.ndarray, cols: np.ndarray, known_xyz: np.ndarray) -> PointCheck:
    """Image residuals and ground differences of points of known world coordinates ``known_xyz`` (p, 3).

    Parameters
    ----------
    models : sequence of SensorModel
        One per strip (the observations' ``strip`` indexes them).
    frame : LocalFrame
        The block's frame (the east, north and radial directions are taken in its body-fixed Cartesian frame).
    point, strip, line : numpy.ndarray (n,) of int
        Each observation's point (row of ``known_xyz``), strip and CCD line index.
    rows, cols : numpy.ndarray (n,)
        The measured Level 0 rows and columns.
    known_xyz : numpy.ndarray (p, 3)
        The points' known coordinates, world frame, metres.
    """
    r, c = project(models, strip, line, known_xyz[point])
    origin, direction = measured_rays(models, strip, line, rows, cols)
    met, miss = intersect(origin, direction, point, known_xyz.shape[0])
    known = frame.local_to_ecef(known_xyz)
    lat = np.degrees(np.arctan2(known[:, 2], np.hypot(known[:, 0], known[:, 1])))
    lon = np.degrees(np.arctan2(known[:, 1], known[:, 0]))
    diff = frame.local_to_ecef(met) - known
    enu = np.einsum("pji,pj->pi", ecef_R_enu(lat, lon), diff)
    return PointCheck(np.column_stack([rows - r, cols - c]), enu, miss)


__all__ = ["PointCheck", "check_known_points", "intersect", "measured_rays", "project"]
