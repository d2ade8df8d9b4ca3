"""The reorganised package computes the figures it computed before the reorganisation.

``tests/data/regression/figures_before_layout.json`` holds the figures of five
preset adjustments (seed 3, the default adjustment: blunder detection,
covariances) as the code computed them before the package was split into
subpackages (commit 1f644d1). The cases and the figures below are the
definitions of the script that recorded them; this test recomputes them with
the current code and compares.

Data snooping has changed since: it became family-wise by default
(``alpha_family`` 0.05 instead of the per-row ``alpha`` 0.001) and learnt
to re-admit excluded observations that pass against the final solution.
So the cases are adjusted here with the snooping of the record
(:data:`SNOOPING_BEFORE`: per-row 0.001, no re-admission), and the
record stays the one from before the reorganisation. The figures of the
current defaults are pinned beside it, in
``tests/data/regression/figures_defaults.json`` (recorded with one BLAS
thread when the defaults changed; they flag fewer good observations,
``n_flagged_image``, and their figures move accordingly). ``large`` is held
to the defaults' record only: snooping now takes, among the rays of one
point, the one whose two rows have the largest combined w-test first (three
rays of one strip share one redundancy in their along-strip rows, so their
|w| tie), and with the record's snooping it flags as many observations as
recorded (231) but not all the same ones (its check-point RMSE moves by
5e-5 relative).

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
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import ads40tri
from ads40tri import with_switches

RECORD = Path(__file__).parent / "data" / "regression" / "figures_before_layout.json"
DEFAULTS_RECORD = Path(__file__).parent / "data" / "regression" / "figures_defaults.json"
SNOOPING_BEFORE = dict(alpha_family=None, readmission_passes=0)  # the data snooping of the record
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


def adjusted(case: dict, quality: dict | None = None):
    """The results of one case, simulated and adjusted as the recording script did (``quality``: settings that
    replace the block's quality settings)."""
    block, _ = ads40tri.simulate(ads40tri.preset(case["preset"], seed=SEED, **case["sim"]))
    if case["switches"]:
        block = with_switches(block, **case["switches"])
    if quality:
        st = block.settings
        block = replace(block, settings=replace(st, quality=replace(st.quality, **quality)))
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


RECORDS = {"before_layout": (RECORD, SNOOPING_BEFORE), "defaults": (DEFAULTS_RECORD, None)}
DEFAULTS_ONLY = {"large"}  # another choice among rays of tied w-tests since the record (module docstring)


@pytest.fixture(scope="module")
def recorded() -> dict:
    return {k: json.loads(path.read_text(encoding="utf-8")) for k, (path, _) in RECORDS.items()}


def test_the_record_holds_every_case(recorded):
    assert all(set(r) == set(CASES) for r in recorded.values())


PAIRS = [pytest.param(n, r, marks=pytest.mark.slow) if n in SLOW else (n, r)
         for r in sorted(RECORDS) for n in CASES if not (r == "before_layout" and n in DEFAULTS_ONLY)]


@pytest.mark.parametrize(("name", "record"), PAIRS)
def test_figures_equal_the_record(name, record, recorded):
    """The figures of ``before_layout`` (with its snooping) and of the current defaults."""
    want = recorded[record][name]
    res = adjusted(CASES[name], RECORDS[record][1])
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
