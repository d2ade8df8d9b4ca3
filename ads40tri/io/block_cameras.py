"""The cameras of a block folder: one ``camera``, or several ``cameras`` with a camera per strip.

``block.json`` gives either ``camera`` (one camera: an object or the name of
a camera file; :func:`ads40tri.io.block_files.read_camera`) or ``cameras``,
an object of camera name -> the same (an object or a camera file), and then
each strip names its camera in ``strips[].camera`` (it may be left out when
there is one camera only). A block of one camera is written with
``camera``, as before, so existing blocks read and write as they did.

Each strip also says what its trajectory holds, ``strips[].trajectory_kind``:
``gps_imu`` (the default: GPS antenna and IMU attitude) or
``projection_centre`` (the exterior orientation itself; see
:mod:`ads40tri.model.trajectory`).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

from ads40tri.errors import InputError
from ads40tri.model.block import Block, Strip
from ads40tri.model.camera import Camera
from ads40tri.model.trajectory import GPS_IMU, TRAJECTORY_KINDS

CameraReader = Callable[[dict, Path, Path], Camera]  # read_camera(data, folder, path) of block_files
CameraWriter = Callable[[Camera, str], dict]  # camera_to_json(camera, table file name) of block_files
CAMERA_TABLE_PATTERN = "camera_table_{}.csv"  # per-pixel table of camera NAME in a block of several
SAFE_NAME = re.compile(r"[A-Za-z0-9_.-]+")  # camera names become parts of file names (tables, adjusted cameras)


def read_cameras(data: dict, folder: Path, path: Path, read_one: CameraReader) -> tuple[tuple[Camera, ...], tuple]:
    """The cameras of ``block.json`` content ``data`` and their names.

    ``camera`` gives one camera (named ``"camera"``), ``cameras`` one or
    more by name; one of the two, not both.

    Raises
    ------
    InputError
        Naming ``block.json`` and the camera, for both or neither key, an
        empty ``cameras`` or a camera that is not valid.
    """
    if "cameras" not in data:
        return (read_one(data, folder, path),), ("camera",)
    if "camera" in data:
        raise InputError('give either "camera" (one camera) or "cameras" (cameras by name), not both', path)
    cams = data["cameras"]
    if not isinstance(cams, dict) or not cams:
        raise InputError(f'"cameras" must be an object of camera name -> camera (an object or a camera file), '
                         f"got {cams!r}", path)
    out = []
    for name, value in cams.items():
        if not SAFE_NAME.fullmatch(name):
            raise InputError(f"camera name {name!r}: a camera name names files too; use letters, digits, '_', '-' "
                             "and '.'", path)
        try:
            out.append(read_one({"camera": value}, folder, path))
        except InputError as exc:
            if exc.path is not None and Path(exc.path) != path:  # an error inside the camera's own file
                raise
            raise InputError(f"cameras.{name}: {exc.detail}", path, exc.row) from None
    return tuple(out), tuple(cams)


def strip_camera_index(strip: object, where: str, path: Path, names: tuple) -> int:
    """The camera of a strip entry of ``block.json``: the position of its ``camera`` name among ``names``.

    A strip may leave ``camera`` out when the block has one camera.
    """
    name = strip.get("camera") if isinstance(strip, dict) else None
    if name is None:
        if len(names) == 1:
            return 0
        raise InputError(f"{where}: missing key 'camera'; the block has several cameras ({', '.join(names)}), "
                         "so each strip names the one that flew it", path)
    if name not in names:
        raise InputError(f"{where}.camera {name!r} is not a camera of the block; valid: {', '.join(names)}", path)
    return names.index(name)


def trajectory_kind(strip: object, where: str, path: Path) -> str:
    """``strips[].trajectory_kind`` (absent: ``gps_imu``)."""
    kind = strip.get("trajectory_kind", GPS_IMU) if isinstance(strip, dict) else GPS_IMU
    if kind not in TRAJECTORY_KINDS:
        raise InputError(f"{where}.trajectory_kind {kind!r} is unknown; valid: {', '.join(TRAJECTORY_KINDS)}", path)
    return str(kind)


def strip_json(block: Block, st: Strip) -> dict:
    """The keys a strip entry of ``block.json`` adds for its camera and its trajectory's kind (none by default)."""
    out: dict[str, str] = {}
    if block.n_cameras > 1:
        out["camera"] = block.camera_names[st.camera_index]
    if st.trajectory.kind != GPS_IMU:
        out["trajectory_kind"] = st.trajectory.kind
    return out


def cameras_json(block: Block, write_one: CameraWriter) -> dict:
    """``{"cameras": {name: camera}}`` of a block of several cameras (each table its own file)."""
    return {"cameras": {name: write_one(cam, CAMERA_TABLE_PATTERN.format(name))
                        for name, cam in zip(block.camera_names, block.cameras)}}


__all__ = ["CAMERA_TABLE_PATTERN", "cameras_json", "read_cameras", "strip_camera_index", "strip_json",
           "trajectory_kind"]
