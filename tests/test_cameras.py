"""A block of several cameras: a camera per strip, each with its own self-calibration.

The simulated two-camera block is the ``demo`` preset (three strips) with
``second_camera``: strips S1 and S3 are flown with camera A (the nominal
ADS40 lines, f = 62.5 mm), S2 with camera B (f = 80 mm, lines at +25, 0 and
-16 degrees). Each camera images with its own planted error (``camera_error``,
drawn from a stream of its own), and the block carries both nominal cameras.
``ideal=True`` plants only what the stochastic model describes, so that the
estimated parameters' errors follow their sigmas.
"""

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest
from conftest import assert_graph_matches_batch, assert_model_jacobian, edit_json, moved_state
from scipy.stats import chi2

import ads40tri
from ads40tri import with_switches
from ads40tri.errors import InputError
from ads40tri.io.block_files import read_block, write_block
from ads40tri.model import keys as K
from ads40tri.model.selfcal import ALL, CameraParameters, adjusted_camera, block_parameters
from ads40tri.settings import QualitySettings
from ads40tri.solve.layout import Layout
from ads40tri.solve.problem import build_problem

TWO = dict(seed=3, second_camera=True, camera_error=True, ideal=True, control_layout="corners+thirds")
SELFCAL = "all"  # offset_x, offset_y, focal, rotation, bending: what a camera error plants
ALPHA = 1e-3  # two-sided probability of a chi-square statistic leaving its band by chance


@pytest.fixture(scope="module")
def two_camera():
    """The simulated two-camera block and its truth."""
    return ads40tri.simulate(ads40tri.preset("demo", **TWO))


@pytest.fixture(scope="module")
def calibrated(two_camera):
    """The two-camera block adjusted with self-calibration of both cameras (no blunder detection)."""
    block = with_switches(two_camera[0], self_calibration=SELFCAL)
    return ads40tri.adjust(block, quality=QualitySettings(blunder_detection=False))


# ---------------------------------------------------------------- the model


def test_each_strip_flies_its_own_camera(two_camera):
    block, truth = two_camera
    assert block.camera_names == ("A", "B")
    assert [s.camera_index for s in block.strips] == [0, 1, 0]
    a, b = block.cameras
    assert (a.focal_length_m, b.focal_length_m) == (0.0625, 0.08)
    np.testing.assert_allclose(b.view_angles_deg(), [25.0, 0.0, -16.0], atol=1e-12)
    assert block.strip_camera(1) is b
    with pytest.raises(InputError, match=r"has 2 cameras \(A, B\); ask for a strip's camera"):
        _ = block.camera
    # each camera's planted error is its own
    assert truth.other_cameras and not np.allclose(truth.camera_values, truth.other_cameras[0][0])


def test_the_observations_go_through_their_strips_camera(two_camera):
    block, _ = two_camera
    x, y, f = block.col_to_focal()
    obs = block.observations
    for i in range(len(block.strips)):
        sel = obs.strip == i
        cam = block.strip_camera(i)
        xs, ys = cam.col_to_focal(obs.line[sel], obs.col[sel])
        np.testing.assert_array_equal(x[sel], xs)
        np.testing.assert_array_equal(y[sel], ys)
        assert np.all(f[sel] == cam.focal_length_m)
    assert block.observation_lines().max() == 5  # three lines of each of two cameras


def test_camera_parameters_of_several_cameras_have_their_own_columns_and_labels():
    cams = ads40tri.simulate(ads40tri.preset("small", seed=1, second_camera=True))[0].cameras
    params = block_parameters(("offset_x", "offset_y", "focal"), cams, ("A", "B"))
    assert params.size == 2 * (1 + 3 * 2)
    assert params.labels()[:3] == ["camera A focal", "camera A line F offset_x", "camera A line F offset_y"]
    assert params.labels()[7] == "camera B focal"
    # a line of camera B touches camera B's focal and its own offsets only
    np.testing.assert_array_equal(params.columns(np.array([4])), [[7, 10, 11]])
    one = block_parameters(ALL, cams[:1])
    assert one == CameraParameters(ALL, cams[0].line_names) and one.labels()[0] == "camera focal"


def test_each_camera_has_its_own_key_and_prior(two_camera):
    problem = build_problem(with_switches(two_camera[0], self_calibration=SELFCAL))
    layout = Layout.of(problem)
    assert layout.extra_keys() == [(K.camera_key(0), 13), (K.camera_key(1), 13)]
    assert problem.keymap.name(K.camera_key(1)) == "camera calibration of camera B"
    from ads40tri.solve.factor_graph import build_graph

    graph = build_graph(problem)
    priors = [graph.at(i) for i in range(graph.size()) if graph.at(i).keys() in ([K.camera_key(0)], [K.camera_key(1)])]
    assert len(priors) == 2


# ---------------------------------------------------------------- Jacobians and the graph


@pytest.fixture(scope="module")
def two_camera_problem():
    block = ads40tri.simulate(ads40tri.preset("small", seed=3, second_camera=True, camera_error=True))[0]
    return build_problem(with_switches(block, self_calibration="all", estimate_datum=True))


def test_two_camera_jacobians_match_numerical_derivatives(two_camera_problem):
    """Every factor's Jacobian on both cameras' parameters, some fixes and points, against central differences."""
    problem = two_camera_problem
    state = moved_state(problem, np.random.default_rng(11))
    layout = Layout.of(problem)
    rng = np.random.default_rng(12)
    cams = layout.extra_offset + np.arange(layout.extra.n_camera)  # all parameters of both cameras
    fixes = layout.fix_offset + rng.choice(6 * problem.n_fixes, 12, replace=False)
    points = rng.choice(3 * problem.block.n_points, 6, replace=False)
    assert_model_jacobian(problem, state, np.concatenate([cams, fixes, points]))


def test_two_camera_graph_matches_the_batch_model(two_camera_problem):
    problem = two_camera_problem
    state = moved_state(problem, np.random.default_rng(13))
    values = assert_graph_matches_batch(problem, state)
    ap = problem.params
    np.testing.assert_array_equal(values.atVector(K.camera_key(1)), state.extra.camera[ap.camera.camera_offsets()[1]:])
    from ads40tri.solve.factor_graph import values_to_state

    back = values_to_state(problem, values)
    np.testing.assert_array_equal(back.extra.camera, state.extra.camera)


# ---------------------------------------------------------------- the adjustment


def test_each_camera_recovers_its_own_planted_error(two_camera, calibrated):
    """The errors of each camera's parameters against its own planted values follow their sigmas (chi-square band);
    against the other camera's planted values they do not."""
    _, truth = two_camera
    s = calibrated.summary()
    assert s["converged"]
    r = s["redundancy"]
    lo, hi = np.sqrt(chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], r) / r)
    assert lo < s["sigma0"] < hi, (s["sigma0"], lo, hi)  # measured: 0.983, band 0.944-1.057 at r = 1701
    ap = calibrated.problem.params.camera
    assert ap.names == ALL and list(ap.camera_sizes()) == [13, 13]  # focal, and four parameters per line
    est = calibrated.solution.state.extra.camera
    cov = calibrated.covariances.extra[: ap.size, : ap.size]
    planted = [truth.camera_values, truth.other_cameras[0][0]]  # each in the order of ALL, as estimated

    def chi2_of(c: int, values: np.ndarray) -> float:
        sel = slice(ap.camera_offsets()[c], ap.camera_offsets()[c] + ap.camera_sizes()[c])
        e = est[sel] - values
        return float(e @ np.linalg.solve(cov[sel, sel], e))

    hi = chi2.ppf(1 - ALPHA, 13)
    for c in (0, 1):
        own = chi2_of(c, planted[c])
        assert own < hi, (c, own, hi)  # measured: 8.2 (A), 10.6 (B); band below 34.5 at 13 parameters
        assert chi2_of(c, planted[1 - c]) > 10 * hi  # the other camera's error is another one


def test_the_results_name_each_camera(calibrated, tmp_path):
    folder = tmp_path / "res"
    calibrated.write(folder)
    s = json.loads((folder / "summary.json").read_text())
    assert set(s["cameras"]) == {"A", "B"} and "camera" not in s
    assert s["strip_cameras"] == {"S1": "A", "S2": "B", "S3": "A"}
    extra = s["additional_parameters"]
    assert set(extra["cameras"]) == {"A", "B"} and set(extra["cameras"]["B"]["lines"]) == {"F", "N", "B"}
    assert extra["adjusted_cameras"] == {"A": "adjusted_camera_A.json", "B": "adjusted_camera_B.json"}
    names = [p["name"] for p in extra["parameters"]]
    assert "camera A focal" in names and "camera B line N offset_y" in names
    for name in ("A", "B"):
        assert (folder / f"adjusted_camera_{name}.json").is_file()
    with pytest.raises(InputError, match="adjusted_cameras"):
        calibrated.adjusted_camera()
    focal = [p["component"] for p in s["determinability"]["parameters"] if p["variable"] == "camera focal"]
    assert focal == ["A", "B"]  # the determinability of each camera's focal length
    offsets = [p["component"] for p in s["determinability"]["parameters"] if p["variable"] == "camera offset_y"]
    assert offsets[:4] == ["A line F", "A line N", "A line B", "B line F"]


@pytest.mark.slow  # the report draws every plot of a demo block
def test_the_report_takes_each_strips_camera(calibrated, tmp_path):
    folder = tmp_path / "res"
    calibrated.write(folder)
    ads40tri.write_report(folder)  # the footprints and residual panels of each strip through its own camera
    assert "adjusted camera B is in adjusted_camera_B.json" in (folder / "report.txt").read_text()


def test_the_adjusted_cameras_reproduce_the_adjusted_projections(calibrated):
    """Each camera with its parameters applied (its own file) projects as the adjustment did."""
    problem = calibrated.problem
    block = problem.block
    cams = calibrated.adjusted_cameras()
    ap = problem.params.camera
    for c, name in enumerate(block.camera_names):
        direct = adjusted_camera(block.cameras[c], ap, calibrated.solution.state.extra.camera, c)
        assert cams[name] == direct
    sm = ads40tri.SensorModel.from_results(calibrated, "S2")
    assert sm.camera == cams["B"]
    assert ads40tri.SensorModel.from_block(block, "S2").camera is block.cameras[1]


# ---------------------------------------------------------------- files


def test_a_two_camera_block_round_trips(two_camera, tmp_path):
    block = two_camera[0]
    folder = tmp_path / "block"
    folder.mkdir()
    write_block(block, folder)
    data = json.loads((folder / "block.json").read_text())
    assert "camera" not in data and set(data["cameras"]) == {"A", "B"}
    assert [st["camera"] for st in data["strips"]] == ["A", "B", "A"]
    back = read_block(folder)
    assert back.camera_names == ("A", "B") and back.cameras == block.cameras
    assert [s.camera_index for s in back.strips] == [0, 1, 0]
    np.testing.assert_array_equal(back.observations.line, block.observations.line)
    np.testing.assert_allclose(np.column_stack(back.col_to_focal()), np.column_stack(block.col_to_focal()), atol=1e-15)


def test_a_camera_may_be_a_file_of_its_own(two_camera, tmp_path):
    folder = tmp_path / "block"
    folder.mkdir()
    write_block(two_camera[0], folder)

    def to_file(data):
        (folder / "b.json").write_text(json.dumps({"camera": data["cameras"]["B"]}))
        data["cameras"]["B"] = "b.json"

    edit_json(folder / "block.json", to_file)
    assert read_block(folder).cameras[1] == two_camera[0].cameras[1]


@pytest.mark.parametrize("change, message", [
    (lambda d: d["strips"][1].pop("camera"), r"strips\[1\]: missing key 'camera'; the block has several cameras"),
    (lambda d: d["strips"][0].update(camera="C"), r"strips\[0\]\.camera 'C' is not a camera of the block; valid: A, B"),
    (lambda d: d.update(camera=d["cameras"]["A"]), r'either "camera" \(one camera\) or "cameras"'),
    (lambda d: d.update(cameras={}), r'"cameras" must be an object of camera name'),
    (lambda d: d["cameras"]["B"].pop("focal_length_m"), r"cameras\.B: camera: missing key 'focal_length_m'"),
    (lambda d: d.update(cameras={"A/1": d["cameras"]["A"], "B": d["cameras"]["B"]}), r"camera name 'A/1'"),
])
def test_bad_camera_entries_name_the_problem(two_camera, tmp_path, change, message):
    folder = tmp_path / "block"
    folder.mkdir()
    write_block(two_camera[0], folder)
    edit_json(folder / "block.json", change)
    with pytest.raises(InputError, match=message) as err:
        read_block(folder)
    assert "block.json" in str(err.value)


def test_a_line_of_another_camera_is_refused(tmp_path):
    block = ads40tri.simulate(ads40tri.preset("small", seed=3, second_camera=True, camera_lines=("N",)))[0]
    cams = (block.cameras[0], replace(block.cameras[1], lines=(replace(block.cameras[1].lines[0], name="M"),)))
    folder = tmp_path / "block"
    folder.mkdir()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        write_block(replace(block, cameras=cams), folder)
    text = (folder / "image_points.csv").read_text().splitlines()
    row = next(i for i, ln in enumerate(text) if ",S2,M," in ln)
    text[row] = text[row].replace(",S2,M,", ",S2,N,")  # camera B has no line N
    (folder / "image_points.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(InputError, match=r"unknown CCD line 'N'; valid: M") as err:
        read_block(folder)
    assert f"row {row}" in str(err.value)


def test_gtsam_levenberg_marquardt_on_the_graph_finds_the_batch_solution():
    """A tiny two-camera block with self-calibration of both: GTSAM's optimizer on the CustomFactor graph and the
    batch engine reach the same cost, points and camera parameters."""
    from conftest import gtsam_optimum

    from ads40tri.solve.factor_graph import build_graph
    from ads40tri.solve.lm import solve

    block = ads40tri.simulate(ads40tri.preset("small", seed=3, second_camera=True, camera_error=True,
                                              strip_length_m=1500.0, tie_across=4, n_check=2))[0]
    problem = build_problem(with_switches(block, self_calibration=("offset_x", "offset_y", "focal")))
    cost, theirs = gtsam_optimum(problem, build_graph(problem))
    ours = solve(problem)
    assert cost == pytest.approx(ours.cost, rel=1e-6)
    assert np.abs(theirs.points_m - ours.state.points_m).max() / problem.gsd_m() < 1e-3
    sig = problem.params.prior_sigmas(problem.block.settings.stochastic)[: problem.params.n_camera]
    assert np.abs((theirs.extra.camera - ours.state.extra.camera) / sig).max() < 1e-3


def test_a_factor_of_ones_own_on_one_cameras_key_moves_that_camera_only():
    """A prior on camera B's focal correction (key c1) added as a factor of one's own: the adjustment (GTSAM's linear
    engine, covariances by gtsam.Marginals) holds B's focal there, and A's follows only by their correlation."""
    import gtsam

    block = ads40tri.simulate(ads40tri.preset("small", seed=3, second_camera=True, camera_error=True,
                                              strip_length_m=1500.0, tie_across=4, n_check=2))[0]
    block = with_switches(block, self_calibration=("offset_x", "offset_y", "focal"))
    plain = ads40tri.adjust(block, quality=QualitySettings(blunder_detection=False))
    ap = plain.problem.params.camera
    b_focal = ap.index("focal", camera=1)
    target = np.zeros(ap.camera_sizes()[1])
    target[0] = plain.solution.state.extra.camera[b_focal] + 5e-5  # 50 um away from the estimate
    sigmas = np.full(target.size, 1e3)
    sigmas[0] = 1e-7
    extra = gtsam.NonlinearFactorGraph()
    extra.add(gtsam.PriorFactorVector(K.camera_key(1), target, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
    held = ads40tri.adjust(block, extra_factors=extra, quality=QualitySettings(blunder_detection=False))
    assert held.covariances.method == "marginals"
    cam = held.solution.state.extra.camera
    assert abs(cam[b_focal] - target[0]) < 1e-6
    # camera A's focal follows as far as it correlates with B's (through the points both see), no further
    a_focal = ap.index("focal", camera=0)
    c = plain.covariances.extra / plain.covariances.scale  # the a priori covariance, as the added prior's weight
    predicted = c[a_focal, b_focal] / c[b_focal, b_focal] * 5e-5
    moved = cam[a_focal] - plain.solution.state.extra.camera[a_focal]
    assert abs(moved - predicted) < 0.05 * abs(predicted)  # measured: 27.196 um moved, 27.208 um predicted
    assert held.covariances.extra[b_focal, b_focal] < 1e-2 * plain.covariances.extra[b_focal, b_focal]
