"""Reader of ISIS control networks: the PVL text form (Version 5) and the binary form (Version 2).

An ISIS control network holds tie and ground points (``ControlPoint``) and their image measurements
(``ControlMeasure``), each naming its image by a *serial number*. ``read_isis_network`` reads

* the PVL form (``Object = ControlNetwork`` with ``Version = 5``), as ISIS's ``cnetbin2pvl`` and
  ``ControlNetVersioner::toPvl`` write it;
* the binary form of Version 2: a PVL label (``Object = ProtoBuffer``, ``Core``: ``HeaderStartByte``,
  ``HeaderBytes``, ``PointsStartByte``, ``PointsBytes``) followed by a protobuf ``ControlNetFileHeaderV0002``
  message (whose ``pointMessageSizes`` give the lengths of the points) and the ``ControlPointFileEntryV0002``
  messages one after the other. The protobuf wire format is decoded here (:mod:`ads40tri.io._protobuf`)
  from the field numbers of ISIS's ``.proto`` files: a few dozen lines, and no generated code or protobuf
  runtime to depend on.

Conventions
-----------
* Point types: ``Free`` (a tie point), ``Constrained`` (a priori coordinates with sigmas) and ``Fixed``
  (a priori coordinates held); the obsolete ``Tie`` and ``Ground`` read as ``Free`` and ``Fixed``, and measure
  types are matched without regard to case, as ISIS reads them.
* A priori coordinates: body-fixed ``X, Y, Z`` in metres (NaN where absent), their covariance in m^2 (the
  upper triangle ``xx, xy, xz, yy, yz, zz`` as written; NaN where absent).
* Image coordinates stay ISIS's own: ``(sample, line)``, the centre of the first pixel at ``(1.0, 1.0)``
  (CSM's ``(line, sample)`` are these minus 0.5). Sigmas in pixels (NaN where absent).
* Ignored points and measures are read and flagged (``ignored``), never dropped.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from ads40tri.errors import InputError
from ads40tri.io._protobuf import decode_message
from ads40tri.io.pvl_text import PvlBlock, parse_pvl

POINT_TYPES = ("Free", "Constrained", "Fixed")
MEASURE_TYPES = ("Candidate", "Manual", "RegisteredPixel", "RegisteredSubPixel")
PROTO_POINT_TYPES = {0: "Free", 1: "Fixed", 2: "Free", 3: "Constrained", 4: "Fixed"}  # 0, 1: obsolete Tie, Ground
PVL_POINT_TYPES = {"Free": "Free", "Tie": "Free", "Constrained": "Constrained", "Fixed": "Fixed", "Ground": "Fixed"}
LABEL_SEARCH_BYTES = 65536   # ISIS writes the binary network's label in its first 64 kB

# ControlPointFileEntryV0002 and its Measure: field number -> (name, wire kind)
POINT_FIELDS = {1: ("id", "string"), 2: ("type", "int"), 6: ("ignore", "int"), 16: ("aprioriX", "double"),
                17: ("aprioriY", "double"), 18: ("aprioriZ", "double"), 19: ("aprioriCovar", "packed_double"),
                25: ("measures", "message")}
MEASURE_FIELDS = {1: ("serialnumber", "string"), 2: ("type", "int"), 3: ("sample", "double"), 4: ("line", "double"),
                  10: ("ignore", "int"), 13: ("apriorisample", "double"), 14: ("aprioriline", "double"),
                  15: ("samplesigma", "double"), 16: ("linesigma", "double")}
HEADER_FIELDS = {1: ("networkId", "string"), 2: ("targetName", "string"), 7: ("pointMessageSizes", "packed_int")}


@dataclass(frozen=True)
class ControlMeasures:
    """All measures of a network, one row each, in file order.

    Parameters
    ----------
    point_index : numpy.ndarray (m,) of int
        Row of the measure's point in :class:`ControlNetwork`'s point arrays.
    serial_numbers : numpy.ndarray (m,) of str
    sample, line : numpy.ndarray (m,)
        ISIS image coordinates, pixels (first pixel's centre at 1.0).
    sample_sigma_px, line_sigma_px : numpy.ndarray (m,)
        A priori sigmas, NaN where not given.
    measure_types : numpy.ndarray (m,) of str
        One of :data:`MEASURE_TYPES`.
    ignored : numpy.ndarray (m,) of bool
    """

    point_index: np.ndarray
    serial_numbers: np.ndarray
    sample: np.ndarray
    line: np.ndarray
    sample_sigma_px: np.ndarray
    line_sigma_px: np.ndarray
    measure_types: np.ndarray
    ignored: np.ndarray

    def csm_line_sample(self) -> tuple[np.ndarray, np.ndarray]:
        """CSM ``(line, sample)`` of the measures (the first pixel's centre at 0.5): ISIS's minus 0.5."""
        return self.line - 0.5, self.sample - 0.5


@dataclass(frozen=True)
class ControlNetwork:
    """An ISIS control network as arrays.

    Parameters
    ----------
    path, network_id, target_name : str
    version : int
        5 for the PVL form, 2 for the binary form read.
    point_ids : numpy.ndarray (p,) of str
    point_types : numpy.ndarray (p,) of str
        One of :data:`POINT_TYPES`.
    point_ignored : numpy.ndarray (p,) of bool
    apriori_xyz_m : numpy.ndarray (p, 3)
        Body-fixed a priori coordinates, NaN where absent.
    apriori_covariance_m2 : numpy.ndarray (p, 6)
        Upper triangle ``xx, xy, xz, yy, yz, zz``, NaN where absent.
    measures : ControlMeasures
    """

    path: str
    network_id: str
    target_name: str
    version: int
    point_ids: np.ndarray
    point_types: np.ndarray
    point_ignored: np.ndarray
    apriori_xyz_m: np.ndarray
    apriori_covariance_m2: np.ndarray
    measures: ControlMeasures

    def apriori_sigmas_m(self) -> np.ndarray:
        """A priori sigmas (p, 3), m, along the local north, east and radial directions at each point.

        The covariance rotated into the axes of the sphere through the point (ISIS's latitude, longitude and
        radius sigmas as distances on a spherical body); NaN where a point has no covariance or coordinates.
        """
        xyz = self.apriori_xyz_m
        c = self.apriori_covariance_m2
        cov = np.stack([c[:, [0, 1, 2]], c[:, [1, 3, 4]], c[:, [2, 4, 5]]], axis=1)
        radial = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
        east = np.cross([0.0, 0.0, 1.0], radial)
        east /= np.linalg.norm(east, axis=1, keepdims=True)
        north = np.cross(radial, east)
        axes = np.stack([north, east, radial], axis=1)                     # rows: the local axes in body axes
        local = axes @ cov @ np.swapaxes(axes, 1, 2)
        return np.sqrt(np.diagonal(local, axis1=1, axis2=2))

    def serial_numbers(self) -> list[str]:
        """The distinct serial numbers of the measures, sorted."""
        return sorted(set(self.measures.serial_numbers.tolist()))

    def image_index(self, images: Mapping[str, object]) -> np.ndarray:
        """Per measure, the position in ``images`` (serial number -> image, in its order) of its image.

        Raises
        ------
        InputError
            A measure whose serial number matches no image (naming the file, the point and the serial).
        """
        order = {serial: k for k, serial in enumerate(images)}
        out = np.empty(self.measures.serial_numbers.size, dtype=int)
        for k, serial in enumerate(self.measures.serial_numbers):
            if serial not in order:
                owner = self.measures.point_index[k]
                point, j = str(self.point_ids[owner]), int(np.sum(self.measures.point_index[:k] == owner))
                raise InputError(f"point {point!r}, measure {j + 1}: serial number {str(serial)!r} matches no image; "
                                 f"images: {', '.join(images) or 'none'}", self.path)
            out[k] = order[serial]
        return out


class _Rows:
    """Accumulates points and measures, checking each one as it comes."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.points: list[tuple[str, str, bool, list[float], list[float]]] = []
        self.measures: list[tuple[int, str, float, float, float, float, str, bool]] = []

    def fail(self, where: str, expected: str) -> InputError:
        return InputError(f"{where}: expected {expected}", self.path)

    def point(self, where: str, point_id: str, point_type: str, ignored: bool, xyz: list[float],
              covariance: list[float]) -> None:
        if not point_id:
            raise self.fail(where, "a PointId")
        if point_type not in POINT_TYPES:
            raise self.fail(where, f"PointType one of {', '.join(POINT_TYPES)}, got {point_type!r}")
        if point_type != "Free" and not all(np.isfinite(xyz)):
            raise self.fail(where, f"a priori AprioriX, AprioriY, AprioriZ for a {point_type} point")
        self.points.append((point_id, point_type, ignored, xyz, covariance))

    def measure(self, where: str, serial: str, sample: float, line: float, sigmas: tuple[float, float],
                measure_type: str, ignored: bool) -> None:
        if not serial:
            raise self.fail(where, "a SerialNumber")
        if measure_type not in MEASURE_TYPES:
            raise self.fail(where, f"MeasureType one of {', '.join(MEASURE_TYPES)}, got {measure_type!r}")
        if not (np.isfinite(sample) and np.isfinite(line)):
            raise self.fail(where, "a Sample and a Line (pixels)")
        self.measures.append((len(self.points) - 1, serial, sample, line, *sigmas, measure_type, ignored))

    def network(self, network_id: str, target: str, version: int) -> ControlNetwork:
        if not self.points:
            raise InputError("expected at least one ControlPoint", self.path)
        ids, types, ignored, xyz, cov = zip(*self.points)
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise InputError(f"point {dup!r}: expected unique PointIds, this one is repeated", self.path)
        m: list[tuple[object, ...]] = list(zip(*self.measures)) if self.measures else [()] * 8
        measures = ControlMeasures(np.asarray(m[0], dtype=int), np.asarray(m[1], dtype=str),
                                   np.asarray(m[2], dtype=float), np.asarray(m[3], dtype=float),
                                   np.asarray(m[4], dtype=float), np.asarray(m[5], dtype=float),
                                   np.asarray(m[6], dtype=str), np.asarray(m[7], dtype=bool))
        return ControlNetwork(self.path, network_id, target, version, np.asarray(ids, dtype=str),
                              np.asarray(types, dtype=str), np.asarray(ignored, dtype=bool),
                              np.asarray(xyz, dtype=float).reshape(-1, 3), np.asarray(cov, dtype=float).reshape(-1, 6),
                              measures)


# ---------------------------------------------------------------------------------------------------- PVL
def _text(block: PvlBlock, key: str) -> str:
    v = block.value(key)
    return "" if v is None else (" ".join(v) if isinstance(v, list) else v)


def _number(rows: _Rows, where: str, block: PvlBlock, key: str) -> float:
    v = block.value(key)
    if v is None:
        return float("nan")
    try:
        if isinstance(v, list):
            raise ValueError
        return float(v)
    except ValueError:
        raise rows.fail(f"{where}, line {block.line_of(key)}", f"{key} a number, got {v!r}") from None


def _flag(block: PvlBlock, key: str) -> bool:
    return _text(block, key).lower() in ("true", "yes", "1")


def _pvl_point(rows: _Rows, k: int, p: PvlBlock) -> None:
    point_id = _text(p, "PointId")
    where = f"point {point_id or k + 1!r} (line {p.line})"
    xyz = [_number(rows, where, p, key) for key in ("AprioriX", "AprioriY", "AprioriZ")]
    covariance = [float("nan")] * 6
    matrix = p.value("AprioriCovarianceMatrix")
    if matrix is not None:
        try:
            covariance = [float(c) for c in matrix] if isinstance(matrix, list) and len(matrix) == 6 else []
        except ValueError:
            covariance = []
        if len(covariance) != 6:
            raise rows.fail(f"{where}, line {p.line_of('AprioriCovarianceMatrix')}",
                            "AprioriCovarianceMatrix of 6 numbers (xx, xy, xz, yy, yz, zz, m^2)")
    point_type = _text(p, "PointType")
    rows.point(where, point_id, PVL_POINT_TYPES.get(point_type, point_type), _flag(p, "Ignore"), xyz, covariance)
    for j, m in enumerate(p.children("ControlMeasure")):
        mwhere = f"point {point_id!r}, measure {j + 1} (line {m.line})"
        sigmas = (_number(rows, mwhere, m, "SampleSigma"), _number(rows, mwhere, m, "LineSigma"))
        measure_type = _text(m, "MeasureType")
        measure_type = next((t for t in MEASURE_TYPES if t.lower() == measure_type.lower()), measure_type)
        rows.measure(mwhere, _text(m, "SerialNumber"), _number(rows, mwhere, m, "Sample"),
                     _number(rows, mwhere, m, "Line"), sigmas, measure_type, _flag(m, "Ignore"))


def _read_pvl_network(path: str, text: str) -> ControlNetwork:
    doc = parse_pvl(text, path)
    net = doc.child("ControlNetwork")
    if net is None:
        raise InputError("expected an Object = ControlNetwork", path)
    version = _text(net, "Version")
    if version != "5":
        raise InputError(f"ControlNetwork Version: expected 5 (the PVL form read here), got {version or 'none'!r}",
                         path)
    rows = _Rows(path)
    for k, p in enumerate(net.children("ControlPoint")):
        _pvl_point(rows, k, p)
    return rows.network(_text(net, "NetworkId"), _text(net, "TargetName"), 5)


# ---------------------------------------------------------------------------------------------------- binary
def _label_of_binary(path: str, data: bytes) -> PvlBlock:
    head = data[:LABEL_SEARCH_BYTES]
    end = head.find(b"\nEnd\n")
    end = head.find(b"\nEnd\r\n") if end < 0 else end
    if end < 0:
        raise InputError("expected a PVL label ending with 'End' in the first 64 kB of a binary network", path)
    try:
        return parse_pvl(head[:end + 5].decode("ascii"), path)
    except UnicodeDecodeError:
        raise InputError("expected an ASCII PVL label at the start of a binary network", path) from None


def _section(path: str, data: bytes, core: PvlBlock, start_key: str, size_key: str) -> bytes:
    try:
        start, size = int(_text(core, start_key)), int(_text(core, size_key))
    except ValueError:
        raise InputError(f"ProtoBuffer Core: expected integer {start_key} and {size_key}", path) from None
    if start < 0 or size < 0 or start + size > len(data):
        raise InputError(f"ProtoBuffer Core: {start_key} {start} + {size_key} {size} run past the end of the file "
                         f"({len(data)} bytes): truncated?", path)
    return data[start:start + size]


def _binary_point(rows: _Rows, k: int, message: bytes) -> None:
    p = decode_message(message, POINT_FIELDS, f"point {k + 1}", rows.path)
    point_id = str(p.get("id", ""))
    where = f"point {point_id or k + 1!r}"
    xyz = [float(p.get(key, np.nan)) for key in ("aprioriX", "aprioriY", "aprioriZ")]
    covar = p.get("aprioriCovar", [])
    covariance = list(covar) if len(covar) == 6 else [float("nan")] * 6
    point_type = PROTO_POINT_TYPES.get(int(p.get("type", -1)), f"code {p.get('type')}")
    rows.point(where, point_id, point_type, bool(p.get("ignore", 0)), xyz, covariance)
    for j, raw in enumerate(p.get("measures", [])):
        mwhere = f"point {point_id!r}, measure {j + 1}"
        m = decode_message(raw, MEASURE_FIELDS, mwhere, rows.path)
        mtype = int(m.get("type", -1))
        rows.measure(mwhere, str(m.get("serialnumber", "")), float(m.get("sample", np.nan)),
                     float(m.get("line", np.nan)), (float(m.get("samplesigma", np.nan)),
                                                    float(m.get("linesigma", np.nan))),
                     MEASURE_TYPES[mtype] if 0 <= mtype < len(MEASURE_TYPES) else f"code {mtype}",
                     bool(m.get("ignore", 0)))


def _read_binary_network(path: str, data: bytes) -> ControlNetwork:
    label = _label_of_binary(path, data)
    info, core = label.child("ControlNetworkInfo"), label.child("Core")
    if label.child("ProtoBuffer") is None or core is None:
        raise InputError("expected an Object = ProtoBuffer with its Object = Core", path)
    version = _text(info, "Version") if info is not None else ""
    if version != "2":
        raise InputError(f"ControlNetworkInfo Version: expected 2 (the binary form read here), got "
                         f"{version or 'none'!r}", path)
    header = decode_message(_section(path, data, core, "HeaderStartByte", "HeaderBytes"), HEADER_FIELDS, "header",
                            path)
    points = _section(path, data, core, "PointsStartByte", "PointsBytes")
    sizes = [int(s) for s in header.get("pointMessageSizes", [])]
    if sum(sizes) != len(points):
        raise InputError(f"header: the point message sizes add up to {sum(sizes)} bytes, the points section has "
                         f"{len(points)}: truncated or corrupt", path)
    rows, offset = _Rows(path), 0
    for k, size in enumerate(sizes):
        _binary_point(rows, k, points[offset:offset + size])
        offset += size
    return rows.network(str(header.get("networkId", "")), str(header.get("targetName", "")), 2)


def read_isis_network(path: str | PathLike[str]) -> ControlNetwork:
    """Read an ISIS control network, PVL (Version 5) or binary (Version 2), into a :class:`ControlNetwork`.

    Raises
    ------
    InputError
        An unreadable, truncated or malformed file, another version, a point or measure lacking an element
        (naming the file, the point or measure and what was expected).
    """
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise InputError(f"cannot read the control network: {e}", str(path)) from None
    if b"ProtoBuffer" in data[:LABEL_SEARCH_BYTES].split(b"\nEnd", 1)[0]:
        return _read_binary_network(str(path), data)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("expected a PVL text network or a binary one with a ProtoBuffer label", str(path)) from None
    return _read_pvl_network(str(path), text)


__all__ = ["MEASURE_TYPES", "POINT_TYPES", "ControlMeasures", "ControlNetwork", "read_isis_network"]
