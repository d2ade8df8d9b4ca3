"""Rows and columns counted from any first number, and camera tables of look directions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import edit_json, read_rows, write_rows

import ads40tri
from ads40tri.errors import InputError
from ads40tri.io.block_files import write_block
from ads40tri.model.camera import CcdLine

PLAIN = ads40tri.QualitySettings(blunder_detection=False)


def renumbered(folder, first_row: int, first_col: int) -> None:
    """Count the block's rows from ``first_row`` and its columns from ``first_col`` (the same pixels)."""

    def change(data):
        for st in data["strips"]:
            st["first_row"] = first_row
        for ln in data["camera"]["lines"]:
            ln["first_col"] = first_col
            ln["principal_col"] = ln.get("principal_col", (ln["pixels"] - 1) / 2) + first_col

    edit_json(folder / "block.json", change)
    header, rows = read_rows(folder / "image_points.csv")
    r, c = header.index("row"), header.index("col")
    for row in rows:
        row[r] = repr(float(row[r]) + first_row)
        row[c] = repr(float(row[c]) + first_col)
    write_rows(folder / "image_points.csv", header, rows)


def test_another_first_row_and_column_is_the_same_block(small_block_dir, block_copy):
    shifted = block_copy(small_block_dir)
    renumbered(shifted, 1, 1)
    how = replace(ads40tri.read_block(small_block_dir).settings.adjustment, compute_covariances=False)
    a = ads40tri.adjust(small_block_dir, how, quality=PLAIN)
    b = ads40tri.adjust(shifted, how, quality=PLAIN)
    assert b.solution.sigma0 == pytest.approx(a.solution.sigma0, rel=1e-9)
    assert np.abs(a.solution.state.points_m - b.solution.state.points_m).max() < 1e-7
    assert np.abs(a.image_residuals_px() - b.image_residuals_px()).max() < 1e-7
    block = ads40tri.read_block(shifted)
    st, ln = block.strips[0], block.camera.lines[0]
    assert (st.first_row, st.last_row, ln.first_col, ln.last_col) == (1, st.n_rows, 1, ln.pixels)
    assert st.time_to_row(st.row_to_time(17.25)) == pytest.approx(17.25, abs=1e-9)
    assert list(st.rows(1000)[:2]) == [1, 1001]


@pytest.mark.parametrize("column, value", [("row", "0.4"), ("col", "0.49")])
def test_a_measurement_before_the_first_pixel_is_refused(small_block_dir, block_copy, column, value):
    shifted = block_copy(small_block_dir)
    renumbered(shifted, 1, 1)
    header, rows = read_rows(shifted / "image_points.csv")
    rows[2][header.index(column)] = value
    write_rows(shifted / "image_points.csv", header, rows)
    with pytest.raises(InputError, match=rf"{column} {value} is outside the scene \(1 \.\. ") as err:
        ads40tri.read_block(shifted)
    assert err.value.row == 3


def test_a_table_of_look_directions_is_the_table_of_focal_plane_positions(small_block_dir, block_copy, tmp_path):
    """``dx, dy, dz`` in the sensor frame, of any length, give the focal-plane table of the same rays."""
    block = ads40tri.read_block(small_block_dir)
    cam = block.camera
    cols = np.arange(0.0, cam.lines[0].pixels, 250.0)
    bend = 1e-9 * (cols - cols.mean()) ** 2  # a bent line: not the nominal geometry
    lines = []
    for i, ln in enumerate(cam.lines):
        x, y = cam.col_to_focal(np.full(cols.size, i), cols)
        lines.append(CcdLine(ln.name, ln.x_m, ln.pixels, ln.principal_col, 0.0, cols, x + bend, y))
    tabled = replace(block, camera=replace(cam, lines=tuple(lines)))
    folder = tmp_path / "xy"
    folder.mkdir()
    write_block(tabled, folder)
    looks = block_copy(folder, "looks")
    header, rows = read_rows(looks / "camera_table.csv")
    out = []
    for k, row in enumerate(rows):  # (x, y, -f) scaled by a different length each row
        x, y = float(row[header.index("x_m")]), float(row[header.index("y_m")])
        d = np.array([x, y, -cam.focal_length_m]) * (0.5 + k % 7)
        out.append([row[header.index("line")], row[header.index("col")], *(repr(float(v)) for v in d)])
    write_rows(looks / "camera_table.csv", ["line", "col", "dx", "dy", "dz"], out)
    a, b = ads40tri.read_block(folder).camera, ads40tri.read_block(looks).camera
    probe = np.linspace(0.0, cols[-1], 997)
    for i in range(len(a.lines)):
        xa, ya = a.col_to_focal(np.full(probe.size, i), probe)
        xb, yb = b.col_to_focal(np.full(probe.size, i), probe)
        assert np.abs(xa - xb).max() < 1e-12 and np.abs(ya - yb).max() < 1e-12


def test_a_look_direction_away_from_the_lens_is_refused(small_block_dir, block_copy):
    folder = block_copy(small_block_dir)
    (folder / "camera_table.csv").write_text("line,col,dx,dy,dz\nN,0,0.0,-0.03,-1.0\nN,11999,0.0,0.03,1.0\n")
    edit_json(folder / "block.json", lambda d: d["camera"].update(calibration_table="camera_table.csv"))
    with pytest.raises(InputError, match="does not look down the lens axis; expected dz < 0") as err:
        ads40tri.read_block(folder)
    assert err.value.row == 2 and "camera_table.csv" in str(err.value)
