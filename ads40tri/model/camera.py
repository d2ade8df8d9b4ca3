"""Focal plane of a pushbroom camera with one to N CCD lines (numpy only).

A single line is a valid camera (a satellite or planetary line scanner); it
has no short base (:mod:`ads40tri.model.fixes`), and its stereo comes from
overlapping strips only.

Frames and units
----------------
Focal-plane coordinates ``(x, y)`` are in metres in the sensor frame: ``x``
along the flight direction, ``y`` to the left, the lens looks down ``-z``.
A line that looks forward by ``angle`` sits at ``x = f * tan(angle)``.
Level 0 columns ``col`` are in units of the physical pixel pitch and increase
towards ``+y``; with the nominal geometry ``y = (col - principal_col) * pitch``.
A staggered line (two arrays offset by ``stagger_px`` across the line) uses
the same column units, so its merged samples fall on half-integer columns.
A per-pixel calibration table replaces the nominal geometry by measured
``(x, y)`` at integer columns, linearly interpolated in between.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import InputError


@dataclass(frozen=True)
class CcdLine:
    """One CCD line of the focal plane.

    Parameters
    ----------
    name : str
        Line name used in ``image_points.csv`` (e.g. ``"F"``, ``"N"``, ``"B"``).
    x_m : float
        Along-track focal-plane position in metres (positive = forward).
    pixels : int
        Number of Level 0 columns.
    principal_col : float
        Column at which ``y = 0``.
    stagger_px : float
        Across-track offset of the second staggered array in pixels (0 = none).
    table_cols, table_x_m, table_y_m : numpy.ndarray or None
        Per-pixel calibration: focal-plane ``x``, ``y`` (metres) at columns
        ``table_cols`` (increasing); ``None`` for the nominal geometry.
    first_col : int
        The number of the first column: columns are ``first_col ..
        first_col + pixels - 1``, each the centre of its pixel (0 by default;
        1 for a product that counts from 1).
    """

    name: str
    x_m: float
    pixels: int
    principal_col: float
    stagger_px: float = 0.0
    table_cols: np.ndarray | None = field(default=None, compare=False)
    table_x_m: np.ndarray | None = field(default=None, compare=False)
    table_y_m: np.ndarray | None = field(default=None, compare=False)
    first_col: int = 0
    # the table's column step when its columns are equally spaced (a table at every pixel), else 0
    _table_step: float = field(init=False, repr=False, compare=False, default=0.0)
    # the table's (y, x, col) in increasing y: x and col as functions of y (line condition, focal_to_col)
    _by_y: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(init=False, repr=False, compare=False,
                                                                     default=None)

    def __post_init__(self) -> None:
        c, x, y = self.table_cols, self.table_x_m, self.table_y_m
        if c is not None and c.size >= 2:
            step = float(c[1] - c[0])
            if step > 0 and np.all(np.abs(np.diff(c) - step) <= 1e-12 * max(1.0, abs(float(c[-1])))):
                object.__setattr__(self, "_table_step", step)
        if c is not None and x is not None and y is not None:
            order = np.argsort(y, kind="stable")
            object.__setattr__(self, "_by_y", (y[order], x[order], c[order]))

    def x_at(self, y: np.ndarray) -> np.ndarray:
        """Along-track ``x`` (metres) of the line at focal-plane ``y``: linear between the table's columns.

        Between two table columns both ``x`` and ``y`` are linear in the
        column, so ``x`` is linear in ``y``; beyond the table it is the end
        value, as :meth:`table_at` gives it.
        """
        if self._by_y is None:
            return np.full(np.shape(y), self.x_m)
        return np.interp(y, self._by_y[0], self._by_y[1])

    def y_to_col(self, y: np.ndarray) -> np.ndarray:
        """Columns of the table line at focal-plane ``y`` (linear between table columns, extrapolated beyond)."""
        assert self._by_y is not None  # a line with a table
        ty, _, tc = self._by_y
        col = np.interp(y, ty, tc)
        lo, hi = y < ty[0], y > ty[-1]
        col[lo] = tc[0] + (y[lo] - ty[0]) * (tc[1] - tc[0]) / (ty[1] - ty[0])
        col[hi] = tc[-1] + (y[hi] - ty[-1]) * (tc[-1] - tc[-2]) / (ty[-1] - ty[-2])
        return col

    def table_at(self, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The table's ``(x, y)`` (metres) at columns ``col``, linear between its columns, constant beyond them."""
        assert self.table_cols is not None and self.table_x_m is not None and self.table_y_m is not None
        if not self._table_step:
            return np.interp(col, self.table_cols, self.table_x_m), np.interp(col, self.table_cols, self.table_y_m)
        n = self.table_cols.size
        u = np.clip((col - self.table_cols[0]) / self._table_step, 0.0, n - 1.0)
        k = np.minimum(u.astype(np.int64), n - 2)
        f = u - k
        x, y = self.table_x_m, self.table_y_m
        return x[k] + f * (x[k + 1] - x[k]), y[k] + f * (y[k + 1] - y[k])

    @property
    def last_col(self) -> int:
        """The number of the last column, ``first_col + pixels - 1``."""
        return self.first_col + self.pixels - 1

    def cols(self) -> np.ndarray:
        """Every column of the line, as floats."""
        return np.arange(self.first_col, self.last_col + 1, dtype=float)

    @property
    def has_table(self) -> bool:
        """True if the line uses a per-pixel calibration table."""
        return self.table_cols is not None


@dataclass(frozen=True)
class Camera:
    """A pushbroom camera with one lens and one to N CCD lines.

    Parameters
    ----------
    focal_length_m : float
        Focal length in metres.
    pixel_pitch_m : float
        Physical pixel pitch in metres (the unit of image residuals).
    lines : tuple of CcdLine
        The CCD lines, at least one (names unique).

    Raises
    ------
    InputError
        If there is no line, two lines share a name, or the focal length or
        the pixel pitch is not positive.
    """

    focal_length_m: float
    pixel_pitch_m: float
    lines: tuple

    def __post_init__(self) -> None:
        if len(self.lines) == 0:
            raise InputError("a camera needs at least one CCD line, got none")
        names = [ln.name for ln in self.lines]
        if len(set(names)) != len(names):
            raise InputError(f"CCD line names must be unique, got {names}")
        if self.focal_length_m <= 0 or self.pixel_pitch_m <= 0:
            raise InputError("focal length and pixel pitch must be positive")

    @property
    def line_names(self) -> tuple:
        """Names of the CCD lines in order."""
        return tuple(ln.name for ln in self.lines)

    def view_angles_deg(self) -> np.ndarray:
        """Along-track view angle of each line at its principal column, degrees."""
        x = np.array([ln.x_m for ln in self.lines])
        return np.degrees(np.arctan2(x, self.focal_length_m))

    def col_to_focal(self, line: ArrayLike, col: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Level 0 columns -> focal-plane ``(x, y)`` in metres.

        Parameters
        ----------
        line : numpy.ndarray of int
            CCD line index of each observation.
        col : numpy.ndarray of float
            Level 0 column of each observation.
        """
        line = np.asarray(line)
        col = np.asarray(col, dtype=float)
        x = np.empty(col.shape)
        y = np.empty(col.shape)
        for i, ln in enumerate(self.lines):
            sel = line == i
            if not np.any(sel):
                continue
            if ln.has_table:
                x[sel], y[sel] = ln.table_at(col[sel])
            else:
                x[sel] = ln.x_m
                y[sel] = (col[sel] - ln.principal_col) * self.pixel_pitch_m
        return x, y

    def focal_to_col(self, line: ArrayLike, y: ArrayLike) -> np.ndarray:
        """Focal-plane ``y`` (metres) -> Level 0 column on the given lines."""
        line = np.asarray(line)
        y = np.asarray(y, dtype=float)
        col = np.empty(y.shape)
        for i, ln in enumerate(self.lines):
            sel = line == i
            if not np.any(sel):
                continue
            if ln.has_table:
                col[sel] = ln.y_to_col(y[sel])
            else:
                col[sel] = y[sel] / self.pixel_pitch_m + ln.principal_col
        return col

    def line_x_at(self, line: ArrayLike, y: ArrayLike) -> np.ndarray:
        """Along-track position ``x`` (metres) of the given lines at focal-plane ``y``."""
        y = np.asarray(y, dtype=float)
        if len(self.lines) == 1:
            return self.lines[0].x_at(y)
        line = np.asarray(line)
        x = np.empty(y.shape)
        for i, ln in enumerate(self.lines):
            sel = line == i
            if np.any(sel):
                x[sel] = ln.x_at(y[sel])
        return x


def nominal_camera(
    focal_length_m: float = 0.0625,
    pixel_pitch_m: float = 6.5e-6,
    pixels: int = 12000,
    view_angles_deg: dict | None = None,
    stagger_px: float = 0.5,
) -> Camera:
    """An ADS40-class camera with lines at the given along-track view angles.

    Parameters
    ----------
    focal_length_m : float
        Focal length, metres (ADS40: 62.5 mm).
    pixel_pitch_m : float
        Pixel pitch, metres.
    pixels : int
        Pixels per line.
    view_angles_deg : dict of str to float
        Line name -> view angle in degrees (positive forward), one line or
        more. Default: the first-generation ADS40 panchromatic lines F +28,
        N 0, B -14.
    stagger_px : float
        Stagger of the panchromatic arrays, pixels.
    """
    if view_angles_deg is None:
        view_angles_deg = {"F": 28.0, "N": 0.0, "B": -14.0}
    lines = tuple(
        CcdLine(
            name=name,
            x_m=float(focal_length_m * np.tan(np.radians(angle))),
            pixels=int(pixels),
            principal_col=(pixels - 1) / 2.0,
            stagger_px=stagger_px,
        )
        for name, angle in view_angles_deg.items()
    )
    return Camera(focal_length_m=focal_length_m, pixel_pitch_m=pixel_pitch_m, lines=lines)


__all__ = ["Camera", "CcdLine", "nominal_camera"]
