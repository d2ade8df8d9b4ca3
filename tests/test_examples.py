"""Every example script and every notebook runs without error.

Examples are imported by path and their ``main()`` is called; notebooks are
executed with nbclient in a ``python3`` kernel. Stored notebooks must carry
no outputs and no execution counts.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import nbformat
import numpy as np
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
NOTEBOOK_TIMEOUT_S = 120  # per cell


def test_there_are_examples_and_notebooks():
    assert EXAMPLES, "no examples/*.py found"
    assert NOTEBOOKS, "no notebooks/*.ipynb found"


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _check_calibration_models(out):
    assert out["datum"][1] < out["datum"][0]  # the datum transformation brings the check points back
    assert out["camera"][0] > 2.0 * out["camera"][1]  # self-calibration (measured: 5x)


def _check_mapping_crs(out):
    assert out["check_rmse_without_rotation_m"] > 1.3 * out["check_rmse_m"]  # measured: 1.6x


def _check_extend_the_graph(out):
    assert out["difference_m"] < 1e-6  # GTSAM's optimiser and the batch engine agree (measured: below 1e-8 m)
    assert abs(out["offset_z"]) < 3.0  # the DEM offset is recovered (measured: +0.27 sigma)
    assert out["sz_after_m"] < out["sz_before_m"]  # the DEM sharpens the tie points' heights (0.176 -> 0.115 m)
    assert all(a < b for a, b in zip(out["fix_sigma_tied_m"], out["fix_sigma_free_m"]))  # and the constraint the fix


def _check_simulate_and_adjust(out):
    assert out["points"]["check"]["count"] > 0 and max(out["points"]["check"]["rmse_gsd"]) < 1.5


def _check_fix_spacing(out):
    assert len(out) > 1 and all(np.isfinite(r["sigma0"]) for r in out)


def _check_pleiades_scene(out):
    assert out["rpc"]["ground_to_image_rms_px"] < 0.01 and out["rpc"]["image_to_ground_rms_m"] < 0.005
    z = (out["recovered_urad"] - out["bias_urad"]) / out["sigma_urad"]
    assert np.all(np.abs(z) < 4.0)  # the planted bias within its sigmas (measured: |z| <= 0.6)
    assert out["error_after_px"] < 0.01 * out["error_before_px"]  # measured: 66.5 px -> 0.26 px


def _check_two_cameras(out):
    for est, sigma, planted in out["focal"].values():  # each camera's own focal error, within its sigmas
        assert abs(est - planted) < 4.0 * sigma  # measured: 0.6 (A) and 1.0 (B) sigmas
    a, b = out["focal"]["A"][2], out["focal"]["B"][2]
    assert a * b < 0  # the planted errors have opposite signs, so a common correction could not fit both
    assert out["pc_lever_arm_estimated"] is False and "projection centre" in out["pc_note"]


def _check_lro_nac_pair(out):
    assert out["points"] == 46 and out["unknowns"] <= 16  # all of jigsaw's 46 points; at most twice its unknowns
    # jigsaw's (measured: 0.0916 and 0.3598 px, the Fixed points as control)
    assert out["mean_px"] <= 0.123064 and out["max_px"] <= 0.381344
    assert out["isd_agreement_px"] < 0.01  # the exported ISDs read back (measured: 1.7e-3 px)
    assert abs(out["csv_mean_px"] - out["mean_px"]) < 1e-4  # jigsaw's residuals.csv says the same


RESULTS = {"calibration_models.py": _check_calibration_models, "lro_nac_pair.py": _check_lro_nac_pair,
           "pleiades_scene.py": _check_pleiades_scene,
           "two_cameras.py": _check_two_cameras,
           "mapping_crs.py": _check_mapping_crs,
           "extend_the_graph.py": _check_extend_the_graph, "simulate_and_adjust.py": _check_simulate_and_adjust,
           "fix_spacing.py": _check_fix_spacing}  # what each example exists to show, on what it returns


@pytest.mark.slow  # each example simulates and adjusts; run with the notebooks
@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(path, capsys):
    module = _load(path)
    assert callable(getattr(module, "main", None)), f"{path.name} has no main()"
    out = module.main()
    assert capsys.readouterr().out.strip(), f"{path.name} printed nothing"
    assert path.name in RESULTS, f"{path.name}: say in RESULTS what its result must show"
    RESULTS[path.name](out)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        assert cell.get("outputs") == [], f"{path.name}: cell {i} has outputs; strip them"
        assert cell.get("execution_count") is None, f"{path.name}: cell {i} has an execution count; strip it"


@pytest.mark.slow  # a kernel per notebook, 4-10 s each
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path):
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=NOTEBOOK_TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors, f"{path.name}: {errors[0].ename}: {errors[0].evalue}"
