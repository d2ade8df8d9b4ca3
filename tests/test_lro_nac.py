"""ISIS's LRO NAC camera model applied to ALE ISDs of an older form (``ads40tri.io.lro_nac``), held against
independent facts: ISDs of the newer form (ISIS's LidarNetwork pair, usgscsm's LRO NAC test ISD) hold the model
and are left alone; the corrected observationPair ISDs start where their own tables do and see the network's
Fixed points (whose coordinates ISIS made) where they are measured, up to one offset common to both points."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ads40tri.io.csm_block import outside_tables
from ads40tri.io.csm_isd import read_csm_isd
from ads40tri.io.isis_labels import read_label
from ads40tri.io.isis_network import read_isis_network
from ads40tri.io.lro_nac import apply_camera_models, nac_form, preroll_ephemeris_time, with_nac_model

DATA = Path(__file__).parent / "data"
PAIR = DATA / "isis_observation_pair"
OLD = [PAIR / "observationImageL.isd", PAIR / "observationImageR.isd"]
NEW = [DATA / "isis_lidar_pair" / "lidarObservationImage1.isd", DATA / "isis_lidar_pair" / "lidarObservationImage2.isd"]
EXPOSURE_S = 0.986133e-3      # the labels' LineExposureDuration
PREROLL_LINES = 1024


def with_labels(paths):
    isds = [read_csm_isd(p) for p in paths]
    return isds, [read_label(Path(p).with_suffix(".pvl")) for p in paths]


def test_the_older_isds_lack_the_preroll_the_line_time_and_the_centre():
    isds, labels = with_labels(OLD)
    for isd, label, centre in zip(isds, labels, (2548.0, 2496.0)):
        form = nac_form(isd, label)
        assert (form.preroll, form.line_time, form.centre) == (False, False, False)
        # the start is the preroll count's time, which ISIS keeps in naif_keywords
        assert preroll_ephemeris_time(isd.naif_keywords) == isd.starting_ephemeris_time_s
        fixed, notes = with_nac_model(isd, form)
        period = EXPOSURE_S * 1.0045
        assert fixed.line_scan_rate.line_durations_s[0] == pytest.approx(period, rel=1e-12)
        assert fixed.starting_ephemeris_time_s - isd.starting_ephemeris_time_s == pytest.approx(
            PREROLL_LINES * period, abs=1e-7)     # 1.014344 s (times of 3e8 s: 6e-8 s apart in doubles)
        assert fixed.camera.detector_center_sample == centre - 0.5
        assert len(notes) == 3 and all(n in fixed.notes for n in notes)
        # told from the ISD alone as well (the line period taken to be of the start time's form, said so)
        alone = nac_form(isd)
        assert (alone.preroll, alone.line_time, alone.centre) == (False, False, False)
        assert any("no label" in h for h in alone.how)


def test_the_corrected_isds_start_where_their_tables_do():
    """As written, 1029 of the image's first rows lie before the ISDs' pointing and position tables (which ISIS
    made with its own timing); corrected, none does."""
    isds, labels = with_labels(OLD)
    fixed, _ = apply_camera_models(isds, labels)
    assert [outside_tables(i) for i in isds] == [(1029, 0), (1029, 0)]
    assert [outside_tables(i) for i in fixed] == [(0, 0), (0, 0)]
    # the first row's time is the tables' first time, to 5 microseconds
    for isd in fixed:
        start = isd.starting_ephemeris_time_s - isd.center_ephemeris_time_s
        assert abs(start - isd.instrument_pointing.times_s[0]) < 5e-6


@pytest.mark.parametrize("path", [*NEW, DATA / "usgscsm_isds" / "toughLroNacLineScan.json"], ids=lambda p: p.stem)
def test_isds_of_the_newer_form_hold_the_model_and_are_left_alone(path):
    isd = read_csm_isd(path)
    label = path.with_suffix(".pvl")
    label = read_label(label) if label.exists() else None
    form = nac_form(isd, label)
    assert form.complete and (form.preroll, form.centre) == (True, True)
    (same,), records = apply_camera_models([isd], [label])
    assert same is isd and records[isd.path]["lacks"] == [] and not records[isd.path]["corrected"]


def test_other_sensors_have_no_nac_form():
    isd = read_csm_isd(DATA / "usgscsm_isds" / "ctxLineScan.json")
    assert nac_form(isd) is None
    (same,), records = apply_camera_models([isd], [None])
    assert same is isd and records == {}


def test_a_start_of_neither_form_is_left_as_it_is_with_a_note():
    isd, label = (x[0] for x in with_labels(OLD[:1]))
    odd = replace(isd, starting_ephemeris_time_s=isd.starting_ephemeris_time_s + 0.3)
    form = nac_form(odd, label)
    assert form.preroll is None and form.line_time is False
    _, notes = with_nac_model(odd, form)
    assert any("start time: of neither known form" in n for n in notes)


def test_the_corrected_model_sees_the_fixed_points_where_they_are_measured():
    """The network's 2 Fixed points (AprioriXYZSource Reference), through the ISDs as written, lie 1042 to 1252
    lines from their measures, 206 lines apart between the two (the 0.45% of the lines between them); through
    the corrected ISDs within 14 lines and 17 samples of them (9 to 13 lines, 13.5 to 16.4 samples: about
    20 m on the ground), and the two points' offsets agree within 1 line and 3 samples in each image: one
    offset common to the images' pointing, which the adjustment takes up with the points as control."""
    net = read_isis_network(PAIR / "observationPair.net")
    isds, labels = with_labels(OLD)
    fixed, _ = apply_camera_models(isds, labels)
    m = net.measures
    offsets: dict[str, list] = {"old": [[], []], "new": [[], []]}
    for k in np.flatnonzero(net.point_types == "Fixed"):
        for j in np.flatnonzero(m.point_index == k):
            image = 0 if m.serial_numbers[j].endswith("NACL") else 1
            for tag, models in (("old", isds), ("new", fixed)):
                line, sample = models[image].model("direct").ground_to_image(net.apriori_xyz_m[k])
                offsets[tag][image].append((line + 0.5 - m.line[j], sample + 0.5 - m.sample[j]))
    old, new = np.array(offsets["old"]), np.array(offsets["new"])     # (image, point, line / sample)
    assert np.all((old[..., 0] > 1040) & (old[..., 0] < 1255)) and np.all(np.abs(np.diff(old[..., 0])) > 200)
    assert np.all(np.abs(new[..., 0]) < 14) and np.all(np.abs(new[..., 1]) < 17)
    assert np.all(np.abs(np.diff(new[..., 0], axis=1)) < 1.0) and np.all(np.abs(np.diff(new[..., 1], axis=1)) < 3.0)


def test_the_import_reports_the_correction_and_can_leave_it_out(tmp_path, run_cli):
    network = PAIR / "observationPair.net"
    run = run_cli(["import", "isis", network, "--images", *OLD, "-o", tmp_path / "a", "--json"])
    assert run.code == 0, run.err
    assert "ISIS's camera model applied" in run.err and "start time lacks the additional preroll" in run.err
    record = json.loads((tmp_path / "a" / "import.json").read_text())
    models = record["camera_models"]
    assert set(models) == {"observationImageL", "observationImageR"}
    assert all(r["corrected"] and r["lacks"] == ["preroll", "line_time", "centre"] for r in models.values())
    assert any("1024 lines" in n for n in record["notes"]["observationImageL"])
    kept = run_cli(["import", "isis", network, "--images", *OLD, "-o", tmp_path / "b", "--as-written", "--json"])
    assert kept.code == 0, kept.err
    assert "left as written (--as-written)" in kept.err and "not corrected" in kept.err
    record = json.loads((tmp_path / "b" / "import.json").read_text())
    assert not any(r["corrected"] for r in record["camera_models"].values())
    assert [im["rows_outside_tables"] for im in json.loads(kept.out)["images"]] == [[1029, 0], [1029, 0]]
