"""The command line end to end: simulate, adjust, evaluate, demo, --json, --force."""

import dataclasses
import json

import numpy as np
import pytest
from conftest import folder_digest

import ads40tri
import ads40tri.model.trajectory
from ads40tri.io.block_files import read_block, write_block
from ads40tri.io.tables import read_table
from ads40tri.model.camera import Camera, CcdLine


@pytest.fixture(scope="module")
def block_dir(simulated_block):
    """A small block (seed 6), simulated once; tests copy it before changing it."""
    return simulated_block("small", seed=6)


def test_adjust_and_evaluate_print_one_json_object(block_dir, tmp_path, run_cli):
    res = tmp_path / "res"
    summary = run_cli(["adjust", block_dir, "-o", res, "--json"]).json()
    assert summary["converged"] and 0.8 < summary["sigma0"] < 1.2
    for key in ("n_observations", "n_unknowns", "redundancy", "misalignment_deg", "lever_arm_m", "check_points", "gsd_m"):
        assert key in summary
    ev = run_cli(["--json", "evaluate", res, block_dir]).json()
    assert ev["points"]["check"]["count"] == summary["check_points"]["count"]
    assert set(ev["orientation"]) == {"S1", "S2"}


def test_evaluate_after_adjust_without_covariances(block_dir, tmp_path, run_cli):
    res = tmp_path / "res"
    assert run_cli(["adjust", block_dir, "-o", res, "--no-covariances"]).code == 0
    ev = run_cli(["evaluate", res, block_dir / "truth", "--json"]).json()
    assert "mean_normalised_error_squared" not in ev["points"]["check"]


def test_force_never_replaces_a_foreign_folder(block_dir, tmp_path, run_cli):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    run = run_cli(["adjust", block_dir, "-o", foreign, "--force"])
    assert run.code == 2 and "not written by ads40tri" in run.error_line()
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_simulate_is_deterministic(tmp_path, run_cli):
    a, b = tmp_path / "a", tmp_path / "b"
    for path in (a, b):
        assert run_cli(["simulate", path, "--preset", "small", "--seed", "9"]).code == 0
    digest = folder_digest(a)
    assert {"block.json", "image_points.csv", "control_points.csv", "truth/points.csv"} <= set(digest)
    assert folder_digest(b) == digest  # every file, the truth included, byte for byte


def test_block_round_trip_keeps_line_times_and_tables(tmp_path):
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=2))
    st = block.strips[0]
    times = st.row_to_time(np.arange(st.n_rows)) + 1e-5 * np.sin(np.arange(st.n_rows) / 500.0)
    strips = (dataclasses.replace(st, line_times_s=times),) + block.strips[1:]
    cam = block.camera
    cols = np.linspace(0, 11999, 25)
    lines = []
    for i, ln in enumerate(cam.lines):
        x, y = cam.col_to_focal(np.full(cols.size, i), cols)
        lines.append(CcdLine(ln.name, ln.x_m, ln.pixels, ln.principal_col, ln.stagger_px, cols, x + 1e-6, y))
    blk = dataclasses.replace(block, strips=strips, camera=Camera(cam.focal_length_m, cam.pixel_pitch_m, tuple(lines)))
    write_block(blk, tmp_path)
    back = read_block(tmp_path)
    np.testing.assert_allclose(back.strips[0].line_times_s, times, atol=1e-9)
    line = np.array([0, 1, 2])
    col = np.array([10.5, 6000.0, 11000.25])
    np.testing.assert_allclose(back.camera.col_to_focal(line, col), blk.camera.col_to_focal(line, col), atol=1e-15)


@pytest.mark.slow  # two demo runs
def test_demo_runs_and_refuses_to_overwrite(tmp_path, run_cli):
    out = tmp_path / "demo"
    summary = run_cli(["demo", out, "--json"]).json()
    assert summary["converged"]
    written = json.loads((out / "results" / "summary.json").read_text())
    for key in ("sigma0", "n_observations", "n_unknowns", "check_points"):
        assert written[key] == summary[key], key
    truth = read_table(out / "block" / "truth" / "points.csv", {"point_id": str, "x": float, "y": float, "z": float})
    assert truth["point_id"].size == summary["n_points"]
    assert summary["evaluation"]["points"]["check"]["count"] == summary["check_points"]["count"]
    before = folder_digest(out)
    refused = run_cli(["demo", out])
    assert refused.code == 2 and "--force" in refused.error_line()
    assert folder_digest(out) == before  # refused before writing anything
    assert run_cli(["demo", out, "--force"]).code == 0
    assert json.loads((out / "results" / "summary.json").read_text())["sigma0"] == summary["sigma0"]


def _no_results(tmp_path):
    return not any(p.name.startswith((".res", "res")) for p in tmp_path.iterdir())


@pytest.mark.parametrize("args, message", [
    (["--robust-threshold", "0"], "robust_threshold must be positive"),
    (["--robust-threshold", "-2"], "robust_threshold must be positive"),
    (["--vce-groups", "image:N,gnss"], "unknown observation group 'gnss'; valid: image:F"),
    (["--alpha", "1.5"], "alpha must lie strictly between 0 and 1"),
])
def test_bad_quality_options_exit_2_and_write_nothing(block_dir, tmp_path, run_cli, args, message):
    run = run_cli(["adjust", block_dir, "-o", tmp_path / "res"] + args)
    assert run.code == 2 and message in run.error_line()
    assert _no_results(tmp_path)


def test_vce_of_a_group_without_redundancy_exits_2(block_dir, block_copy, tmp_path, run_cli):
    blk = block_copy(block_dir, "blk")
    lines = (blk / "control_points.csv").read_text().splitlines()
    keep = [lines[0]] + [ln for ln in lines[1:] if ln.endswith(",check")] + [next(ln for ln in lines[1:] if ln.endswith(",full"))]
    (blk / "control_points.csv").write_text("\n".join(keep) + "\n")
    run = run_cli(["adjust", blk, "-o", tmp_path / "res", "--vce-groups", "control"])
    assert run.code == 2
    assert "variance component of group 'control' cannot be estimated" in run.err.strip().splitlines()[-1]
    assert not (tmp_path / "res").exists()


def test_simulate_force_never_replaces_a_block_that_was_not_simulated(block_dir, block_copy, run_cli):
    import shutil

    mine = block_copy(block_dir, "mine")
    shutil.rmtree(mine / "truth")
    before = folder_digest(mine)
    run = run_cli(["simulate", mine, "--preset", "small", "--force"])
    assert run.code == 2 and "not written by ads40tri" in run.error_line()
    assert folder_digest(mine) == before


def test_ids_with_commas_survive_a_round_trip(tmp_path):
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=2))
    ids = block.point_ids.copy()
    ids[5] = 'P,"odd"'
    write_block(dataclasses.replace(block, point_ids=ids), tmp_path)
    back = read_block(tmp_path)
    assert 'P,"odd"' in set(back.point_ids)


def test_results_written_when_the_trajectory_misses_some_lines(tmp_path):
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=2))
    t = block.observation_times()
    strips = []
    for i, st in enumerate(block.strips):
        tr = st.trajectory
        lo, hi = t[block.observations.strip == i].min() - 0.5, t[block.observations.strip == i].max() + 0.5
        keep = (tr.time_s >= lo) & (tr.time_s <= hi)
        strips.append(dataclasses.replace(st, trajectory=ads40tri.model.trajectory.Trajectory(
            tr.time_s[keep], tr.antenna_m[keep], tr.world_R_imu[keep], tr.source)))
    cut = dataclasses.replace(block, strips=tuple(strips))
    res = ads40tri.adjust(cut, quality=ads40tri.QualitySettings(blunder_detection=False))
    out = res.write(tmp_path / "res", orientation_step=100)
    for st in cut.strips:  # every 100th line the cut trajectory recorded, and only those
        ori = read_table(out / f"orientation_{st.name}.csv", {"row": int, "time_s": float, "x": float, "y": float,
                                                                 "z": float})
        rows = np.arange(0, st.n_rows, 100)
        t0, t1 = st.trajectory.span
        times = st.row_to_time(rows)
        recorded = (times >= t0) & (times <= t1)
        assert 0 < recorded.sum() < rows.size
        np.testing.assert_array_equal(ori["row"], rows[recorded])
        np.testing.assert_allclose(ori["time_s"], times[recorded], atol=1e-6)  # written with 6 decimals
        antenna, _ = st.trajectory.interpolate(ori["time_s"])
        assert np.linalg.norm(np.column_stack([ori["x"], ori["y"], ori["z"]]) - antenna, axis=1).max() < 5.0


def test_added_factors_count_as_observations():
    import gtsam

    from ads40tri.model import keys
    from ads40tri.solve.lm import solve
    from ads40tri.solve.problem import build_problem

    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=2))
    problem = build_problem(block)
    plain = solve(problem)
    extra = gtsam.NonlinearFactorGraph()
    for i in range(5):
        extra.add(gtsam.PriorFactorPoint3(keys.point_key(10 + i), plain.state.points_m[10 + i],
                                          gtsam.noiseModel.Isotropic.Sigma(3, 0.05)))
    with_extra = solve(problem, extra_factors=extra)
    assert with_extra.n_observations == plain.n_observations + 15
    assert with_extra.redundancy == plain.redundancy + 15


def test_adjust_of_a_block_without_a_mapping_crs_leaves_pyproj_matplotlib_and_the_simulator_unimported(
        small_block_dir, tmp_path):
    """pyproj is imported by what makes a CRS, matplotlib by the report and the simulator by simulate: a plain
    block's adjust (the source of each compiled anew without bytecode files) needs none of them."""
    import subprocess
    import sys

    out = tmp_path / "results"
    code = ("import sys\nfrom ads40tri.cli import main\n"
            f"assert main(['adjust', {str(small_block_dir)!r}, '-o', {str(out)!r}]) == 0\n"
            "heavy = [m for m in ('pyproj', 'matplotlib', 'ads40tri.simulation', 'ads40tri.quality.variance_components')"
            " if m in sys.modules]\n"
            "assert not heavy, heavy\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "summary.json").is_file()


def test_one_blas_thread_holds_every_loaded_openblas_and_sets_it_back(monkeypatch):
    import scipy.linalg  # noqa: F401  (scipy's OpenBLAS beside numpy's)

    from ads40tri.cli import blas_threads

    found = list(filter(None, map(blas_threads._thread_functions, blas_threads._loaded_openblas())))
    if not found:
        pytest.skip("no OpenBLAS with its thread functions is loaded")
    before = [get() for get, _ in found]
    for variable in blas_threads.THREAD_VARIABLES:
        monkeypatch.delenv(variable, raising=False)
    try:
        for _, put in found:
            put(2)
        with blas_threads.one_blas_thread(True):
            assert [get() for get, _ in found] == [1] * len(found)
        assert [get() for get, _ in found] == [2] * len(found)
    finally:
        for (_, put), n in zip(found, before):
            put(n)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")  # the environment's say: left alone
    monkeypatch.setattr(blas_threads, "_loaded_openblas", lambda: pytest.fail("the threads were touched"))
    with blas_threads.one_blas_thread(True):
        pass
