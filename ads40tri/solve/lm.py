"""Levenberg-Marquardt over the batch-linearized model.

The loop is our own (GTSAM's optimizers would call back into Python for
every factor and copy all values each time): each iteration linearizes the
whole model in one vectorised pass (:mod:`ads40tri.solve.residuals`) and solves the
Marquardt-damped normal equations by the points' Schur complement in numpy
(3x3 point blocks eliminated, the reduced system over fixes and calibration
by Cholesky). Factors a user added, and variables of their own, are
linearized by GTSAM and folded into the same structure: the points stay
eliminated one by one, the user's variables join the reduced system
(:mod:`ads40tri.solve.added_factors`, :mod:`ads40tri.solve._reduced_engine`).
The ``gtsam`` engine solves each step with every factor in GTSAM instead,
for comparison.
The covariances at the solution are :mod:`ads40tri.solve.covariances`.
"""

from __future__ import annotations

import copy
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace

import gtsam
import numpy as np

from ads40tri.errors import ConvergenceError, SettingsError, SingularDesignError
from ads40tri.model import keys as K
from ads40tri.settings import AdjustmentSettings
from ads40tri.solve import _reduced_engine
from ads40tri.solve.added_factors import AddedFactors, ExtendedColumns, added_factors
from ads40tri.solve.elimination import damped_step
from ads40tri.solve.layout import Layout, sparse_jacobian
from ads40tri.solve.normal_equations import NormalEquations, normal_equations, prior_information
from ads40tri.solve.problem import Problem, State
from ads40tri.solve.rank import MAX_DENSE_UNKNOWNS, Determinability, analyse, analyse_normal_equations, unreached_fixes
from ads40tri.solve.residuals import Linearization, evaluate, reweighted
from ads40tri.solve.robust import RobustLoss, reweight, robust_cost
from ads40tri.solve.weights import ObservationWeights

LINEAR_ENGINES = ("auto", "schur", "gtsam")
COST_ROUNDING = 1e-12  # a trial cost this much (relative) above the current one still counts as no worse
LAMBDA_MIN = 1e-10  # damping never drops below this (relative to the Hessian diagonal)


@dataclass
class Iteration:
    """One accepted LM step: cost after it, damping used, tries, seconds."""

    cost: float
    lam: float
    tries: int
    seconds: float


@dataclass
class StartLinearization:
    """A least-squares linearization with Jacobians near the start of an adjustment, reweighted instead of evaluated.

    ``linearization`` was made with ``weights`` at a state that differs from
    the start at most in the coordinates of the points ``moved`` ((P,)
    bool); :func:`solve` evaluates only the rows that changed
    (:func:`ads40tri.solve.residuals.reweighted`) and changes it in place:
    the caller gives it up.
    """

    linearization: Linearization | None  # (None once used)
    weights: ObservationWeights | None
    moved: np.ndarray | None = None


def points_moved(before: State, after: State) -> np.ndarray | None:
    """The points (P,) bool whose coordinates differ between two states, or None if anything else differs.

    Fields other than the points are compared by identity (a state made by
    ``replace(state, points_m=...)`` shares them), so None may also mean
    equal values held in other arrays.
    """
    if any(getattr(before, f.name) is not getattr(after, f.name) for f in fields(State) if f.name != "points_m"):
        return None
    return np.any(before.points_m != after.points_m, axis=1)


@dataclass
class Solution:
    """The outcome of :func:`solve`.

    Attributes
    ----------
    state : State
        Adjusted values of all variables.
    cost : float
        Final GTSAM error (half the sum of squared whitened residuals).
    converged : bool
        True if a tolerance was met before ``max_iterations``.
    iterations : list of Iteration
        Accepted steps.
    n_observations : int
        Number of scalar observations (image coordinates count 2).
    n_unknowns : int
        Number of scalar unknowns.
    determinability : Determinability
        Result of the design analysis.
    """

    state: State
    cost: float
    converged: bool
    iterations: list[Iteration]
    n_observations: int
    n_unknowns: int
    determinability: Determinability
    initial_cost: float = 0.0
    seconds: float = 0.0
    stop_reason: str = ""
    weights: ObservationWeights | None = None  # the static weights used (None: all 1)
    robust: RobustLoss | None = None  # the robust loss used (None: least squares)
    anchored: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # points without rays left
    added: AddedFactors | None = None  # the user's factors and variables the solution includes
    # the weighted least-squares linearization at ``state`` (under a robust loss the one before the reweighting), for
    # the covariances, the observation quality, the determinability, the image residuals and the next adjustment,
    # which would otherwise linearize again
    linearization: Linearization | None = field(default=None, repr=False)

    def solution_linearization(self) -> Linearization | None:
        """The weighted least-squares linearization at ``state`` with Jacobians, if the solver left it (else None).

        None for a solution under a robust loss: its normal equations are
        not those of this linearization.
        """
        lin = self.linearization
        return lin if self.robust is None and lin is not None and lin.image_jp is not None else None

    def take_linearization(self) -> StartLinearization | None:
        """The least-squares linearization at ``state`` (robust or not) for the next adjustment; the solution gives it up."""
        lin, self.linearization = self.linearization, None
        if lin is None or lin.image_jp is None:
            return None
        return StartLinearization(lin, self.weights)

    @property
    def redundancy(self) -> int:
        """Degrees of freedom ``n - u``."""
        return self.n_observations - self.n_unknowns

    @property
    def sigma0(self) -> float:
        """A posteriori standard deviation of unit weight."""
        return float(np.sqrt(2.0 * self.cost / self.redundancy)) if self.redundancy > 0 else float("nan")


def count_observations(lin: Linearization) -> int:
    """Scalar observations in a linearization (factors with a zero weight do not count)."""
    n = 0
    for r, j in ((lin.image_r, lin.image_jp), (lin.gps_r, lin.gps_jfix), (lin.imu_r, lin.imu_jfix)):
        if r is not None:
            active = np.any(j.reshape(j.shape[0], -1) != 0, axis=1) if j is not None else np.ones(r.shape[0], bool)
            n += int(active.sum()) * r.shape[1]
    for r in lin.prior_residuals():
        n += r.size
    if lin.ctrl_w is not None:
        n += int(np.count_nonzero(lin.ctrl_w))
    return n


def anchored_points(problem: Problem, weights: ObservationWeights | None) -> np.ndarray:
    """Points left with fewer than two active rays and no active full control (all their rays excluded)."""
    if weights is None:
        return np.zeros(0, dtype=np.int64)
    obs = problem.block.observations
    rays = np.bincount(obs.point, weights=(weights.image > 0).astype(float), minlength=problem.block.n_points)
    ctrl = problem.block.control
    held = np.zeros(problem.block.n_points, bool)
    held[ctrl.point[(ctrl.kind == "full") & weights.control_whole()]] = True
    return np.nonzero((rays < 2) & ~held)[0]


def check_design(problem: Problem, lin: Linearization, layout: Layout, state: State,
                 anchored: np.ndarray | None = None, system: NormalEquations | None = None) -> Determinability:
    """Raise :class:`SingularDesignError` if the design is not determinable.

    ``system``, the normal equations of ``lin`` if already formed, makes the
    analysis work on them instead of a sparse Jacobian.
    """
    sw = problem.switches
    names = problem.keymap
    if not (sw.use_gps or sw.use_imu):
        lost = unreached_fixes(problem)
        if lost:
            free = [names.name(K.fix_key(i)) for i in lost]
            raise SingularDesignError(
                f"singular design: {', '.join(free)} {'is' if len(free) == 1 else 'are'} reached by no "
                "image observation and GPS/IMU is off; observe the strip there or use GPS/IMU" + outage_note(problem, free),
                free,
            )
    if layout.size - layout.fix_offset > MAX_DENSE_UNKNOWNS:
        return Determinability(analysed=False)
    prior = prior_information(lin, layout)
    if system is not None:
        result = analyse_normal_equations(system, layout, names, state, prior)
    else:
        result = analyse(sparse_jacobian(problem, lin, layout, anchored)[0], layout, names, state, prior)
    if result.singular:
        raise SingularDesignError(result.message() + outage_note(problem, result.free_variables),
                                  result.datum_directions + result.free_variables, result)
    return result


def outage_note(problem: Problem, free: list[str]) -> str:
    """What a GPS outage has to do with undetermined variables ``free`` (their names): "" when nothing."""
    outage = problem.gps_outage()
    if not np.any(outage):
        return ""
    names = {problem.keymap.name(K.fix_key(int(i))) for i in np.nonzero(outage)[0]}
    hit = [n for n in free if n in names]
    if not hit:
        return ""
    return (f"; {len(hit)} of these fixes lie in a GPS outage (no GPS observation there), so only image rays "
            "hold their positions: measure tie points in the outage's span, or bridge the outage in the GPS/IMU "
            "processing")


class _Solver:
    """Linear solves of the (damped) model plus user factors."""

    def __init__(self, problem: Problem, layout: Layout, extra: gtsam.NonlinearFactorGraph | AddedFactors | None,
                 weights: ObservationWeights | None = None, robust: RobustLoss | None = None,
                 engine: str = "auto", extra_values: gtsam.Values | None = None) -> None:
        self.problem = problem
        self.layout = layout
        if engine not in LINEAR_ENGINES:
            raise SettingsError(f"linear engine {engine!r} is unknown; valid: {', '.join(LINEAR_ENGINES)}")
        self.engine = "schur" if engine == "auto" else engine
        self.robust = robust
        self.anchored = anchored_points(problem, weights)
        if self.anchored.size and weights is not None:  # (points are anchored only by weights that exclude rays)
            # a point left with one ray cannot be determined: drop that ray and its control
            weights = weights.without(image=np.isin(problem.block.observations.point, self.anchored),
                                      control=np.isin(problem.block.control.point, self.anchored))
        self.weights = weights
        self.added = extra if isinstance(extra, AddedFactors) else added_factors(problem, extra, extra_values)
        self.columns = self.added.columns if self.added is not None else ExtendedColumns(layout)
        self.last_failure = ""
        self.plain: Linearization | None = None  # under a robust loss: the last least-squares linearization

    def extra_rows(self) -> int:
        """Scalar observations of the added factors."""
        return 0 if self.added is None else self.added.n_rows

    def linearize(self, state: State, jacobians: bool = True) -> Linearization:
        """The weighted (and, with Jacobians, robustly reweighted) linearization.

        Under a robust loss the least-squares one, before the reweighting,
        stays in :attr:`plain` (the last one only: the last call is at the
        solution), beside the reweighted one while the next normal equations
        are formed: one linearization more at a robust adjustment's peak
        (about 250 MB at 10^6 observations), which the least-squares
        adjustment that follows starts from instead of linearizing again.
        """
        self.plain = None  # (not kept while the next one is evaluated)
        plain = evaluate(self.problem, state, jacobians, self.weights)
        if self.robust is not None:
            self.plain = plain
        return self.robustified(plain, jacobians)

    def robustified(self, lin: Linearization, jacobians: bool = True) -> Linearization:
        """``lin``, the weighted least-squares linearization, with the robust cost and reweighted (with Jacobians).

        The reweighting makes new arrays: ``lin`` itself stays the least-squares one.
        """
        if self.robust is None:
            lin.robust_cost = None
            return lin
        out = copy.copy(lin)
        out.robust_cost = robust_cost(out, self.robust)
        if jacobians:
            reweight(out, self.robust)
        return out

    def cost(self, lin: Linearization, state: State) -> float:
        """The cost of a linearization at ``state``, the added factors' error included."""
        total = lin.cost() if lin.robust_cost is None else lin.robust_cost
        if self.added is not None:
            total += self.added.error(self.problem, state)
        return total

    def linear_system(self, lin: Linearization, state: State, model: NormalEquations | None = None) -> NormalEquations:
        """Normal equations of the model (``model``, if formed already), the added factors folded in.

        See :mod:`ads40tri.solve._reduced_engine`.
        """
        ne = model if model is not None else normal_equations(self.problem, lin, self.layout, self.anchored)
        if self.added is None:
            return ne
        return _reduced_engine.with_added_factors(self.problem, ne, self.added, state)

    def step(self, system: NormalEquations, diag: np.ndarray, lam: float, lin: Linearization | None,
             state: State) -> np.ndarray | None:
        """The damped step over :attr:`columns`, or None where the system is indeterminate.

        ``lin``, the linearization of ``system``, is needed by the ``gtsam`` engine only.
        """
        if self.engine == "gtsam":
            assert lin is not None, "the gtsam engine steps from the linearization"
            try:
                return _reduced_engine.whole_graph_step(self.problem, lin, self.layout, self.anchored, self.added,
                                                        state, self.columns, diag, lam)
            except RuntimeError as exc:
                self.last_failure = indeterminate_variable(exc, self.problem)
                return None
        dx = damped_step(system, diag, lam, self.layout.n_points)
        if dx is None:
            self.last_failure = "the reduced normal equations (fixes and calibration" + (
                ", the variables of your own)" if self.columns.n_user else ")")
        return dx

    def advance(self, state: State, dx: np.ndarray) -> State:
        """``state`` moved by a step over :attr:`columns` (the user's variables by GTSAM's retract)."""
        layout = self.layout
        dx_model, dx_user = self.columns.to_layout(dx)
        fix, pts, mis, lever = layout.split(dx_model)
        trial = state.retract(fix, pts, mis, lever, layout.extra_tangent(dx_model), layout.extra)
        if self.added is not None:
            trial = replace(trial, user=self.added.retract(state, dx_user))
        return trial


def indeterminate_variable(exc: RuntimeError, problem: Problem) -> str:
    """The variable named by GTSAM's indeterminate-system error, in the project's terms."""
    match = re.search(r"near variable\s+(\d+)", str(exc))
    if match is None:
        raise exc
    return problem.keymap.name(int(match.group(1)))


def solve(
    problem: Problem,
    settings: AdjustmentSettings | None = None,
    extra_factors: gtsam.NonlinearFactorGraph | AddedFactors | None = None,
    progress: Callable[[int, float, float], object] | None = None,
    weights: ObservationWeights | None = None,
    robust: RobustLoss | None = None,
    start: State | None = None,
    check: bool = True,
    engine: str = "auto",
    extra_values: gtsam.Values | None = None,
    start_linearization: StartLinearization | None = None,
) -> Solution:
    """Adjust the block by Levenberg-Marquardt from ``problem.initial``.

    Parameters
    ----------
    problem : Problem
        The block's arrays (see :func:`ads40tri.solve.problem.build_problem`).
    settings : AdjustmentSettings, optional
        Iterations, tolerances and damping; default: the block's.
    extra_factors : gtsam.NonlinearFactorGraph or AddedFactors, optional
        Factors of the user's own on the model's variables and on variables
        of their own (:mod:`ads40tri.solve.added_factors`).
    progress : callable, optional
        Called as ``progress(iteration, cost, lam)`` after each accepted step.
    weights : ObservationWeights, optional
        Multipliers of the whitened factors (0 excludes an observation).
    robust : RobustLoss, optional
        Robust loss for image, GPS, IMU and control factors (IRLS).
    start : State, optional
        Initial values (default ``problem.initial``).
    check : bool
        Run the design analysis before the first step.
    engine : str
        Linear solver of each step: ``"schur"`` (points eliminated in numpy,
        the added factors folded in, the reduced system by Cholesky; also
        ``"auto"``) or ``"gtsam"`` (every whitened factor in one
        ``gtsam.GaussianFactorGraph``, multifrontal; slower, for comparison).
    extra_values : gtsam.Values, optional
        Initial values of the user's variables in ``extra_factors`` (keys
        outside the key alphabet); the solution's ``state.user`` holds them
        adjusted.
    start_linearization : StartLinearization, optional
        The least-squares linearization of an adjustment that ended at (or
        next to) ``start`` (:meth:`Solution.take_linearization`): only the
        rows whose weight or point changed are evaluated at the start, the
        same numbers as a whole linearization. Changed in place.

    Raises
    ------
    SingularDesignError
        If the design is not determinable (explained in the message).
    ConvergenceError
        If no step can reduce the cost even with the largest damping.
    """
    settings = settings or problem.block.settings.adjustment
    started = time.perf_counter()
    layout = Layout.of(problem)
    solver = _Solver(problem, layout, extra_factors, weights, robust, engine, extra_values)
    state = problem.initial if start is None else start
    if solver.added is not None and (state.user is None or state.user.size() != solver.added.initial.size()):
        state = replace(state, user=solver.added.initial)
    given = None if start_linearization is None else start_linearization.linearization
    if start_linearization is not None and given is not None:  # (the check's least-squares linearization too)
        start_linearization.linearization = None
        plain = reweighted(problem, state, given, start_linearization.weights, solver.weights,
                           start_linearization.moved, in_place=True)
    else:
        plain = evaluate(problem, state, True, solver.weights)
    del given
    solver.plain = plain if robust is not None else None
    lin = solver.robustified(plain)
    determinability = Determinability(analysed=False)
    first_system = None  # normal equations at the start, shared by the check and the first step
    if check:  # on the least-squares weights: a robust loss may silence factors at the start
        if solver.engine == "schur":
            first_system = normal_equations(problem, plain, layout, solver.anchored)
        determinability = check_design(problem, plain, layout, state, solver.anchored, first_system)
        if robust is not None:
            first_system = None
    del plain
    cost = initial_cost = solver.cost(lin, state)
    lam = settings.lambda_initial
    history: list[Iteration] = []
    converged, reason = False, "iteration limit"
    for it in range(settings.max_iterations):
        t0 = time.perf_counter()
        system = solver.linear_system(lin, state, first_system)
        first_system = None  # (the start's normal equations are not kept past the first step)
        diag = np.concatenate([np.einsum("nii->ni", system.hpp).ravel(), np.diag(system.hff)])
        step_lin = lin if solver.engine == "gtsam" else None  # the Schur engine's steps need the system only
        del lin  # (its Jacobians are in the system now; the accepted trial replaces it)
        tries = 0
        while True:
            tries += 1
            dx = solver.step(system, diag, lam, step_lin, state)
            if dx is not None:
                trial = solver.advance(state, dx)
                # the first trial with Jacobians at once (most are accepted, and the next step needs them);
                # after a rejection the damping is larger and a trial more likely to fail: residuals first
                trial_lin = solver.linearize(trial, jacobians=tries == 1)
                trial_cost = solver.cost(trial_lin, trial)
                if np.isfinite(trial_cost) and trial_cost <= cost * (1.0 + COST_ROUNDING) + COST_ROUNDING:
                    break
            lam *= settings.lambda_factor
            if lam > settings.lambda_max:
                if solver.last_failure:
                    raise SingularDesignError(
                        f"singular design: the normal equations are indeterminate near {solver.last_failure}",
                        [solver.last_failure],
                    )
                raise ConvergenceError(
                    f"no step reduces the cost (cost {cost:.6g}, damping {lam:.3g}); check the input"
                )
        del system, step_lin  # (not kept while the next system is formed)
        decrease = cost - trial_cost
        step_size = float(np.max(np.abs(dx * np.sqrt(diag)))) if dx.size else 0.0
        if tries == 1:
            lin = trial_lin
        else:  # the accepted trial was evaluated without Jacobians
            del trial_lin
            lin = solver.linearize(trial)
        state, cost = trial, trial_cost
        lam = max(lam / settings.lambda_factor, LAMBDA_MIN)
        history.append(Iteration(cost, lam, tries, time.perf_counter() - t0))
        if progress is not None:
            progress(it + 1, cost, lam)
        if decrease <= settings.relative_tolerance * cost or decrease <= settings.absolute_tolerance:
            converged, reason = True, "cost decrease below tolerance"
            break
        if step_size <= settings.step_tolerance:
            converged, reason = True, "step below tolerance"
            break
    return Solution(
        state=state, cost=cost, converged=converged, iterations=history,
        n_observations=count_observations(lin) + solver.extra_rows(),
        n_unknowns=layout.size - 3 * solver.anchored.size + solver.columns.n_user,
        determinability=determinability,
        initial_cost=initial_cost, seconds=time.perf_counter() - started, stop_reason=reason,
        weights=solver.weights, robust=robust, anchored=solver.anchored, added=solver.added,
        linearization=lin if robust is None else solver.plain,
    )


__all__ = [
    "COST_ROUNDING",
    "LAMBDA_MIN",
    "LINEAR_ENGINES",
    "Iteration",
    "Solution",
    "StartLinearization",
    "anchored_points",
    "check_design",
    "count_observations",
    "indeterminate_variable",
    "outage_note",
    "points_moved",
    "solve",
]
