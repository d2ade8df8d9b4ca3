"""Trustworthy results: warnings of a likely systematic error, control kept for the datum, per-component
control tests, the global model test, family-wise thresholds, and every input problem at once.

Every block is simulated with a fixed seed; bands come from the simulated noise and the tests' nominal levels.
"""

from dataclasses import replace

import numpy as np
import pytest
from conftest import edit_json, read_rows, write_rows
from scipy import stats

import ads40tri
from ads40tri import with_switches
from ads40tri.model.checks import block_problems
from ads40tri.quality.blunders import datum_minimum, protect_datum, snooping_limit
from ads40tri.quality.model_test import chi_square_test, truncation_factor
from ads40tri.quality.readmission import local_snooping
from ads40tri.settings import QualitySettings
from ads40tri.simulation.truth import without_planted
from ads40tri.solve.problem import build_problem
from ads40tri.solve.weights import ObservationWeights


def systematic_block(preset: str, case: str, seed: int = 1):
    """A block with an unmodelled systematic error: camera, datum, or x and y swapped in the control file."""
    kw = {"camera": dict(camera_error=True), "datum": dict(datum_error=True), "swap": {}}[case]
    block, _ = ads40tri.simulate(ads40tri.preset(preset, seed=seed, **kw))
    if case == "swap":
        c = block.control
        xyz = c.xyz_m.copy()
        xyz[:, [0, 1]] = xyz[:, [1, 0]]
        block = replace(block, control=replace(c, xyz_m=xyz))
    return block


def codes(results) -> list[str]:
    return [w["code"] for w in results.summary()["warnings"]]


@pytest.mark.parametrize("preset", ["small", pytest.param("demo", marks=pytest.mark.slow)])
@pytest.mark.parametrize("case", ["camera", "datum", "swap"])
def test_a_systematic_error_is_named_and_the_datum_stays_held(preset, case):
    res = ads40tri.adjust(systematic_block(preset, case))
    s = res.summary()
    assert "systematic_error_likely" in codes(res), s["warnings"]
    assert ("suspect_input" in codes(res)) == (case == "swap")
    w = next(w for w in s["warnings"] if w["code"] == "systematic_error_likely")
    for option in ("--self-calibration", "--datum", "--strip-gps"):
        assert option in w["message"]
    assert s["use_gps"]  # GPS holds the datum here: position, height, scale and rotation stay determined
    assert s["design"]["rank_defect"] == 0


def test_without_gps_the_last_datum_control_is_kept():
    """With a datum transformation estimated, the control holds the datum: two plan and three height points stay."""
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=1))
    problem = build_problem(with_switches(block, estimate_datum=True))
    assert datum_minimum(problem) == (2, 3)
    weights = ObservationWeights.ones(problem)
    n = len(block.control)
    axes = np.tile(block.control.mask(), 1)  # every control coordinate beyond the critical value
    kept = np.zeros((n, 3), bool)
    out = protect_datum(problem, weights, axes, np.ones((n, 2)), kept)
    rows = weights.without_control_axes(out).control_rows() * block.control.mask()
    assert np.sum(rows[:, 0] > 0) == 2 and np.sum(rows[:, 2] > 0) == 3
    assert kept.any()
    assert datum_minimum(build_problem(block)) == (0, 0)  # GPS holds it: nothing kept


def test_strict_exits_3_on_a_warning(simulated_block, block_copy, run_cli, tmp_path):
    folder = block_copy(simulated_block("small", seed=1))
    header, rows = read_rows(folder / "control_points.csv")
    ix, iy = header.index("x"), header.index("y")
    for r in rows:
        r[ix], r[iy] = r[iy], r[ix]
    write_rows(folder / "control_points.csv", header, rows)
    run = run_cli(["check", folder])
    assert run.code == 2 and "x and y are probably swapped" in run.err
    run = run_cli(["adjust", folder, "-o", tmp_path / "r", "--strict", "--no-covariances"])
    assert run.code == 3, run.err  # adjusted, with the suspicion and the systematic error among the warnings
    assert "x and y are probably swapped" in run.err and "systematic error is more likely" in run.err
    clean = simulated_block("small", seed=1, datum_error=True)
    run = run_cli(["adjust", clean, "-o", tmp_path / "r2", "--strict", "--no-covariances"])
    assert run.code == 3, run.err
    assert "ads40tri: warning:" in run.err and "systematic error" in run.err
    run = run_cli(["adjust", clean, "-o", tmp_path / "r3", "--no-covariances"])
    assert run.code == 0


@pytest.mark.slow  # 10 blocks
def test_a_horizontal_control_blunder_keeps_its_height():
    kept = planted = 0
    for seed in range(1, 11):
        block, truth = ads40tri.simulate(ads40tri.preset("small", seed=seed, control_blunders=2,
                                                         control_blunder_direction="horizontal"))
        res = ads40tri.adjust(block)
        rows = res.solution.weights.control_rows()
        pl = truth.control_blunder_m > 0
        assert np.all(rows[pl, :2] == 0)  # every horizontal blunder found (0.5 m at least: 17 sigma)
        kept += int(np.sum(rows[pl, 2] > 0))
        planted += int(pl.sum())
    assert kept == planted


@pytest.mark.slow  # 10 blocks
def test_a_vertical_control_blunder_keeps_its_plan_position():
    """Vertical blunders of 0.5-2 m (10-40 sigma) are found; the plan coordinates of at least 90% stay in."""
    kept = planted = 0
    for seed in range(1, 11):
        block, truth = ads40tri.simulate(ads40tri.preset("small", seed=seed, control_blunders=2,
                                                         control_blunder_direction="vertical"))
        rows = ads40tri.adjust(block).solution.weights.control_rows()
        pl = truth.control_blunder_m > 0
        assert np.all(rows[pl, 2] == 0)
        kept += int(np.sum(rows[pl, 0] > 0))
        planted += int(pl.sum())
    assert kept >= 0.9 * planted, (kept, planted)


@pytest.mark.slow  # 20 blocks
def test_the_global_model_test_holds_its_size_on_ideal_blocks():
    """On blocks whose errors the stochastic model describes exactly, the test of size 0.05 fails about 5%."""
    p = []
    for seed in range(1, 21):
        block, _ = ads40tri.simulate(ads40tri.preset("small", seed=seed, ideal=True))
        p.append(ads40tri.adjust(block).summary()["model_test"]["global"]["p_value"])
    fails = int(np.sum(np.array(p) < 0.05))
    assert fails <= stats.binom.ppf(0.999, 20, 0.05), p


def test_the_model_test_fails_for_a_camera_error():
    res = ads40tri.adjust(systematic_block("small", "camera"))
    mt = res.summary()["model_test"]
    assert mt["global"]["passed"] is False and mt["global"]["direction"] == "high"
    assert any(w["code"] == "model_test_failed" and w["concerns"].startswith("image") for w in res.summary()["warnings"])


def test_a_significant_model_test_fails_only_beyond_the_margin():
    """A redundancy of 1e6 makes a sigma factor of 1.02 significant: within a 5% margin it passes, without a margin
    it fails; 1.10 and 1/1.10 fail with the margin too."""
    dof = 1e6
    t = chi_square_test(dof * 1.02**2, dof, 0.01, margin=0.05)
    assert t["significant"] and t["passed"] and t["p_value"] < 1e-10
    assert chi_square_test(dof * 1.02**2, dof, 0.01, margin=0.0)["passed"] is False
    for factor in (1.10, 1 / 1.10):
        t = chi_square_test(dof * factor**2, dof, 0.01, margin=0.05)
        assert t["significant"] and t["passed"] is False
    assert chi_square_test(dof * 1.0001, dof, 0.01, margin=0.0)["passed"]  # 1e-4 is within the noise of 1e6


def test_truncation_factor_matches_a_truncated_normal():
    rng = np.random.default_rng(1)
    w = rng.standard_normal(2_000_000)
    w = w[np.abs(w) < 3.29]
    assert truncation_factor(3.29) == pytest.approx(np.mean(w**2), abs=4 * np.sqrt(2 / w.size))
    assert truncation_factor(np.inf) == 1.0


def test_family_wise_threshold_scales_with_the_block():
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=1))
    problem = build_problem(block)
    c_row, a_row, n = snooping_limit(problem, QualitySettings(alpha_family=None))
    c_fam, a_fam, _ = snooping_limit(problem, QualitySettings())  # the default: family-wise 0.05
    assert a_row == 0.001 and a_fam == pytest.approx(0.05 / n)
    assert c_fam > c_row and c_fam == pytest.approx(stats.norm.isf(0.025 / n))
    s = ads40tri.adjust(block).summary()
    assert s["snooping"]["expected_false_alarms"] == pytest.approx(0.05)
    # the minimal detectable blunders refer to the test that was run
    assert s["reliability"]["alpha"] == pytest.approx(a_fam)
    assert s["reliability"]["delta0"] == pytest.approx(c_fam + stats.norm.ppf(0.8))


def test_the_command_line_alpha_asks_for_a_per_row_test(small_block_dir, tmp_path, run_cli):
    """The family-wise size is the default; --alpha alone asks for a per-row test, --alpha-family wins over it."""
    import json

    for args, family in (([], 0.05), (["--alpha", "0.001"], None), (["--alpha", "0.001", "--alpha-family", "0.01"], 0.01)):
        out = tmp_path / f"res{len(args)}"
        assert run_cli(["adjust", small_block_dir, "-o", out] + args).code == 0
        snooping = json.loads((out / "summary.json").read_text())["snooping"]
        assert snooping["alpha_family"] == family
        assert snooping["row_alpha"] == (0.001 if family is None else pytest.approx(family / snooping["tested_rows"]))


def broken_block(simulated_block, block_copy):
    """A small block with seven different input errors."""
    folder = block_copy(simulated_block("small", seed=1))

    def mm(data):
        cam = data["camera"]
        cam["focal_length_m"] *= 1000.0  # 1: focal length in millimetres
        cam["pixel_pitch_m"] *= 1e6  # 2: pixel pitch in micrometres
    edit_json(folder / "block.json", mm)
    header, rows = read_rows(folder / "trajectory_S2.csv")  # 3: angles in radians
    for c in ("omega_deg", "phi_deg", "kappa_deg"):
        i = header.index(c)
        for r in rows:
            r[i] = repr(float(np.radians(float(r[i]))))
    write_rows(folder / "trajectory_S2.csv", header, rows)
    header, rows = read_rows(folder / "trajectory_S1.csv")  # 4: observations beyond the trajectory's end
    write_rows(folder / "trajectory_S1.csv", header, rows[: len(rows) * 3 // 4])
    header, rows = read_rows(folder / "control_points.csv")  # 5: x and y swapped
    ix, iy = header.index("x"), header.index("y")
    for r in rows:
        r[ix], r[iy] = r[iy], r[ix]
    write_rows(folder / "control_points.csv", header, rows)
    check_id = next(r[0] for r in rows if r[header.index("kind")] == "check")
    controlled = {r[0] for r in rows}
    header, rows = read_rows(folder / "image_points.csv")
    tie_id = next(r[0] for r in rows if r[0] not in controlled)
    for pid in (tie_id, check_id):  # 6 and 7: a tie point and a check point with one ray
        first = next(i for i, r in enumerate(rows) if r[0] == pid)
        rows = [r for i, r in enumerate(rows) if r[0] != pid or i == first]
    write_rows(folder / "image_points.csv", header, rows)
    return folder, tie_id, check_id


def test_check_lists_seven_input_errors_at_once(simulated_block, block_copy, run_cli, tmp_path):
    folder, tie_id, check_id = broken_block(simulated_block, block_copy)
    run = run_cli(["--json", "check", folder])
    assert run.code == 2
    import json

    found = json.loads(run.out)["problems"]
    text = "\n".join(p["problem"] for p in found)
    for needle in ("focal_length_m", "millimetres", "pixel_pitch_m", "micrometres", "look like radians",
                   "outside the trajectory span", "x and y are probably swapped", f"point {tie_id} has 1 ray",
                   f"point {check_id} has 1 ray; a check point"):
        assert needle in text, (needle, text)
    assert len(found) == 7, text
    run = run_cli(["adjust", folder, "-o", tmp_path / "r"])
    assert run.code == 2
    assert run.err.count("ads40tri: problem:") == 7 and "7 problems" in run.err


def test_drop_orphans_removes_points_with_one_ray(simulated_block, block_copy, run_cli, tmp_path):
    folder = block_copy(simulated_block("small", seed=1))
    controlled = {r[0] for r in read_rows(folder / "control_points.csv")[1]}
    header, rows = read_rows(folder / "image_points.csv")
    tie_id = next(r[0] for r in rows if r[0] not in controlled)
    first = next(i for i, r in enumerate(rows) if r[0] == tie_id)
    write_rows(folder / "image_points.csv", header, [r for i, r in enumerate(rows) if r[0] != tie_id or i == first])
    assert run_cli(["check", folder]).code == 2
    run = run_cli(["check", folder, "--drop-orphans", "--write", tmp_path / "fixed"])
    assert run.code == 0 and tie_id in run.err
    assert run_cli(["check", tmp_path / "fixed"]).code == 0
    block = ads40tri.load_block(tmp_path / "fixed")
    assert block_problems(block) == [] and tie_id not in set(block.point_ids)


def test_fixed_control_is_held(simulated_block, block_copy, run_cli, tmp_path):
    """Sigma 0 is read as a fixed coordinate: the adjusted point keeps it to a tenth of a millimetre."""
    folder = block_copy(simulated_block("small", seed=1))
    header, rows = read_rows(folder / "control_points.csv")
    for r in rows:
        if r[header.index("kind")] == "full":
            for c in ("sx", "sy", "sz"):
                r[header.index(c)] = "0"
    write_rows(folder / "control_points.csv", header, rows)
    block = ads40tri.load_block(folder)
    assert block.control.fixed().sum() == 3 * np.sum(block.control.kind == "full")
    res = ads40tri.adjust(block)
    ctrl = block.control
    full = ctrl.kind == "full"
    moved = res.solution.state.points_m[ctrl.point[full]] - ctrl.xyz_m[full]
    assert np.max(np.abs(moved)) < 1e-4, moved
    assert not res.flagged("control").any()
    free = ads40tri.adjust(ads40tri.load_block(simulated_block("small", seed=1)))
    moved_free = free.solution.state.points_m[ctrl.point[full]] - ctrl.xyz_m[full]
    assert np.max(np.abs(moved_free)) > 10 * np.max(np.abs(moved))  # with its sigmas the control moves


def test_latitude_and_longitude_swapped_are_named(simulated_block, block_copy, run_cli):
    folder = block_copy(simulated_block("small", seed=4, crs="EPSG:25832", crs_heights="ellipsoidal",
                                        earth_centre_deg=(51.0, 10.2)))
    path = folder / "trajectory_S1.csv"
    header, rows = read_rows(path)
    ia, io = header.index("lat_deg"), header.index("lon_deg")
    for r in rows:
        r[ia], r[io] = r[io], r[ia]
    write_rows(path, header, rows)
    run = run_cli(["check", folder])
    assert run.code == 2
    assert "trajectory_S1.csv, row 1" in run.err and "lat_deg and lon_deg are probably swapped" in run.err


def test_unit_mistakes_are_named_one_by_one(simulated_block, block_copy):
    """Each unit mistake alone gets a message naming its probable cause."""
    base = simulated_block("small", seed=1)
    cases = {"focal": ("focal_length_m", "millimetres"), "pitch": ("pixel_pitch_m", "millimetres"),
             "radians": ("look like radians", "expected omega_deg")}
    for name, needles in cases.items():
        folder = block_copy(base, name)
        if name in ("focal", "pitch"):
            key = {"focal": "focal_length_m", "pitch": "pixel_pitch_m"}[name]
            edit_json(folder / "block.json", lambda d, key=key: d["camera"].__setitem__(key, d["camera"][key] * 1e3))
        else:
            header, rows = read_rows(folder / "trajectory_S2.csv")
            for c in ("omega_deg", "phi_deg", "kappa_deg"):
                i = header.index(c)
                for r in rows:
                    r[i] = repr(float(np.radians(float(r[i]))))
            write_rows(folder / "trajectory_S2.csv", header, rows)
        problems = block_problems(ads40tri.load_block(folder))
        assert len(problems) == 1, problems
        assert all(n in str(problems[0]) for n in needles), problems[0]


PLANTED = dict(image_blunder_fraction=0.02, control_blunders=2, control_blunder_direction="horizontal")



def good_rays_lost(block, truth, flagged):
    """Good image observations flagged whose point keeps two or more good rays (those that could be tested)."""
    obs = block.observations
    ok = truth.image_blunder_px == 0
    good_rays = np.bincount(obs.point[ok], minlength=block.n_points)
    return int((flagged & ok & (good_rays[obs.point] >= 2)).sum()), int(ok.sum())


def test_local_snooping_finds_the_blunder_and_intersects_the_point():
    """Four rays of a point 0.3 m from its start, one with a blunder of 40 sigma across: the blunder goes, the
    point comes to within the noise; two rays with a blunder on one cannot tell it: both go."""
    rng = np.random.default_rng(3)
    j = rng.normal(0.0, 4.0, (1, 4, 2, 3))  # whitened rows per metre
    move = np.array([0.3, -0.2, 0.1])
    r = -np.einsum("pmki,i->pmk", j, move) + 0.01 * rng.standard_normal((1, 4, 2))
    r[0, 2, 1] += 40.0
    active, step = local_snooping(r, j, np.ones((1, 4), bool), limit=4.0)
    assert active.tolist() == [[True, True, False, True]]
    assert step[0] == pytest.approx(move, abs=0.01)
    r2 = r[:, :2].copy()
    r2[0, 1] += 40.0
    active, step = local_snooping(r2, j[:, :2], np.ones((1, 2), bool), limit=4.0)
    assert not active.any() and not step.any()


def test_readmission_brings_back_the_good_rays_of_a_point_with_a_blunder():
    """Small, seed 1, planted blunders: without re-admission the robust pass costs good rays of points with a
    blunder (and then the whole point); with it none of the good rays that could be tested is lost."""
    block, truth = ads40tri.simulate(ads40tri.preset("small", seed=1, **PLANTED))
    without = ads40tri.adjust(block, quality=QualitySettings(readmission_passes=0))
    res = ads40tri.adjust(block)
    assert good_rays_lost(block, truth, without.flagged("image"))[0] >= 1
    assert good_rays_lost(block, truth, res.flagged("image"))[0] == 0
    assert res.blunders.readmitted >= 1
    big = truth.image_blunder_px / block.observations.sigma_px >= 8
    assert res.flagged("image")[big].all()


@pytest.mark.slow  # 20 adjustments
def test_family_wise_snooping_on_planted_blunders():
    """The defaults (alpha_family 0.05, re-admission) on 10 seeds of small: recall of blunders of 8 sigma or more
    >= 95%, false alarms on points without a blunder within Poisson(10 x 0.05) (<= 4 at 0.999), good rays lost
    (of points with two or more good rays) at most 0.05%, the heights of plan-blundered control kept, and the
    check-point RMSE within 10% of plain least squares on the blocks with the planted blunders deleted."""
    q = QualitySettings()
    found = big_total = free = kept = planted = lost = good = 0
    e_det, e_ref = [], []
    for seed in range(1, 11):
        block, truth = ads40tri.simulate(ads40tri.preset("small", seed=seed, **PLANTED))
        res = ads40tri.adjust(block, quality=q)
        obs = block.observations
        ok = truth.image_blunder_px == 0
        hit = np.zeros(block.n_points, bool)
        hit[obs.point[~ok]] = True
        big = truth.image_blunder_px / obs.sigma_px >= 8
        found += int((res.flagged("image") & big).sum())
        big_total += int(big.sum())
        free += int((res.flagged("image") & ok & ~hit[obs.point]).sum())
        n_lost, n_good = good_rays_lost(block, truth, res.flagged("image"))
        lost, good = lost + n_lost, good + n_good
        pl = truth.control_blunder_m > 0
        kept += int((res.solution.weights.control_rows()[pl, 2] > 0).sum())
        planted += int(pl.sum())
        e_det.append(res.check_point_errors())
        ref = ads40tri.adjust(without_planted(block, truth), quality=replace(q, blunder_detection=False))
        e_ref.append(ref.check_point_errors())
    assert found >= 0.95 * big_total, (found, big_total)
    assert free <= stats.poisson.ppf(0.999, 10 * 0.05), free
    assert lost <= 0.0005 * good, (lost, good)
    assert kept == planted
    after, plain = (np.sqrt(np.mean(np.concatenate(e) ** 2)) for e in (e_det, e_ref))
    assert after <= 1.10 * plain, (after, plain)


@pytest.mark.slow  # the large preset: 1e5 image observations, about 25 s
def test_family_wise_snooping_keeps_a_clean_large_block():
    """On a clean large block the default alpha_family 0.05 expects 0.05 false alarms: at most 0.05% are excluded."""
    block, _ = ads40tri.simulate(ads40tri.preset("large", seed=1))
    res = ads40tri.adjust(block)
    assert res.summary()["snooping"]["expected_false_alarms"] == pytest.approx(0.05)
    assert res.flagged("image").sum() <= 0.0005 * len(block.observations)
