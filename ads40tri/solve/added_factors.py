"""Factors and variables of the user's own, in the columns of the points' Schur complement.

A ``gtsam.NonlinearFactorGraph`` added to the adjustment (``extra_factors``)
may use the model's variables (the keys of :mod:`ads40tri.model.keys`) and
variables of the user's own: any key outside the key alphabet, with its
initial value in ``extra_values`` (a ``gtsam.Values``; ``Point3``, ``Pose3``,
``Rot3``, vectors, any GTSAM type). At every step GTSAM linearizes the
factors (a robust noise model is reweighted by GTSAM, as its own optimizers
do) and hands back their whitened Jacobian in one call
(``GaussianFactorGraph.sparseJacobian_``); the user's variables move on their
manifolds by ``gtsam.Values.retract``.

The columns (:class:`ExtendedColumns`) are those of the model's Schur
complement, extended: every point is eliminated by its own 3x3 block unless
an added factor ties it to another point (a *joined* point). A factor on one
point and any fixes, calibration or user variables only adds to that
point's block and to its coupling with the reduced system, so the points
stay eliminated one by one; the reduced system grows by the user's variables
and the joined points. :mod:`ads40tri.solve._reduced_engine` forms those
normal equations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np
import scipy.sparse as sp

from ads40tri.errors import InputError
from ads40tri.model import keys as K
from ads40tri.solve.factor_graph import state_to_values
from ads40tri.solve.layout import Layout
from ads40tri.solve.problem import Problem, State


@dataclass(frozen=True)
class ExtendedColumns:
    """Where each variable sits in the stacked vector of the points' Schur complement with added factors.

    First the points, 3 columns each (all of them; those of a joined point
    are unused), then the reduced columns: the model's (``Layout.reduced_keys``:
    fixes and calibration, ``F`` columns), the user's variables (``U``) and
    the joined points (3 each).
    """

    layout: Layout
    user_keys: tuple[int, ...] = ()
    user_dims: tuple[int, ...] = ()
    joined: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (J,) ascending indices of the joined points

    @property
    def n_model(self) -> int:
        """Reduced columns of the model (fixes and calibration)."""
        return self.layout.size - self.layout.fix_offset

    @property
    def n_user(self) -> int:
        return int(sum(self.user_dims))

    @property
    def n_reduced(self) -> int:
        """All reduced columns: the model's, the user's variables', the joined points'."""
        return self.n_model + self.n_user + 3 * self.joined.size

    @property
    def size(self) -> int:
        return self.layout.fix_offset + self.n_reduced

    def user_start(self, key: int) -> int:
        """Reduced column of the first component of a user variable."""
        i = self.user_keys.index(key)
        return self.n_model + int(sum(self.user_dims[:i]))

    def joined_start(self, point: int) -> int:
        """Reduced column of the first coordinate of a joined point."""
        return self.n_model + self.n_user + 3 * int(np.searchsorted(self.joined, point))

    def starts(self, keys: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Column of the first component of each key in the stacked vector, and its dimension.

        Raises
        ------
        InputError
            For a key that is no variable of the adjustment.
        """
        lay = self.layout
        base = K.point_key(0)
        reduced = dict(zip(lay.reduced_keys(), np.cumsum([0] + lay.reduced_dims()[:-1]).tolist()))
        red_dims = dict(zip(lay.reduced_keys(), lay.reduced_dims()))
        joined = set(self.joined.tolist())
        start, dim = np.empty(len(keys), np.int64), np.empty(len(keys), np.int64)
        for n, key in enumerate(keys):
            if 0 <= key - base < lay.n_points:
                i = key - base
                start[n], dim[n] = (lay.fix_offset + self.joined_start(i) if i in joined else 3 * i), 3
            elif key in reduced:
                start[n], dim[n] = lay.fix_offset + reduced[key], red_dims[key]
            elif key in self.user_keys:
                start[n], dim[n] = lay.fix_offset + self.user_start(key), self.user_dims[self.user_keys.index(key)]
            else:
                raise InputError(f"{K.label(key)} is not a variable of this adjustment")
        return start, dim

    def to_layout(self, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A stacked step split into the model's (in :class:`Layout` order) and the user variables' (U,)."""
        fo, f, u = self.layout.fix_offset, self.n_model, self.n_user
        dx_p = dx[:fo].reshape(-1, 3).copy()
        if self.joined.size:
            dx_p[self.joined] = dx[fo + f + u :].reshape(-1, 3)
        return np.concatenate([dx_p.ravel(), dx[fo : fo + f]]), dx[fo + f : fo + f + u]


class AddedFactors:
    """The user's factors and variables, checked against the model once.

    Parameters
    ----------
    problem : Problem
        The problem the factors are added to.
    graph : gtsam.NonlinearFactorGraph
        The factors (keys of the model or of the user's variables).
    values : gtsam.Values, optional
        Initial values of the user's variables: every key the factors use
        that is not a variable of the model, and only those.

    Raises
    ------
    InputError
        For a key of the model's alphabet that is not a variable of this
        model (or that ``values`` gives as a user variable), a key without
        an initial value, and a user variable no factor uses.
    """

    def __init__(self, problem: Problem, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values | None = None) -> None:
        layout = Layout.of(problem)
        self.graph = graph
        self.initial = gtsam.Values(values) if values is not None else gtsam.Values()
        user = [int(k) for k in self.initial.keys()]  # noqa: SIM118 (gtsam.Values is no dict)
        base, n_p = K.point_key(0), layout.n_points
        used, joined = _scan(graph, base, n_p)
        _check_keys(problem, layout, used, user, self.initial)
        dims = self.initial.dims()
        self.columns = ExtendedColumns(layout, tuple(user), tuple(int(dims[k]) for k in user),
                                       np.array(sorted(joined), dtype=np.int64))
        self.model_keys = sorted(used - set(user))
        model_points = np.array([k for k in self.model_keys if 0 <= k - base < n_p], dtype=np.int64)
        self._point_keys, self._points = model_points.tolist(), (model_points - base).tolist()
        self._other_keys = [k for k in self.model_keys if not 0 <= k - base < n_p]  # fixes and calibration
        self._last: tuple[State, gtsam.Values] | None = None  # the values of the last state asked for
        self.sorted_keys = sorted(used)
        starts, dim = self.columns.starts(self.sorted_keys)
        self._colmap = np.concatenate([s + np.arange(d) for s, d in zip(starts, dim)]) if used else np.zeros(0, int)
        self.n_rows = int(sum(graph.at(i).dim() for i in range(graph.size()) if graph.at(i) is not None))
        self.plan_cache: list[Any] = []  # the chunk plan of the last pairs (ads40tri.solve._reduced_engine)

    @property
    def user_keys(self) -> tuple[int, ...]:
        return self.columns.user_keys

    def values(self, problem: Problem, state: State) -> gtsam.Values:
        """The values the factors use at ``state``: its model variables they touch and the user's variables.

        Kept for the last state asked for (its error and its linearization use the same values).
        """
        if self._last is not None and self._last[0] is state:
            return self._last[1]
        values = state_to_values(problem, state, self._other_keys)
        points = state.points_m
        for key, i in zip(self._point_keys, self._points):
            values.insertPoint3(key, points[i])
        values.insert(self.user_values(state))
        self._last = (state, values)
        return values

    def user_values(self, state: State) -> gtsam.Values:
        """The user's variables at ``state`` (their initial values if it has none)."""
        return state.user if state.user is not None else self.initial

    def error(self, problem: Problem, state: State) -> float:
        """GTSAM's error of the added factors at ``state`` (half the squared whitened norm, or the robust loss)."""
        return float(self.graph.error(self.values(problem, state)))

    def linearize(self, problem: Problem, state: State) -> tuple[sp.csr_matrix, np.ndarray]:
        """Whitened Jacobian (rows, :attr:`ExtendedColumns.size`) and whitened residuals of the factors at ``state``.

        GTSAM linearizes (robust noise models reweighted); ``J dx + r`` is
        the factors' whitened error to first order.
        """
        gfg = self.graph.linearize(self.values(problem, state))
        i, j, s = gfg.sparseJacobian_()
        rows, cols = i.astype(np.int64) - 1, j.astype(np.int64) - 1
        n_rows = int(rows.max()) + 1 if rows.size else 0
        is_b = cols == self._colmap.size  # the last column is the right-hand side b = -r
        r = np.zeros(n_rows)
        np.add.at(r, rows[is_b], -s[is_b])
        a = ~is_b
        jac = sp.csr_matrix((s[a], (rows[a], self._colmap[cols[a]])), shape=(n_rows, self.columns.size))
        return jac, r

    def retract(self, state: State, dx_user: np.ndarray) -> gtsam.Values:
        """The user's variables moved by their step (stacked in column order), on their manifolds."""
        delta = gtsam.VectorValues()
        start = 0
        for key, dim in zip(self.columns.user_keys, self.columns.user_dims):
            delta.insert(key, np.asarray(dx_user[start : start + dim], float))
            start += dim
        return self.user_values(state).retract(delta)


def _scan(graph: gtsam.NonlinearFactorGraph, base: int, n_points: int) -> tuple[set[int], set[int]]:
    """The keys the factors use, and the points that share a factor with another point (point ``i``: key ``base + i``)."""
    used: set[int] = set()
    joined: set[int] = set()
    for i in range(graph.size()):
        factor = graph.at(i)
        if factor is None:
            continue
        keys = [int(k) for k in factor.keys()]  # noqa: SIM118 (a factor is no dict)
        used.update(keys)
        points = {k - base for k in keys if 0 <= k - base < n_points}
        if len(points) > 1:
            joined.update(points)
    return used, joined


def _check_keys(problem: Problem, layout: Layout, used: set[int], user: list[int], initial: gtsam.Values) -> None:
    """Refuse user keys of the alphabet, model keys that are no variable, keys without a value, unused values."""
    clash = [k for k in user if K.in_alphabet(k)]
    if clash:
        letter = chr(gtsam.Symbol(clash[0]).chr())
        raise InputError(f"extra_values: {K.label(clash[0])} clashes with the model's key alphabet (letter "
                         f"{letter!r} is the {problem.keymap.kind(clash[0])}); give your variable a letter "
                         f"outside {', '.join(K.ALPHABET)}")
    model = set(layout.reduced_keys())
    base, n_p = K.point_key(0), layout.n_points
    for key in sorted(used):
        if 0 <= key - base < n_p or key in model or initial.exists(key):
            continue
        if K.in_alphabet(key):
            raise InputError(f"an added factor uses {problem.keymap.name(key)} ({K.label(key)}), which is not "
                             "a variable of the model")
        raise InputError(f"an added factor uses {K.label(key)}, which has no initial value; give it in "
                         "extra_values (a gtsam.Values)")
    unused = [k for k in user if k not in used]
    if unused:
        raise InputError(f"extra_values: {K.label(unused[0])} is used by no added factor")


VALUE_TYPES = ("Pose3", "Rot3", "Pose2", "Rot2", "Similarity3", "Vector", "Double")  # tried in this order


def describe_value(values: gtsam.Values, key: int) -> dict[str, Any]:
    """A variable's GTSAM type and value as JSON-ready numbers (``rotation`` 3x3, ``translation``, ``value``).

    A type other than those of :data:`VALUE_TYPES` (or a vector, which
    includes ``Point2`` and ``Point3``) is reported as ``unknown``.
    """
    for name in VALUE_TYPES:
        try:
            value = getattr(values, f"at{name}")(key)
        except RuntimeError:
            continue
        if name in ("Pose3", "Similarity3"):
            out: dict[str, Any] = {"rotation": value.rotation().matrix().tolist(),
                                   "translation": np.asarray(value.translation(), float).tolist()}
            if name == "Similarity3":
                out["scale"] = float(value.scale())
        elif name == "Rot3":
            out = {"rotation": value.matrix().tolist()}
        elif name == "Pose2":
            out = {"x": value.x(), "y": value.y(), "theta": value.theta()}
        elif name == "Rot2":
            out = {"theta": value.theta()}
        else:
            out = {"value": np.atleast_1d(np.asarray(value, float)).tolist()}
        return {"type": "Vector" if name == "Double" else name, **out}
    return {"type": "unknown"}


def factor_residuals(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> dict[str, np.ndarray]:
    """Per added factor: its keys, dimension, error, whitened residual (Gaussian part) and robust weight.

    Columns ``factor, keys, dim, error, norm, robust_weight, w_0 .. w_{d-1}``:
    ``error`` is GTSAM's (the robust loss for a robust noise model), ``norm``
    the whitened residual's length and ``w_i`` its components (NaN beyond
    a factor's dimension), ``robust_weight`` the IRLS weight of the noise
    model's robust kernel (1 without one). A factor without a noise model
    has only its error.
    """
    n = graph.size()
    dims = [graph.at(i).dim() if graph.at(i) is not None else 0 for i in range(n)]
    width = max(dims, default=0)
    cols: dict[str, Any] = {"factor": np.arange(n), "keys": np.empty(n, object), "dim": np.array(dims),
                            "error": np.full(n, np.nan), "norm": np.full(n, np.nan), "robust_weight": np.ones(n)}
    wcols = np.full((n, width), np.nan)
    for i in range(n):
        factor: Any = graph.at(i)  # a NoiseModelFactor's methods are not on the base class of the stubs
        if factor is None:
            cols["keys"][i] = ""
            continue
        cols["keys"][i] = " ".join(K.label(k) for k in factor.keys())  # noqa: SIM118 (a factor is no dict)
        cols["error"][i] = factor.error(values)
        if not hasattr(factor, "noiseModel"):
            continue
        model: Any = factor.noiseModel()
        if isinstance(model, gtsam.noiseModel.Robust):
            w = np.asarray(model.noise().whiten(factor.unwhitenedError(values)), dtype=float)
            kernel: Any = model.robust()  # an mEstimator (the stubs give its base class no weight)
            cols["robust_weight"][i] = kernel.weight(float(np.linalg.norm(w)))
        else:
            w = np.asarray(factor.whitenedError(values), dtype=float)
        cols["norm"][i] = float(np.linalg.norm(w))
        wcols[i, : w.size] = w
    for j in range(width):
        cols[f"w_{j}"] = wcols[:, j]
    return cols


def added_factors(problem: Problem, graph: gtsam.NonlinearFactorGraph | None,
                  values: gtsam.Values | None = None) -> AddedFactors | None:
    """:class:`AddedFactors` of a graph, or None for no graph or an empty one (then ``values`` must be empty)."""
    if graph is None or graph.size() == 0:
        if values is not None and values.size():
            raise InputError("extra_values: variables of your own need factors in extra_factors that use them")
        return None
    return AddedFactors(problem, graph, values)


__all__ = ["VALUE_TYPES", "AddedFactors", "ExtendedColumns", "added_factors", "describe_value", "factor_residuals"]
