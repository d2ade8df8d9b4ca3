"""Images taken together as one strip with a line per image (``ads40tri.io.csm_observations``): LRO NAC-L and
NAC-R of one observation grouped, images of other orbits not; the two-line camera held against the readers' own
models; the control points' height bias of held heights."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ads40tri.io.block_files import read_block
from ads40tri.io.csm_observations import observation_groups, prepare_images
from ads40tri.io.isis_block import control_height_bias, triangulate
from ads40tri.io.isis_labels import serial_numbers_of_images
from ads40tri.io.isis_network import read_isis_network
from ads40tri.model.sensor_model import SensorModel

DATA = Path(__file__).parent / "data"
PAIR = DATA / "isis_observation_pair"
NETWORK = PAIR / "observationPair.net"
IMAGES = [PAIR / "observationImageL.isd", PAIR / "observationImageR.isd"]
NAMES = ["observationImageL", "observationImageR"]
LIDAR = [DATA / "isis_lidar_pair" / "lidarObservationImage1.isd", DATA / "isis_lidar_pair" / "lidarObservationImage2.isd"]


@pytest.fixture(scope="module")
def prepared():
    return prepare_images([str(p) for p in IMAGES], NAMES)


def test_nac_left_and_right_of_one_observation_are_grouped(prepared):
    (group,) = prepared.groups
    assert group.images == (0, 1)
    # the same spacecraft positions; their relative orientation changes by 0.89 urad (0.09 px) over the image
    assert group.position_m < 1e-3 and 0.5 < group.rotation_urad < 1.2 and group.rotation_px < 0.12
    assert len(observation_groups(prepared.isds, separate=True)) == 2


def test_images_of_two_orbits_are_not():
    isds = prepare_images([str(p) for p in LIDAR], ["a", "b"]).isds
    assert [g.images for g in observation_groups(isds)] == [(0,), (1,)]


def test_the_two_line_camera_sees_the_ground_where_the_readers_do(tmp_path, run_cli, prepared):
    """NAC-L, the strip's own line: within 1e-4 px at -2, 0 and 2 km; NAC-R, turned into NAC-L's frame at the
    middle line: within the group's relative-orientation change (0.09 px, measured 0.087 px) plus 1e-3 px."""
    folder = tmp_path / "pair"
    run = run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", folder, "--json"])
    assert run.code == 0, run.err
    assert "make one strip 'observationImageL-observationImageR' with a 2-line camera" in run.err
    block = read_block(folder)
    assert block.strip_names == ("observationImageL-observationImageR",) and block.cameras[0].line_names == tuple(NAMES)
    sensor = SensorModel.from_block(block, block.strip_names[0])
    bound = {NAMES[0]: 1e-4, NAMES[1]: prepared.groups[0].rotation_px + 1e-3}
    for isd, name in zip(prepared.isds, NAMES):
        model = isd.model("direct")
        lines, samples = np.meshgrid(np.linspace(0.5, isd.lines - 0.5, 9), np.linspace(0.5, isd.samples - 0.5, 9))
        for h in (-2000.0, 0.0, 2000.0):
            ground, hits = model.image_to_ground(lines.ravel(), samples.ravel(), h)
            row, col = sensor.ground_to_image(block.frame.ecef_to_local(ground[hits]), line=name)
            worst = max(np.abs(row - lines.ravel()[hits] - 0.5).max(), np.abs(col - samples.ravel()[hits] - 0.5).max())
            assert worst < bound[name], (name, h, worst)
    # the measures on their lines, as written
    obs = block.observations
    assert set(obs.strip) == {0} and np.bincount(obs.line).tolist() == [46, 46]
    record = json.loads((folder / "import.json").read_text())
    (entry,) = record["strips_of_images"]
    assert entry["images"] == NAMES and entry["rotation_change_px"] < 0.12


def test_separate_images_keep_a_strip_each(tmp_path, run_cli):
    run = run_cli(["import", "csm", *IMAGES, "-o", tmp_path / "csm", "--separate-images", "--json"])
    assert run.code == 0, run.err
    assert len(read_block(tmp_path / "csm").strips) == 2 and "images taken together" not in run.err
    grouped = run_cli(["import", "csm", *IMAGES, "-o", tmp_path / "one", "--json"])
    assert grouped.code == 0 and len(read_block(tmp_path / "one").strips) == 1


def test_the_control_points_height_bias(prepared):
    """The 2 Fixed points' rays meet 3.33 and 3.07 km above their a priori coordinates (the rays meet at 0.09
    degrees: 1 km per line of offset between NAC-L and NAC-R); the free points between them get the bias
    interpolated along NAC-L's lines."""
    net = read_isis_network(NETWORK)
    image = net.image_index(serial_numbers_of_images([str(p) for p in IMAGES]))
    use = np.ones(image.size, dtype=bool)
    meet = triangulate(net, image, use, [i.model("direct") for i in prepared.isds])
    biases, bias = control_height_bias(net, image, use, meet)
    assert biases == pytest.approx([3327.4, 3072.0], abs=1.0)
    assert np.all(np.isfinite(bias)) and np.all((bias >= biases.min() - 1e-6) & (bias <= biases.max() + 1e-6))


def test_the_import_says_when_heights_are_held(tmp_path, run_cli):
    held = run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", tmp_path / "a", "--hold-heights", "0.01"])
    assert "heights held: 44 free points" in held.err and "less the bias of the control points' rays" in held.err
    assert json.loads((tmp_path / "a" / "import.json").read_text())["heights_held"] is True
    free = run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", tmp_path / "b"])
    assert "heights not held" in free.err
    assert json.loads((tmp_path / "b" / "import.json").read_text())["heights_held"] is False
    raw = run_cli(["import", "isis", NETWORK, "--images", *IMAGES, "-o", tmp_path / "c", "--hold-heights", "0.01",
                   "--heights-where-rays-meet"])
    assert "held where their rays meet" in raw.err and "less the bias" not in raw.err
