"""A public sensor model of one strip: ground <-> image for arrays of points.

A :class:`SensorModel` joins a strip's camera, its Level 0 time convention
and a pose of the sensor as a function of time (``world_R_sensor`` and the
projection centre in the block's world frame):

- :meth:`SensorModel.from_block`: the a priori orientation, the GPS/IMU
  trajectory with the a priori lever arm and misalignment
  (:meth:`ads40tri.model.trajectory.Trajectory.sensor_poses`);
- :meth:`SensorModel.from_results`: the adjusted orientation, the fix model
  with the adjusted corrections as :func:`ads40tri.report.orientation.line_poses`
  computes it, and the adjusted camera if self-calibration ran.

Rows are Level 0 rows (:meth:`ads40tri.model.block.Strip.time_to_row`, the
convention of the block's observations), columns Level 0 columns of the
camera. Points are in the block's world frame (metres) or in any CRS PROJ
knows, through the block's :class:`ads40tri.geometry.frames.LocalFrame`.

Finding the row of a ground point
---------------------------------
The line time is the root of the line condition ``g(t)``
(:func:`ads40tri.model.projection.line_condition`). The model tabulates the
pose at a few thousand times of the strip once; a search on the table
(regula falsi with bisection steps) brackets each root between two
tabulated times (exact values, so a point outside the strip's span is known
from the table's ends), linear interpolation gives the first guess, and
secant steps on the exact pose refine it (three pose evaluations per point,
a few more where the pose has a kink). Points where that does not converge
are handed to :func:`ads40tri.model.projection.ground_to_image`
(bracketed Newton steps).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from os import PathLike
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.frames import CRS_EXAMPLES, LocalFrame
from ads40tri.geometry.geodesy import ecef_R_enu
from ads40tri.model import projection
from ads40tri.model.block import Block, Strip
from ads40tri.model.camera import Camera
from ads40tri.model.sensor import intersect_terrain, ray_directions

if TYPE_CHECKING:
    import pyproj

    from ads40tri.report.results import Results

PoseFunction = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
CHUNK = 65536  # points per pass (temporaries stay in cache)
TABLE_LINES = 16  # Level 0 lines between tabulated poses
TABLE_SIZE = (64, 8192)  # fewest and most tabulated poses
SPAN_MARGIN_S = 2 * projection.DERIVATIVE_STEP_S  # kept from the ends of the pose's span (its derivatives)
CONVERGED_M = 1e-10  # focal-plane residual (about 1e-5 pixel) below which the secant steps have converged
TIGHT_M = 1e-13  # residual (about 1e-8 pixel) above which a point takes further secant steps
NOISE_M = 1e-13  # change of the residual below which a secant step says nothing about its rate
EXTRA_STEPS = 3
HEIGHT_TOLERANCE_M = 1e-8  # ellipsoidal height of the intersection
HEIGHT_ITERATIONS = 30


@dataclass(frozen=True)
class Dem:
    """A regular grid of heights in the block's world frame, interpolated bilinearly.

    Parameters
    ----------
    x0_m, y0_m : float
        World coordinates of the grid node ``heights[0, 0]``, metres.
    dx_m, dy_m : float
        Node spacing along x (columns of ``heights``) and y (rows), metres (non-zero).
    heights : numpy.ndarray, shape (ny, nx)
        World ``z`` of node ``(x0 + i dx, y0 + j dy)`` at ``heights[j, i]``, metres.
        Outside the grid the height is NaN (and so is a ray's intersection).
    """

    x0_m: float
    y0_m: float
    dx_m: float
    dy_m: float
    heights: np.ndarray

    def __post_init__(self) -> None:
        h = np.asarray(self.heights, dtype=float)
        if h.ndim != 2 or min(h.shape) < 2:
            raise InputError(f"the DEM's heights must be a 2-D grid of at least 2 x 2 nodes, got shape {h.shape}")
        if not (np.isfinite(self.dx_m) and np.isfinite(self.dy_m) and self.dx_m != 0 and self.dy_m != 0):
            raise InputError(f"the DEM's spacing must be finite and non-zero, got dx {self.dx_m}, dy {self.dy_m}")
        object.__setattr__(self, "heights", h)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """World ``z`` (metres) at world ``x``, ``y`` (metres), bilinear; NaN outside the grid."""
        u = (np.asarray(x, dtype=float) - self.x0_m) / self.dx_m
        v = (np.asarray(y, dtype=float) - self.y0_m) / self.dy_m
        ny, nx = self.heights.shape
        inside = (u >= 0) & (u <= nx - 1) & (v >= 0) & (v <= ny - 1)
        i = np.clip(np.floor(np.where(inside, u, 0.0)).astype(int), 0, nx - 2)
        j = np.clip(np.floor(np.where(inside, v, 0.0)).astype(int), 0, ny - 2)
        a, b = np.where(inside, u - i, 0.0), np.where(inside, v - j, 0.0)
        h = self.heights
        z = ((1 - a) * (1 - b) * h[j, i] + a * (1 - b) * h[j, i + 1] + (1 - a) * b * h[j + 1, i]
             + a * b * h[j + 1, i + 1])
        return np.where(inside, z, np.nan)


class SensorModel:
    """Ground <-> image of one strip, vectorised over points.

    Parameters
    ----------
    camera : Camera
        The focal plane (the adjusted one for an adjusted model).
    strip : Strip
        The strip: its name, Level 0 rows and their times.
    poses : callable
        ``t (N,) -> (world_R_sensor (N, 3, 3), centre (N, 3))``, times in
        seconds from the strip epoch, world frame, metres.
    time_span_s : (float, float)
        Times ``poses`` may be evaluated at.
    frame : LocalFrame or None
        The block's mapping CRS and local frame (None for a block in a local
        Cartesian frame only).
    description : str
        What the orientation is, for ``repr`` and messages.

    Notes
    -----
    Use :meth:`from_block` or :meth:`from_results`; the constructor takes any
    pose function (e.g. a simulated block's true flight, ``Truth.flights``).
    """

    def __init__(self, camera: Camera, strip: Strip, poses: PoseFunction, time_span_s: tuple[float, float],
                 frame: LocalFrame | None = None, description: str = "orientation") -> None:
        self.camera = camera
        self.strip = strip
        self.poses = poses
        self.frame = frame
        self.description = description
        rows_t = strip.row_to_time(np.array([strip.first_row - 0.5, strip.last_row + 0.5]))  # the pixels' extent
        lo, hi = max(float(rows_t[0]), time_span_s[0]), min(float(rows_t[1]), time_span_s[1])
        if not hi > lo:
            raise InputError(f"strip {strip.name}: its rows (times {rows_t[0]:.6f} .. {rows_t[1]:.6f} s) and the "
                             f"{description} ({time_span_s[0]:.6f} .. {time_span_s[1]:.6f} s) have no time in common")
        self.time_span_s = (lo, hi)
        self._table: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._transformers: dict[str, tuple[pyproj.Transformer, bool]] = {}

    def __repr__(self) -> str:
        return (f"SensorModel(strip {self.strip.name!r}, lines {list(self.camera.line_names)}, "
                f"{self.description})")

    # ------------------------------------------------------------ constructors

    @classmethod
    def from_block(cls, block: Block | str | PathLike[str], strip: str) -> SensorModel:
        """The a priori model of a strip: GPS/IMU with the a priori lever arm and misalignment.

        Parameters
        ----------
        block : Block, str or os.PathLike
            The block, or its folder.
        strip : str
            Strip name.

        Raises
        ------
        InputError
            For an unknown strip (the valid names are listed).
        """
        if not isinstance(block, Block):
            from ads40tri.io.block_files import read_block  # files stand above the model

            block = read_block(block)
        st = block.strips[_strip_index(block, strip)]
        cal, traj = block.calibration, st.trajectory

        def poses(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return traj.sensor_poses(t, cal.lever_arm_m, cal.sensor_R_imu, "a line of the sensor model")

        t0, t1 = traj.span
        return cls(block.cameras[st.camera_index], st, poses, (t0 + SPAN_MARGIN_S, t1 - SPAN_MARGIN_S), block.frame,
                   "a priori orientation (GPS/IMU)")

    @classmethod
    def from_results(cls, results: Results, strip: str) -> SensorModel:
        """The adjusted model of a strip: the fix model with the adjusted corrections and camera.

        Parameters
        ----------
        results : Results
            An adjustment's results.
        strip : str
            Strip name.

        Raises
        ------
        InputError
            For an unknown strip (the valid names are listed).
        """
        from ads40tri.report.orientation import line_poses  # the report stands above the model

        problem, state = results.problem, results.solution.state
        block = problem.block
        i = _strip_index(block, strip)
        st = block.strips[i]

        def poses(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            _, rot, centre, _ = line_poses(problem, state, i, st.time_to_row(t))
            return rot, centre

        t0, t1 = st.trajectory.span
        sw = problem.switches
        if not (sw.interpolate_with_trajectory and (sw.use_gps or sw.use_imu)):  # poses between the fixes only
            ft = problem.fix_time_s[problem.fixes_of_strip(i)]
            t0, t1 = max(t0, float(ft[0])), min(t1, float(ft[-1]))
        adjusted = results.adjusted_cameras()  # the strip's own camera, adjusted if it was calibrated
        camera = adjusted[block.camera_names[st.camera_index]] if adjusted else block.cameras[st.camera_index]
        return cls(camera, st, poses, (t0 + SPAN_MARGIN_S, t1 - SPAN_MARGIN_S), block.frame,
                   "adjusted orientation")

    # ------------------------------------------------------------ the model

    def line_pose(self, rows: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``world_R_sensor`` (n, 3, 3) and projection centres (n, 3) (world frame, metres) of Level 0 rows.

        Raises
        ------
        InputError
            For a row outside the strip's rows with a pose (the range is named).
        """
        rows = _vector(rows, "rows")
        t = self.strip.row_to_time(rows)
        lo, hi = self.time_span_s
        bad = ~((t >= lo) & (t <= hi))
        if np.any(bad):
            r0, r1 = self.strip.time_to_row(np.array([lo, hi]))
            raise InputError(f"row {rows[np.argmax(bad)]!r} of strip {self.strip.name} has no pose; valid rows "
                             f"are {r0:.3f} .. {r1:.3f}")
        return self.poses(t)

    def ground_to_image(self, points: ArrayLike, line: str | None = None,
                        crs: str | pyproj.CRS | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Level 0 rows and columns (n,) of ground points on one CCD line.

        Parameters
        ----------
        points : array_like, shape (n, 3)
            Points in the block's world frame (metres), or in ``crs`` in its
            own axis order (``"EPSG:4979"``: latitude, longitude in degrees,
            ellipsoidal height in metres).
        line : str, optional
            CCD line name; needed when the camera has several lines.
        crs : str or pyproj.CRS, optional
            The CRS of ``points`` (the block needs a mapping CRS).

        Returns
        -------
        rows, cols : numpy.ndarray, shape (n,)
            Level 0 row (float, the strip's time convention) and column. NaN
            for a point the line does not see in the strip: imaged outside
            the strip's rows (or the span of its orientation), outside the
            line's columns ``-0.5 .. pixels - 0.5``, behind the camera, or
            where the line condition has no regular root (a fold of the
            image).
        """
        li = self._line_index(line)
        world = self._to_world(_points(points), crs)
        n = world.shape[0]
        t = np.full(n, np.nan)
        col = np.full(n, np.nan)
        for s in range(0, n, CHUNK):
            sl = slice(s, min(s + CHUNK, n))
            t[sl], col[sl] = self._image_chunk(li, world[sl])
        ccd = self.camera.lines[li]
        seen = np.isfinite(t) & (col >= ccd.first_col - 0.5) & (col <= ccd.last_col + 0.5)
        rows = np.where(seen, self.strip.time_to_row(np.where(seen, t, self.time_span_s[0])), np.nan)
        return rows, np.where(seen, col, np.nan)

    def image_to_ground(self, rows: ArrayLike, cols: ArrayLike, line: str | None = None,
                        height: float | ArrayLike | None = None, crs: str | pyproj.CRS | None = None,
                        dem: Dem | tuple | None = None) -> np.ndarray:
        """Ground points (n, 3) of Level 0 image positions: their rays intersected with a surface.

        Parameters
        ----------
        rows, cols : array_like, shape (n,)
            Level 0 rows and columns.
        line : str, optional
            CCD line name; needed when the camera has several lines.
        height : float or array_like, optional
            The surface: for a block with a mapping CRS the ellipsoidal height
            (metres, on the frame's ellipsoid; solved through the frame's exact
            geodesy), otherwise the plane ``z = height`` of the world frame.
        crs : str or pyproj.CRS, optional
            Return the points in this CRS (its axis order) instead of the
            world frame.
        dem : Dem or (x0, y0, dx, dy, heights), optional
            Instead of ``height``: a regular grid of world-frame heights
            (:class:`Dem`), bilinear; points whose ray leaves the grid are NaN.

        Returns
        -------
        numpy.ndarray, shape (n, 3)
            World frame (metres) or ``crs``; NaN for rows without a pose.

        Raises
        ------
        InputError
            For neither or both of ``height`` and ``dem``, and bad shapes.
        """
        li = self._line_index(line)
        rows, cols = _vector(rows, "rows"), _vector(cols, "cols")
        if rows.size != cols.size and 1 not in (rows.size, cols.size):
            raise InputError(f"rows and cols must have the same length, got {rows.size} and {cols.size}")
        rows, cols = np.broadcast_arrays(rows, cols)
        if (height is None) == (dem is None):
            raise InputError("give the surface of image_to_ground: either height (metres) or dem, not "
                             f"{'both' if dem is not None else 'neither'}")
        n = rows.size
        h = None
        if height is not None:
            hv = np.asarray(height, dtype=float)
            if hv.ndim > 1 or hv.size not in (1, n):
                raise InputError(f"height must be a number or one per row ({n}), got shape {hv.shape}")
            h = np.broadcast_to(hv.ravel(), (n,))
        t = self.strip.row_to_time(rows)
        ok = np.nonzero((t >= self.time_span_s[0]) & (t <= self.time_span_s[1]) & np.isfinite(cols))[0]
        out = np.full((n, 3), np.nan)
        if ok.size:
            lines = np.full(ok.size, li)
            if dem is not None:
                grid = dem if isinstance(dem, Dem) else Dem(*dem)
                start = float(np.nanmean(grid.heights))
                out[ok] = projection.image_to_ground(self.poses, self.camera, lines, cols[ok], t[ok], grid.height,
                                                     start)
            else:
                assert h is not None  # one of height and dem, checked above
                rot, centre = self.poses(t[ok])
                x, y = self.camera.col_to_focal(lines, cols[ok])
                d = ray_directions(rot, np.column_stack([x, y]), self.camera.focal_length_m)
                hk = h[ok]
                out[ok] = intersect_terrain(centre, d, lambda x, y: hk)
                if self.frame is not None:
                    out[ok] = _ellipsoidal_intersection(self.frame, centre, d, out[ok], hk)
        return self._from_world(out, crs)

    # ------------------------------------------------------------ internals

    def _line_index(self, line: str | None) -> int:
        names = self.camera.line_names
        if line is None:
            if len(names) == 1:
                return 0
            raise InputError(f"the camera has {len(names)} CCD lines; name one: {', '.join(names)}")
        if line not in names:
            raise InputError(f"CCD line {line!r} is unknown; valid: {', '.join(names)}")
        return names.index(line)

    def _pose_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tabulated times (M,), attitudes (M, 3, 3) and centres (M, 3) over the span (made once)."""
        if self._table is None:
            lo, hi = self.time_span_s
            lines = (hi - lo) / max(abs(self.strip.line_period_s), 1e-300)
            m = int(np.clip(lines / TABLE_LINES + 2, *TABLE_SIZE))
            times = np.linspace(lo, hi, m)
            rot, centre = self.poses(times)
            self._table = (times, np.asarray(rot, dtype=float), np.asarray(centre, dtype=float))
        return self._table

    def _image_chunk(self, li: int, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Line times and columns (NaN: not imaged in the span) of points (N, 3)."""
        times, rot, centre = self._pose_table()
        cam, n, m = self.camera, pts.shape[0], times.size
        lines = np.full(n, li)

        def table_g(j: np.ndarray, sel: np.ndarray | slice = slice(None)) -> np.ndarray:
            p = np.einsum("nji,nj->ni", rot[j], pts[sel] - centre[j])
            f = cam.focal_length_m
            g = -f * p[:, 0] / p[:, 2] - cam.line_x_at(lines[sel], -f * p[:, 1] / p[:, 2])
            return np.where(p[:, 2] < 0, g, np.nan)

        g_lo, g_hi = table_g(np.zeros(n, int)), table_g(np.full(n, m - 1))
        inside = (g_lo >= 0) & (g_hi <= 0)
        lo, hi = np.zeros(n, int), np.full(n, m - 1)
        glo, ghi = g_lo.copy(), g_hi.copy()
        step = 0
        while True:  # the bracket g(times[lo]) >= 0 >= g(times[hi]) narrowed to neighbouring table entries
            open_ = np.nonzero(inside & (hi - lo > 1))[0]
            if not open_.size:
                break
            a, b = lo[open_], hi[open_]
            if step % 4 == 3:  # a bisection now and then bounds the number of steps
                mid = (a + b) // 2
            else:  # regula falsi on the table (g is nearly linear in time), from either side in turn
                frac = glo[open_] / np.where(glo[open_] > ghi[open_], glo[open_] - ghi[open_], 1.0)
                pos = a + np.clip(frac, 0.0, 1.0) * (b - a)
                mid = np.clip((np.floor(pos) if step % 2 == 0 else np.ceil(pos)).astype(int), a + 1, b - 1)
            step += 1
            gm = table_g(mid, open_)
            up = gm > 0
            lo[open_] = np.where(up, mid, lo[open_])
            glo[open_] = np.where(up, gm, glo[open_])
            hi[open_] = np.where(up, hi[open_], mid)
            ghi[open_] = np.where(up, ghi[open_], gm)
        idx = np.nonzero(inside)[0]
        t_out = np.full(n, np.nan)
        col = np.full(n, np.nan)
        if not idx.size:
            return t_out, col
        ta, tb = times[lo[idx]], times[hi[idx]]
        ga, gb = glo[idx], ghi[idx]
        slope = np.where(ga > gb, (gb - ga) / (tb - ta), -1.0)
        t0 = np.where(ga > gb, ta - ga / slope, ta)
        t_out[idx], col[idx] = self._refine(lines[idx], pts[idx], t0, slope, ta, tb)
        return t_out, col

    def _refine(self, lines: np.ndarray, pts: np.ndarray, t0: np.ndarray, slope: np.ndarray, ta: np.ndarray,
                tb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Secant steps on the exact pose from ``t0`` (the root bracketed by ``ta``, ``tb``); fall back on failure."""
        cam = self.camera
        g0, _ = projection.line_condition(self.poses, cam, lines, pts, t0)
        t1 = np.clip(t0 - g0 / slope, ta, tb)
        g1, xy1 = projection.line_condition(self.poses, cam, lines, pts, t1)
        dg = g1 - g0
        rate = np.where((dg < 0) & (t1 != t0), dg / np.where(t1 != t0, t1 - t0, 1.0), slope)
        t2 = np.clip(t1 - g1 / rate, ta, tb)
        g2, xy = projection.line_condition(self.poses, cam, lines, pts, t2)
        for _ in range(EXTRA_STEPS):  # further secant steps where the first ones were slow (a kink of the pose)
            rate = _secant_rate(t1, g1, t2, g2, rate)
            slow = np.nonzero(np.abs(g2) > TIGHT_M)[0]
            if not slow.size:
                break
            t1[slow], g1[slow], xy1[slow] = t2[slow], g2[slow], xy[slow]
            t2[slow] = np.clip(t2[slow] - g2[slow] / rate[slow], ta[slow], tb[slow])
            g2[slow], xy[slow] = projection.line_condition(self.poses, cam, lines[slow], pts[slow], t2[slow])
        step = t2 - t1
        rate = _secant_rate(t1, g1, t2, g2, rate)
        t = t2 - g2 / rate  # the last secant step, and y carried along it
        y_rate = np.where(step != 0, (xy[:, 1] - xy1[:, 1]) / np.where(step != 0, step, 1.0), 0.0)
        col = cam.focal_to_col(lines, xy[:, 1] + y_rate * (t - t2))
        bad = np.nonzero(~(np.abs(g2) < CONVERGED_M) | ~(rate < 0) | ~(t >= ta) | ~(t <= tb))[0]
        if bad.size:  # the bracketed Newton iteration of the simulator, on the exact pose
            res = projection.ground_to_image(self.poses, cam, lines[bad], pts[bad], t2[bad], self.time_span_s)
            t[bad] = np.where(res.ok, res.time_s, np.nan)
            col[bad] = np.where(res.ok, res.col, np.nan)
        return t, col

    def _transformer(self, crs: str | pyproj.CRS) -> tuple[pyproj.Transformer, bool]:
        """PROJ's conversion from the frame's geographic 3D CRS to ``crs``, and whether latitude comes first."""
        key = crs if isinstance(crs, str) else crs.to_wkt()
        if key not in self._transformers:
            import pyproj  # (only points in a CRS of their own need it)
            from pyproj.exceptions import CRSError

            if self.frame is None:
                raise SettingsError(f"crs {key!r}: the block has no mapping CRS, so its world frame is a local "
                                    "Cartesian frame only; give points in the world frame (crs=None)")
            try:
                target = pyproj.CRS.from_user_input(crs)
            except CRSError:
                raise SettingsError(f"crs {key!r} is not a CRS PROJ knows; e.g. " + ", ".join(CRS_EXAMPLES)) from None
            if target.is_compound or target.is_vertical:
                raise SettingsError(f"crs {key!r} has gravity-related heights; the sensor model takes ellipsoidal "
                                    f"heights (no geoid model is applied), e.g. {CRS_EXAMPLES[2]}")
            if len(target.axis_info) == 2:
                target = target.to_3d()
            geo = self.frame.crs.geodetic_crs
            assert geo is not None  # a frame's CRS has one (frames.mapping_crs)
            geo3 = geo.to_3d()
            lat_first = geo3.axis_info[0].direction.lower() == "north"
            self._transformers[key] = (pyproj.Transformer.from_crs(geo3, target, always_xy=False), lat_first)
        return self._transformers[key]

    def _to_world(self, xyz: np.ndarray, crs: str | pyproj.CRS | None) -> np.ndarray:
        if crs is None:
            return xyz
        tr, lat_first = self._transformer(crs)
        a, b, h = tr.transform(xyz[:, 0], xyz[:, 1], xyz[:, 2], direction="INVERSE")
        lat, lon = (a, b) if lat_first else (b, a)
        assert self.frame is not None  # _transformer refuses a block without one
        return self.frame.geographic_to_local(np.asarray(lat), np.asarray(lon), np.asarray(h))

    def _from_world(self, xyz: np.ndarray, crs: str | pyproj.CRS | None) -> np.ndarray:
        if crs is None:
            return xyz
        tr, lat_first = self._transformer(crs)
        assert self.frame is not None  # _transformer refuses a block without one
        lat, lon, h = self.frame.local_to_geographic(xyz)
        a, b = (lat, lon) if lat_first else (lon, lat)
        x, y, z = tr.transform(a, b, h)
        return np.column_stack([x, y, z]).astype(float)


def _secant_rate(t1: np.ndarray, g1: np.ndarray, t2: np.ndarray, g2: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """dg/dt from the last secant step where it is informative, else the rate before it.

    Once both ends of a step have converged, ``g2 - g1`` is rounding noise
    (about 1e-15 m) and its quotient may have any sign; the rate of the
    earlier, longer step is kept then.
    """
    step = t2 - t1
    new = (g2 - g1) / np.where(step != 0, step, 1.0)
    informative = (step != 0) & (np.abs(g2 - g1) > NOISE_M) & (new < 0)
    return np.where(informative, new, rate)


def _ellipsoidal_intersection(frame: LocalFrame, centre: np.ndarray, direction: np.ndarray, first: np.ndarray,
                              height_m: np.ndarray) -> np.ndarray:
    """Points of rays at ellipsoidal heights ``height_m``: Newton steps along each ray from ``first`` (N, 3)."""
    lam = np.einsum("ni,ni->n", first - centre, direction) / np.einsum("ni,ni->n", direction, direction)
    ecef_R_local = frame.plane.ecef_R_local
    for _ in range(HEIGHT_ITERATIONS):
        p = centre + lam[:, None] * direction
        lat, lon, h = frame.local_to_geographic(p)
        up = ecef_R_local.T @ ecef_R_enu(lat, lon)[..., 2:3]  # the ellipsoid normal in the local frame
        rate = np.einsum("ni,ni->n", direction, up[..., 0])  # dh / dlambda
        step = (h - height_m) / rate
        lam = lam - step
        if not np.any(np.abs(step * np.linalg.norm(direction, axis=1)) > HEIGHT_TOLERANCE_M):
            break
    return centre + lam[:, None] * direction


def _strip_index(block: Block, strip: str) -> int:
    names = block.strip_names
    if strip not in names:
        raise InputError(f"strip {strip!r} is unknown; valid: {', '.join(names)}", block.source)
    return names.index(strip)


def _points(points: ArrayLike) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must be an (n, 3) array, got shape {p.shape}")
    return p


def _vector(values: ArrayLike, name: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.ndim > 1:
        raise InputError(f"{name} must be a number or a 1-D array, got shape {v.shape}")
    return np.atleast_1d(v)


__all__ = ["Dem", "SensorModel"]
