"""Where the observationPair points lie along the track (``benchmarks/lro_nac_along_track.py``): in jigsaw's
parametrisation (a cubic in 2 angles per image, no pointing prior, radii held) the free points' along-track
positions follow their held heights; with one pointing shared by NAC-L and NAC-R they do not."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import lro_nac_along_track as bench


@pytest.fixture(scope="module")
def lin(tmp_path_factory):
    return bench.Linearised(bench.adjusted_points(tmp_path_factory.mktemp("nac_along")))


def rise(lin, fixes, sigma_deg=None):
    a, n_or = lin.design(fixes)
    return lin.height_response(a, n_or, np.full(lin.line_l.size, 1000.0), sigma_deg)


@pytest.mark.slow
def test_jigsaws_parametrisation_moves_the_points_along_the_track_with_their_heights(lin):
    """Heights 1 km higher: jigsaw's per-image cubics without a prior move the 44 free points 1.8 km south on
    average, non-rigidly (some north), at no cost in the residuals; the shared pointing moves them by metres."""
    north, _, rms = rise(lin, None)
    assert -1900.0 < north.mean() < -1700.0 and north.min() < -3000.0 and north.max() > 1500.0
    for fixes in (2, 4):
        shared_north, _, shared_rms = rise(lin, fixes)
        assert abs(shared_north.mean()) < 20.0 and np.abs(shared_north).max() < 40.0
        assert abs(rms - shared_rms) < 0.02 and rms < 0.2


@pytest.mark.slow
def test_a_pointing_prior_pins_the_along_track_positions_and_the_package_agrees(lin, tmp_path):
    """With 0.05 degrees on jigsaw's coefficients the move is about 1 m, as the package's nonlinear adjustment of
    a strip per image (4 fixes, twist held) finds; with 1 degree the package finds that design singular."""
    north, _, _ = rise(lin, None, 0.05)
    assert abs(north.mean()) < 5.0
    line = bench.package_cross_check(tmp_path, lin, 0.05)
    package_mean = float(line.split("by ")[1].split(" m")[0])
    assert abs(package_mean - north.mean()) < 2.0
    assert "rank defect" in bench.package_cross_check(tmp_path, lin, 1.0)
