"""ISIS serial numbers of images, from their cube labels, to match control-network measures to images.

ISIS names an image by a serial number composed from its label by a per-instrument rule
(``isis/appdata/serialnumbers/*SerialNumber.trn``). The rules of the instruments at hand are here:

* LRO NAC: ``LRO/<SpacecraftClockStartCount>/<InstrumentId>`` (e.g. ``LRO/1/269182000:51104/NACL``);
* MRO CTX: ``MRO/CTX/<SpacecraftClockCount>`` (ISIS writes ``SpacecraftName/InstrumentId/clock``);
* an image with a ``CsmInfo`` group (``csminit``): ``<CSMPlatformID>/<CSMInstrumentId>/<ReferenceTime>``.

A label is a detached ``.pvl``/``.lbl`` file or the text at the start of a ``.cub``. An ISD carries no serial
number: :func:`serial_numbers_of_images` takes it from the label of the same name beside it
(``observationImageL.isd`` -> ``observationImageL.pvl``), as ISIS's test data pair them, or from a
``SERIAL=PATH`` given explicitly.
"""

from __future__ import annotations

from collections.abc import Iterable
from os import PathLike
from pathlib import Path

from ads40tri.errors import InputError
from ads40tri.io.pvl_text import PvlBlock, parse_pvl

LABEL_SUFFIXES = (".pvl", ".lbl", ".cub")
LABEL_BYTES = 1 << 20          # a cube's label is in its first megabyte
SPACECRAFT_SHORT = {"LUNAR RECONNAISSANCE ORBITER": "LRO", "MARS_RECONNAISSANCE_ORBITER": "MRO",
                    "MARS RECONNAISSANCE ORBITER": "MRO"}


def read_label(path: str | PathLike[str]) -> PvlBlock:
    """The PVL label of a cube or of a detached label file."""
    try:
        data = Path(path).read_bytes()[:LABEL_BYTES]
    except OSError as e:
        raise InputError(f"cannot read the label: {e}", str(path)) from None
    end = data.find(b"\nEnd\n")
    text = (data if end < 0 else data[:end + 5]).decode("latin-1")
    return parse_pvl(text, path)


def _keyword(label: PvlBlock, group: str, key: str, path: str) -> str:
    block = label.child(group)
    value = None if block is None else block.value(key)
    if value is None or isinstance(value, list) or not value:
        raise InputError(f"group {group}: expected the keyword {key} to compose the serial number", path)
    return value


def serial_number(label: PvlBlock, path: str = "<label>") -> str:
    """The ISIS serial number of the image of ``label`` (see the module notes for the rules known here)."""
    if label.child("CsmInfo") is not None:
        return "/".join(_keyword(label, "CsmInfo", k, path) for k in ("CSMPlatformID", "CSMInstrumentId",
                                                                       "ReferenceTime"))
    spacecraft = _keyword(label, "Instrument", "SpacecraftName", path)
    short = SPACECRAFT_SHORT.get(spacecraft.upper().replace("_", " "), SPACECRAFT_SHORT.get(spacecraft.upper()))
    instrument = _keyword(label, "Instrument", "InstrumentId", path)
    if short == "LRO" and instrument in ("NACL", "NACR"):
        return f"LRO/{_keyword(label, 'Instrument', 'SpacecraftClockStartCount', path)}/{instrument}"
    if short == "MRO" and instrument == "CTX":
        return f"MRO/CTX/{_keyword(label, 'Instrument', 'SpacecraftClockCount', path)}"
    raise InputError(f"no serial-number rule for spacecraft {spacecraft!r}, instrument {instrument!r}; known: "
                     "LRO NACL/NACR, MRO CTX, CsmInfo labels (or give SERIAL=PATH)", path)


def label_beside(path: Path) -> Path | None:
    """The label of an image: ``path`` itself if it is one, else the label of the same name beside it, or None."""
    if path.suffix.lower() in LABEL_SUFFIXES:
        return path
    for suffix in LABEL_SUFFIXES:
        candidate = path.with_suffix(suffix)
        if candidate.exists():
            return candidate
    return None


def serial_numbers_of_images(images: Iterable[str | PathLike[str]]) -> dict[str, str]:
    """Serial number -> image path for labels, cubes and ISDs (``SERIAL=PATH`` entries name it explicitly).

    Raises
    ------
    InputError
        An image whose serial number cannot be told, or two images with the same serial number.
    """
    out: dict[str, str] = {}
    for image in images:
        text = str(image)
        if "=" in text and not Path(text).exists():
            serial, _, name = text.rpartition("=")
        else:
            path = Path(text)
            label = label_beside(path)
            if label is None:
                raise InputError(f"no label beside it ({', '.join(path.with_suffix(s).name for s in LABEL_SUFFIXES)})"
                                 " to give its serial number; name it as SERIAL=PATH", text)
            serial, name = serial_number(read_label(label), str(label)), text
        if serial in out:
            raise InputError(f"serial number {serial!r} of {name} is also that of {out[serial]}", name)
        out[serial] = name
    return out


__all__ = ["label_beside", "read_label", "serial_number", "serial_numbers_of_images"]
