"""Acceptance: ISIS's observationPair network adjusted with orientation fixes beside jigsaw's published figures
(``FunctionalTestJigsawCamSolveAll``: mean 0.123064 px, max 0.381344 px, 46 valid points), as
``benchmarks/lro_nac_pair.py`` prints it for the documentation."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import lro_nac_pair as bench

TOLERANCE_PX = 5e-4          # the measured figures, as printed


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    return bench.import_pair(tmp_path_factory.mktemp("nac") / "pair")


@pytest.mark.slow
@pytest.mark.parametrize("fixes, mean_px, max_px", [(2, 0.0916, 0.3598), (3, 0.0826, 0.3144), (4, 0.0831, 0.2972)])
def test_with_per_line_offsets_the_pair_fits_as_well_as_jigsaw(pair, fixes, mean_px, max_px):
    """One strip with a two-line camera, ISIS's NAC model applied, the 2 Fixed points as control, the 44 free
    points' heights held (1 cm), positions held (1 cm): at most 16 orientation and calibration unknowns
    (jigsaw's: a cubic in 2 angles per image)."""
    r = bench.adjust(pair, fixes, offsets=True)
    assert r["fixes"] == fixes and r["strips"] == 1 and r["unknowns"] == 3 * fixes + 4 <= 16
    assert r["points"] == 46 and r["measures"] == 92 and r["heights_held"]["points"] == 44
    assert r["mean_px"] <= bench.JIGSAW["mean_px"] and r["max_px"] <= bench.JIGSAW["max_px"]
    assert r["mean_px"] == pytest.approx(mean_px, abs=TOLERANCE_PX)
    assert r["max_px"] == pytest.approx(max_px, abs=TOLERANCE_PX)
    # the points where jigsaw has them, to the kilometre (heights held at different a priori: see the docs)
    for axis in "XYZ":
        assert r[axis][0] == pytest.approx(bench.JIGSAW[axis][0], abs=1.0)


@pytest.mark.slow
def test_without_per_line_offsets_the_control_points_pull_the_pair_apart(pair):
    """The same with the rigid two-line camera of the ISDs: NAC-R sits 3.3 lines along the track from where the
    control points put it relative to NAC-L, and the residuals are 1.6 px (docs/real-data.md)."""
    r = bench.adjust(pair, 4, offsets=False)
    assert r["unknowns"] == 12 and r["mean_px"] == pytest.approx(1.5837, abs=TOLERANCE_PX)


@pytest.mark.slow
def test_a_strip_per_image_fits_as_jigsaw_does_without_offsets(tmp_path):
    """As jigsaw orients NAC-L and NAC-R (observations of their own by ISIS's serial-number rule): a strip per
    image, 2 fixes each, no offsets, 12 unknowns."""
    r = bench.adjust(bench.import_pair(tmp_path / "separate", ("--separate-images",)), 2, offsets=False)
    assert r["strips"] == 2 and r["unknowns"] == 12 and r["points"] == 46
    assert r["mean_px"] <= bench.JIGSAW["mean_px"] and r["max_px"] <= bench.JIGSAW["max_px"]
    assert r["mean_px"] == pytest.approx(0.0824, abs=TOLERANCE_PX) and r["max_px"] == pytest.approx(0.3158, abs=TOLERANCE_PX)
