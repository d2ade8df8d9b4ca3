"""The reorganised package computes the figures it computed before the reorganisation.

``tests/data/regression/figures_before_layout.json`` holds the figures of five
preset adjustments (seed 3, the default adjustment: blunder detection,
covariances) as the code computed them before the package was split into
subpackages (commit 1f644d1). The cases and the figures below are the
definitions of the script that recorded them; this test recomputes them with
the current code and compares.

Re-recorded once since, on purpose: when data snooping became family-wise by
default (``alpha_family`` 0.05 instead of the per-row ``alpha`` 0.001) and
learnt to re-admit excluded observations that pass against the final
solution, the cases flag fewer good observations (``n_flagged_image``) and
their figures move accordingly; recorded with one BLAS thread, as
``conftest.py`` runs the tests.

Counts must be equal; every other figure agrees to ``RTOL`` relative.
Measured on the reorganised code: with the default BLAS threads (as
recorded) every figure is bit-identical to the record; with one BLAS thread
(as ``conftest.py`` runs the tests) the figures differ by round-off only, at
most 7e-12 relative (the lever arm of ``demo``, 4e-14 m) and 4e-17 in the
datum rotation's entries. The tolerances leave a factor of 100 or more for
another BLAS or another machine.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import ads40tri
from ads40tri import with_switches

RECORD = Path(__file__).parent / "data" / "regression" / "figures_before_layout.json"
SEED = 3
CASES = {  # as recorded: preset, simulation overrides, model switches
    "demo": dict(preset="demo", sim={}, switches={}),
    "small": dict(preset="small", sim={}, switches={}),
    "large": dict(preset="large", sim={}, switches={}),
    "demo_calibration": dict(preset="demo", sim=dict(camera_error=True, datum_error=True, control_layout="corners+thirds"),
                             switches=dict(self_calibration=("offset_x", "offset_y", "focal"), estimate_datum=True)),
    "small_blunders": dict(preset="small", sim=dict(image_blunder_fraction=0.02), switches={}),
}
SLOW = {"large"}  # 2e5 image observations: 10-13 s; the other cases take under a second each

COUNTS = ("iterations", "n_observations", "n_unknowns", "n_flagged_image")  # equal, no tolerance
RTOL = 1e-9  # sigma0, coordinates, calibration and their sigmas, RMS values: relative
# the datum rotation's matrix entries (they come first among its values, after the camera's) are within 5e-5 rad
# of the identity: the diagonal differs from 1 by 1e-9 only, so a relative 1e-9 of the entries would not see a
# change of the rotation; an absolute 1e-14 is 1e-9 of the rotation angle, as for the other figures
DATUM_ROTATION_ATOL = 1e-14


def extra_values(v):
    """The additional parameters in the record's order: camera, datum rotation (3 x 3), shift, scale, strip GPS."""
    if v is None:
        return None
    return [float(x) for x in np.concatenate([v.camera, v.datum_R.ravel(), v.datum_t, [v.datum_scale], v.strip.ravel()])]


def adjusted(case: dict):
    """The results of one case, simulated and adjusted as the recording script did."""
    block, _ = ads40tri.simulate(ads40tri.preset(case["preset"], seed=SEED, **case["sim"]))
    if case["switches"]:
        block = with_switches(block, **case["switches"])
    return ads40tri.adjust(block)


def figures(res) -> dict:
    """The figures of one adjustment, as the recording script computed them."""
    s = res.summary()
    pts = res.solution.state.points_m
    cov = res.covariances
    return {
        "sigma0": s["sigma0"], "iterations": s["iterations"], "n_observations": s["n_observations"],
        "n_unknowns": s["n_unknowns"], "check_rmse_m": s["check_points"]["rmse_m"],
        "image_rms_px": s["image_rms_px"],
        "misalignment_deg": s["misalignment_deg"]["values"], "misalignment_sigma_deg": s["misalignment_deg"]["sigmas"],
        "lever_arm_m": s["lever_arm_m"]["values"], "lever_arm_sigma_m": s["lever_arm_m"]["sigmas"],
        "n_flagged_image": int(res.flagged("image").sum()),
        "points_mean_m": [float(v) for v in pts.mean(axis=0)],
        "points_first_m": [float(v) for v in pts[0]],
        "point_sigma_rms_m": [float(v) for v in np.sqrt(np.mean(np.diagonal(cov.points, axis1=1, axis2=2), axis=0))],
        "fix_sigma_rms": [float(v) for v in np.sqrt(np.mean(np.diagonal(cov.fixes, axis1=1, axis2=2), axis=0))],
        "extra_values": extra_values(res.solution.state.extra),
    }


@pytest.fixture(scope="module")
def recorded() -> dict:
    return json.loads(RECORD.read_text(encoding="utf-8"))


def test_the_record_holds_every_case(recorded):
    assert set(recorded) == set(CASES)


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in CASES])
def test_figures_equal_the_record_from_before_the_reorganisation(name, recorded):
    want = recorded[name]
    res = adjusted(CASES[name])
    got = figures(res)
    assert set(got) == set(want)
    for key in COUNTS:
        assert got[key] == want[key], key
    for key in sorted(set(want) - set(COUNTS) - {"extra_values"}):
        np.testing.assert_allclose(got[key], want[key], rtol=RTOL, atol=0, err_msg=key)
    if want["extra_values"] is None:
        assert got["extra_values"] is None
        return
    g, w = np.array(got["extra_values"]), np.array(want["extra_values"])
    assert g.shape == w.shape
    n_camera = np.size(res.solution.state.extra.camera)
    rotation = np.zeros(w.size, bool)
    rotation[n_camera : n_camera + 9] = True
    np.testing.assert_allclose(g[rotation], w[rotation], rtol=0, atol=DATUM_ROTATION_ATOL, err_msg="datum rotation")
    np.testing.assert_allclose(g[~rotation], w[~rotation], rtol=RTOL, atol=0, err_msg="additional parameters")
