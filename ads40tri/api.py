"""The stages behind the command line, callable from Python and Jupyter.

Each stage takes paths or objects, does one job and returns what it made;
the command line (:mod:`ads40tri.cli`) only parses arguments and prints.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gtsam

from ads40tri.errors import InputError
from ads40tri.io.atomic import atomic_folder
from ads40tri.io.block_files import read_block, write_block
from ads40tri.model.block import Block
from ads40tri.quality.blunders import detect_blunders
from ads40tri.report.results import Results
from ads40tri.settings import AdjustmentSettings, ModelSwitches, QualitySettings
from ads40tri.solve.added_factors import added_factors
from ads40tri.solve.covariances import covariances
from ads40tri.solve.factor_graph import build_graph, state_to_values
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import Problem, build_problem
from ads40tri.solve.weights import ObservationWeights

if TYPE_CHECKING:  # (the simulator and variance components: imported by the stage that runs them)
    from ads40tri.simulation.settings import SimulationSettings
    from ads40tri.simulation.truth import Truth

SIMULATED_MARKER = "truth/calibration.json"  # --force replaces only simulated blocks (they have a truth)


def simulate_to_folder(out: str | PathLike[str], settings: SimulationSettings,
                       force: bool = False) -> tuple[Block, Truth]:
    """Simulate a block and write it (with ``truth/``) to ``out``, all or nothing."""
    from ads40tri.simulation.simulate import simulate
    from ads40tri.simulation.truth import write_truth

    with atomic_folder(out, force, SIMULATED_MARKER) as tmp:
        block, truth = simulate(settings)
        write_block(block, tmp)
        write_truth(block, truth, tmp / "truth")
    return block, truth


def load_block(block: Block | str | PathLike[str]) -> Block:
    """A :class:`Block` from a folder path (or the block itself)."""
    return block if isinstance(block, Block) else read_block(block)


def check(block: Block | str | PathLike[str], drop_orphans: bool = False,
          write_to: str | PathLike[str] | None = None) -> tuple[Block | None, list[InputError], list[str]]:
    """Read and validate a whole block; every problem at once; without problems, write it to ``write_to`` (a new
    folder), all or nothing.

    Returns
    -------
    block : Block or None
        The block (None if it could not be read: every problem of its files is then listed, and the checks run
        on what could be read).
    problems : list of InputError
        Every problem found (:func:`ads40tri.model.checks.block_problems`), one each.
    dropped : list of str
        With ``drop_orphans``, the ids of the points removed before checking (fewer than two rays).
    """
    from ads40tri.model import checks

    try:
        found = load_block(block)
    except InputError as exc:  # (a Block given is not read, so this is a folder)
        return _collected_problems(cast("str | PathLike[str]", block), exc, drop_orphans)
    dropped: list[str] = []
    if drop_orphans:
        found, dropped = checks.drop_orphans(found)
    problems = checks.block_problems(found)
    if write_to is not None and not problems:
        with atomic_folder(write_to, False, "block.json") as tmp:
            write_block(found, tmp)
    return found, problems, dropped


def _collected_problems(block: str | PathLike[str], first: InputError,
                        drop_orphans: bool) -> tuple[None, list[InputError], list[str]]:
    """Every problem of a block folder whose reading raised ``first``: read again, logging each problem of each
    file, then the checks of :func:`check` on what could be read (not those that follow from what could not)."""
    from ads40tri.io.block_files import collect_block
    from ads40tri.model import checks

    found, log = collect_block(block)
    problems = log.problems() or [first]
    dropped: list[str] = []
    if found is not None:
        if drop_orphans:
            found, dropped = checks.drop_orphans(found)
        problems = problems + checks.block_problems(found, checks.Unread(log.points, log.strips, log.files))
    return None, problems, dropped


def prepare(block: Block | str | PathLike[str]) -> Problem:
    """Check a block against its trajectories and build the arrays of the adjustment.

    Parameters
    ----------
    block : str, pathlib.Path or Block
        The block.

    Returns
    -------
    Problem
        What :func:`adjust` runs on (it also accepts it in place of a block).

    Raises
    ------
    InputError
        For observations outside a trajectory's span, strips without
        observations and points whose rays do not intersect.
    """
    return build_problem(load_block(block))


def with_switches(block: Block, **switches: Any) -> Block:
    """A copy of ``block`` with some :class:`ModelSwitches` replaced."""
    sw = replace(block.settings.switches, **switches)
    return replace(block, settings=replace(block.settings, switches=sw))


def with_fix_spacing(block: Block, value: float, unit: str, sim: SimulationSettings) -> Block:
    """A copy of ``block`` with a fix spacing in ``unit`` (``short_base``, ``seconds``, ``metres``), not capped by the gyro.

    ``sim``, the settings the block was simulated with, gives the flying
    height and speed a spacing in short bases is converted with (the short
    base of the first camera for a block of several).
    """
    from ads40tri.model.fixes import short_base_m

    value, mode = float(value), unit
    if unit == "short_base":
        mode, value = "seconds", value * short_base_m(block.cameras[0], sim.flying_height_m) / sim.ground_speed_m_s
    fs = replace(block.settings.fix_spacing, mode=mode, value=value, gyro_stability_s=1e6)
    return replace(block, settings=replace(block.settings, fix_spacing=fs))


def adjust(
    block: Block | Problem | str | PathLike[str],
    settings: AdjustmentSettings | None = None,
    extra_factors: gtsam.NonlinearFactorGraph | None = None,
    progress: Callable[[int, float, float], object] | None = None,
    quality: QualitySettings | None = None,
    stage: Callable[[str], object] | None = None,
    weights: ObservationWeights | None = None,
    extra_values: gtsam.Values | None = None,
) -> Results:
    """Adjust a block (a folder, a :class:`Block` or a :class:`Problem`).

    With the block's quality settings (or ``quality``): blunder detection
    (robust adjustment, data snooping), variance components, then
    covariances; the results carry redundancy numbers and reliability.
    With ``gps_imu_errors.estimate`` the sigma and correlation time of the
    GPS and IMU errors are estimated first, by plain least squares of the
    block alone (:func:`ads40tri.quality.markov_fit.fit`), and the block is
    adjusted with them (``results.gps_imu_fit``).

    Parameters
    ----------
    block : str, pathlib.Path, Block or Problem
        The block, or the problem :func:`prepare` made of it.
    settings : AdjustmentSettings, optional
        LM and covariance settings (default: the block's).
    extra_factors : gtsam.NonlinearFactorGraph, optional
        Factors of the user's own on the model's variables (keys from
        :mod:`ads40tri.model.keys`) and on variables of their own; GTSAM
        linearizes them (a robust noise model is reweighted), and they take
        part in blunder detection, variance components and covariances.
    progress : callable, optional
        ``progress(iteration, cost, lam)`` after each LM step.
    quality : QualitySettings, optional
        Blunder detection and variance components (default: the block's).
    stage : callable, optional
        ``stage(message)`` after each stage of blunder detection and VCE.
    weights : ObservationWeights, optional
        Weights of one's own (0 drops an observation), e.g. from an
        interactive inspection; blunder detection is then not run.
    extra_values : gtsam.Values, optional
        Initial values of the variables of the user's own in
        ``extra_factors``: every key they use outside the key alphabet (any
        GTSAM type). The results hold them adjusted (``results.values()``)
        with their covariances.

    Raises
    ------
    InputError
        For an added factor on a key of the alphabet that is no variable of
        the model, a user variable without an initial value or with a key of
        the alphabet.
    """
    problem = block if isinstance(block, Problem) else prepare(block)
    settings = settings or problem.block.settings.adjustment
    quality = quality or problem.block.settings.quality
    fitted = None
    if problem.block.settings.gps_imu_errors.estimate:  # sigma and tau first, from a plain adjustment
        from ads40tri.quality.markov_fit import fit

        fitted = fit(problem, settings, stage)
        problem = build_problem(fitted.apply(problem.block))
    added = added_factors(problem, extra_factors, extra_values)  # checked once, before any work
    run = components = None
    if quality.blunder_detection and weights is None:
        solution, run = detect_blunders(problem, quality, settings, stage, added)
    else:
        solution = solve(problem, settings, added, progress, weights=weights)
    known = run.quality if run is not None else None  # quality at the final solution, if detection made it
    if quality.variance_components:
        from ads40tri.quality import variance_components as vce

        solution, components = vce.estimate(problem, solution, quality, settings, stage, added)
        known = None
    cov = None
    if settings.compute_covariances:
        if stage is not None:
            stage(f"covariances of {problem.block.n_points} points and {problem.n_fixes} fixes ...")
        reuse = known is not None and (added is None or not added.columns.joined.size)  # the same system
        cov = covariances(problem, solution, settings.scale_covariance_by_sigma0,
                          system=known.system if reuse and known is not None else None)
    return Results(problem, solution, cov, run, components, quality, known_quality=known, gps_imu_fit=fitted)


def factor_graph(block: Block | str | PathLike[str]) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, Problem]:
    """The model as a GTSAM graph with initial values, and the problem (key names).

    ``problem.keymap.name(key)`` names any key; :mod:`ads40tri.model.keys` makes them.
    """
    problem = build_problem(load_block(block))
    return build_graph(problem), state_to_values(problem, problem.initial), problem


def check_results_target(block_folder: str | PathLike[str], results_folder: str | PathLike[str]) -> None:
    """Refuse a results folder that is, or contains, the block folder."""
    b = Path(block_folder).resolve()
    r = Path(results_folder).resolve()
    if r == b or r in b.parents:
        raise InputError("the results folder would replace the block folder; choose another", results_folder)


__all__ = [
    "ModelSwitches",
    "adjust",
    "check",
    "factor_graph",
    "load_block",
    "prepare",
    "simulate_to_folder",
    "with_fix_spacing",
    "with_switches",
]
