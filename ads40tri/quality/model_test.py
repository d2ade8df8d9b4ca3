"""The global model test: sigma0 against the a priori stochastic model, per observation group.

For a group ``g`` of active observation rows, the weighted sum of squared
whitened residuals ``Omega_g = sum (s v)^2`` is compared with its
redundancy ``f_g = sum r`` (the group's redundancy numbers): if the a
priori model holds, ``Omega_g`` follows a chi-square distribution with
``f_g`` degrees of freedom (exactly for the whole adjustment, ``Omega = 2
cost``, ``f = n - u``; approximately for a group). The test is two-sided
of size ``model_test_alpha``: a variance factor ``Omega_g / f_g`` far above
1 means the group is noisier than its sigmas say (or carries an unmodelled
error), far below 1 that its sigmas are pessimistic.

Data snooping removes the rows beyond its critical value ``c``, and with
them the tail of the distribution of the good rows: the retained rows'
expected squared standardised residual is ``kappa(c) = 1 - 2 c phi(c) /
(2 Phi(c) - 1)`` (0.988 at ``c = 3.29``, 1 - 1e-5 at 5), so the test
compares ``Omega_g / kappa`` with the chi-square distribution.

Significance and relevance: with ``f`` in the hundreds of thousands the
test resolves a sigma factor of 1.005, far less than an a priori image
sigma is known to. A group fails (``passed`` False, a warning) only when
the test is significant (``p < model_test_alpha``) and its sigma factor
``sqrt(Omega_g / (kappa f_g))`` lies beyond ``1 + model_test_margin`` (or
below ``1 / (1 + model_test_margin)``); ``significant`` tells the first
alone. Measured (``docs/quality-control.md``): the slowly varying and
the white GPS/IMU errors of the default simulation between the fixes,
which the model does not describe, raise the image groups' sigma factors
of a clean ``large`` block to 1.014-1.021 (p < 1e-4); an unmodelled camera
error raises them to 1.2-1.7, a datum error the control's to 2.2.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ads40tri.report.results import Results


def truncation_factor(limit: float) -> float:
    """``E[w^2 | |w| < limit]`` for a standard-normal ``w`` (1 for an infinite limit)."""
    from scipy.special import ndtr  # scipy.special, not scipy.stats: the latter takes 0.4 s to import

    if not np.isfinite(limit):
        return 1.0
    inside = 2.0 * float(ndtr(limit)) - 1.0
    density = np.exp(-0.5 * limit * limit) / np.sqrt(2.0 * np.pi)
    return float(1.0 - 2.0 * limit * density / inside)


def chi_square_test(omega: float, dof: float, alpha: float, kappa: float = 1.0,
                    margin: float = 0.0) -> dict[str, object]:
    """Two-sided chi-square test of ``omega`` (a weighted sum of squares) with ``dof`` degrees of freedom.

    It fails when significant at ``alpha`` and the sigma factor (corrected
    by ``kappa``; ``sigma_factor_tested``, beside the plain ``sigma_factor``)
    lies beyond ``1 + margin`` or below ``1 / (1 + margin)``.
    """
    from scipy.special import chdtr, chdtrc  # scipy.special, not scipy.stats: the latter takes 0.4 s to import

    if not dof > 0:
        return {"omega": omega, "redundancy": dof, "variance_factor": None, "p_value": None, "passed": None}
    t = omega / kappa
    lower, upper = float(chdtr(dof, t)), float(chdtrc(dof, t))
    p = min(1.0, 2.0 * min(lower, upper))
    factor = float(np.sqrt(t / dof))
    relevant = factor > 1.0 + margin or factor < 1.0 / (1.0 + margin)
    return {"omega": float(omega), "redundancy": float(dof), "variance_factor": float(omega / dof),
            "sigma_factor": float(np.sqrt(omega / dof)), "sigma_factor_tested": factor, "p_value": p,
            "significant": bool(p < alpha),
            "passed": bool(p >= alpha or not relevant), "direction": "high" if upper < lower else "low"}


def model_tests(results: Results) -> dict[str, object]:
    """The global model test of the whole adjustment and of each observation group (image per CCD line, GPS,
    IMU, control): ``{"alpha", "truncation", "global": test, "groups": {name: test}}``."""
    from ads40tri.solve.weights import group_masks, group_names

    prob, sol = results.problem, results.solution
    qs = results.quality_settings
    alpha = qs.model_test_alpha if qs is not None else 0.01
    margin = qs.model_test_margin if qs is not None else 0.0
    run = results.blunders
    kappa = truncation_factor(run.limit) if run is not None and np.isfinite(run.limit) else 1.0
    q = results.observation_quality()
    out: dict[str, object] = {"alpha": alpha, "margin": margin, "truncation": kappa,
                              "global": chi_square_test(2.0 * sol.cost, float(sol.redundancy), alpha, kappa, margin)}
    groups: dict[str, object] = {}
    for name in group_names(prob):
        omega = dof = 0.0
        for kind, mask in group_masks(prob, name).items():
            rq = getattr(q, kind)
            if rq is None or not mask.any():
                continue
            v = (rq.rows * rq.residual)[mask]
            r = rq.redundancy[mask]
            ok = rq.active_rows[mask] & np.isfinite(v) & np.isfinite(r)
            omega += float(np.sum(v[ok] ** 2))
            dof += float(np.sum(r[ok]))
        groups[name] = chi_square_test(omega, dof, alpha, kappa, margin)
    out["groups"] = groups
    return out


__all__ = ["chi_square_test", "model_tests", "truncation_factor"]
