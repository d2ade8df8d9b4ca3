"""Decoding of protobuf (proto2) wire-format messages, for ISIS's binary control networks; private to ``io``.

A message is a sequence of fields, each a varint key ``field_number << 3 | wire_type`` and a value: a varint
(type 0), 8 little-endian bytes (type 1), a varint length and that many bytes (type 2: strings, nested
messages, packed repeated numbers) or 4 bytes (type 5). Only the fields a caller names are kept; the others
are skipped by their wire type, as protobuf readers do.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from typing import Any

from ads40tri.errors import InputError

VARINT, FIXED64, LENGTH, FIXED32 = 0, 1, 2, 5
REPEATED_KINDS = ("message", "packed_double", "packed_int")


class _Stream:
    def __init__(self, data: bytes, where: str, path: str) -> None:
        self.data, self.pos, self.where, self.path = data, 0, where, path

    def fail(self, what: str) -> InputError:
        return InputError(f"{self.where}: corrupt or truncated protobuf message ({what} at byte {self.pos})",
                          self.path)

    def varint(self) -> int:
        value, shift = 0, 0
        while True:
            if self.pos >= len(self.data) or shift > 63:
                raise self.fail("a varint runs past the end")
            b = self.data[self.pos]
            self.pos += 1
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise self.fail(f"a field of {n} bytes runs past the end")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out


def _signed(v: int) -> int:
    return v - (1 << 64) if v >= 1 << 63 else v


def _packed(stream: _Stream, payload: bytes, kind: str) -> list[Any]:
    if kind == "packed_double":
        if len(payload) % 8:
            raise stream.fail("packed doubles not a multiple of 8 bytes")
        return list(struct.unpack(f"<{len(payload) // 8}d", payload))
    inner, out = _Stream(payload, stream.where, stream.path), []
    while inner.pos < len(payload):
        out.append(_signed(inner.varint()))
    return out


def decode_message(data: bytes, fields: Mapping[int, tuple[str, str]], where: str, path: str) -> dict[str, Any]:
    """The fields named in ``fields`` (number -> (name, kind)) of a message.

    Kinds: ``string``, ``int`` (varint, two's complement), ``double``, ``message`` (repeated: a list of the
    nested messages' bytes), ``packed_double`` and ``packed_int`` (repeated numbers, packed or not).

    Raises
    ------
    InputError
        A truncated or malformed message (naming ``path`` and ``where``).
    """
    stream = _Stream(data, where, path)
    out: dict[str, Any] = {}
    while stream.pos < len(data):
        key = stream.varint()
        number, wire = key >> 3, key & 7
        name, kind = fields.get(number, ("", ""))
        if wire == VARINT:
            value: Any = _signed(stream.varint())
        elif wire == FIXED64:
            value = struct.unpack("<d", stream.take(8))[0]
        elif wire == LENGTH:
            value = stream.take(stream.varint())
        elif wire == FIXED32:
            value = stream.take(4)
        else:
            raise stream.fail(f"wire type {wire}")
        if not name:
            continue
        if kind in REPEATED_KINDS:
            items = out.setdefault(name, [])
            if kind == "message" or wire != LENGTH:
                items.append(value)
            else:
                items.extend(_packed(stream, value, kind))
        elif kind == "string":
            if wire != LENGTH:
                raise stream.fail(f"field {number} ({name}) is not a string")
            out[name] = value.decode("utf-8", errors="replace")
        elif (kind == "double") != (wire == FIXED64) or (kind == "int" and wire != VARINT):
            raise stream.fail(f"field {number} ({name}) has wire type {wire}")
        else:
            out[name] = value
    return out


__all__ = ["decode_message"]
