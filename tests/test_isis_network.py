"""ISIS control networks (PVL Version 5, binary Version 2), serial numbers from labels, the PVL reader.

Expected counts: ISIS's ``observationPair.net`` (46 points of which 2 Fixed, 92 measures) and
``LidarNetwork/network.pvl`` (311 points, each in two images), and ASP's ``examples/CTX/control.net``, whose
label states ``NumberOfPoints = 65`` and ``NumberOfMeasures = 130``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ads40tri.errors import InputError
from ads40tri.io.isis_labels import read_label, serial_number, serial_numbers_of_images
from ads40tri.io.isis_network import read_isis_network
from ads40tri.io.pvl_text import parse_pvl

DATA = Path(__file__).parent / "data"
PAIR = DATA / "isis_observation_pair"
LIDAR = DATA / "isis_lidar_pair"
CTX = DATA / "asp_ctx_network" / "control.net"


def test_observation_pair_network():
    net = read_isis_network(PAIR / "observationPair.net")
    assert (net.version, net.network_id, net.target_name) == (5, "AS15_LandingSide_Metric-NAC-LO5H", "MOON")
    assert len(net.point_ids) == 46 and len(net.measures.sample) == 92
    assert (net.point_types == "Fixed").sum() == 2 and (net.point_types == "Free").sum() == 44
    assert net.point_ids[0] == "M102128467LE_bndry_11"
    np.testing.assert_array_equal(net.apriori_xyz_m[0], [1540508.4661565, 96995.079477496, 793843.57431071])
    assert np.isnan(net.apriori_xyz_m[1]).all()                     # a Free point has none
    assert net.measures.serial_numbers[0] == "LRO/1/269182000:51104/NACR"
    assert (net.measures.sample[0], net.measures.line[0]) == (153.00896361958, 1173.3491751455)   # ISIS's own
    line, sample = net.measures.csm_line_sample()
    assert (line[0], sample[0]) == (1173.3491751455 - 0.5, 153.00896361958 - 0.5)
    assert net.measures.measure_types[0] == "RegisteredSubPixel"
    assert net.serial_numbers() == ["LRO/1/269182000:51104/NACL", "LRO/1/269182000:51104/NACR"]
    assert not net.point_ignored.any() and not net.measures.ignored.any()
    np.testing.assert_array_equal(np.bincount(net.measures.point_index), np.full(46, 2))


def test_lidar_network():
    net = read_isis_network(LIDAR / "network.pvl")
    assert len(net.point_ids) == 311 and len(net.measures.sample) == 622
    assert set(net.point_types) == {"Free"}
    assert set(net.measures.measure_types) == {"Candidate", "RegisteredSubPixel"}
    assert net.serial_numbers() == ["LRO/1/286265995:36824/NACL", "LRO/1/286272781:34203/NACL"]


def test_binary_network_matches_its_label():
    net = read_isis_network(CTX)
    assert (net.version, net.network_id, net.target_name) == (2, "ctx", "Mars")
    assert len(net.point_ids) == 65 and len(net.measures.sample) == 130
    assert net.serial_numbers() == ["MRO/CTX/0851801283:213", "MRO/CTX/0853666165:232"]
    assert set(net.measures.measure_types) <= {"Candidate", "Manual", "RegisteredSubPixel"}
    assert np.all((net.measures.sample > 0.5) & (net.measures.sample < 5000.5))   # CTX lines are 5000 samples
    assert np.isfinite(net.measures.line).all()


def test_measures_matched_to_images_by_serial_number():
    net = read_isis_network(PAIR / "observationPair.net")
    images = serial_numbers_of_images([PAIR / "observationImageL.isd", PAIR / "observationImageR.isd"])
    assert list(images) == ["LRO/1/269182000:51104/NACL", "LRO/1/269182000:51104/NACR"]
    index = net.image_index(images)
    assert index[0] == 1 and index[1] == 0
    with pytest.raises(InputError) as e:
        net.image_index({"LRO/1/269182000:51104/NACL": "left"})
    message = str(e.value)
    assert message.startswith(str(PAIR / "observationPair.net"))
    assert "'M102128467LE_bndry_11'" in message and "'LRO/1/269182000:51104/NACR' matches no image" in message


def test_serial_numbers_of_labels_and_explicit_ones(tmp_path):
    assert serial_number(read_label(LIDAR / "lidarObservationImage2.pvl")) == "LRO/1/286272781:34203/NACL"
    isd = tmp_path / "alone.isd"
    isd.write_text("{}")
    with pytest.raises(InputError, match=r"alone\.isd: no label beside it"):
        serial_numbers_of_images([isd])
    assert serial_numbers_of_images([f"MRO/CTX/0851801283:213={isd}"]) == {"MRO/CTX/0851801283:213": str(isd)}
    with pytest.raises(InputError, match="is also that of"):
        serial_numbers_of_images([PAIR / "observationImageL.pvl", PAIR / "observationImageL.isd"])


def test_constrained_point_sigmas_and_obsolete_names(tmp_path):
    lat, lon = np.radians(27.2165), np.radians(3.60276)
    radial = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    east = np.array([-np.sin(lon), np.cos(lon), 0.0])
    north = np.cross(radial, east)
    axes = np.stack([north, east, radial])
    cov = axes.T @ np.diag([10.0 ** 2, 20.0 ** 2, 5.0 ** 2]) @ axes      # sigmas 10 m N, 20 m E, 5 m radial
    matrix = ", ".join(repr(float(cov[i, j])) for i, j in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)])
    path = _edited(tmp_path, "    AprioriZ         = 793843.57431071 <meters>\n",
                   f"    AprioriZ         = 793843.57431071 <meters>\n    AprioriCovarianceMatrix = ({matrix})\n")
    path.write_text(path.read_text().replace("PointType        = Fixed", "PointType = Ground", 1)
                    .replace("MeasureType        = RegisteredSubPixel", "MeasureType = manual", 1))
    net = read_isis_network(path)
    assert net.point_types[0] == "Fixed" and net.measures.measure_types[0] == "Manual"
    np.testing.assert_allclose(net.apriori_sigmas_m()[0], [10.0, 20.0, 5.0], rtol=1e-9)
    assert np.isnan(net.apriori_sigmas_m()[2]).all()
    no_coordinates = tmp_path / "no_coordinates.net"
    no_coordinates.write_text(path.read_text().replace("PointType   = Free", "PointType = Constrained", 1))
    with pytest.raises(InputError, match="expected a priori AprioriX, AprioriY, AprioriZ for a Constrained point"):
        read_isis_network(no_coordinates)


def test_pvl_reader():
    doc = parse_pvl('Object = A\n  K = "two\n   lines"  # comment\n  L = (1, 2 <m>,\n 3)\n  M = abc-\n    def\n'
                    '  Group = G\n    N = 4 <meters>\n  End_Group\nEnd_Object\nEnd\n')
    a = doc.child("A")
    assert a.value("K") == "two lines" and a.value("L") == ["1", "2", "3"] and a.value("M") == "abcdef"
    assert a.child("G").value("N") == "4" and a.child("G").line == 8
    with pytest.raises(InputError, match=r"x\.pvl: line 2: expected .=. after .K."):
        parse_pvl("Object = A\n K 5\nEnd_Object\n", "x.pvl")
    with pytest.raises(InputError, match="End_Object for Object 'A' of line 1"):
        parse_pvl("Object = A\n K = 5\n", "x.pvl")


# ---------------------------------------------------------------------------------------------------- bad input
def _edited(tmp_path, old, new, count=1):
    text = (PAIR / "observationPair.net").read_text().replace(old, new, count)
    path = tmp_path / "edited.net"
    path.write_text(text)
    return path


@pytest.mark.parametrize("old,new,message", [
    ("      Sample             = 153.00896361958\n", "", "point 'M102128467LE_bndry_11', measure 1 (line 26): "
                                                         "expected a Sample and a Line"),
    ("SerialNumber       = LRO/1/269182000:51104/NACR", "Comment = x", "measure 1 (line 26): expected a SerialNumber"),
    ("MeasureType        = RegisteredSubPixel", "MeasureType = Guessed", "expected MeasureType one of"),
    ("PointType        = Fixed", "PointType = Bogus", "point 'M102128467LE_bndry_11' (line 10): expected PointType"),
    ("    AprioriX         = 1540508.4661565 <meters>\n", "", "expected a priori AprioriX, AprioriY, AprioriZ for a "
                                                             "Fixed point"),
    ("AprioriX         = 1540508.4661565", "AprioriX = east", "(line 10), line 18: expected AprioriX a number, "
                                                          "got 'east'"),
    ("Version      = 5", "Version      = 3", "expected 5 (the PVL form read here), got '3'"),
    ("PointId     = M102128467LE_bndry_15", "PointId = M102128467LE_bndry_11", "expected unique PointIds"),
])
def test_bad_pvl_network(tmp_path, old, new, message):
    path = _edited(tmp_path, old, new)
    with pytest.raises(InputError) as e:
        read_isis_network(path)
    assert str(e.value).startswith(f"{path}: ") and message in str(e.value)


@pytest.mark.parametrize("cut", [70000, 65600, 65700])
def test_truncated_binary_network(tmp_path, cut):
    path = tmp_path / "cut.net"
    path.write_bytes(CTX.read_bytes()[:cut])
    with pytest.raises(InputError, match=r"cut.net: ProtoBuffer Core: .* run past the end of the file"):
        read_isis_network(path)


def test_corrupt_binary_network(tmp_path):
    data = bytearray(CTX.read_bytes())
    data[65738] = 0x0F                         # the first point's first key now has wire type 7, which is none
    path = tmp_path / "corrupt.net"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"corrupt.net: point 1: corrupt or truncated protobuf message"):
        read_isis_network(path)
    header = bytearray(CTX.read_bytes())
    header[65536 + 200] ^= 0x7F                # the last point size changes: the sizes no longer add up
    path.write_bytes(bytes(header))
    with pytest.raises(InputError, match=r"corrupt\.net: header"):
        read_isis_network(path)
