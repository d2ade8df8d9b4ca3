"""Every problem of a block at once: structure, spans and probable unit mistakes.

:func:`block_problems` returns one :class:`~ads40tri.errors.InputError` per
problem (the file, the row, what is wrong and what was expected), so that
``ads40tri check`` lists them all in one run and ``adjust`` refuses a block
with the same list (a :class:`SuspectInput` alone, it adjusts and warns). Unit mistakes are named by their probable cause:

- a focal length or pixel pitch off by 1000 (millimetres or micrometres
  for metres): the value lies outside the plausible range and the value
  times 1e-3 (or 1e-6) inside it;
- trajectory angles in radians: the kappa of a strip does not follow its
  flight direction as degrees, but does as radians;
- control x and y swapped: the control points lie far from where their
  image rays meet, and near it with x and y exchanged.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np

from ads40tri.errors import InputError
from ads40tri.geometry.rotation import matrix_to_opk
from ads40tri.model.block import Block

FOCAL_RANGE_M = (0.005, 30.0)  # plausible focal lengths, metres: airborne cameras to satellite telescopes (13 m)
PITCH_RANGE_M = (5e-7, 5e-5)  # plausible pixel pitches, metres
HEADING_TOLERANCE_DEG = 20.0  # kappa within this of the flight direction "follows" it
SWAP_MIN_M = 10.0  # control this far (median) from their rays' intersection ...
SWAP_RATIO = 10.0  # ... and this many times nearer with x and y exchanged: swapped
UNIT_FACTORS = ((1e-3, "millimetres"), (1e-6, "micrometres"), (1e3, "kilometres"))


class SuspectInput(InputError):
    """A probable mistake that does not stop the adjustment (control x and y swapped): ``check`` lists it, ``adjust``
    runs and warns (``summary.json`` ``warnings``, code ``suspect_input``)."""


def blocking(problems: list[InputError]) -> list[InputError]:
    """The problems that stop an adjustment (all but the :class:`SuspectInput` ones)."""
    return [p for p in problems if not isinstance(p, SuspectInput)]


def _inside(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] <= value <= bounds[1]


def _wrap_deg(a: np.ndarray | float) -> np.ndarray:
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def camera_problems(block: Block) -> list[InputError]:
    """A focal length or pixel pitch off by a unit factor."""
    where = f"{block.source}/block.json"
    out = []
    for label, cam in zip(block.camera_names, block.cameras):
        which = "camera" if block.n_cameras == 1 else f"camera {label}"
        for name, value, bounds in (("focal_length_m", cam.focal_length_m, FOCAL_RANGE_M),
                                    ("pixel_pitch_m", cam.pixel_pitch_m, PITCH_RANGE_M)):
            if _inside(value, bounds):
                continue
            cause = next((f"; it looks like {unit}: {value:g} {unit[:-1]}s = {value * f:g} m"
                          for f, unit in UNIT_FACTORS if _inside(value * f, bounds)), "")
            out.append(InputError(f"{which} {name} is {value:g} m, outside the plausible {bounds[0]:g} .. "
                                  f"{bounds[1]:g} m{cause}; expected metres", where))
    return out


def trajectory_problems(block: Block) -> list[InputError]:
    """Trajectory attitudes that look like radians (kappa against the flight direction)."""
    out = []
    for s in block.strips:
        tr = s.trajectory
        if tr.antenna_m.shape[0] < 2:
            continue
        d = tr.antenna_m[-1, :2] - tr.antenna_m[0, :2]
        if not np.hypot(*d) > 0:
            continue
        heading = float(np.degrees(np.arctan2(d[1], d[0])))
        opk = matrix_to_opk(tr.world_R_imu)  # as read, in degrees
        if np.max(np.abs(opk)) > np.pi + 1e-6:
            continue
        kappa = float(np.median(opk[:, 2]))
        as_degrees = abs(float(_wrap_deg(kappa - heading)))
        as_radians = abs(float(_wrap_deg(np.degrees(kappa) - heading)))
        if as_degrees > HEADING_TOLERANCE_DEG and as_radians < HEADING_TOLERANCE_DEG:
            out.append(InputError(
                f"the attitude angles of strip {s.name} look like radians: kappa {kappa:.4f} does not follow the "
                f"flight direction ({heading:.1f} deg) as degrees, but does as radians ({np.degrees(kappa):.1f} deg); "
                "expected omega_deg, phi_deg, kappa_deg in degrees", tr.source))
    return out


def _plausible(value: float, bounds: tuple[float, float]) -> float:
    """``value``, or it times the unit factor that brings it into ``bounds``."""
    if _inside(value, bounds):
        return value
    return next((value * f for f, _ in UNIT_FACTORS if _inside(value * f, bounds)), value)


def control_problems(block: Block) -> list[InputError]:
    """Control points with x and y swapped: their rays, intersected from the trajectories (with the camera's
    probable units and on strips whose attitudes look like degrees), meet far from the given x, y and near
    them with x and y exchanged."""
    from dataclasses import replace

    from ads40tri.model.sensor import intersect_rays, ray_directions

    ctrl, obs = block.control, block.observations
    if not len(ctrl):
        return []
    cams = [replace(c, focal_length_m=_plausible(c.focal_length_m, FOCAL_RANGE_M),
                    pixel_pitch_m=_plausible(c.pixel_pitch_m, PITCH_RANGE_M)) for c in block.cameras]
    radians = {p.path for p in trajectory_problems(block)}
    slot = np.full(block.n_points, -1)
    slot[ctrl.point] = np.arange(len(ctrl))
    t = block.observation_times()
    centre = np.full((len(obs), 3), np.nan)
    direction = np.full((len(obs), 3), np.nan)
    use = slot[obs.point] >= 0
    for i, s in enumerate(block.strips):
        t0, t1 = s.trajectory.span
        sel = use & (obs.strip == i) & (t >= t0) & (t <= t1)
        if not sel.any() or s.trajectory.source in radians:
            continue
        r, x = s.trajectory.sensor_poses(t[sel], block.calibration.lever_arm_m, block.calibration.sensor_R_imu,
                                         "an image observation")
        cam = cams[s.camera_index]
        fx, fy = cam.col_to_focal(obs.line[sel], obs.col[sel])
        centre[sel], direction[sel] = x, ray_directions(r, np.column_stack([fx, fy]), cam.focal_length_m)
    ok = np.isfinite(centre[:, 0])
    if not ok.any():
        return []
    pts, _ = intersect_rays(slot[obs.point[ok]], centre[ok], direction[ok], len(ctrl))
    seen = np.isfinite(pts[:, 0])
    if seen.sum() < 2:
        return []
    given = ctrl.xyz_m[seen, :2]
    straight = float(np.median(np.linalg.norm(given - pts[seen, :2], axis=1)))
    swapped = float(np.median(np.linalg.norm(given[:, ::-1] - pts[seen, :2], axis=1)))
    if not (straight > SWAP_MIN_M and swapped < straight / SWAP_RATIO):
        return []
    return [SuspectInput(f"the control points lie {straight:.0f} m (median) from where their rays meet, and "
                       f"{swapped:.1f} m with x and y exchanged: x and y are probably swapped; expected x, y in "
                       "the block's frame", f"{block.source}/control_points.csv")]


def structure_problems(block: Block, unread: Unread | None = None) -> list[InputError]:
    """Points with fewer than two rays, strips without observations, observations outside a trajectory's span
    (not judged for the points, strips and trajectory files of ``unread``)."""
    unread = unread or Unread()
    out = []
    obs = block.observations
    rays = block.rays_per_point()
    full = np.zeros(block.n_points, dtype=bool)
    full[block.control.point[block.control.kind == "full"]] = True
    kind = np.full(block.n_points, "tie", dtype=object)
    kind[block.control.point] = block.control.kind
    for i in (int(v) for v in np.nonzero((rays < 2) & ~full)[0]):
        if str(block.point_ids[i]) in unread.points:
            continue
        rows = obs.source_row[obs.point == i]
        what = "a check point" if kind[i] == "check" else "a tie point" if kind[i] == "tie" else f"a {kind[i]} control point"
        out.append(InputError(f"point {block.point_ids[i]} has {int(rays[i])} ray{'s' if rays[i] != 1 else ''}; "
                              f"{what} needs at least 2 (or drop it: --drop-orphans)",
                              f"{block.source}/image_points.csv", int(rows[0]) if rows.size else None))
    t = block.observation_times()
    for k, s in enumerate(block.strips):
        sel = obs.strip == k
        if not sel.any():
            if s.name not in unread.strips:
                out.append(InputError(f"strip {s.name} has no image observations; expected observations on every "
                                      "strip (or remove the strip from block.json)", f"{block.source}/block.json"))
            continue
        if s.trajectory.source in unread.files:  # samples left out: the span may be shorter than the file's
            continue
        t0, t1 = s.trajectory.span
        bad = np.nonzero(sel & ((t < t0) | (t > t1)))[0]
        if bad.size:
            j = int(bad[0])
            out.append(InputError(
                f"{bad.size} observation{'s' if bad.size != 1 else ''} on strip {s.name} (the first of point "
                f"{block.point_ids[obs.point[j]]} at row {obs.row[j]:.3f}, time {t[j]:.3f} s) lie outside the "
                f"trajectory span {t0:.3f} .. {t1:.3f} s of {s.trajectory.source}; expected times inside it",
                f"{block.source}/image_points.csv", int(obs.source_row[j])))
    return out


@dataclass(frozen=True)
class Unread:
    """What a block was read without (rows that could not be read): the problems that would only follow from it
    are not reported."""

    points: Collection[str] = ()  # ids of points with an observation or a control entry left out
    strips: Collection[str] = ()  # strips with an entry or observations left out
    files: Collection[str] = ()  # trajectory files with samples left out


def block_problems(block: Block, unread: Unread | None = None) -> list[InputError]:
    """Every problem of the block found without adjusting it, one error each (``unread``: what the block was read
    without; see :func:`ads40tri.io.block_files.collect_block`)."""
    return camera_problems(block) + trajectory_problems(block) + control_problems(block) + \
        structure_problems(block, unread)


def problem_record(error: InputError) -> dict[str, object]:
    """A problem as a JSON object: file, row, message, and whether it stops an adjustment."""
    return {"file": error.path, "row": error.row, "problem": error.detail,
            "blocks_adjustment": not isinstance(error, SuspectInput)}


def drop_orphans(block: Block) -> tuple[Block, list[str]]:
    """A copy of ``block`` without the points left with fewer than two rays (not held by full control), their
    observations and their control entries; and the ids of the points removed."""
    from dataclasses import replace

    rays = block.rays_per_point()
    full = np.zeros(block.n_points, dtype=bool)
    full[block.control.point[block.control.kind == "full"]] = True
    drop = (rays < 2) & ~full
    if not drop.any():
        return block, []
    keep = np.nonzero(~drop)[0]
    new_index = np.full(block.n_points, -1, dtype=np.int64)
    new_index[keep] = np.arange(keep.size)
    obs, ctrl = block.observations, block.control
    so, sc = ~drop[obs.point], ~drop[ctrl.point]
    observations = type(obs)(new_index[obs.point[so]], obs.strip[so], obs.line[so], obs.row[so], obs.col[so],
                             obs.sigma_px[so], obs.source_row[so])
    control = type(ctrl)(new_index[ctrl.point[sc]], ctrl.xyz_m[sc], ctrl.sigma_m[sc], ctrl.kind[sc])
    removed = [str(v) for v in block.point_ids[drop]]
    return replace(block, point_ids=block.point_ids[keep], observations=observations, control=control), removed


__all__ = ["SuspectInput", "Unread", "block_problems", "blocking", "camera_problems", "control_problems", "drop_orphans",
           "problem_record", "structure_problems", "trajectory_problems"]
