"""Shared fixtures and helpers of the test suite.

Fixtures
--------
simulated_block
    ``simulated_block(preset_name, **settings)``: a block folder simulated
    once per session for each preset and settings (read-only: copy it first).
small_block_dir
    The ``small`` preset, seed 3, simulated once per session (read-only).
block_copy
    ``block_copy(folder, name="block")``: a private copy of a block folder in
    the test's ``tmp_path``.
run_cli
    ``run_cli(argv)``: run the command line in-process and capture its exit
    code, standard output and standard error (:class:`CliRun`).

Functions (``from conftest import ...``)
----------------------------------------
folder_digest, read_rows, write_rows, set_value, edit_json
    Hash a folder; read, write and edit the simulated block's CSV and JSON
    files.
worst_reprojection_px
    How far the simulated noise-free observations lie from their
    reprojection through the true poses and a camera.
moved_state, assert_graph_matches_batch, gtsam_optimum
    A state away from the initial one; the CustomFactor graph against the
    batch model there; the graph optimised by GTSAM's Levenberg-Marquardt.
assert_model_jacobian
    The whole model's whitened Jacobian (every factor) against central
    differences of its residuals, on chosen columns.
"""

from __future__ import annotations

import os

# One BLAS thread, set before numpy is first imported (the environment wins if it says otherwise): the
# adjustments' matrices are small, and on a shared machine with 2 cores OpenBLAS's threads mostly wait for
# each other; measured under load, the fast tests of test_calibration_models, test_design and test_examples
# took 16-20 s with one thread and 49-113 s with the default. Child processes (the CLI, notebooks) inherit it.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import hashlib  # noqa: E402  (the imports follow the BLAS threads)
import json  # noqa: E402
import shutil  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import ads40tri  # noqa: E402

ERROR_PREFIX = "ads40tri: error: "
PROBLEM_PREFIX = "ads40tri: problem: "  # each of several problems a refused adjustment lists


# ---------------------------------------------------------------- files


def folder_digest(folder: Path) -> dict:
    """SHA-256 of every file below ``folder``, keyed by relative path.

    Parameters
    ----------
    folder : pathlib.Path
        The folder.

    Returns
    -------
    dict of str to str
        Relative path -> hex digest.
    """
    folder = Path(folder)
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def read_rows(path: Path) -> tuple[list, list]:
    """Header and data rows (lists of fields) of a simulated CSV file (no quoting)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    return lines[0].split(","), [ln.split(",") for ln in lines[1:]]


def write_rows(path: Path, header: list, rows: list) -> None:
    """Write a CSV file from a header and data rows."""
    Path(path).write_text("\n".join(",".join(r) for r in [header] + rows) + "\n", encoding="utf-8")


def set_value(path: Path, row: int, column: str, value: str) -> None:
    """Replace one value of a CSV file; ``row`` is the 1-based data row."""
    header, rows = read_rows(path)
    rows[row - 1][header.index(column)] = value
    write_rows(path, header, rows)


def edit_json(path: Path, change) -> None:
    """Load a JSON file (``block.json``), apply ``change(data)`` in place and write it back."""
    path = Path(path)
    data = json.loads(path.read_text(encoding="utf-8"))
    change(data)
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")


# ---------------------------------------------------------------- models and solutions


def worst_reprojection_px(block, truth, camera) -> float:
    """Largest distance (pixels) of a noise-free observation from its reprojection through the true poses and ``camera``."""
    obs = block.observations
    worst = 0.0
    for i, (st, flight) in enumerate(zip(block.strips, truth.flights)):
        sel = obs.strip == i
        rot, centre = flight.poses(st.row_to_time(truth.row_noise_free[sel]))
        p = np.einsum("nji,nj->ni", rot, truth.points_m[obs.point[sel]] - centre)
        x = -camera.focal_length_m * p[:, 0] / p[:, 2]
        y = -camera.focal_length_m * p[:, 1] / p[:, 2]
        x_line, y_meas = camera.col_to_focal(obs.line[sel], truth.col_noise_free[sel])
        worst = max(worst, float(np.hypot(x - x_line, y - y_meas).max() / camera.pixel_pitch_m))
    return worst


def moved_state(problem, rng):
    """A state away from the initial one: tangents of 1e-3 for fixes and calibration, additional parameters of
    their prior sigmas (points stay)."""
    from ads40tri.solve.layout import Layout

    lay = Layout.of(problem)
    dx = np.zeros(lay.size)
    dx[lay.fix_offset :] = rng.normal(0.0, 1e-3, lay.size - lay.fix_offset)
    if lay.n_extra:
        dx[lay.extra_offset :] = rng.normal(0.0, 1.0, lay.n_extra) * lay.extra.prior_sigmas(
            problem.block.settings.stochastic)
    fix, pts, mis, lever = lay.split(dx)
    return problem.initial.retract(fix, pts, mis, lever, lay.extra_tangent(dx), lay.extra)


def assert_graph_matches_batch(problem, state, cost_rtol: float = 1e-10, hessian_rtol: float = 1e-9):
    """The CustomFactor graph at ``state`` has the batch model's cost and augmented Hessian; its ``gtsam.Values``."""
    from ads40tri.solve.factor_graph import build_graph, state_to_values
    from ads40tri.solve.layout import Layout
    from ads40tri.solve.linear_graph import gaussian_graph, ordering
    from ads40tri.solve.residuals import evaluate

    graph = build_graph(problem)
    values = state_to_values(problem, state)
    lin = evaluate(problem, state, jacobians=True)
    assert graph.error(values) == pytest.approx(lin.cost(), rel=cost_rtol)
    layout = Layout.of(problem)
    order = ordering(layout)
    h_graph = graph.linearize(values).augmentedHessian(order)
    h_batch = gaussian_graph(problem, lin, layout).augmentedHessian(order)
    assert np.abs(h_graph - h_batch).max() <= hessian_rtol * np.abs(h_graph).max()
    return values


def assert_model_jacobian(problem, state, columns, step: float = 1e-6, rtol: float = 1e-5):
    """The whitened Jacobian of every factor (``sparse_jacobian``) on ``columns`` against central differences.

    Each column is a tangent direction of the :class:`~ads40tri.solve.layout.Layout`;
    the residuals are moved by retracting the state along it (as the
    adjustment does). Columns whose numerical derivative is zero are
    checked to be zero.
    """
    from ads40tri.solve.layout import Layout, sparse_jacobian
    from ads40tri.solve.residuals import evaluate

    layout = Layout.of(problem)
    jac, _ = sparse_jacobian(problem, evaluate(problem, state, jacobians=True), layout)
    jac = jac.toarray()

    def residuals(dx):
        fix, pts, mis, lever = layout.split(dx)
        moved = state.retract(fix, pts, mis, lever, layout.extra_tangent(dx), layout.extra)
        return sparse_jacobian(problem, evaluate(problem, moved, jacobians=True), layout)[1]

    for c in columns:
        d = np.zeros(layout.size)
        d[c] = step
        num = (residuals(d) - residuals(-d)) / (2 * step)
        scale = max(np.abs(num).max(), 1e-9)
        assert np.abs(jac[:, c] - num).max() <= rtol * scale, (c, np.abs(jac[:, c] - num).max(), scale)


def gtsam_optimum(problem, graph, extra_values=None):
    """``graph`` optimised by GTSAM's Levenberg-Marquardt from the problem's initial state: its cost and the state.

    ``extra_values`` (a ``gtsam.Values``) adds the initial values of variables of one's own.
    """
    import gtsam

    from ads40tri.solve.factor_graph import state_to_values, values_to_state

    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    params.setMaxIterations(50)
    initial = state_to_values(problem, problem.initial)
    if extra_values is not None:
        initial.insert(extra_values)
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    return graph.error(result), values_to_state(problem, result)


# ---------------------------------------------------------------- simulated blocks


@pytest.fixture(scope="session")
def simulated_block(tmp_path_factory):
    """``simulated_block(preset_name, **settings)``: a block folder with ``truth/``, simulated once per session.

    The same preset name and settings give the same folder. Tests must not
    modify it; copy it first (fixture ``block_copy``).

    Returns
    -------
    callable
        ``(preset_name="small", **settings) -> pathlib.Path``, the settings
        those of :func:`ads40tri.preset`.
    """
    made = {}

    def make(preset_name: str = "small", **settings) -> Path:
        key = (preset_name, repr(sorted(settings.items())))
        if key not in made:
            folder = tmp_path_factory.mktemp(f"{preset_name}_block") / "block"
            ads40tri.simulate_to_folder(folder, ads40tri.preset(preset_name, **settings))
            made[key] = folder
        return made[key]

    return make


@pytest.fixture(scope="session")
def small_block_dir(simulated_block):
    """A small simulated block folder (preset ``small``, seed 3), made once per session.

    Tests must not modify it; copy it first (fixture ``block_copy``).

    Returns
    -------
    pathlib.Path
        The block folder.
    """
    return simulated_block("small", seed=3)


@pytest.fixture
def block_copy(tmp_path):
    """``block_copy(folder, name="block")``: a private copy of a block folder in ``tmp_path``."""

    def copy(folder: Path, name: str = "block") -> Path:
        return Path(shutil.copytree(folder, tmp_path / name))

    return copy


# ---------------------------------------------------------------- the command line


@dataclass
class CliRun:
    """Exit code and captured output of one in-process run of the command line."""

    code: int
    out: str
    err: str

    def error_line(self, alone: bool = True) -> str:
        """The one line ``ads40tri: error: ...`` of stderr, with no traceback.

        With ``alone`` it must be the only line of stderr (no progress
        either); otherwise progress lines may come before it.
        """
        assert "Traceback" not in self.err, self.err
        lines = self.err.splitlines()
        errors = [ln for ln in lines if ln.startswith(ERROR_PREFIX)]
        assert len(errors) == 1, self.err
        if alone:
            assert lines == errors, self.err
        return errors[0]

    def problem_lines(self) -> list[str]:
        """The problems a refused ``adjust`` listed (``ads40tri: problem: ...``), prefix removed; empty if it
        stopped at one (then the one error line, alone, holds it)."""
        line = self.error_line(alone=False)
        lines = self.err.splitlines()
        problems = [ln[len(PROBLEM_PREFIX):] for ln in lines if ln.startswith(PROBLEM_PREFIX)]
        if problems:
            assert line.endswith(f"{len(problems)} problems in the block (listed above)"), self.err
            assert len(lines) == len(problems) + 1, self.err
        return problems

    def first_problem(self) -> str:
        """The one error line, alone on stderr, or of several problems listed the first."""
        problems = self.problem_lines()
        return problems[0] if problems else self.error_line()

    def json(self):
        """Standard output of a successful run (exit code 0) read as one JSON document (``--json``)."""
        assert self.code == 0, self.err
        return json.loads(self.out)


@pytest.fixture
def run_cli(capsys):
    """``run_cli(argv)``: run ``ads40tri`` in-process; a :class:`CliRun`.

    The arguments may be paths; output captured before the run is discarded.
    """

    from ads40tri import cli

    def run(argv) -> CliRun:
        capsys.readouterr()
        code = cli.main([str(a) for a in argv])
        captured = capsys.readouterr()
        return CliRun(code, captured.out, captured.err)

    return run


# numerical derivatives for the Jacobian tests
JACOBIAN_STEP = 1e-6  # central-difference step in tangent units
JACOBIAN_RTOL = 1e-5  # relative agreement required (Jacobian norm)


def numerical(fun, pose_or_vec, dim, kind):
    """d fun / d tangent by central differences (kind: pose, point, rot)."""
    cols = []
    for a in range(dim):
        d = np.zeros(dim)
        d[a] = JACOBIAN_STEP
        if kind == "point":
            plus, minus = pose_or_vec + d, pose_or_vec - d
        else:
            plus, minus = pose_or_vec.retract(d), pose_or_vec.retract(-d)
        cols.append((fun(plus) - fun(minus)) / (2 * JACOBIAN_STEP))
    return np.stack(cols, axis=-1)


def assert_jacobian(analytic, num):
    """An analytic Jacobian equals a numerical one within JACOBIAN_RTOL of the largest entry."""
    scale = max(np.abs(num).max(), 1e-12)
    assert np.abs(analytic - num).max() <= JACOBIAN_RTOL * scale, (analytic, num)
