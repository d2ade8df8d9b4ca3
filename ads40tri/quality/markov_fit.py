"""The sigma and correlation time of the Gauss-Markov GPS/IMU errors estimated from the block.

With ``gps_imu_errors: {model: gauss-markov, estimate: true}``
(:class:`ads40tri.settings.GpsImuErrors`) the steady-state sigma of each
group (GPS antenna position, IMU attitude: one factor on the stochastic
model's three sigmas of the group) and its correlation time (one per group,
all three axes alike) are the maximum of the restricted (REML) likelihood of
the adjustment::

    -2 log L_R = sum z^2 + log det C(sigma, tau) + log det(J^T J)  (+ const)

``z`` the whitened rows at the solution of the block adjusted with those
parameters, ``C`` the covariance of the GPS and IMU observations of the
Gauss-Markov model (per fix and axis ``sigma^2 (1 - phi^2)``) and ``J^T J``
the normal matrix (points and reduced system). The log-determinants matter:
the cost alone falls without bound as the sigmas grow. The restricted form
accounts for the variables the adjustment estimates, so that residuals made
small by the adjustment do not pass for small errors.

The four parameters are searched in logarithms (Nelder-Mead, each
evaluation an adjustment started from the previous one); their precision is
the inverse curvature of ``-2 log L_R`` at the maximum (covariance ``2
H^-1``). A correlation time at the lower end of the search is reported as
such: the errors are independent from fix to fix (the white model).

Then each group's ``tau -> 0`` is tested by the restricted likelihood ratio
(:mod:`ads40tri.quality.markov_select`: the boundary mixture of chi2(0) and
chi2(1), a backward elimination over the groups): the search here is run
again with one group white (tau 0, its sigma factor and the rest re-fitted,
started from the correlated estimate) and, if a group is dropped, with both
white. The result is the selected model, its precision from the curvature
of that model; a group selected white has tau 0 and no precision of tau.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize

from ads40tri.errors import SettingsError, SingularDesignError
from ads40tri.model.block import Block
from ads40tri.quality.markov_select import TauTest, backward_elimination, critical_value
from ads40tri.settings import AdjustmentSettings, GpsImuErrors
from ads40tri.solve.gauss_markov import coefficients, gps_restarts
from ads40tri.solve.layout import Layout
from ads40tri.solve.lm import Solution, solve
from ads40tri.solve.normal_equations import inverse_point_blocks, normal_equations, reduced_matrix
from ads40tri.solve.problem import Problem, State, build_problem
from ads40tri.solve.residuals import evaluate

GROUPS = ("gps", "imu")
LOG_STEP = 0.1  # step of the curvature's central differences, in natural log units of sigma and tau


def restricted_likelihood(problem: Problem, sol: Solution) -> float:
    """``-2 log`` of the restricted likelihood at ``sol`` up to a constant that depends on nothing estimated here.

    ``2 cost + log det C + log det H``: ``C`` the GPS/IMU covariance of the
    block's stochastic model and GPS/IMU error model (sigmas in metres and
    radians), ``H = J^T J`` the normal matrix at the solution.
    """
    block = problem.block
    errs, sw = block.settings.gps_imu_errors, block.settings.switches
    logdet_c = 0.0
    active = ~problem.gps_outage()  # a fix in a GPS outage has no GPS row
    every = np.ones(problem.n_fixes, bool)
    correlated_gps = active & ~gps_restarts(problem)  # the first fix after an outage has its white row
    for used, sigma, tau, rows, innovations in (
            (sw.use_gps, problem.gps_sigma_m(), errs.gps_tau_s, active, correlated_gps),
            (sw.use_imu, np.radians(problem.imu_sigma_deg()), errs.imu_tau_s, every, every)):
        if not used:
            continue
        logdet_c += 2.0 * float(np.sum(np.log(sigma[rows])))
        if errs.correlated:
            phi, _ = coefficients(problem, tau)
            logdet_c += float(np.sum(np.log1p(-phi[innovations] ** 2)))
    return 2.0 * sol.cost + logdet_c + log_det_normal_matrix(problem, sol)


def log_det_normal_matrix(problem: Problem, sol: Solution) -> float:
    """``log det(J^T J)`` at ``sol``: the points' 3x3 blocks and the Cholesky factor of the reduced matrix.

    ``det H = det H_pp det S`` (``S`` the points' Schur complement); the factor of ``S`` gives its
    determinant without the inverse (a third of the cost of inverting, which grows as the cube of the
    number of fixes).

    Raises
    ------
    SingularDesignError
        If a point block or the reduced matrix is not positive definite.
    """
    ne = normal_equations(problem, evaluate(problem, sol.state, True), Layout.of(problem))
    try:
        hpp_inv = inverse_point_blocks(ne.hpp) if ne.hpp.size else ne.hpp
        s = reduced_matrix(ne, hpp_inv)  # (not W = H_pp^-1 H_pf, which the determinant does not need)
        factor = np.linalg.cholesky(s) if s.size else np.ones((0, 0))
    except np.linalg.LinAlgError:
        raise SingularDesignError("singular design: the normal matrix is not positive definite") from None
    return -float(np.sum(np.linalg.slogdet(hpp_inv)[1])) + 2.0 * float(np.sum(np.log(np.diag(factor))))


@dataclass(frozen=True)
class MarkovFit:
    """Estimated steady-state sigmas and correlation times of the GPS and IMU errors, of the selected model.

    Attributes
    ----------
    sigma_factor : dict
        Per group (``gps``, ``imu``): estimated over a priori steady-state sigma.
    sigma_factor_sd : dict
        Its standard deviation (curvature of the likelihood), None if not determined.
    tau_s : dict
        Per group: correlation time, seconds; 0 for a group selected white.
    tau_interval_s : dict
        Per group: 95% interval of the correlation time (from the curvature in log tau), seconds;
        None if not determined or the group is white.
    at_lower_bound : dict
        Per group: its correlation time is at the short end of the search (for a group selected white:
        that of the estimate with both groups correlated).
    minus_2_log_likelihood : float
        ``-2 log L_R`` of the selected model; ``white_minus_2_log_likelihood`` of the white model with the
        a priori sigmas, for comparison.
    evaluations : int
        Adjustments run.
    model : dict
        Per group: ``gauss-markov`` or ``white``, as the test of ``tau -> 0`` selected
        (:mod:`ads40tri.quality.markov_select`); a group not used keeps its settings' model.
    tau_test : dict
        Per group the test that decided it (None for a group not used).
    correlated_estimate : dict
        Per group ``(sigma factor, tau in seconds)`` of the estimate with both groups correlated.
    correlated_minus_2_log_likelihood : float
        ``-2 log L_R`` of that estimate.
    tau_test_size : float
        Size of each test.
    """

    sigma_factor: dict[str, float]
    sigma_factor_sd: dict[str, float | None]
    tau_s: dict[str, float]
    tau_interval_s: dict[str, tuple[float, float] | None]
    at_lower_bound: dict[str, bool]
    a_priori_sigma: dict[str, tuple[float, ...]]
    minus_2_log_likelihood: float
    white_minus_2_log_likelihood: float
    evaluations: int
    model: dict[str, str]
    tau_test: dict[str, TauTest | None]
    correlated_estimate: dict[str, tuple[float, float]]
    correlated_minus_2_log_likelihood: float
    tau_test_size: float

    def sigma(self, group: str) -> tuple[float, ...]:
        """Estimated steady-state sigmas of a group per axis (GPS metres, IMU degrees)."""
        return tuple(v * self.sigma_factor[group] for v in self.a_priori_sigma[group])

    def tau_sd_s(self, group: str) -> float | None:
        """Standard deviation of the correlation time (delta method from log tau), seconds."""
        iv = self.tau_interval_s[group]
        if iv is None:
            return None
        return float(self.tau_s[group] * (np.log(iv[1]) - np.log(iv[0])) / (2 * 1.959964))

    def apply(self, block: Block) -> Block:
        """``block`` with the estimated sigmas in its stochastic model and the selected correlation times (0: white)."""
        return with_parameters(block, self.sigma_factor["gps"], self.tau_s["gps"], self.sigma_factor["imu"],
                               self.tau_s["imu"])

    def as_dict(self) -> dict[str, object]:
        """For ``summary.json`` (``gps_imu_errors_estimated``)."""
        out: dict[str, object] = {}
        for g, unit in (("gps", "m"), ("imu", "deg")):
            iv = self.tau_interval_s[g]
            test = self.tau_test[g]
            factor, tau = self.correlated_estimate[g]
            out[g] = {"model": self.model[g], f"sigma_{unit}": list(self.sigma(g)), "sigma_factor": self.sigma_factor[g],
                      "sigma_factor_sd": self.sigma_factor_sd[g], "tau_s": self.tau_s[g], "tau_sd_s": self.tau_sd_s(g),
                      "tau_interval_95_s": list(iv) if iv is not None else None,
                      "tau_at_lower_bound": self.at_lower_bound[g],
                      "tau_test": test.as_dict() if test is not None else None,
                      "correlated_estimate": {"sigma_factor": factor, "tau_s": tau}}
        out["_meta"] = {"minus_2_log_restricted_likelihood": self.minus_2_log_likelihood,
                        "correlated_minus_2_log_restricted_likelihood": self.correlated_minus_2_log_likelihood,
                        "white_minus_2_log_restricted_likelihood": self.white_minus_2_log_likelihood,
                        "tau_test_size": self.tau_test_size, "critical_value": critical_value(self.tau_test_size),
                        "adjustments": self.evaluations}
        return out


def with_parameters(block: Block, gps_factor: float, gps_tau_s: float, imu_factor: float, imu_tau_s: float) -> Block:
    """``block`` with its GPS and IMU sigmas times the factors and the Gauss-Markov model of these correlation times."""
    st = block.settings
    sto = replace(st.stochastic, gps_sigma_m=tuple(v * gps_factor for v in st.stochastic.gps_sigma_m),
                  imu_sigma_deg=tuple(v * imu_factor for v in st.stochastic.imu_sigma_deg))
    errs = replace(st.gps_imu_errors, model="gauss-markov", gps_tau_s=(gps_tau_s,) * 3, imu_tau_s=(imu_tau_s,) * 3)
    return replace(block, settings=replace(st, stochastic=sto, gps_imu_errors=errs))


def tau_bounds(problem: Problem) -> tuple[float, float]:
    """The search range of the correlation times, seconds: a tenth of the shortest fix interval to 20 strip lengths."""
    t = problem.fix_time_s
    start = problem.fix_local == 0
    dt = np.diff(t)[~start[1:]]
    dt = dt[dt > 0]
    if not dt.size:
        return 0.1, 1000.0
    strip = np.split(t, np.nonzero(start)[0][1:])
    longest = max(float(s.max() - s.min()) for s in strip)
    return 0.1 * float(dt.min()), 20.0 * max(longest, float(dt.max()))


@dataclass(frozen=True)
class _Model:
    """The parameters one search varies: a log sigma factor per free group, a log tau per correlated one."""

    free: tuple[str, ...]
    correlated: frozenset[str]
    fixed: dict[str, tuple[float, float]]  # groups not free: (factor, tau)

    def params(self, x: np.ndarray) -> tuple[float, float, float, float]:
        v = dict(self.fixed)
        i = 0
        for g in self.free:
            if g in self.correlated:
                v[g] = (float(np.exp(x[i])), float(np.exp(x[i + 1])))
                i += 2
            else:
                v[g] = (float(np.exp(x[i])), 0.0)
                i += 1
        return v["gps"][0], v["gps"][1], v["imu"][0], v["imu"][1]

    def vector(self, params: dict[str, tuple[float, float]], lo: float, hi: float) -> np.ndarray:
        x: list[float] = []
        for g in self.free:
            x.append(float(np.log(params[g][0])))
            if g in self.correlated:
                x.append(float(np.log(np.clip(params[g][1], 2 * lo, hi / 2))))
        return np.array(x)

    def bounds(self, lo: float, hi: float) -> list[tuple[float, float]]:
        out = []
        for g in self.free:
            out.append((np.log(0.1), np.log(10.0)))
            if g in self.correlated:
                out.append((np.log(lo), np.log(hi)))
        return out

    def steps(self, sigma: float, tau: float) -> np.ndarray:
        return np.array([s for g in self.free for s in ((sigma, tau) if g in self.correlated else (sigma,))])


def _by_group(values: tuple[float, float, float, float]) -> dict[str, tuple[float, float]]:
    return {"gps": (values[0], values[1]), "imu": (values[2], values[3])}


def fit(problem: Problem, settings: AdjustmentSettings | None = None,
        stage: Callable[[str], object] | None = None) -> MarkovFit:
    """Estimate the sigma factor and correlation time of the GPS and of the IMU errors, then select per group.

    Plain least squares. The estimate with both groups correlated comes first; then each group's
    ``tau -> 0`` is tested by the restricted likelihood ratio (:mod:`ads40tri.quality.markov_select`,
    size ``gps_imu_errors.tau_test_size``), and a group not significantly correlated is white (tau 0)
    with its sigma factor from the fit with it white. Groups switched off keep factor 1 and their
    settings' correlation time (first axis).
    """
    block = problem.block
    sw, errs = block.settings.switches, block.settings.gps_imu_errors
    used = {"gps": sw.use_gps, "imu": sw.use_imu}
    lo, hi = tau_bounds(problem)
    start_tau = {"gps": float(errs.gps_tau_s[0]), "imu": float(errs.imu_tau_s[0])}
    free = tuple(g for g in GROUPS if used[g])
    if not free:
        raise SettingsError("gps_imu_errors estimate: neither GPS nor IMU observations are used")
    if problem.quality is not None and problem.quality.per_epoch:
        raise SettingsError("gps_imu_errors estimate: the trajectories give sigmas per epoch, which the estimated "
                            "sigma factors would not scale; estimate on the block without those columns")
    last: list[State] = []  # the latest solution: the next adjustment starts from it
    cache: dict[tuple[object, ...], float] = {}
    fixed = {g: (1.0, start_tau[g]) for g in GROUPS if g not in free}

    def evaluator(model: _Model) -> Callable[[np.ndarray], float]:
        def value(x: np.ndarray) -> float:
            key = (model.correlated, *np.round(x, 10))
            if key not in cache:
                p = build_problem(with_parameters(block, *model.params(x)))
                sol = solve(p, settings, start=last[-1] if last else None, check=False)
                last[:] = [sol.state]
                cache[key] = restricted_likelihood(p, sol)
            return cache[key]
        return value

    if stage is not None:
        stage(f"estimating the sigma and correlation time of {' and '.join(g.upper() for g in free)} errors ...")
    full = _Model(free, frozenset(free), fixed)
    value = evaluator(full)
    bounds = full.bounds(lo, hi)
    x0 = full.vector({g: (1.0, start_tau[g]) for g in free}, lo, hi)
    best = minimize(value, x0, method="Nelder-Mead", bounds=bounds,
                    options={"xatol": 0.01, "fatol": 0.01, "initial_simplex": _simplex(x0, full.steps(0.3, 1.0)),
                             "maxfev": 400})
    x = best.x
    f0 = value(x)
    cov = _curvature_covariance(value, x, bounds)
    white_block = replace(block, settings=replace(block.settings, gps_imu_errors=GpsImuErrors()))
    wp = build_problem(white_block)
    white = restricted_likelihood(wp, solve(wp, settings, start=last[-1] if last else None, check=False))
    low = dict.fromkeys(GROUPS, False)
    for j, g in enumerate(free):
        low[g] = bool(x[2 * j + 1] <= np.log(lo) + 2 * LOG_STEP)

    if stage is not None:
        stage(f"testing tau -> 0 per group (restricted likelihood ratio, size {errs.tau_test_size:g}) ...")
    fits: dict[frozenset[str], tuple[_Model, np.ndarray, float]] = {full.correlated: (full, x, f0)}

    def minimum(correlated: frozenset[str]) -> float:
        if correlated not in fits:
            parent = min((k for k in fits if correlated < k), key=lambda k: (len(k), fits[k][2]))  # made white from
            pm, px, _ = fits[parent]
            model = _Model(free, correlated, fixed)
            v = evaluator(model)
            xs = model.vector(_by_group(pm.params(px)), lo, hi)
            r = minimize(v, xs, method="Nelder-Mead", bounds=model.bounds(lo, hi),
                         options={"xatol": 0.01, "fatol": 0.01, "initial_simplex": _simplex(xs, model.steps(0.2, 0.5)),
                                  "maxfev": 400})
            fits[correlated] = (model, r.x, v(r.x))
        return fits[correlated][2]

    chosen = backward_elimination(free, minimum, errs.tau_test_size)
    model, xm, fm = fits[chosen.correlated]
    if chosen.correlated != full.correlated:
        cov = _curvature_covariance(evaluator(model), xm, model.bounds(lo, hi))
    est = _by_group(model.params(xm))
    factors = {g: est[g][0] for g in GROUPS}
    taus = {g: est[g][1] for g in GROUPS}
    fsd: dict[str, float | None] = dict.fromkeys(GROUPS)
    ivs: dict[str, tuple[float, float] | None] = dict.fromkeys(GROUPS)
    i = 0
    for g in free:
        if g in model.correlated:  # its tau from the selected model's search
            low[g] = bool(xm[i + 1] <= np.log(lo) + 2 * LOG_STEP)
        if cov is not None:
            sd_f = np.sqrt(cov[i, i])
            fsd[g] = float(factors[g] * sd_f) if np.isfinite(sd_f) else None
            if g in model.correlated:
                sd_t = np.sqrt(cov[i + 1, i + 1])
                if np.isfinite(sd_t) and not low[g]:
                    ivs[g] = (float(taus[g] * np.exp(-1.959964 * sd_t)), float(taus[g] * np.exp(1.959964 * sd_t)))
        i += 2 if g in model.correlated else 1
    kinds = {g: "gauss-markov" if g in model.correlated or g not in free else "white" for g in GROUPS}
    sto = block.settings.stochastic
    return MarkovFit(factors, fsd, taus, ivs, low, {"gps": tuple(sto.gps_sigma_m), "imu": tuple(sto.imu_sigma_deg)},
                     fm, white, len(cache) + 1, kinds, {g: chosen.tests.get(g) for g in GROUPS},
                     _by_group(full.params(x)), f0, errs.tau_test_size)


def _simplex(x0: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """A starting simplex of ``steps`` along each parameter (log sigma, log tau)."""
    return np.vstack([x0] + [x0 + np.eye(x0.size)[i] * steps[i] for i in range(x0.size)])


def _curvature_covariance(value: Callable[[np.ndarray], float], x: np.ndarray,
                          bounds: list[tuple[float, float]]) -> np.ndarray | None:
    """``2 H^-1`` of ``-2 log L`` by central differences; None if not positive definite.

    Near a bound the stencil's centre is moved inside it by one step, so the curvature there is that of the
    point one step from the bound, not of the estimate on it.
    """
    n = x.size
    h = LOG_STEP
    xc = x.copy()
    for i, (lo, hi) in enumerate(bounds):  # keep the stencil inside the bounds
        xc[i] = min(max(xc[i], lo + h), hi - h)
    f0 = value(xc)
    hess = np.zeros((n, n))
    e = np.eye(n) * h
    fp = [value(xc + e[i]) for i in range(n)]
    fm = [value(xc - e[i]) for i in range(n)]
    for i in range(n):
        hess[i, i] = (fp[i] - 2 * f0 + fm[i]) / h**2
        for j in range(i):
            fpp, fmm = value(xc + e[i] + e[j]), value(xc - e[i] - e[j])
            hess[i, j] = hess[j, i] = (fpp - fp[i] - fp[j] + 2 * f0 - fm[i] - fm[j] + fmm) / (2 * h**2)
    try:
        np.linalg.cholesky(hess)
    except np.linalg.LinAlgError:
        diag = np.diag(hess)
        return np.diag(np.where(diag > 0, 2.0 / np.where(diag > 0, diag, 1.0), np.inf))
    return 2.0 * np.linalg.inv(hess)


__all__ = ["GROUPS", "MarkovFit", "fit", "log_det_normal_matrix", "restricted_likelihood", "tau_bounds", "with_parameters"]
