"""The key alphabet: the one place where GTSAM keys are made and read.

==========  ==========  =========================================  ============
letter      GTSAM type  meaning                                    index
==========  ==========  =========================================  ============
``f``       Pose3       orientation fix ``world_T_sensor``          global fix index
``p``       Point3      tie, control or check point (world frame)  point index
``m``       Rot3        misalignment ``sensor_R_imu`` (boresight)   0
``l``       Point3      GPS lever arm in the sensor frame          0
``c``       Vector      self-calibration parameters of a camera    camera index
``d``       Similarity3 datum ground -> GPS frame (eq. 18)          0
``g``       Vector      GPS shift (and drift) of one strip         strip index
==========  ==========  =========================================  ============

Indices are positions in the block's arrays (``Block.fix_*``, ``Block.point_ids``).
Use :class:`KeyMap` to turn a key back into a name such as ``"fix 3 of strip S2"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

FIX = "f"
POINT = "p"
MISALIGNMENT = "m"
LEVER_ARM = "l"
CAMERA = "c"
DATUM = "d"
STRIP_GPS = "g"

_LETTERS = {FIX: "fix", POINT: "point", MISALIGNMENT: "misalignment", LEVER_ARM: "lever arm",
            CAMERA: "camera calibration", DATUM: "datum transformation", STRIP_GPS: "strip GPS"}


def fix_key(index: int) -> int:
    """Key of the orientation fix with global index ``index``."""
    return gtsam.symbol(FIX, int(index))


def point_key(index: int) -> int:
    """Key of the ground point with index ``index``."""
    return gtsam.symbol(POINT, int(index))


def misalignment_key() -> int:
    """Key of the misalignment (boresight) rotation."""
    return gtsam.symbol(MISALIGNMENT, 0)


def lever_arm_key() -> int:
    """Key of the GPS lever arm."""
    return gtsam.symbol(LEVER_ARM, 0)


def camera_key(camera: int = 0) -> int:
    """Key of the self-calibration parameters of camera ``camera`` (its index in ``Block.cameras``; 0 for one camera)."""
    return gtsam.symbol(CAMERA, int(camera))


def datum_key() -> int:
    """Key of the datum transformation."""
    return gtsam.symbol(DATUM, 0)


def strip_gps_key(strip: int) -> int:
    """Key of the GPS shift/drift of strip ``strip``."""
    return gtsam.symbol(STRIP_GPS, int(strip))


def fix_keys(indices: np.ndarray) -> list[int]:
    """Keys of many fixes at once."""
    base = gtsam.symbol(FIX, 0)
    return [base + int(i) for i in np.asarray(indices)]


def point_keys(indices: np.ndarray) -> list[int]:
    """Keys of many points at once."""
    base = gtsam.symbol(POINT, 0)
    return [base + int(i) for i in np.asarray(indices)]


@dataclass(frozen=True)
class KeyMap:
    """Names for keys, in the project's terms.

    Parameters
    ----------
    fix_strip_names : tuple of str
        Strip name of each global fix index.
    fix_local_index : tuple of int
        Index of each fix within its strip (0-based).
    point_ids : tuple of str
        User point id of each point index.
    strip_names : tuple of str
        Strip names in order (for the strip GPS keys).
    camera_names : tuple of str
        Camera names in order, for the camera keys of a block of several
        cameras (empty: one camera).
    """

    fix_strip_names: tuple
    fix_local_index: tuple
    point_ids: tuple
    strip_names: tuple = ()
    camera_names: tuple = ()

    def name(self, key: int) -> str:
        """Return a readable name such as ``"fix 3 of strip S2"`` or ``"point P17"``."""
        sym = gtsam.Symbol(key)
        letter, index = chr(sym.chr()), int(sym.index())
        if letter == FIX and index < len(self.fix_strip_names):
            return f"fix {self.fix_local_index[index]} of strip {self.fix_strip_names[index]}"
        if letter == POINT and index < len(self.point_ids):
            return f"point {self.point_ids[index]}"
        if letter == STRIP_GPS and index < len(self.strip_names):
            return f"GPS shift/drift of strip {self.strip_names[index]}"
        if letter == CAMERA and index < len(self.camera_names):
            return f"camera calibration of camera {self.camera_names[index]}"
        if letter in _LETTERS:
            return _LETTERS[letter]
        return f"variable {sym.string()}"

    def kind(self, key: int) -> str:
        """Return the variable kind: ``fix``, ``point``, ``misalignment``, ``lever arm``."""
        return _LETTERS.get(chr(gtsam.Symbol(key).chr()), "other")


__all__ = [
    "CAMERA",
    "DATUM",
    "FIX",
    "LEVER_ARM",
    "MISALIGNMENT",
    "POINT",
    "STRIP_GPS",
    "KeyMap",
    "camera_key",
    "datum_key",
    "fix_key",
    "fix_keys",
    "lever_arm_key",
    "misalignment_key",
    "point_key",
    "point_keys",
    "strip_gps_key",
]
