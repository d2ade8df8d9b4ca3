"""Bad input through the command line: exit code 2, one line naming file and row, nothing written.

Every case copies the small simulated block (fixture ``small_block_dir``),
corrupts one file and runs ``ads40tri adjust`` in-process. A failed run must

- return exit code 2,
- print exactly one line ``ads40tri: error: ...`` to stderr, naming the file,
  the row (``row N``: 1-based data row, the header is row 0) where one
  applies, and the problem, with no traceback,
- leave every file of the block folder as it was,
- leave no results folder and no temporary ``.NAME.*`` folder behind.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import edit_json, folder_digest, read_rows, set_value, write_rows

IMAGE = "image_points.csv"
CONTROL = "control_points.csv"
BLOCK = "block.json"


# ---------------------------------------------------------------- helpers


def drop_column(path: Path, column: str) -> None:
    """Remove a column from the header and every row."""
    header, rows = read_rows(path)
    j = header.index(column)
    write_rows(path, header[:j] + header[j + 1:], [r[:j] + r[j + 1:] for r in rows])


def rename_column(path: Path, old: str, new: str) -> None:
    """Rename a column in the header."""
    header, rows = read_rows(path)
    header[header.index(old)] = new
    write_rows(path, header, rows)


def strip_of(data: dict, name: str) -> dict:
    """The ``strips`` entry of ``block.json`` with the given name."""
    return next(s for s in data["strips"] if s["name"] == name)


def last_trajectory_time(block: Path, strip: str) -> float:
    """Time of the last sample of a strip's trajectory file."""
    _, rows = read_rows(block / f"trajectory_{strip}.csv")
    return float(rows[-1][0])


def first_late_row(block: Path, strip: str, first_line_time_s: float, period_s: float, t_end: float) -> int:
    """1-based row of the first observation of ``strip`` whose time is after ``t_end``."""
    header, rows = read_rows(block / IMAGE)
    js, jr = header.index("strip"), header.index("row")
    for i, r in enumerate(rows, start=1):
        if r[js] == strip and first_line_time_s + float(r[jr]) * period_s > t_end:
            return i
    raise AssertionError("no observation falls after the trajectory; the test case is broken")


def assert_nothing_written(tmp_path: Path, block: Path, before: dict, out: Path | None) -> None:
    """Block files unchanged, no results folder, no ``.NAME.*`` temporary folders."""
    assert folder_digest(block) == before
    if out is not None:
        assert not out.exists()
    stray = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("."))
    assert stray == []


@pytest.fixture
def block(small_block_dir, block_copy) -> Path:
    """A private copy of the small simulated block."""
    return block_copy(small_block_dir)


# ---------------------------------------------------------------- corruptions
# Each takes the block folder, corrupts it and returns (file name, row or None, fragments of the message).


def missing_image_points(b):
    (b / IMAGE).unlink()
    return IMAGE, None, ["file not found"]


def missing_trajectory(b):
    (b / "trajectory_S2.csv").unlink()
    return "trajectory_S2.csv", None, ["file not found"]


def missing_block_json(b):
    (b / BLOCK).unlink()
    return BLOCK, None, ["file not found"]


def missing_column_image(b):
    drop_column(b / IMAGE, "col")
    return IMAGE, None, ["missing column 'col'"]


def wrong_column_name_control(b):
    rename_column(b / CONTROL, "x", "X")
    return CONTROL, None, ["missing column 'x'"]


def missing_column_trajectory(b):
    drop_column(b / "trajectory_S1.csv", "z_m")
    return "trajectory_S1.csv", None, ["missing column 'z_m'"]


def missing_attitude_column(b):
    drop_column(b / "trajectory_S1.csv", "kappa_deg")
    return "trajectory_S1.csv", None, ["attitude columns"]


def duplicate_column(b):
    rename_column(b / IMAGE, "sigma_px", "col")
    return IMAGE, None, ["'col'", "twice"]


def short_row(b):
    header, rows = read_rows(b / IMAGE)
    rows[10] = rows[10][:-1]
    write_rows(b / IMAGE, header, rows)
    return IMAGE, 11, ["fields"]


def nan_in_col(b):
    set_value(b / IMAGE, 7, "col", "nan")
    return IMAGE, 7, ["'col'", "'nan'", "finite number"]


def text_in_row(b):
    set_value(b / IMAGE, 3, "row", "abc")
    return IMAGE, 3, ["'row'", "'abc'"]


def empty_number(b):
    set_value(b / IMAGE, 12, "sigma_px", "")
    return IMAGE, 12, ["'sigma_px'", "finite number"]


def text_in_control(b):
    set_value(b / CONTROL, 2, "z", "high")
    return CONTROL, 2, ["'z'", "'high'"]


def nan_in_trajectory(b):
    set_value(b / "trajectory_S2.csv", 100, "x_m", "NaN")
    return "trajectory_S2.csv", 100, ["'x_m'", "finite number"]


def trajectory_time_not_increasing(b):
    set_value(b / "trajectory_S1.csv", 50, "time_s", "-7.0")
    return "trajectory_S1.csv", 50, ["increase"]


def text_in_json_number(b):
    edit_json(b / BLOCK, lambda d: strip_of(d, "S1").update(line_period_s="fast"))
    return BLOCK, None, ["line_period_s", "'fast'"]


def text_in_json_optional_number(b):
    edit_json(b / BLOCK, lambda d: strip_of(d, "S2").update(first_line_time_s="soon"))
    return BLOCK, None, ["first_line_time_s", "'soon'"]


def null_in_json_epoch(b):
    edit_json(b / BLOCK, lambda d: strip_of(d, "S2").update(epoch_s=None))
    return BLOCK, None, ["epoch_s", "None"]


def text_in_json_sigma(b):
    edit_json(b / BLOCK, lambda d: d["stochastic"].update(gps_sigma_m="small"))
    return BLOCK, None, ["stochastic", "gps_sigma_m"]


def text_in_json_stagger(b):
    edit_json(b / BLOCK, lambda d: d["camera"]["lines"][1].update(stagger_px="half"))
    return BLOCK, None, ["camera.lines[1].stagger_px", "'half'"]


def text_in_json_switch(b):
    edit_json(b / BLOCK, lambda d: d["switches"].update(use_gps="no"))
    return BLOCK, None, ["switches.use_gps", "true or false"]


def strips_not_a_list(b):
    edit_json(b / BLOCK, lambda d: d.update(strips=3))
    return BLOCK, None, ["strips", "list"]


def invalid_json(b):
    (b / BLOCK).write_text((b / BLOCK).read_text(encoding="utf-8")[:-20], encoding="utf-8")
    return BLOCK, None, ["not valid JSON"]


def not_utf8(b):
    """A Latin-1 byte in a point id; the message names its row."""
    data = (b / IMAGE).read_bytes()
    row = data[: data.index(b"P00010")].count(b"\n")
    (b / IMAGE).write_bytes(data.replace(b"P00010", b"P\xe900010", 1))
    return IMAGE, row, ["not UTF-8"]


def late_first_line_time(b):
    """Rows inside the scene whose time falls after the last trajectory sample."""
    t_end = last_trajectory_time(b, "S1")
    period = json.loads((b / BLOCK).read_text(encoding="utf-8"))["strips"][0]["line_period_s"]
    edit_json(b / BLOCK, lambda d: strip_of(d, "S1").update(first_line_time_s=10.0))
    return IMAGE, first_late_row(b, "S1", 10.0, period, t_end), ["outside the trajectory span", "S1"]


def truncated_trajectory(b):
    """The trajectory ends 20 s early."""
    path = b / "trajectory_S2.csv"
    header, rows = read_rows(path)
    t_end = float(rows[-1][0]) - 20.0
    write_rows(path, header, [r for r in rows if float(r[0]) <= t_end])
    period = json.loads((b / BLOCK).read_text(encoding="utf-8"))["strips"][1]["line_period_s"]
    return IMAGE, first_late_row(b, "S2", 0.0, period, t_end), ["outside the trajectory span", "S2"]


def row_beyond_trajectory(b):
    """More rows than the trajectory covers, and an observation on one of them."""
    edit_json(b / BLOCK, lambda d: strip_of(d, "S1").update(n_rows=60000))
    header, rows = read_rows(b / IMAGE)
    i = next(k for k, r in enumerate(rows, start=1) if r[header.index("strip")] == "S1")
    set_value(b / IMAGE, i, "row", "50000.0")
    return IMAGE, i, ["outside the trajectory span"]


def blank_line_keeps_row_numbers(b):
    """Blank lines are skipped, but ``row N`` still counts them (line N + 1 of the file)."""
    set_value(b / IMAGE, 7, "col", "nan")
    header, rows = read_rows(b / IMAGE)
    write_rows(b / IMAGE, header, rows[:4] + [[""]] + rows[4:])
    return IMAGE, 8, ["'col'", "'nan'"]


def row_outside_scene(b):
    set_value(b / IMAGE, 8, "row", "-20.0")
    return IMAGE, 8, ["outside the scene"]


def unknown_strip(b):
    set_value(b / IMAGE, 5, "strip", "S9")
    return IMAGE, 5, ["unknown strip 'S9'"]


def renamed_strip(b):
    """The strip renamed in block.json (and its trajectory file named explicitly)."""
    edit_json(b / BLOCK, lambda d: strip_of(d, "S2").update(name="S2b"))
    header, rows = read_rows(b / IMAGE)
    i = next(k for k, r in enumerate(rows, start=1) if r[header.index("strip")] == "S2")
    return IMAGE, i, ["unknown strip 'S2'"]


def unknown_line(b):
    set_value(b / IMAGE, 6, "line", "X")
    return IMAGE, 6, ["unknown CCD line 'X'"]


def one_ray(b):
    """A tie point observed once: delete all of its rows but the first."""
    header, rows = read_rows(b / IMAGE)
    pid = next(r[0] for r in rows if r[0].startswith("P") and sum(q[0] == r[0] for q in rows) >= 2)
    first = next(i for i, r in enumerate(rows) if r[0] == pid)
    kept = [r for i, r in enumerate(rows) if r[0] != pid or i == first]
    write_rows(b / IMAGE, header, kept)
    return IMAGE, first + 1, [f"point {pid} has 1 ray"]


def control_without_rays(b):
    """A check point whose image observations were all deleted."""
    header, rows = read_rows(b / IMAGE)
    write_rows(b / IMAGE, header, [r for r in rows if r[0] != "K1"])
    _, crow = read_rows(b / CONTROL)
    return CONTROL, 1 + [r[0] for r in crow].index("K1"), ["point K1", "no image observations"]


def duplicate_observation(b):
    header, rows = read_rows(b / IMAGE)
    write_rows(b / IMAGE, header, rows + [rows[3]])
    return IMAGE, 4, ["observed twice"]


def negative_sigma_px(b):
    set_value(b / IMAGE, 9, "sigma_px", "-0.25")
    return IMAGE, 9, ["sigma_px", "positive"]


def zero_sigma_px(b):
    set_value(b / IMAGE, 2, "sigma_px", "0")
    return IMAGE, 2, ["sigma_px", "positive"]


def negative_control_sigma(b):
    set_value(b / CONTROL, 3, "sy", "-0.03")
    return CONTROL, 3, ["sigma", "positive"]


def negative_check_sigma(b):
    set_value(b / CONTROL, 6, "sz", "-1")
    return CONTROL, 6, ["sigma", "positive"]


def negative_image_sigma_setting(b):
    edit_json(b / BLOCK, lambda d: d["stochastic"].update(image_sigma_px=-0.3))
    return BLOCK, None, ["stochastic", "image_sigma_px", "positive"]


def negative_gps_sigma_setting(b):
    edit_json(b / BLOCK, lambda d: d["stochastic"].update(gps_sigma_m=[0.05, -0.05, 0.08]))
    return BLOCK, None, ["stochastic", "gps_sigma_m", "positive"]


def unknown_setting(b):
    edit_json(b / BLOCK, lambda d: d["stochastic"].update(gsp_sigma_m=[0.05, 0.05, 0.08]))
    return BLOCK, None, ["stochastic", "gsp_sigma_m"]


CASES = [
    missing_image_points, missing_trajectory, missing_block_json,
    missing_column_image, wrong_column_name_control, missing_column_trajectory, missing_attitude_column,
    duplicate_column, short_row,
    nan_in_col, text_in_row, empty_number, text_in_control, nan_in_trajectory, trajectory_time_not_increasing,
    text_in_json_number, text_in_json_optional_number, null_in_json_epoch, text_in_json_sigma,
    text_in_json_stagger, text_in_json_switch, strips_not_a_list, invalid_json, not_utf8,
    blank_line_keeps_row_numbers,
    late_first_line_time, truncated_trajectory, row_beyond_trajectory, row_outside_scene,
    unknown_strip, renamed_strip, unknown_line,
    one_ray, control_without_rays, duplicate_observation,
    negative_sigma_px, zero_sigma_px, negative_control_sigma, negative_check_sigma,
    negative_image_sigma_setting, negative_gps_sigma_setting, unknown_setting,
]


# ---------------------------------------------------------------- tests


@pytest.mark.parametrize("corrupt", CASES, ids=lambda f: f.__name__)
def test_bad_block_is_refused(corrupt, block, tmp_path, run_cli):
    """A corrupted block: exit code 2, one line naming file, row and problem; nothing written."""
    name, row, fragments = corrupt(block)
    before = folder_digest(block)
    out = tmp_path / "results"
    res = run_cli(["adjust", str(block), "-o", str(out)])
    assert res.code == 2, res.err
    line = res.first_problem()  # one problem, or the first of a list (renamed_strip: each row on the strip)
    assert name in line
    if row is None:
        assert ", row " not in line
    else:
        assert f"{name}, row {row}: " in line
    for fragment in fragments:
        assert fragment in line
    assert_nothing_written(tmp_path, block, before, out)


def test_default_results_folder_is_not_left_behind(block, tmp_path, run_cli):
    """Without ``-o`` the failed run leaves no ``BLOCK_results`` either."""
    set_value(block / IMAGE, 7, "col", "nan")
    before = folder_digest(block)
    res = run_cli(["adjust", str(block)])
    assert res.code == 2
    assert f"{IMAGE}, row 7: " in res.error_line()
    assert_nothing_written(tmp_path, block, before, tmp_path / "block_results")


def test_missing_block_folder(tmp_path, run_cli):
    """A block folder that does not exist: the message names block.json."""
    res = run_cli(["adjust", str(tmp_path / "nowhere"), "-o", str(tmp_path / "results")])
    assert res.code == 2
    line = res.error_line()
    assert "nowhere" in line and BLOCK in line and "not found" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_existing_results_folder_is_refused(block, tmp_path, run_cli):
    """An existing results folder is kept as it is unless ``--force`` is given."""
    out = tmp_path / "results"
    out.mkdir()
    (out / "mine.txt").write_text("keep me\n", encoding="utf-8")
    before, before_out = folder_digest(block), folder_digest(out)
    res = run_cli(["adjust", str(block), "-o", str(out)])
    assert res.code == 2
    line = res.error_line()
    assert str(out) in line and "exists" in line and "--force" in line
    assert folder_digest(out) == before_out
    assert_nothing_written(tmp_path, block, before, None)


def test_existing_file_as_results_folder_is_refused_even_with_force(block, tmp_path, run_cli):
    """A results path that is a file is refused before any work."""
    out = tmp_path / "results"
    out.write_text("not a folder\n", encoding="utf-8")
    before = folder_digest(block)
    res = run_cli(["adjust", str(block), "-o", str(out), "--force"])
    assert res.code == 2
    line = res.error_line()
    assert str(out) in line and "not a folder" in line
    assert out.read_text(encoding="utf-8") == "not a folder\n"
    assert_nothing_written(tmp_path, block, before, None)


def test_results_folder_below_a_file_is_refused(block, tmp_path, run_cli):
    """A results folder that cannot be made (a file in its path) is refused before any work."""
    (tmp_path / "notes.txt").write_text("a file\n", encoding="utf-8")
    out = tmp_path / "notes.txt" / "results"
    before = folder_digest(block)
    res = run_cli(["adjust", str(block), "-o", str(out), "--force"])
    assert res.code == 2
    line = res.error_line()
    assert "notes.txt: is a file" in line
    assert_nothing_written(tmp_path, block, before, None)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["block", "notes.txt"]


def test_default_results_folder_of_dot(block, tmp_path, run_cli, monkeypatch):
    """``adjust .`` inside the block folder means ``../block_results``, not ``._results`` inside it."""
    out = tmp_path / "block_results"
    out.mkdir()
    before = folder_digest(block)
    monkeypatch.chdir(block)
    res = run_cli(["adjust", "."])
    assert res.code == 2
    line = res.error_line()
    assert str(out) in line and "exists" in line
    assert folder_digest(block) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["block", "block_results"]


def test_force_replaces_existing_results_folder(block, tmp_path, run_cli):
    """``--force`` replaces the old folder completely, with no temporary folders left."""
    out = tmp_path / "results"
    out.mkdir()
    (out / "stale.txt").write_text("old\n", encoding="utf-8")
    (out / "summary.json").write_text("{}\n", encoding="utf-8")
    before = folder_digest(block)
    res = run_cli(["adjust", str(block), "-o", str(out), "--force", "--no-covariances"])
    assert res.code == 0, res.err
    assert "Traceback" not in res.err
    assert not (out / "stale.txt").exists()
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["n_points"] > 0
    assert {"points.csv", "fixes.csv", "residuals.csv", "orientation_S1.csv"} <= {p.name for p in out.iterdir()}
    assert folder_digest(block) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["block", "results"]


@pytest.mark.parametrize("force", [[], ["--force"]], ids=["plain", "force"])
@pytest.mark.parametrize("target", ["block", "parent"])
def test_results_folder_must_not_replace_block(block, tmp_path, run_cli, force, target):
    """``-o`` naming the block folder (or a folder containing it) is refused, even with ``--force``."""
    out = block if target == "block" else tmp_path
    before = folder_digest(block)
    res = run_cli(["adjust", str(block), "-o", str(out), *force])
    assert res.code == 2
    line = res.error_line()
    assert str(out) in line and "block folder" in line
    assert folder_digest(block) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["block"]


@pytest.mark.slow  # a new interpreter each (2 s); the fast tests check the same messages in-process
@pytest.mark.parametrize("corrupt", [missing_image_points, one_ray, late_first_line_time],
                         ids=lambda f: f.__name__)
def test_subprocess_has_no_traceback(corrupt, block, tmp_path):
    """Through a real process: exit code 2 and exactly one line on stderr."""
    name, row, _ = corrupt(block)
    before = folder_digest(block)
    out = tmp_path / "results"
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.run([sys.executable, "-m", "ads40tri.cli", "adjust", str(block), "-o", str(out)],
                          capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("ads40tri: error: ")
    assert name in lines[0]
    if row is not None:
        assert f"{name}, row {row}: " in lines[0]
    assert proc.stdout == ""
    assert_nothing_written(tmp_path, block, before, out)
