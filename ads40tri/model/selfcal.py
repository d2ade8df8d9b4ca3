"""Self-calibration of the camera: additional parameters per CCD line (numpy only).

The a priori camera turns a Level 0 column into focal-plane coordinates
``(x0, y0)`` (metres, sensor frame; :mod:`ads40tri.model.camera`). The additional
parameters correct them, per CCD line ``L``::

    x = x0 + offset_x_L + rotation_L * y0 + bending_L * (y0 / h_L)^2
    y = y0 + offset_y_L

and the line is imaged with the focal length ``f + focal (+ focal_L)``:
``offset_x``/``offset_y`` shift the line along and across track (metres),
``rotation`` turns it in the focal plane about its principal point
(radians), ``bending`` bends it into a parabola that reaches ``bending``
metres at the line ends (``h_L`` is half the line's length), ``focal`` is
one correction of the focal length common to all lines, ``focal_per_line``
one per line (metres). All parameters are zero for the a priori camera.

A common shift of all lines across track is a roll of the misalignment, a
common shift along track nearly a pitch; both are held by the priors of the
misalignment and of these parameters (the determinability report says so).

A block of several cameras has these parameters for each camera, the same
selection for all: the vector holds one camera's after the other's, and
the lines are numbered over all cameras, camera after camera
(:class:`CameraParameters`, :func:`block_parameters`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ads40tri.errors import SettingsError
from ads40tri.model.camera import Camera, CcdLine

PER_LINE = ("offset_x", "offset_y", "focal_per_line", "rotation", "bending")
COMMON = ("focal",)
PARAMETER_NAMES = ("offset_x", "offset_y", "focal", "focal_per_line", "rotation", "bending")
ALL = ("offset_x", "offset_y", "focal", "rotation", "bending")  # what "all" selects
UNITS = {"offset_x": "m", "offset_y": "m", "focal": "m", "focal_per_line": "m", "rotation": "rad", "bending": "m"}


def parse_selection(text: str | Iterable[object] | None) -> tuple[str, ...]:
    """Parameter names from ``"all"``, ``"none"``, a comma list or a sequence.

    Raises
    ------
    SettingsError
        For a name that does not exist (listing the valid ones), or both
        ``focal`` and ``focal_per_line`` (their sum would be undetermined).
    """
    if text is None:
        return ()
    if isinstance(text, str):
        items = [t.strip() for t in text.split(",") if t.strip()]
    else:
        items = [str(t).strip() for t in text]
    if items == ["all"]:
        return ALL
    if items in (["none"], []):
        return ()
    bad = [t for t in items if t not in PARAMETER_NAMES]
    if bad:
        raise SettingsError(
            f"self-calibration parameter {bad[0]!r} does not exist; valid: {', '.join(PARAMETER_NAMES)}, all, none"
        )
    if "focal" in items and "focal_per_line" in items:
        raise SettingsError("self-calibration: choose either focal (common) or focal_per_line, not both")
    return tuple(n for n in PARAMETER_NAMES if n in items)


@dataclass(frozen=True)
class CameraParameters:
    """Which camera parameters are estimated and their order in the parameter vector.

    The vector holds, camera after camera, the common parameters first,
    then, line after line, the per-line parameters in the order of
    :data:`PER_LINE`. ``line_names`` lists the lines of all cameras, camera
    after camera; ``lines_per_camera`` says how many each camera has and
    ``camera_names`` names them (empty: one camera, whose labels carry no
    name). A line index (``line``) is a position in ``line_names``.
    """

    names: tuple  # selected names (subset of PARAMETER_NAMES), the same for every camera
    line_names: tuple  # the lines of all cameras, camera after camera
    camera_names: tuple = ()  # names of several cameras; empty for one camera
    lines_per_camera: tuple = ()  # number of lines of each camera; empty: one camera with all lines

    @property
    def common(self) -> tuple[str, ...]:
        return tuple(n for n in COMMON if n in self.names)

    @property
    def per_line(self) -> tuple[str, ...]:
        return tuple(n for n in PER_LINE if n in self.names)

    @property
    def n_cameras(self) -> int:
        return len(self.lines_per_camera) or 1

    def _lines_per_camera(self) -> np.ndarray:
        return np.array(self.lines_per_camera or (len(self.line_names),), dtype=np.int64)

    def camera_sizes(self) -> np.ndarray:
        """Number of parameters of each camera, (C,)."""
        return len(self.common) + len(self.per_line) * self._lines_per_camera()

    def camera_offsets(self) -> np.ndarray:
        """Where each camera's parameters start in the vector, (C,)."""
        sizes = self.camera_sizes()
        return np.cumsum(sizes) - sizes

    def line_cameras(self) -> np.ndarray:
        """Camera of each line, (L,)."""
        return np.repeat(np.arange(self.n_cameras), self._lines_per_camera())

    def first_lines(self) -> np.ndarray:
        """Index of each camera's first line, (C,)."""
        n = self._lines_per_camera()
        return np.cumsum(n) - n

    @property
    def size(self) -> int:
        return int(self.camera_sizes().sum())

    def index(self, name: str, line: int | None = None, camera: int | None = None) -> int:
        """Position of a parameter: ``line`` for the per-line ones, ``camera`` (or the camera of ``line``) for the common ones."""
        if name in self.common:
            cam = camera if camera is not None else (int(self.line_cameras()[line]) if line is not None else 0)
            return int(self.camera_offsets()[cam]) + self.common.index(name)
        if line is None:
            raise ValueError(f"{name} is a per-line parameter: its line is needed")
        cam = int(self.line_cameras()[line])
        local = line - int(self.first_lines()[cam])
        return int(self.camera_offsets()[cam]) + len(self.common) + local * len(self.per_line) + self.per_line.index(name)

    def camera_prefix(self, camera: int) -> str:
        """``"camera"``, or ``"camera NAME"`` when there are several."""
        return f"camera {self.camera_names[camera]}" if self.camera_names else "camera"

    def labels(self) -> list[str]:
        """One readable name per element, e.g. ``"camera focal"``, ``"camera line F offset_x"``.

        With several cameras the camera's name follows ``camera``:
        ``"camera A focal"``, ``"camera A line F offset_x"``.
        """
        out: list[str] = []
        lines = self.line_cameras()
        for c in range(self.n_cameras):
            prefix = self.camera_prefix(c)
            out += [f"{prefix} {n}" for n in self.common]
            for li in np.nonzero(lines == c)[0]:
                out += [f"{prefix} line {self.line_names[li]} {n}" for n in self.per_line]
        return out

    def columns(self, line: np.ndarray) -> np.ndarray:
        """Per observation, the positions (N, p) of the parameters its line depends on."""
        line = np.asarray(line)
        cam = self.line_cameras()[line] if line.size else np.zeros(0, np.int64)
        start = self.camera_offsets()[cam][:, None]
        local = (line - self.first_lines()[cam])[:, None]
        common = start + np.arange(len(self.common))
        per = start + len(self.common) + local * len(self.per_line) + np.arange(len(self.per_line))
        return np.concatenate([common, per], axis=1)

    def camera_dict(self, values: np.ndarray, camera: int = 0) -> dict:
        """``{"focal": v, "lines": {"F": {"offset_x": v, ...}}}`` of one camera in a parameter vector."""
        out: dict[str, float | dict[str, dict[str, float]]] = {
            n: float(values[self.index(n, camera=camera)]) for n in self.common}
        out["lines"] = {self.line_names[i]: {n: float(values[self.index(n, int(i))]) for n in self.per_line}
                        for i in np.nonzero(self.line_cameras() == camera)[0]}
        return out

    def as_dict(self, values: np.ndarray) -> dict:
        """:meth:`camera_dict` of one camera; of several, ``{camera name: camera_dict}``."""
        if not self.camera_names:
            return self.camera_dict(values)
        return {name: self.camera_dict(values, c) for c, name in enumerate(self.camera_names)}


def block_parameters(names: tuple, cameras: Sequence[Camera], camera_names: tuple = ()) -> CameraParameters:
    """The parameters ``names`` of every camera of a block (``camera_names`` only when there are several)."""
    cameras = list(cameras)
    lines = tuple(n for cam in cameras for n in cam.line_names)
    if len(cameras) == 1:
        return CameraParameters(tuple(names), lines)
    return CameraParameters(tuple(names), lines, tuple(camera_names), tuple(len(c.lines) for c in cameras))


def half_lengths_m(camera: Camera | Sequence[Camera]) -> np.ndarray:
    """Half the length of each CCD line (of all cameras, camera after camera), metres (the bending reaches its value there)."""
    cams = [camera] if isinstance(camera, Camera) else list(camera)
    return np.array([0.5 * (ln.pixels - 1) * cam.pixel_pitch_m for cam in cams for ln in cam.lines])


def focal_lengths_m(camera: Camera | Sequence[Camera]) -> np.ndarray:
    """The focal length of each line's camera (lines of all cameras, camera after camera), metres."""
    cams = [camera] if isinstance(camera, Camera) else list(camera)
    return np.array([cam.focal_length_m for cam in cams for _ in cam.lines])


@dataclass(frozen=True)
class Corrections:
    """The corrections at the observations (arrays of length N).

    ``dx``, ``dy`` (metres) add to the a priori focal-plane coordinates;
    ``focal_m`` is the focal length of each observation; ``jac`` (N, 2, p)
    is ``d(dx, dy) / d(parameters)`` on ``cols`` (N, p), and ``focal_col``
    (N,) the position in ``cols`` of the focal parameter that applies (-1:
    none).
    """

    dx: np.ndarray
    dy: np.ndarray
    focal_m: np.ndarray
    jac: np.ndarray
    cols: np.ndarray
    focal_col: int


def corrections(params: CameraParameters, values: np.ndarray, camera: Camera | Sequence[Camera], line: np.ndarray,
                y0_m: np.ndarray) -> Corrections:
    """Evaluate the additional parameters at observations on ``line`` with a priori ``y0_m``.

    ``camera`` is the camera, or the cameras of ``params`` in order (then
    ``line`` indexes the lines of all of them, camera after camera).
    """
    line = np.asarray(line)
    n = line.size
    cols = params.columns(line)
    vals = values[cols] if params.size else np.zeros((n, 0))
    jac = np.zeros((n, 2, cols.shape[1]))
    dx, dy = np.zeros(n), np.zeros(n)
    f = np.full(n, camera.focal_length_m) if isinstance(camera, Camera) else focal_lengths_m(camera)[line]
    terms = {  # axis and d(correction)/d(parameter), made only for the selected parameters
        "offset_x": (0, lambda: 1.0),
        "offset_y": (1, lambda: 1.0),
        "rotation": (0, lambda: y0_m),
        "bending": (0, lambda: (y0_m / half_lengths_m(camera)[line]) ** 2),
    }
    focal_col = -1
    for j, name in enumerate(params.common + params.per_line):
        if name in ("focal", "focal_per_line"):
            f = f + vals[:, j]
            focal_col = j
            continue
        axis, make = terms[name]
        g = make()
        jac[:, axis, j] = g
        if axis == 0:
            dx = dx + g * vals[:, j]
        else:
            dy = dy + g * vals[:, j]
    return Corrections(dx, dy, f, jac, cols, focal_col)


def adjusted_camera(camera: Camera, params: CameraParameters, values: np.ndarray, index: int = 0) -> Camera:
    """The camera with the parameters applied, as per-pixel calibration tables.

    The common focal correction changes the focal length; the per-line
    corrections (and a per-line focal length, by scaling the line's
    coordinates) go into a table at every integer column. Reading a block
    with this camera and zero parameters gives the same projections.
    ``index`` is the camera's position among the cameras of ``params``.
    """
    values = np.asarray(values, dtype=float)
    focal = values[params.index("focal", camera=index)] if "focal" in params.common else 0.0
    f_common = camera.focal_length_m + focal
    # the camera's own parameters, as the parameters of a camera of its own
    own = CameraParameters(params.names, camera.line_names)
    start = int(params.camera_offsets()[index])
    values = values[start : start + own.size]
    lines = []
    for i, ln in enumerate(camera.lines):
        cols = ln.cols()
        x0, y0 = camera.col_to_focal(np.full(cols.size, i), cols)
        c = corrections(own, values, camera, np.full(cols.size, i), y0)
        scale = f_common / c.focal_m
        x, y = (x0 + c.dx) * scale, (y0 + c.dy) * scale
        if not np.all(np.diff(y) > 0) and not np.all(np.diff(y) < 0):
            raise SettingsError(f"the adjusted camera's line {ln.name} is not monotonic across the line")
        lines.append(CcdLine(ln.name, float(np.interp(ln.principal_col, cols, x)), ln.pixels, ln.principal_col,
                             ln.stagger_px, cols, x, y, ln.first_col))
    return Camera(float(f_common), camera.pixel_pitch_m, tuple(lines))


__all__ = ["ALL", "PARAMETER_NAMES", "CameraParameters", "Corrections", "adjusted_camera", "block_parameters",
           "corrections", "focal_lengths_m", "parse_selection"]
