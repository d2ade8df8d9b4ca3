"""ads40tri: bundle adjustment of three-line pushbroom imagery on GTSAM.

Units and frames, once for the whole package: lengths in metres, angles in
radians inside and degrees in files, times in seconds from each strip's
epoch. The world frame is a right-handed local Cartesian frame (east, north,
up); the sensor frame has x along the flight, y to the left, z up, and the
lens looks down -z. A fix is ``world_T_sensor``. File angles are omega, phi,
kappa of ``Rx(omega) Ry(phi) Rz(kappa)``.

Typical use::

    import ads40tri
    block, truth = ads40tri.simulate(ads40tri.preset("demo", seed=1))
    results = ads40tri.adjust(block)
    print(results.summary()["sigma0"])

The package is laid out by stage: :mod:`ads40tri.io` (files) ->
:mod:`ads40tri.model` (block, camera, trajectories, sensor model, keys) ->
:mod:`ads40tri.solve` (linearization, LM, covariances) ->
:mod:`ads40tri.quality` (blunders, reliability, variance components) ->
:mod:`ads40tri.report` (results, report, plots); :mod:`ads40tri.simulation`
and :mod:`ads40tri.studies` stand beside them. The names below are the
public API; each is imported when first used, so that ``import ads40tri``
and the command line's help stay fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS = {
    # stages
    "adjust": "ads40tri.api",
    "factor_graph": "ads40tri.api",
    "load_block": "ads40tri.api",
    "prepare": "ads40tri.api",
    "simulate_to_folder": "ads40tri.api",
    "with_fix_spacing": "ads40tri.api",
    "with_switches": "ads40tri.api",
    # files
    "read_block": "ads40tri.io.block_files",
    "write_block": "ads40tri.io.block_files",
    "write_report": "ads40tri.report.document",
    "read_dimap": "ads40tri.io.dimap",
    "dimap_block": "ads40tri.io.dimap_block",
    "import_dimap": "ads40tri.io.dimap_block",
    "read_csm_isd": "ads40tri.io.csm_isd",
    "read_isis_network": "ads40tri.io.isis_network",
    "import_csm": "ads40tri.io.csm_block",
    "import_isis": "ads40tri.io.isis_block",
    "export_isd": "ads40tri.report.exports",
    "export_isis_csv": "ads40tri.report.exports",
    "read_isis_lidar": "ads40tri.io.isis_lidar",
    "TrajectoryInterpolation": "ads40tri.settings",
    # the block and its settings
    "Block": "ads40tri.model.block",
    "SensorModel": "ads40tri.model.sensor_model",
    "Dem": "ads40tri.model.sensor_model",
    "AdjustmentSettings": "ads40tri.settings",
    "BlockSettings": "ads40tri.settings",
    "FixSpacing": "ads40tri.settings",
    "GpsImuErrors": "ads40tri.settings",
    "ModelSwitches": "ads40tri.settings",
    "QualitySettings": "ads40tri.settings",
    "StochasticModel": "ads40tri.settings",
    "ObservationWeights": "ads40tri.solve.weights",
    # what an adjustment gives back
    "Problem": "ads40tri.solve.problem",
    "State": "ads40tri.solve.problem",
    "Solution": "ads40tri.solve.lm",
    "Covariances": "ads40tri.solve.covariances",
    "Results": "ads40tri.report.results",
    "BlunderRun": "ads40tri.quality.blunders",
    "Quality": "ads40tri.quality.reliability",
    "VarianceComponents": "ads40tri.quality.variance_components",
    "CalibrationDeterminability": "ads40tri.quality.determinability",
    "Inspector": "ads40tri.report.inspector",
    # simulation
    "SimulationSettings": "ads40tri.simulation.settings",
    "preset": "ads40tri.simulation.settings",
    "simulate": "ads40tri.simulation.simulate",
    "Truth": "ads40tri.simulation.truth",
    "evaluate_results": "ads40tri.simulation.truth",
    # errors
    "Ads40Error": "ads40tri.errors",
    "ConvergenceError": "ads40tri.errors",
    "InputError": "ads40tri.errors",
    "ResultsExistError": "ads40tri.errors",
    "SettingsError": "ads40tri.errors",
    "SingularDesignError": "ads40tri.errors",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    """Import a public name's module when the name is first used (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ads40tri' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:  # the same names, for type checkers and editors
    from ads40tri.api import adjust, factor_graph, load_block, prepare, simulate_to_folder, with_fix_spacing, with_switches
    from ads40tri.errors import Ads40Error, ConvergenceError, InputError, ResultsExistError, SettingsError, SingularDesignError
    from ads40tri.io.block_files import read_block, write_block
    from ads40tri.io.csm_block import import_csm
    from ads40tri.io.csm_isd import read_csm_isd
    from ads40tri.io.dimap import read_dimap
    from ads40tri.io.dimap_block import dimap_block, import_dimap
    from ads40tri.io.isis_block import import_isis
    from ads40tri.io.isis_lidar import read_isis_lidar
    from ads40tri.io.isis_network import read_isis_network
    from ads40tri.model.block import Block
    from ads40tri.model.sensor_model import Dem, SensorModel
    from ads40tri.quality.blunders import BlunderRun
    from ads40tri.quality.determinability import CalibrationDeterminability
    from ads40tri.quality.reliability import Quality
    from ads40tri.quality.variance_components import VarianceComponents
    from ads40tri.report.document import write_report
    from ads40tri.report.exports import export_isd, export_isis_csv
    from ads40tri.report.inspector import Inspector
    from ads40tri.report.results import Results
    from ads40tri.settings import (
        AdjustmentSettings,
        BlockSettings,
        FixSpacing,
        GpsImuErrors,
        ModelSwitches,
        QualitySettings,
        StochasticModel,
        TrajectoryInterpolation,
    )
    from ads40tri.simulation.settings import SimulationSettings, preset
    from ads40tri.simulation.simulate import simulate
    from ads40tri.simulation.truth import Truth, evaluate_results
    from ads40tri.solve.covariances import Covariances
    from ads40tri.solve.lm import Solution
    from ads40tri.solve.problem import Problem, State
    from ads40tri.solve.weights import ObservationWeights
