"""Which GPS/IMU error groups are correlated in time: restricted likelihood-ratio tests of ``tau -> 0``.

After the estimate of :mod:`ads40tri.quality.markov_fit` (sigma factor and
correlation time of the GPS and of the IMU errors), each group is tested:
is its Gauss-Markov model significantly better than white errors for that
group? The statistic is the gain of the correlated model in the restricted
likelihood,

    gain = min -2 log L_R (the group white)  -  min -2 log L_R (the group correlated)

both minimised over every remaining parameter (the sigma factors, the other
group's correlation time if it is correlated). White is ``tau -> 0``, a
point on the boundary of the parameter space (``tau >= 0``), so under white
errors the gain is not chi2(1) but the 50:50 mixture of chi2(0) (a point
mass at 0: the estimate on the boundary) and chi2(1) (Self and Liang 1987;
Stram and Lee 1994 for variance components). The critical value of size
``alpha`` is the chi2(1) quantile of ``1 - 2 alpha``: 2.71 at 5%. A group
whose gain is below it is taken as white: tau 0 on its axes and its sigma
factor from the fit with it white.

The search is a backward elimination over the groups: start with every
group correlated; test each against the model with that group alone white;
if the weakest gain is below the critical value, make that group white and
test the remaining ones again within that model (for two groups: the other
against both white), until every group left is significant or none is left.
With two groups this costs the correlated fit, two fits with one group white
and, if one is dropped, the fit with both white: each group is tested in
the presence of what the data keep of the other, so that a correlation
shared between the groups (both drifting alike) is not counted twice nor
tested away twice. The two tests are each of size ``alpha`` (no family-wise
correction): the choice is per group, as the model is.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from ads40tri.errors import SettingsError


def critical_value(size: float) -> float:
    """Critical value of the 50:50 mixture of chi2(0) and chi2(1) for a test of ``size`` (0.05: 2.7055).

    ``P(gain > c) = P(chi2(1) > c) / 2`` for ``c > 0``.

    Raises
    ------
    SettingsError
        If ``size`` is not in ``(0, 0.5)``.
    """
    from scipy.special import chdtri  # scipy.special, not scipy.stats: the latter takes 0.4 s to import

    if not 0.0 < size < 0.5:
        raise SettingsError(f"the size of the test of tau -> 0 must be in (0, 0.5), got {size!r}")
    return float(chdtri(1, 2.0 * size))


@dataclass(frozen=True)
class TauTest:
    """One group's test of ``tau -> 0``.

    Attributes
    ----------
    group : str
        ``gps`` or ``imu``.
    gain : float
        ``-2 log L_R`` of the model with the group white minus that with it correlated (both minimised).
    critical_value : float
        Of the 50:50 mixture of chi2(0) and chi2(1) at ``size``.
    size : float
        Of the test.
    others_correlated : tuple of str
        The other groups correlated in both models of the comparison (the rest white).
    """

    group: str
    gain: float
    critical_value: float
    size: float
    others_correlated: tuple[str, ...]

    @property
    def correlated(self) -> bool:
        """True when the gain reaches the critical value: the Gauss-Markov model is kept for the group."""
        return self.gain >= self.critical_value

    def as_dict(self) -> dict[str, object]:
        """For ``summary.json`` (per group ``tau_test``)."""
        return {"gain": self.gain, "critical_value": self.critical_value, "size": self.size,
                "others_correlated": list(self.others_correlated), "correlated": self.correlated}


@dataclass(frozen=True)
class Selection:
    """The correlated groups chosen and the test that decided each group."""

    correlated: frozenset[str]
    tests: dict[str, TauTest]


def backward_elimination(groups: Iterable[str], minimum: Callable[[frozenset[str]], float], size: float) -> Selection:
    """Choose the correlated groups by backward elimination (module docstring).

    Parameters
    ----------
    groups : iterable of str
        The groups that may be correlated, in a fixed order (ties go to the first).
    minimum : callable
        ``minimum(correlated)``: ``-2 log L_R`` minimised with the groups in ``correlated`` Gauss-Markov and the
        others white; called once per model (the caller may cache).
    size : float
        Of each test, in ``(0, 0.5)``.
    """
    crit = critical_value(size)
    order = list(groups)
    current = frozenset(order)
    values: dict[frozenset[str], float] = {}

    def at(model: frozenset[str]) -> float:
        if model not in values:
            values[model] = minimum(model)
        return values[model]

    tests: dict[str, TauTest] = {}
    while current:
        here = at(current)
        trial = {g: TauTest(g, at(current - {g}) - here, crit, size, tuple(h for h in order if h in current and h != g))
                 for g in order if g in current}
        weakest = min(trial.values(), key=lambda t: t.gain)
        if weakest.correlated:
            tests.update(trial)
            break
        tests[weakest.group] = weakest
        current = current - {weakest.group}
    return Selection(current, tests)


__all__ = ["Selection", "TauTest", "backward_elimination", "critical_value"]
