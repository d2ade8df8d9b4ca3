"""The two readers together on ISIS's real LRO NAC networks: measures matched to ISDs by serial number,
rays triangulated, points reprojected.

The expected figures come from an earlier, independent reading of the same files, given to two digits
(observationPair: 0.26 px mean with a systematic +-0.25 px in sample between L and R; LidarNetwork: 0.54 px
mean, almost all along the track, rays missing each other by 0.63 m mean); the bands are that rounding.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ads40tri.io.csm_isd import read_csm_isd
from ads40tri.io.isis_labels import serial_numbers_of_images
from ads40tri.io.isis_network import read_isis_network

DATA = Path(__file__).parent / "data"
ROUNDING = 0.006   # the independent figures are given to two digits


def triangulate(network_path, isd_paths, scheme="usgscsm"):
    """Per measure the reprojection residual (sample, line) in px and per two-ray point the rays' miss, m."""
    net = read_isis_network(network_path)
    images = serial_numbers_of_images(isd_paths)
    models = [read_csm_isd(path).model(scheme) for path in images.values()]
    image = net.image_index(images)
    line, sample = net.measures.csm_line_sample()
    origin, direction = np.zeros((line.size, 3)), np.zeros((line.size, 3))
    for k, model in enumerate(models):
        sel = image == k
        origin[sel], direction[sel] = model.ray(line[sel], sample[sel])
    projector = np.eye(3) - direction[:, :, None] * direction[:, None, :]     # the least-squares ray meeting
    p = net.measures.point_index
    n = len(net.point_ids)
    lhs = np.zeros((n, 3, 3))
    rhs = np.zeros((n, 3))
    np.add.at(lhs, p, projector)
    np.add.at(rhs, p, np.einsum("mij,mj->mi", projector, origin))
    points = np.linalg.solve(lhs, rhs[..., None])[..., 0]
    residual = np.zeros((line.size, 2))
    for k, model in enumerate(models):
        sel = image == k
        got_line, got_sample = model.ground_to_image(points[p[sel]])
        residual[sel] = np.stack([got_sample - sample[sel], got_line - line[sel]], axis=1)
    first, second = (np.flatnonzero(np.r_[True, np.diff(p) != 0]), np.flatnonzero(np.r_[np.diff(p) != 0, True]))
    normal = np.cross(direction[first], direction[second])
    miss = np.abs(np.einsum("ij,ij->i", origin[second] - origin[first], normal)) / np.linalg.norm(normal, axis=1)
    return residual, image, miss


@pytest.mark.parametrize("scheme", ["usgscsm", "direct"])
def test_observation_pair_a_priori(scheme):
    folder = DATA / "isis_observation_pair"
    residual, image, _ = triangulate(folder / "observationPair.net",
                                     [folder / "observationImageL.isd", folder / "observationImageR.isd"], scheme)
    assert np.hypot(*residual.T).mean() == pytest.approx(0.26, abs=ROUNDING)
    assert residual[image == 0, 0].mean() == pytest.approx(-0.25, abs=ROUNDING)     # L, sample
    assert residual[image == 1, 0].mean() == pytest.approx(0.25, abs=ROUNDING)      # R, sample
    assert np.abs(residual[:, 1].mean()) < 0.01                                     # nothing along the track


@pytest.mark.parametrize("scheme", ["usgscsm", "direct"])
def test_lidar_network_a_priori(scheme):
    folder = DATA / "isis_lidar_pair"
    residual, image, miss = triangulate(folder / "network.pvl", [folder / "lidarObservationImage1.isd",
                                                                 folder / "lidarObservationImage2.isd"], scheme)
    assert np.hypot(*residual.T).mean() == pytest.approx(0.54, abs=ROUNDING)
    assert residual[image == 0, 1].mean() == pytest.approx(-0.54, abs=ROUNDING)     # along the track
    assert residual[image == 1, 1].mean() == pytest.approx(0.54, abs=ROUNDING)
    assert np.abs(residual[:, 0]).mean() < 0.05
    assert miss.mean() == pytest.approx(0.63, abs=ROUNDING)
