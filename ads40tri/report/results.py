"""Adjustment results: the Python object, its summary and the results folder.

Files of a results folder (coordinates in the block's local Cartesian frame,
angles in degrees, omega-phi-kappa of ``world_R_sensor``):

- ``summary.json``: sigma0, convergence, counts, calibration with sigmas,
  check points, GSD, fix spacing, quality (blunders, reliability,
  variance components, precision, calibration correlations) and
  ``determinability``: per calibration component its estimate, sigma, prior
  sigma, verdict and reasons (:mod:`ads40tri.quality.determinability`);
- ``points.csv``: ``point_id, x, y, z, sx, sy, sz, n_rays, n_active_rays, kind`` (``n_active_rays``
  leaves out flagged rays);
- ``check_covariance.csv``: the joint covariance of the check points (at most
  100), ``point_i, axis_i, point_j, axis_j, covariance_m2``, upper triangle;
- ``fixes.csv``: ``strip, index, time_s, x, y, z, omega_deg, phi_deg,
  kappa_deg, sx, sy, sz`` (world-frame position sigmas, metres) and
  ``s_rx_deg, s_ry_deg, s_rz_deg`` (attitude sigmas about the sensor axes);
- ``residuals.csv``: one row per image observation, ``vx_px`` (along the
  flight, the row direction) and ``vy_px`` (across, the column direction),
  ``v = projected - measured``;
- ``orientation_<strip>.csv``: the adjusted pose of every Level 0 line (or
  every n-th), ``strip, row, time_s, x, y, z, omega_deg, phi_deg, kappa_deg,
  extrapolated``;
- for a block with a mapping CRS, also ``mapping.json``, ``points_mapping.csv``
  and ``geographic_orientation_<strip>.csv`` (:mod:`ads40tri.io.mapping_files`);
- with self-calibration, ``adjusted_camera.json`` and its per-pixel table
  ``adjusted_camera_table.csv``: the camera with the estimated parameters,
  which the per-line orientation belongs to; a block uses it next time with
  ``"camera": "adjusted_camera.json"`` in ``block.json`` (both files copied
  into the block folder). With a datum transformation the orientation and
  points stay in the ground frame; ``summary.json`` reports the datum
  (``additional_parameters``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from os import PathLike
from pathlib import Path
from queue import Empty, SimpleQueue
from typing import TYPE_CHECKING, Any, overload

import numpy as np
import numpy.typing as npt

from ads40tri.errors import InputError, SettingsError
from ads40tri.geometry.rotation import matrix_to_opk
from ads40tri.io.atomic import atomic_folder
from ads40tri.io.block_files import ADJUSTED_CAMERA, write_camera_file
from ads40tri.io.mapping_files import write_mapping_results
from ads40tri.io.tables import FLOAT64, write_table
from ads40tri.model import addparams
from ads40tri.model import keys as K
from ads40tri.model.camera import Camera
from ads40tri.model.fixes import fix_interval_note
from ads40tri.model.selfcal import adjusted_camera
from ads40tri.model.sensor import FixCorrections, fix_corrections
from ads40tri.quality.determinability import summary_section as determinability_section
from ads40tri.quality.precision import Ellipses, read_only_ellipses
from ads40tri.quality.summary import quality_summary, write_quality_tables
from ads40tri.report.epochs import epochs_section
from ads40tri.report.orientation import line_poses
from ads40tri.settings import QualitySettings
from ads40tri.solve.covariances import Covariances
from ads40tri.solve.lm import Solution
from ads40tri.solve.problem import Problem, calibration_note
from ads40tri.solve.residuals import evaluate

if TYPE_CHECKING:
    import gtsam

    from ads40tri.model.block import Block
    from ads40tri.quality.blunders import BlunderRun
    from ads40tri.quality.markov_fit import MarkovFit
    from ads40tri.quality.reliability import CustomReliability, Quality
    from ads40tri.quality.variance_components import VarianceComponents

RESULTS_MARKER = "summary.json"  # a folder with this file is an ads40tri results folder
ADDED_RESIDUALS = "added_factors.csv"  # the whitened residuals of the user's own factors
CHECK_COVARIANCE = "check_covariance.csv"  # the check points' joint covariance (as the results' covariances), m^2
MAX_JOINT_CHECK_POINTS = 100  # more check points: no joint covariance file
LARGE_TABLE_FORMATS = ("csv", "npz")  # the forms of orientation_<strip> and residuals (Results.write)


@dataclass
class Results:
    """An adjusted block.

    Attributes
    ----------
    problem : Problem
        The arrays the adjustment ran on.
    solution : Solution
        Adjusted values, cost, sigma0, iterations.
    covariances : Covariances or None
        Marginal covariances (None if not computed).
    blunders : BlunderRun or None
        What blunder detection flagged (None if it did not run).
    variance_components : VarianceComponents or None
        Estimated variance factors (None if not estimated).
    quality_settings : QualitySettings or None
        The settings of blunder detection, variance components and reliability.
    known_quality : Quality or None
        The observation quality at ``solution``, if already made (else made on demand); it must be that of
        ``solution``: its image residuals are also those written to ``residuals.csv``.
    gps_imu_fit : MarkovFit or None
        The estimated sigmas and correlation times of the GPS/IMU errors (None if not estimated).
    """

    problem: Problem
    solution: Solution
    covariances: Covariances | None = None
    blunders: BlunderRun | None = None
    variance_components: VarianceComponents | None = None
    quality_settings: QualitySettings | None = None
    known_quality: Quality | None = field(default=None, repr=False)  # observation quality at the solution, if already made
    gps_imu_fit: MarkovFit | None = None
    _orientation: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = field(
        default_factory=dict, repr=False)
    _residuals: np.ndarray | None = field(default=None, repr=False)
    _summary: tuple[Covariances | None, dict[str, Any]] | None = field(default=None, repr=False)  # and its covariances
    _ellipses: tuple[Covariances, Ellipses] | None = field(default=None, repr=False)  # and the covariances they are of

    def observation_quality(self) -> Quality:
        """Redundancy numbers, standardised residuals and reliability (:class:`ads40tri.quality.reliability.Quality`)."""
        if self.known_quality is None:
            from ads40tri.quality.reliability import observation_quality
            from ads40tri.solve.covariances import shared_system

            # the covariances' factored system, when it is the one the quality needs (no second factorization)
            self.known_quality = observation_quality(self.problem, self.solution,
                                                     shared_system(self.covariances, self.solution))
        return self.known_quality

    def point_ellipses(self) -> Ellipses | None:
        """The points' 1-sigma error ellipses and ellipsoids (:class:`~ads40tri.quality.precision.Ellipses`, frozen,
        read-only arrays; None without covariances), made once for these covariances (again if they are replaced)."""
        cov = self.covariances
        if cov is None:
            return None
        if self._ellipses is None or self._ellipses[0] is not cov:
            self._ellipses = (cov, read_only_ellipses(cov.points))
        return self._ellipses[1]

    def flagged(self, kind: str) -> np.ndarray:
        """Boolean mask of flagged factors of ``kind`` (image, gps, imu, control)."""
        weights = self.solution.weights
        size = {"image": len(self.problem.block.observations), "gps": self.problem.n_fixes,
                "imu": self.problem.n_fixes, "control": len(self.problem.block.control)}[kind]
        if weights is None:
            return np.zeros(size, bool)
        if kind == "control":  # a control point with its horizontal or its vertical component excluded, too
            return ~np.all(weights.control_rows() > 0, axis=1) & np.any(self.problem.block.control.mask(), axis=1)
        return getattr(weights, kind) == 0

    @property
    def sigma0(self) -> float:
        return self.solution.sigma0

    def image_residuals_px(self) -> np.ndarray:
        """Residuals ``projected - measured`` of every image observation, pixels, (N, 2) (computed once)."""
        if self._residuals is None:
            self._residuals = self._unweighted_image_r() * self.problem.block.observations.sigma_px[:, None]
        return self._residuals

    def _unweighted_image_r(self) -> np.ndarray:
        """Image residuals ``projected - measured`` at the solution, (N, 2) (x along the flight, the row direction;
        y across, the column direction), divided by their a priori sigmas (dimensionless), without the weights
        (flagged rows included).

        Those of the observation quality or of the solver's linearization when at hand (the same numbers, bit
        for bit), else evaluated.
        """
        q = self.known_quality  # (its rows are the solution's without weights)
        if q is not None and q.image is not None:
            return q.image.residual
        lin = self.solution.linearization
        if lin is not None and self.solution.weights is None:
            return lin.image_r
        return evaluate(self.problem, self.solution.state).image_r

    def point_kinds(self) -> np.ndarray:
        """``tie`` or the control kind of each point."""
        kinds = np.full(self.problem.block.n_points, "tie", dtype=object)
        ctrl = self.problem.block.control
        kinds[ctrl.point] = ctrl.kind
        return kinds

    def check_point_errors(self) -> np.ndarray:
        """Adjusted minus given coordinates of the check points, metres, (C, 3)."""
        ctrl = self.problem.block.control
        sel = ctrl.kind == "check"
        return self.solution.state.points_m[ctrl.point[sel]] - ctrl.xyz_m[sel]

    def summary(self) -> dict[str, Any]:  # JSON values
        """The content of ``summary.json`` (computed once for these covariances; a copy is returned)."""
        if self._summary is None or self._summary[0] is not self.covariances:
            self._summary = (self.covariances, self._make_summary())
        return dict(self._summary[1])

    def _make_summary(self) -> dict[str, Any]:
        from ads40tri.quality import alerts

        summary = self._summary_figures()
        return {"warnings": alerts.collect(self, summary), **summary}

    def _summary_figures(self) -> dict[str, Any]:
        sol, prob = self.solution, self.problem
        gsd = prob.gsd_m()
        err = self.check_point_errors()
        rmse = np.sqrt(np.mean(err**2, axis=0)) if err.size else np.full(3, np.nan)
        cov = self.covariances
        sw = prob.switches

        def calib(values: np.ndarray, cov_mat: np.ndarray | None, unit_scale: float,
                  estimated: bool) -> dict[str, object]:
            sigmas: list[float | None] = ([float(s) for s in np.sqrt(np.diag(cov_mat)) * unit_scale]
                                          if cov_mat is not None else [None] * 3)
            return {"values": [float(v) for v in values], "sigmas": sigmas, "estimated": bool(estimated)}

        res = self.image_residuals_px()[~self.flagged("image")]
        return {
            "sigma0": sol.sigma0,
            "converged": sol.converged,
            "stop_reason": sol.stop_reason,
            "iterations": len(sol.iterations),
            "n_observations": sol.n_observations,
            "n_unknowns": sol.n_unknowns,
            "redundancy": sol.redundancy,
            "n_image_observations": len(prob.block.observations),
            "n_points": prob.block.n_points,
            "n_fixes": prob.n_fixes,
            "fix_interval_s": {n: float(np.mean(np.diff(prob.fix_time_s[prob.fix_strip == i])))
                               for i, n in enumerate(prob.block.strip_names)},
            # why the interval is what it is, when that is not the spacing asked for (e.g. a single-line camera)
            "fix_interval_note": _interval_note(prob.block),
            # why the lever arm and misalignment asked for are not estimated (every trajectory a projection centre)
            "calibration_note": calibration_note(prob.block),
            "gsd_m": gsd,
            # points whose heights alone are held (vertical control, e.g. jigsaw's radius=no at import)
            "heights_held": heights_held(prob.block),
            "image_rms_px": [float(v) for v in np.sqrt(np.mean(res**2, axis=0))] if res.size else [None, None],
            "misalignment_deg": calib(
                matrix_to_opk(sol.state.sensor_R_imu), cov.misalignment if cov is not None else None, np.degrees(1.0),
                sw.use_imu and sw.estimate_misalignment,
            ),
            "lever_arm_m": calib(sol.state.lever_arm_m, cov.lever_arm if cov is not None else None, 1.0,
                                 sw.use_gps and sw.estimate_lever_arm),
            "check_points": {
                "count": int(err.shape[0]),
                "rmse_m": [None if not np.isfinite(v) else float(v) for v in rmse],
                "rmse_gsd": [None if not np.isfinite(v) else float(v / gsd) for v in rmse],
            },
            "covariances_scaled_by_sigma0": bool(cov is not None and cov.scale != 1.0),
            "design": {"analysed": sol.determinability.analysed, "rank_defect": sol.determinability.rank_defect,
                       "held_by_priors": sol.determinability.held_by_priors,
                       "smallest_scaled_eigenvalues": [float(v) for v in sol.determinability.smallest_eigenvalues[:5]],
                       "smallest_scaled_eigenvalue_at_least": sol.determinability.eigenvalue_bound},
            "use_gps": sw.use_gps,
            "use_imu": sw.use_imu,
            "seconds": sol.seconds,
            "block": str(Path(prob.block.source).resolve()) if Path(prob.block.source).is_dir() else prob.block.source,
            **_camera_section(prob.block),
            "settings": {"fix_spacing": asdict(prob.block.settings.fix_spacing),
                         "stochastic": asdict(prob.block.settings.stochastic),
                         "switches": asdict(sw),
                         "gps_imu_errors": asdict(prob.block.settings.gps_imu_errors),
                         "quality": asdict(self.quality_settings) if self.quality_settings is not None else None},
            **quality_summary(self),
            **determinability_section(self),
            **self._additional_parameters(),
            **self._added_factors_section(),
            **epochs_section(self),  # sigmas per fix and GPS outages, when the trajectories give them
        }

    def _added_factors_section(self) -> dict[str, object]:
        """``added_factors`` and ``user_variables`` of ``summary.json`` (absent without added factors)."""
        from ads40tri.solve.added_factors import describe_value

        added, state = self.solution.added, self.solution.state
        if added is None:
            return {}
        user = {}
        for key in added.user_keys:
            sigmas = (np.sqrt(np.diag(self.covariances.marginal(key))).tolist() if self.covariances is not None
                      else None)
            user[K.label(key)] = {**describe_value(state.user, key), "tangent_sigmas": sigmas}
        return {"added_factors": {"count": int(added.graph.size()), "rows": added.n_rows,
                                  "error": added.error(self.problem, state), "residuals": ADDED_RESIDUALS},
                "user_variables": user}

    def _additional_parameters(self) -> dict[str, object]:
        """``additional_parameters`` of ``summary.json`` (absent when none are estimated)."""
        prob = self.problem
        if prob.params is None:
            return {}
        assert self.solution.state.extra is not None, "the values of the additional parameters"
        cov = self.covariances
        section = addparams.summary_section(prob.params, self.solution.state.extra, None if cov is None else cov.extra,
                                            prob.block.settings.stochastic)
        if prob.params.n_camera and prob.block.n_cameras == 1:
            section["adjusted_camera"] = ADJUSTED_CAMERA
        elif prob.params.n_camera:  # one file per camera
            section["adjusted_cameras"] = {name: adjusted_camera_file(name) for name in prob.block.camera_names}
        return {"additional_parameters": section}

    def adjusted_camera(self) -> Camera | None:
        """The camera with the estimated self-calibration applied (:func:`ads40tri.model.selfcal.adjusted_camera`), or None.

        Raises
        ------
        InputError
            For a block of several cameras (see :meth:`adjusted_cameras`).
        """
        block = self.problem.block
        if block.n_cameras > 1:
            raise InputError(f"block {block.name} has {block.n_cameras} cameras ({', '.join(block.camera_names)}); "
                             "Results.adjusted_cameras() gives each of them")
        cams = self.adjusted_cameras()
        return None if cams is None else cams[block.camera_names[0]]

    def adjusted_cameras(self) -> dict[str, Camera] | None:
        """Camera name -> the camera with its estimated self-calibration applied, or None without self-calibration."""
        prob = self.problem
        if prob.params is None or prob.params.n_camera == 0:
            return None
        assert self.solution.state.extra is not None, "the values of the additional parameters"
        values = self.solution.state.extra.camera
        return {name: adjusted_camera(cam, prob.params.camera, values, i)
                for i, (name, cam) in enumerate(zip(prob.block.camera_names, prob.block.cameras))}

    def fix_corrections(self) -> FixCorrections:
        """Corrections of the fixes against GPS/IMU (:class:`ads40tri.model.sensor.FixCorrections`).

        ``d`` (K, 3) world-frame position corrections in metres and ``phi``
        (K, 3) attitude corrections in radians (sensor frame); the per-line
        corrections are their linear interpolation between fixes (eq. 3-5).
        """
        st, prob = self.solution.state, self.problem
        return fix_corrections(st.world_R_fix, st.fix_centre_m, prob.fix_ref_R, prob.fix_ref_centre)

    def customized_reliability(self, points: npt.ArrayLike) -> CustomReliability:
        """Effect of every image row's MDB on the chosen points.

        See :func:`ads40tri.quality.reliability.customized_external_reliability`.
        """
        from ads40tri.quality.blunders import test_size
        from ads40tri.quality.reliability import customized_external_reliability

        qs = self.quality_settings
        kw = {"alpha": test_size(self.problem, qs, self.blunders), "power": 0.8 if qs is None else qs.power}
        return customized_external_reliability(self.problem, self.solution, points, self.observation_quality(), **kw)

    def points_in_area(self, area: Sequence[float]) -> np.ndarray:
        """Indices of the points whose adjusted x, y lie in ``(xmin, ymin, xmax, ymax)``, metres."""
        p = self.solution.state.points_m
        return np.nonzero((p[:, 0] >= area[0]) & (p[:, 0] <= area[2]) & (p[:, 1] >= area[1]) & (p[:, 1] <= area[3]))[0]

    def active_rays(self) -> np.ndarray:
        """Number of image observations of each point that were not flagged."""
        obs = self.problem.block.observations
        return np.bincount(obs.point[~self.flagged("image")], minlength=self.problem.block.n_points)

    def point_sigmas(self) -> np.ndarray:
        """Standard deviations (P, 3) of the points, metres (NaN without covariances)."""
        if self.covariances is None:
            return np.full((self.problem.block.n_points, 3), np.nan)
        return np.sqrt(np.einsum("nii->ni", self.covariances.points))

    def values(self) -> gtsam.Values:
        """Every adjusted variable as a ``gtsam.Values`` under its key: the model's and the user's own."""
        from ads40tri.solve.factor_graph import state_to_values

        state = self.solution.state
        values = state_to_values(self.problem, state)
        if state.user is not None:
            values.insert(state.user)
        return values

    def marginal_covariance(self, key: int) -> np.ndarray:
        """Marginal covariance of one variable (point, fix, calibration or the user's own) in its tangent space.

        As GTSAM's ``Marginals.marginalCovariance``; scaled like
        :attr:`covariances` (by sigma0^2 unless the settings say otherwise).
        From the factored system: no solve per query.
        """
        return self._covariances().marginal(key)

    def joint_marginal_covariance(self, keys: Sequence[int]) -> np.ndarray:
        """Joint covariance of any variables, one matrix with blocks in the order of ``keys``.

        As GTSAM's ``Marginals.jointMarginalCovariance`` (``.fullMatrix()``),
        from the same factored system as :meth:`marginal_covariance`.
        """
        return self._covariances().joint(list(keys))

    def _covariances(self) -> Covariances:
        """The covariances, computed now if the adjustment did not (``compute_covariances`` off)."""
        if self.covariances is None:
            from ads40tri.solve.covariances import covariances

            scale = self.problem.block.settings.adjustment.scale_covariance_by_sigma0
            self.covariances = covariances(self.problem, self.solution, scale)
        return self.covariances

    def line_orientation(self, strip: int, step: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                                    np.ndarray]:
        """``(rows, time_s, world_R_sensor, centre_m, extrapolated)`` of every ``step``-th Level 0 line of a strip.

        Lines the GPS/IMU did not record have no orientation and are left
        out. Computed once per strip and step (the local and the mapping
        files share it).
        """
        key = (int(strip), max(1, int(step)))
        if key not in self._orientation:
            st = self.problem.block.strips[key[0]]
            rows = st.rows(key[1])
            t0, t1 = st.trajectory.span
            times = st.row_to_time(rows)
            rows = rows[(times >= t0) & (times <= t1)]
            self._orientation[key] = (rows, *line_poses(self.problem, self.solution.state, key[0], rows))
        return self._orientation[key]

    def write(self, folder: str | PathLike[str], force: bool = False, orientation_step: int = 1,
              large_tables: str = "csv") -> Path:
        """Write the results folder completely or not at all (see module docstring).

        ``large_tables``: ``csv``, or ``npz`` for ``orientation_<strip>`` and
        ``residuals`` in their binary columnar form, unrounded
        (:func:`ads40tri.io.tables.write_table`; ``docs/file-formats.md``).
        """
        if large_tables not in LARGE_TABLE_FORMATS:
            raise SettingsError(f"large_tables {large_tables!r}: expected one of {', '.join(LARGE_TABLE_FORMATS)}")
        try:
            with atomic_folder(folder, force, RESULTS_MARKER) as tmp:
                self._write_into(tmp, orientation_step, large_tables == "npz")
        finally:
            self._orientation.clear()  # the per-line poses of every line: not kept after the files
        return Path(folder)

    def _write_into(self, folder: Path, orientation_step: int, binary: bool = False) -> None:
        block = self.problem.block
        strips: SimpleQueue[int] = SimpleQueue()  # the strips whose orientation file no thread has begun
        for i in range(len(block.strips)):
            strips.put(i)
        with ThreadPoolExecutor(max_workers=1) as pool:  # the orientation files beside the rest (numpy frees the GIL)
            lines = pool.submit(self._write_orientation, folder, orientation_step, binary, strips)
            self._write_tables(folder, binary)
            self._write_orientation(folder, orientation_step, binary, strips)  # then this thread takes some too
        lines.result()  # (its error, if it had one)
        if block.frame is not None:  # the same results in the mapping CRS and geographic terms
            write_mapping_results(self, folder, orientation_step)

    def _write_orientation(self, folder: Path, orientation_step: int, binary: bool, strips: SimpleQueue[int]) -> None:
        """``orientation_<strip>.csv`` (or ``.npz``): the adjusted pose of every ``orientation_step``-th line, for
        each strip taken from ``strips`` until it is empty (two threads share them)."""
        while True:
            try:
                i = strips.get_nowait()
            except Empty:
                return
            st = self.problem.block.strips[i]
            rows, t, rot, centre, extra = self.line_orientation(i, orientation_step)
            opk = matrix_to_opk(rot)
            write_table(folder / f"orientation_{st.name}.csv",
                        {"strip": np.full(rows.size, st.name, dtype=object), "row": rows, "time_s": t,
                         "x": centre[:, 0], "y": centre[:, 1], "z": centre[:, 2],
                         "omega_deg": opk[:, 0], "phi_deg": opk[:, 1], "kappa_deg": opk[:, 2],
                         "extrapolated": np.where(extra, "true", "false")},
                        {"time_s": FLOAT64, "x": "%.4f", "y": "%.4f", "z": "%.4f",
                         "omega_deg": "%.8f", "phi_deg": "%.8f", "kappa_deg": "%.8f"}, binary)

    def _write_tables(self, folder: Path, binary: bool) -> None:
        """The summary, points, fixes, quality tables, cameras and added factors' residuals."""
        prob, state = self.problem, self.solution.state
        block = prob.block
        summary = json.dumps(strict_json(self.summary()), indent=2, allow_nan=False)
        (folder / "summary.json").write_text(summary + "\n", encoding="utf-8")
        sig = self.point_sigmas()
        pts = state.points_m
        f6 = "%.6f"
        write_table(folder / "points.csv",
                    {"point_id": block.point_ids, "x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2],
                     "sx": sig[:, 0], "sy": sig[:, 1], "sz": sig[:, 2], "n_rays": block.rays_per_point(),
                     "n_active_rays": self.active_rays(),
                     "kind": self.point_kinds()},
                    {"x": "%.4f", "y": "%.4f", "z": "%.4f", "sx": f6, "sy": f6, "sz": f6})
        self._write_fixes(folder)
        self._write_check_covariance(folder)
        write_quality_tables(self, folder, binary)
        cameras = self.adjusted_cameras()
        if cameras is not None and block.n_cameras == 1:  # what a block can use next ("camera": "adjusted_camera.json")
            write_camera_file(cameras[block.camera_names[0]], folder / ADJUSTED_CAMERA)
        elif cameras is not None:  # one file per camera ("cameras": {"A": "adjusted_camera_A.json", ...})
            for name, camera in cameras.items():
                write_camera_file(camera, folder / adjusted_camera_file(name))
        added = self.solution.added
        if added is not None:  # the whitened residuals of the user's factors
            from ads40tri.solve.added_factors import factor_residuals

            table = factor_residuals(added.graph, added.values(prob, state))
            write_table(folder / ADDED_RESIDUALS, table, {"error": "%.9g", "norm": "%.6f", "robust_weight": "%.6f"}
                        | {name: "%.6f" for name in table if name.startswith("w_")})

    def _write_check_covariance(self, folder: Path) -> None:
        """``check_covariance.csv``: the joint covariance of the check points (upper triangle), if not too many."""
        block = self.problem.block
        idx = block.control.point[block.control.kind == "check"]
        if self.covariances is None or not 0 < idx.size <= MAX_JOINT_CHECK_POINTS:
            return
        cov = self.covariances.joint_points(idx)
        i, j = np.triu_indices(cov.shape[0])
        ids = np.asarray(block.point_ids, dtype=object)[idx]
        axes = np.array(list("xyz"), dtype=object)
        write_table(folder / CHECK_COVARIANCE,
                    {"point_i": ids[i // 3], "axis_i": axes[i % 3], "point_j": ids[j // 3], "axis_j": axes[j % 3],
                     "covariance_m2": cov[i, j]}, {"covariance_m2": "%.9e"})

    def _write_fixes(self, folder: Path) -> None:
        prob, state = self.problem, self.solution.state
        opk = matrix_to_opk(state.world_R_fix)
        if self.covariances is not None:
            sp = np.sqrt(np.einsum("nii->ni", self.covariances.fix_position_world))
            sr = np.degrees(np.sqrt(np.einsum("nii->ni", self.covariances.fixes[:, :3, :3])))
        else:
            sp = sr = np.full((prob.n_fixes, 3), np.nan)
        c = state.fix_centre_m
        corr = self.fix_corrections()
        f6 = "%.6f"
        write_table(folder / "fixes.csv",
                    {"strip": np.array(prob.block.strip_names, dtype=object)[prob.fix_strip], "index": prob.fix_local,
                     "time_s": prob.fix_time_s, "x": c[:, 0], "y": c[:, 1], "z": c[:, 2],
                     "omega_deg": opk[:, 0], "phi_deg": opk[:, 1], "kappa_deg": opk[:, 2],
                     "sx": sp[:, 0], "sy": sp[:, 1], "sz": sp[:, 2],
                     "s_rx_deg": sr[:, 0], "s_ry_deg": sr[:, 1], "s_rz_deg": sr[:, 2],
                     "dx_m": corr.d[:, 0], "dy_m": corr.d[:, 1], "dz_m": corr.d[:, 2],
                     "phi_x_deg": np.degrees(corr.phi[:, 0]), "phi_y_deg": np.degrees(corr.phi[:, 1]),
                     "phi_z_deg": np.degrees(corr.phi[:, 2])},
                    {"dx_m": f6, "dy_m": f6, "dz_m": f6, "phi_x_deg": "%.8f", "phi_y_deg": "%.8f", "phi_z_deg": "%.8f",
                     "time_s": FLOAT64, "x": "%.4f", "y": "%.4f", "z": "%.4f", "omega_deg": "%.8f", "phi_deg": "%.8f",
                     "kappa_deg": "%.8f", "sx": f6, "sy": f6, "sz": f6, "s_rx_deg": "%.8f", "s_ry_deg": "%.8f",
                     "s_rz_deg": "%.8f"})


def adjusted_camera_file(name: str) -> str:
    """The file of the adjusted camera ``name`` of a block of several cameras."""
    return f"adjusted_camera_{name}.json"


def heights_held(block: Block) -> dict | None:
    """The points held in height alone (vertical control): their number and the median sigma, m; None if none."""
    vertical = block.control.kind == "vertical"
    if not np.any(vertical):
        return None
    return {"points": int(vertical.sum()), "sigma_m": float(np.median(block.control.sigma_m[vertical, 2]))}


def _interval_note(block: Block) -> str | None:
    """The fix interval notes of the block's cameras (:func:`ads40tri.model.fixes.fix_interval_note`), or None."""
    notes = [fix_interval_note(block.settings.fix_spacing, cam) for cam in block.cameras]
    if block.n_cameras > 1:
        notes = [f"camera {name}: {n}" for name, n in zip(block.camera_names, notes) if n]
    return "; ".join(n for n in notes if n) or None


def _camera_section(block: Block) -> dict[str, object]:
    """``camera`` of ``summary.json``; for several cameras ``cameras`` (name -> the same) and ``strip_cameras``."""
    def describe(cam: Camera) -> dict[str, object]:
        return {"focal_length_m": cam.focal_length_m, "pixel_pitch_m": cam.pixel_pitch_m,
                "lines": {ln.name: {"x_m": ln.x_m, "pixels": ln.pixels} for ln in cam.lines}}

    if block.n_cameras == 1:
        return {"camera": describe(block.camera)}
    return {"cameras": {name: describe(cam) for name, cam in zip(block.camera_names, block.cameras)},
            "strip_cameras": {st.name: block.camera_names[st.camera_index] for st in block.strips}}


@overload
def strict_json(value: dict[str, object]) -> dict[str, object]: ...
@overload
def strict_json(value: object) -> object: ...
def strict_json(value: object) -> object:
    """A copy of ``value`` with NaN and infinities replaced by None (strict JSON)."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


__all__ = ["ADDED_RESIDUALS", "CHECK_COVARIANCE", "LARGE_TABLE_FORMATS", "RESULTS_MARKER", "Results",
           "adjusted_camera_file", "heights_held",
           "strict_json"]
