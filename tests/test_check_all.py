"""Every input problem of a block folder in one run: parse errors of every file with the structural and unit checks.

``ads40tri check`` lists them all (exit 2, ``--json`` a list) and ``adjust``
refuses the block with the same list; problems that would only follow from
a row that could not be read are not reported.
"""

import json
from collections import Counter

import numpy as np
import pytest
from conftest import edit_json, folder_digest, read_rows, write_rows

from ads40tri.errors import InputError
from ads40tri.io.problem_log import ROWS_PER_PROBLEM, ProblemLog
from ads40tri.io.tables import read_table


def two_ray_points(header, rows, exclude):
    """Ids of the points with exactly two observations, not in ``exclude``, in the order of the file."""
    counts = Counter(r[0] for r in rows)
    return [p for p in dict.fromkeys(r[0] for r in rows) if counts[p] == 2 and p not in exclude]


def add_column(header, rows, name, values):
    header.append(name)
    for r, v in zip(rows, values):
        r.append(v)


def broken_files(folder):
    """Eleven different input errors over block.json, two trajectories, image_points.csv and control_points.csv.

    Returns the fragments each problem's message holds (with its file and row), and the ids of the points whose
    bad rows leave them with one readable ray: those must not be reported.
    """
    expected = []
    edit_json(folder / "block.json", lambda d: (d["camera"].__setitem__("focal_length_m", d["camera"]["focal_length_m"]
                                                                        * 1e3),
                                                d["adjustment"].__setitem__("max_iterations", "many")))
    expected += [("block.json", None, "focal_length_m"), ("block.json", None, "millimetres"),
                 ("block.json", None, "adjustment.max_iterations must be a finite number, got 'many'")]

    path = folder / "trajectory_S1.csv"
    header, rows = read_rows(path)
    it = header.index("time_s")
    rows[100][it] = rows[99][it]  # a time that does not increase
    add_column(header, rows, "gps_outage", ["0"] * len(rows))
    rows[200][-1] = "2"  # an outage flag that is neither 0 nor 1
    rows[300][-1] = "yes"  # and one that is not a number
    write_rows(path, header, rows)
    expected += [("trajectory_S1.csv", 101, "times must increase strictly"),
                 ("trajectory_S1.csv", 201, "gps_outage is 2; expected 1 (no GPS solution) or 0"),
                 ("trajectory_S1.csv", 301, "column 'gps_outage' has 'yes'; expected a finite number")]

    path = folder / "trajectory_S2.csv"
    header, rows = read_rows(path)
    for c in ("omega_deg", "phi_deg", "kappa_deg"):  # angles in radians
        i = header.index(c)
        for r in rows:
            r[i] = repr(float(np.radians(float(r[i]))))
    for c in ("sigma_x_m", "sigma_y_m", "sigma_z_m"):
        add_column(header, rows, c, ["0.05"] * len(rows))
    rows[50][header.index("sigma_y_m")] = "-1"  # a sigma that is not positive
    write_rows(path, header, rows)
    expected += [("trajectory_S2.csv", None, "look like radians"),
                 ("trajectory_S2.csv", 51, "sigma_y_m is -1.0; expected a positive finite sigma")]

    controlled = {r[0] for r in read_rows(folder / "control_points.csv")[1]}
    header, rows = read_rows(folder / "image_points.csv")
    bad_col, bad_strip, one_ray = two_ray_points(header, rows, controlled)[:3]
    i = next(k for k, r in enumerate(rows) if r[0] == bad_col)
    rows[i][header.index("col")] = "12x4"  # not a number
    expected.append(("image_points.csv", i + 1, "column 'col' has '12x4'; expected a finite number"))
    j = next(k for k, r in enumerate(rows) if r[0] == bad_strip)
    rows[j][header.index("strip")] = "S9"  # a strip the block does not have
    expected.append(("image_points.csv", j + 1, "unknown strip 'S9'; valid: S1, S2"))
    first = next(k for k, r in enumerate(rows) if r[0] == one_ray)
    rows = [r for k, r in enumerate(rows) if r[0] != one_ray or k == first]  # a tie point with one ray
    write_rows(folder / "image_points.csv", header, rows)
    expected.append(("image_points.csv", first + 1, f"point {one_ray} has 1 ray; a tie point needs at least 2"))

    header, rows = read_rows(folder / "control_points.csv")
    rows.append(["GHOST"] + rows[0][1:])  # control without image observations
    write_rows(folder / "control_points.csv", header, rows)
    expected.append(("control_points.csv", len(rows), "point GHOST has no image observations"))
    return expected, (bad_col, bad_strip)


def test_check_lists_parse_errors_with_the_structural_and_unit_problems(simulated_block, block_copy, run_cli,
                                                                        tmp_path):
    folder = block_copy(simulated_block("small", seed=1))
    expected, unread = broken_files(folder)
    before = folder_digest(folder)
    run = run_cli(["--json", "check", folder])
    assert run.code == 2, run.err
    found = json.loads(run.out)["problems"]
    text = "\n".join(f"{p['file']} {p['row']} {p['problem']}" for p in found)
    for name, row, fragment in expected:
        assert any(p["file"].endswith(name) and p["row"] == row and fragment in p["problem"] for p in found), (
            name, row, fragment, text)
    assert len(found) == len(expected) - 1, text  # the focal length's two fragments are one problem
    for pid in unread:  # one ray left readable, but not one ray: not reported
        assert f"point {pid} " not in text
    assert all(p["blocks_adjustment"] for p in found)

    human = run_cli(["check", folder])
    listed = human.err.splitlines()[:-1]
    assert human.code == 2 and len(listed) == len(found) and "Traceback" not in human.err
    out = tmp_path / "results"
    refused = run_cli(["adjust", folder, "-o", out])
    assert refused.code == 2
    assert refused.problem_lines() == listed  # the same list, in the same order
    assert f"{len(found)} problems in the block" in refused.error_line(alone=False)
    assert not out.exists() and folder_digest(folder) == before


def test_a_clean_block_has_no_problems_and_a_lone_parse_error_keeps_its_message(simulated_block, block_copy,
                                                                                 run_cli, tmp_path):
    folder = block_copy(simulated_block("small", seed=1))
    assert run_cli(["check", folder]).code == 0
    header, rows = read_rows(folder / "image_points.csv")
    rows[6][header.index("row")] = "abc"
    write_rows(folder / "image_points.csv", header, rows)
    run = run_cli(["adjust", folder, "-o", tmp_path / "r"])
    assert run.code == 2 and run.problem_lines() == []  # one problem: the one error line, as before
    assert run.error_line().endswith("image_points.csv, row 7: column 'row' has 'abc'; expected a finite number")


def test_every_bad_row_is_logged_up_to_a_cap(tmp_path):
    """Each bad row up to ROWS_PER_PROBLEM per column and problem, then one line counting the rest; a record of
    the wrong length is one problem (not one per column); without a log, the first one raises."""
    n_bad = ROWS_PER_PROBLEM + 7
    lines = ["a,b,name"] + [f"{k},{'x' if k < n_bad else k},p{k}" for k in range(40)] + ["1,2", "1.5,3,"]
    path = tmp_path / "t.csv"
    path.write_text("\n".join(lines) + "\n")
    kinds = {"a": int, "b": float, "name": str}
    with pytest.raises(InputError) as first:
        read_table(path, kinds)
    assert str(first.value).endswith("t.csv, row 41: 2 fields, expected 3 (a, b, name)")  # records come first
    log = ProblemLog()
    cols = read_table(path, kinds, log=log)
    messages = [str(e) for e in log.errors]
    assert messages[0] == str(first.value)
    b_rows = [e.row for e in log.errors if "column 'b'" in e.detail and e.row is not None]
    assert b_rows == list(range(1, ROWS_PER_PROBLEM + 1))
    assert any(e.detail.startswith("... and 7 more rows with the same problem as row 1") for e in log.errors)
    assert [e.detail for e in log.errors if e.row == 42] == ["column 'a' has '1.5'; expected a whole number",
                                                             "column 'name' is empty; expected a name"]
    assert len(log.errors) == 1 + ROWS_PER_PROBLEM + 1 + 2
    assert cols["_bad"].tolist() == [True] * n_bad + [False] * (40 - n_bad) + [True, True]
    assert np.isnan(cols["b"][:n_bad]).all() and cols["b"][n_bad:40].tolist() == list(range(n_bad, 40))


def test_geographic_trajectories_list_every_bad_row(simulated_block, block_copy, run_cli):
    """A block in a mapping CRS: bad values and times in its geographic trajectory files are listed row by row."""
    folder = block_copy(simulated_block("small", seed=4, crs="EPSG:25832", crs_heights="ellipsoidal",
                                        earth_centre_deg=(51.0, 10.2)))
    header, rows = read_rows(folder / "trajectory_S1.csv")
    rows[10][header.index("lat_deg")] = "fifty"
    rows[20][header.index("heading_deg")] = ""
    write_rows(folder / "trajectory_S1.csv", header, rows)
    header, rows = read_rows(folder / "trajectory_S2.csv")
    it = header.index("time_s")
    rows[30][it], rows[31][it] = rows[31][it], rows[30][it]
    write_rows(folder / "trajectory_S2.csv", header, rows)
    run = run_cli(["--json", "check", folder])
    assert run.code == 2
    found = [(p["file"].rsplit("/", 1)[-1], p["row"], p["problem"].split(";")[0]) for p in json.loads(run.out)["problems"]]
    assert found == [("trajectory_S1.csv", 11, "column 'lat_deg' has 'fifty'"),
                     ("trajectory_S1.csv", 21, "column 'heading_deg' has ''"),
                     ("trajectory_S2.csv", 32, "times must increase strictly")], found


def test_line_time_tables_are_read_in_the_collecting_pass(tmp_path):
    """A clean line-time table is read as before when another file has a problem; each bad value of one is listed,
    and the observations of its strip are then not judged (not said to have no strip)."""
    import dataclasses

    import ads40tri
    from ads40tri.api import check
    from ads40tri.io.block_files import write_block

    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=2))
    strips = tuple(dataclasses.replace(st, line_times_s=st.row_to_time(np.arange(st.n_rows))) for st in block.strips)
    write_block(dataclasses.replace(block, strips=strips), tmp_path)
    header, rows = read_rows(tmp_path / "image_points.csv")
    rows[4][header.index("row")] = "four"
    write_rows(tmp_path / "image_points.csv", header, rows)
    problems = check(tmp_path)[1]
    assert [(p.row, p.detail) for p in problems] == [(5, "column 'row' has 'four'; expected a finite number")]
    header, rows = read_rows(tmp_path / "line_times_S1.csv")
    rows[7][header.index("time_s")] = "soon"
    rows[9][header.index("row")] = "9.5"
    write_rows(tmp_path / "line_times_S1.csv", header, rows)
    problems = check(tmp_path)[1]
    assert [(p.path.rsplit("/", 1)[-1], p.row, p.detail.split(";")[0]) for p in problems] == [
        ("line_times_S1.csv", 10, "column 'row' has '9.5'"), ("line_times_S1.csv", 8, "column 'time_s' has 'soon'"),
        ("image_points.csv", 5, "column 'row' has 'four'")]


def test_a_problem_found_by_two_readers_of_one_file_is_listed_once():
    """A geographic trajectory and its quality columns are read from one file: a bad record is one problem."""
    log = ProblemLog()
    first = InputError("row 3: 3 fields, expected 10", "/b/trajectory_S1.csv", 3)
    log.errors += [first, InputError("row 3: 3 fields, expected 10", "/b/trajectory_S1.csv", 3),
                   InputError("row 3: 3 fields, expected 10", "/b/trajectory_S2.csv", 3)]
    assert [str(e) for e in log.problems()] == [str(first), str(log.errors[2])]
