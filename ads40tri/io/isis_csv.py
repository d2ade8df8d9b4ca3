"""The CSV files ISIS ``jigsaw`` writes beside its bundle output: ``bundleout_points.csv`` and ``residuals.csv``.

The layout follows jigsaw's (``BundleSolutionInfo::outputPointsCSV`` and ``outputResiduals`` in ISIS), so that a
script reading jigsaw's files reads these: three header lines whose columns, read downwards, name each field and
its unit, then one line per point or per measure.

``bundleout_points.csv``
    Point Label, Point Status (``FIXED``, ``CONSTRAINED`` or ``FREE``), Accepted Measures, Rejected Measures,
    Residual RMS (px, of the accepted measures' sample and line residuals together), 3-d Latitude and Longitude
    (planetocentric, east, 0 .. 360, degrees), Radius (km), with sigmas the Sigma Latitude, Longitude and Radius
    (m), then the Correction Latitude, Longitude and Radius (adjusted minus a priori, m: latitude and longitude
    differences times the local radius, the longitude's also times the cosine of the latitude) and the body-fixed
    Coordinate X, Y, Z (km).
``residuals.csv``
    Point Label, Image Filename, Image Serial Number, x and y image coordinate (the measure's undistorted
    focal-plane position, mm), Measured Sample and Line (ISIS pixels, the centre of the first pixel at 1), sample
    and line residual (measured minus computed, px), Residual Vector Magnitude (px) and ``*`` in an eleventh field
    for a rejected measure.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

POINT_HEADER = (
    ",,,,,3-d,3-d,3-d,{sigma}Correction,Correction,Correction,Coordinate,Coordinate,Coordinate\n"
    "Point,Point,Accepted,Rejected,Residual,Latitude,Longitude,Radius,{sigma_names}Latitude,Longitude,Radius,X,Y,Z\n"
    "Label,Status,Measures,Measures,RMS,(dd),(dd),(km),{sigma_units}(m),(m),(m),(km),(km),(km)\n")
RESIDUAL_HEADER = (",,,x image,y image,Measured,Measured,sample,line,Residual Vector\n"
                   "Point,Image,Image,coordinate,coordinate,Sample,Line,residual,residual,Magnitude\n"
                   "Label,Filename,Serial Number,(mm),(mm),(pixels),(pixels),(pixels),(pixels),(pixels),Rejected\n")
STATUSES = ("FIXED", "CONSTRAINED", "FREE")


def spherical(xyz_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Planetocentric latitude (rad), east longitude in 0 .. 2 pi (rad) and radius (m) of body-fixed points (n, 3)."""
    x, y, z = xyz_m[:, 0], xyz_m[:, 1], xyz_m[:, 2]
    lon = np.mod(np.arctan2(y, x), 2.0 * np.pi)
    return np.arctan2(z, np.hypot(x, y)), lon, np.linalg.norm(xyz_m, axis=1)


def _number(value: float) -> str:
    return f"{value:16.8f}" if np.isfinite(value) else ""


def points_csv(labels: Sequence[str], statuses: Sequence[str], accepted: np.ndarray, rejected: np.ndarray,
               residual_rms_px: np.ndarray, xyz_m: np.ndarray, corrections_m: np.ndarray,
               sigmas_m: np.ndarray | None) -> str:
    """The text of ``bundleout_points.csv``.

    Parameters
    ----------
    labels, statuses : sequence of str
        Point ids and their status (one of :data:`STATUSES`).
    accepted, rejected : numpy.ndarray (n,)
        Measures of each point used and rejected.
    residual_rms_px : numpy.ndarray (n,)
    xyz_m : numpy.ndarray (n, 3)
        Adjusted points, body-fixed, m.
    corrections_m : numpy.ndarray (n, 3)
        Latitude, longitude and radius corrections, m.
    sigmas_m : numpy.ndarray (n, 3) or None
        Latitude, longitude and radius sigmas, m; None leaves the sigma columns out (as jigsaw does without error
        propagation).
    """
    lat, lon, radius = spherical(xyz_m)
    with_sigma = sigmas_m is not None
    out = [POINT_HEADER.format(sigma="Sigma,Sigma,Sigma," if with_sigma else "",
                               sigma_names="Latitude,Longitude,Radius," if with_sigma else "",
                               sigma_units="(m),(m),(m)," if with_sigma else "")]
    for i, label in enumerate(labels):
        values = [np.degrees(lat[i]), np.degrees(lon[i]), radius[i] / 1e3]
        if sigmas_m is not None:
            values += list(sigmas_m[i])
        values += list(corrections_m[i]) + list(xyz_m[i] / 1e3)
        out.append(f"{label},{statuses[i]},{int(accepted[i])},{int(rejected[i])},{residual_rms_px[i]:6.2f},"
                   + ",".join(_number(v) for v in values) + "\n")
    return "".join(out)


def residuals_csv(labels: Sequence[str], files: Sequence[str], serials: Sequence[str], focal_mm: np.ndarray,
                  sample: np.ndarray, line: np.ndarray, residual_px: np.ndarray, rejected: np.ndarray) -> str:
    """The text of ``residuals.csv``: per measure its point, image, focal-plane position (mm), measured sample and
    line, residuals ``(sample, line)`` (measured minus computed, px) and whether it was rejected."""
    out = [RESIDUAL_HEADER]
    magnitude = np.hypot(residual_px[:, 0], residual_px[:, 1])
    for i, label in enumerate(labels):
        values = (focal_mm[i, 0], focal_mm[i, 1], sample[i], line[i], residual_px[i, 0], residual_px[i, 1],
                  magnitude[i])
        out.append(f"{label},{files[i]},{serials[i]}," + ",".join(_number(v) for v in values)
                   + (",*" if rejected[i] else "") + "\n")
    return "".join(out)


__all__ = ["POINT_HEADER", "RESIDUAL_HEADER", "STATUSES", "points_csv", "residuals_csv",
           "spherical"]
