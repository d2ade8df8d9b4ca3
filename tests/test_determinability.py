"""Determinability of the calibration: one heading against opposite headings, priors, summary and report.

The acceptance blocks are the ``demo`` preset flown at 1,500 m (seed 3),
once with alternating headings and once with every strip flown east; at the
preset's 2,500 m the lever arm y is tied to the misalignment omega (a shift
across the flight and a roll move the footprint alike, in every heading) and
the prior keeps about 60% of its information, which is the weak verdict,
not the acceptance case.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import ads40tri
from ads40tri.quality import determinability as det
from ads40tri.report.console import summary_text
from ads40tri.report.document import write_report

ACCEPTANCE = dict(seed=3, flying_height_m=1500.0)  # demo preset overrides of the acceptance blocks
NO_DETECTION = ads40tri.QualitySettings(blunder_detection=False)
SHARE_ATOL = 0.01  # prior's share before and after solving: the design barely moves with the solution


def _adjust(name="demo", quality=NO_DETECTION, **over):
    block, _ = ads40tri.simulate(ads40tri.preset(name, **over))
    return ads40tri.adjust(block, quality=quality)


@pytest.fixture(scope="module")
def one_heading():
    return _adjust(headings="same", **ACCEPTANCE)


@pytest.fixture(scope="module")
def opposite_headings():
    return _adjust(headings="alternating", **ACCEPTANCE)


def _share_bound_from_heading_wobble(results, axis: int) -> float:
    """Smallest possible prior's share of a lever arm component with the GPS free to shift, one heading.

    With a free world-frame GPS shift the GPS can only see how the world
    vector ``R_k e_axis`` of the component varies over the fixes (the
    aircraft's yaw and roll wobble); its information is at most
    ``sum_k |u_k - mean u|^2 / sigma_gps_min^2`` (photogrammetry only adds
    uncertainty), so the share is at least ``1 / (1 + info * prior^2)``.
    """
    u = results.solution.state.world_R_fix[:, :, axis]
    sto = results.problem.block.settings.stochastic
    info = np.sum((u - u.mean(axis=0)) ** 2) / min(sto.gps_sigma_m) ** 2
    return 1.0 / (1.0 + info * sto.lever_arm_sigma_m[axis] ** 2)


def _gps_only_sigma(results, axis: int) -> float:
    """Best possible lever arm sigma with opposite headings: half the difference of the strips' GPS means.

    Every fix of an eastbound strip sees ``+a``, of a westbound one ``-a``;
    with perfect photogrammetry the lever arm is half the difference of the
    two mean GPS offsets, ``0.5 sigma sqrt(1/n_east + 1/n_west)``, combined
    with the prior. The adjustment cannot do better.
    """
    prob = results.problem
    sto = prob.block.settings.stochastic
    east = results.solution.state.world_R_fix[:, 0, 0] > 0
    sigma = 0.5 * sto.gps_sigma_m[axis] * np.sqrt(1.0 / east.sum() + 1.0 / (~east).sum())
    return 1.0 / np.sqrt(1.0 / sigma**2 + 1.0 / sto.lever_arm_sigma_m[axis] ** 2)


@pytest.mark.parametrize("axis, comp", [(0, "x"), (1, "y")])
def test_one_heading_lever_arm_xy_not_determinable(one_heading, axis, comp):
    d = det.of_results(one_heading)
    a = d.component(f"lever arm {comp}")
    assert a.verdict == "not determinable"
    assert any("opposite heading" in r for r in a.reasons), a.reasons
    assert a.prior_share_free >= _share_bound_from_heading_wobble(one_heading, axis) - SHARE_ATOL
    assert a.prior_share_free >= det.PRIOR_ONLY_SHARE
    # the number is still reported, with its verdict next to it
    entry = {p["name"]: p for p in one_heading.summary()["determinability"]["parameters"]}[a.name]
    assert entry["estimate"] == pytest.approx(one_heading.solution.state.lever_arm_m[axis])
    assert entry["verdict"] == "not determinable" and entry["reasons"]


@pytest.mark.parametrize("axis, comp", [(0, "x"), (1, "y")])
def test_opposite_headings_determine_lever_arm_xy(opposite_headings, axis, comp):
    d = det.of_results(opposite_headings)
    a = d.component(f"lever arm {comp}")
    assert a.verdict == "determined", a.reasons
    _, truth = ads40tri.simulate(ads40tri.preset("demo", headings="alternating", **ACCEPTANCE))
    assert abs(a.estimate - truth.calibration.lever_arm_m[axis]) < 3.0 * a.sigma
    prior = opposite_headings.problem.block.settings.stochastic.lever_arm_sigma_m[axis]
    unscaled = a.sigma / opposite_headings.sigma0
    assert _gps_only_sigma(opposite_headings, axis) <= unscaled <= prior * np.sqrt(det.WEAK_SHARE)
    assert a.prior_share_free < det.WEAK_SHARE  # the headings, not the control points, determine it


def test_headings_are_reported(one_heading, opposite_headings):
    same = det.of_results(one_heading).headings_deg
    alt = det.of_results(opposite_headings).headings_deg
    assert det.heading_spread_deg(same) < det.ONE_HEADING_DEG
    assert det.heading_spread_deg(alt) > 180.0 - det.ONE_HEADING_DEG
    assert set(same) == {"S1", "S2", "S3"}


def test_lever_arm_z_is_not_determinable_in_any_heading(one_heading, opposite_headings):
    for results in (one_heading, opposite_headings):
        a = det.of_results(results).component("lever arm z")
        assert a.verdict == "not determinable"
        assert any("height" in r and "in any heading" in r for r in a.reasons), a.reasons


def test_misalignment_is_determined_by_the_imu(one_heading, opposite_headings):
    """The IMU averaged over K fixes: sigma about imu_sigma / sqrt(K), far below the prior."""
    for results in (one_heading, opposite_headings):
        sto = results.problem.block.settings.stochastic
        bound = (max(sto.imu_sigma_deg) / np.sqrt(results.problem.n_fixes) / min(sto.misalignment_sigma_deg)) ** 2
        for comp in ("omega", "phi", "kappa"):
            a = det.of_results(results).component(f"misalignment {comp}")
            assert a.verdict == "determined"
            assert a.prior_share < 2.0 * bound  # at most twice the IMU-only share (the images add little)


def test_without_control_the_prior_alone_determines_the_lever_arm():
    results = _adjust("small", seed=3, headings="same", control_layout="none")
    for comp in "xyz":
        a = det.of_results(results).component(f"lever arm {comp}")
        assert a.verdict == "not determinable"
        assert a.prior_share >= det.PRIOR_ONLY_SHARE
        assert "determined by the prior only" in a.reasons[0]


def test_misalignment_against_fix_attitude_with_a_weak_imu():
    """An IMU of 1 degree per fix tells less about the misalignment than its 0.03-degree prior."""
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=3))
    sto = ads40tri.StochasticModel(**{**block.settings.stochastic.__dict__, "imu_sigma_deg": (1.0, 1.0, 1.0)})
    from dataclasses import replace

    block = replace(block, settings=replace(block.settings, stochastic=sto))
    results = ads40tri.adjust(block, quality=NO_DETECTION)
    for comp in ("omega", "phi", "kappa"):
        a = det.of_results(results).component(f"misalignment {comp}")
        assert a.verdict == "not determinable"
        assert any("IMU observes the fix attitude and the misalignment only together" in r for r in a.reasons)


def test_before_solving_agrees_with_after(opposite_headings):
    before = det.before_solving(opposite_headings.problem)
    after = det.of_results(opposite_headings)
    assert before.stage == "before solving"
    assert [c.name for c in before.components] == [c.name for c in after.components] and before.components
    for b, a in zip(before.components, after.components):
        assert b.name == a.name and b.verdict == a.verdict
        assert b.prior_share == pytest.approx(a.prior_share, abs=SHARE_ATOL)


def test_marginals_give_the_same_assessment(opposite_headings):
    from dataclasses import replace

    from ads40tri.solve.covariances import covariances

    cov = covariances(opposite_headings.problem, opposite_headings.solution, method="marginals")
    other = det.of_results(replace(opposite_headings, covariances=cov, _summary=None))
    schur = det.of_results(opposite_headings)
    assert [c.name for c in other.components] == [c.name for c in schur.components] and other.components
    for b, a in zip(other.components, schur.components):
        assert b.verdict == a.verdict
        assert b.prior_share == pytest.approx(a.prior_share, rel=1e-6)


def test_unknown_component_lists_the_valid_ones(one_heading):
    with pytest.raises(KeyError, match="lever arm x"):
        det.of_results(one_heading).component("datum scale")


@pytest.mark.slow  # writes a results folder and its report
def test_summary_report_and_command_line_show_the_section(one_heading, tmp_path):
    folder = one_heading.write(tmp_path / "results", orientation_step=50)
    summary = json.loads((folder / "summary.json").read_text())
    section = summary["determinability"]
    names = [p["name"] for p in section["parameters"]]
    assert names == [f"lever arm {c}" for c in "xyz"] + [f"misalignment {c}" for c in ("omega", "phi", "kappa")]
    for p in section["parameters"]:
        assert {"estimate", "sigma", "prior_sigma", "verdict", "reasons"} <= set(p)
        assert p["verdict"] in det.VERDICTS and p["reasons"]
    write_report(folder)
    text = (folder / "report.txt").read_text()
    assert "determinability of the calibration" in text
    for p in section["parameters"]:
        row = next(line for line in text.splitlines() if line.startswith(p["name"] + " "))
        assert f"{p['estimate']:.5f}" in row and row.rstrip().endswith(p["verdict"])
    assert "no strip of opposite heading" in text
    table = [line.split() for line in text.splitlines() if line.startswith("lever arm  ") and " True " in line]
    assert [row[2] for row in table] == ["x", "y", "z"]  # the calibration table: verdict in the last column
    assert all(" ".join(row[-2:]) == "not determinable" for row in table)
    assert "determinability of the calibration" in (folder / "report.html").read_text()
    line = next(x for x in summary_text(summary).splitlines() if x.startswith("lever arm (m)"))
    assert line.count("(not determinable)") == 3


def test_bad_headings_setting_lists_the_valid_values(tmp_path, run_cli):
    with pytest.raises(ads40tri.SettingsError, match="alternating, same"):
        ads40tri.preset("small", headings="north")
    run = run_cli(["simulate", tmp_path / "b", "--preset", "small", "--set", "headings=north"])
    assert run.code == 2
    assert "headings 'north' is unknown; valid: alternating, same" in run.error_line()
    assert not (tmp_path / "b").exists()


def test_fix_correlations_are_in_the_world_frame_and_summarised_per_strip():
    """Fix centres ``X_k = g_k - a`` (world), two fixes flown east and two west, in body-frame tangents.

    With sigma_a = 0.05 m and sigma_g = 0.01 m every fix coordinate
    correlates with the same lever arm coordinate by
    ``-sigma_a / sqrt(sigma_a^2 + sigma_g^2) = -0.981``, in either heading.
    """
    sig_a, sig_g = 0.05, 0.01
    rz = np.diag([-1.0, -1.0, 1.0])  # heading 180 degrees
    world_R_fix = np.array([np.eye(3), np.eye(3), rz, rz])
    k = world_R_fix.shape[0]
    n_ind = 6 * k + 3  # independent: attitude and g per fix, then a
    j = np.zeros((6 * k + 3, n_ind))
    for i in range(k):
        j[6 * i : 6 * i + 3, 6 * i : 6 * i + 3] = np.eye(3)  # attitude
        j[6 * i + 3 : 6 * i + 6, 6 * i + 3 : 6 * i + 6] = world_R_fix[i].T  # v = R^T (g - a)
        j[6 * i + 3 : 6 * i + 6, 6 * k :] = -world_R_fix[i].T
    j[6 * k :, 6 * k :] = np.eye(3)
    sd = np.r_[np.tile(np.r_[np.full(3, 1e-4), np.full(3, sig_g)], k), np.full(3, sig_a)]
    s_inv = j @ np.diag(sd**2) @ j.T
    expected = -sig_a / np.hypot(sig_a, sig_g)
    strips = np.array(["S1", "S1", "S2", "S2"], dtype=object)
    for axis, comp in enumerate("xyz"):
        rho = det.fix_correlations(s_inv, 6 * k + axis, world_R_fix)
        np.testing.assert_allclose(rho[:, axis], expected, atol=1e-12)
        np.testing.assert_allclose(np.delete(rho, axis, axis=1), 0.0, atol=1e-12)
        summary = det.fix_correlation_summary(rho, strips)
        assert [t for t, _ in summary] == [f"fix {comp} of strip S1 (2 of 2 fixes)", f"fix {comp} of strip S2 (2 of 2 fixes)"]


@pytest.mark.slow  # writes a results folder and its report
def test_without_covariances_the_section_says_why(tmp_path):
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=3))
    settings = ads40tri.AdjustmentSettings(compute_covariances=False)
    results = ads40tri.adjust(block, settings=settings, quality=NO_DETECTION)
    section = results.summary()["determinability"]
    assert section == {"assessed": False, "reason": "covariances were not computed", "parameters": []}
    folder = results.write(tmp_path / "results", orientation_step=50)
    write_report(folder)
    assert "Determinability: not assessed (covariances were not computed)." in (folder / "report.txt").read_text()
