"""Determinability of the calibration variables: which are fixed by the data, which by their priors.

After an adjustment (or before, from the initial values: :func:`before_solving`)
every component of every estimated calibration variable (the lever arm x, y,
z in the sensor frame, the misalignment omega, phi, kappa about the IMU axes,
and the additional parameters of :mod:`ads40tri.model.addparams`: camera
parameters per kind and line, the datum rotation, shift and scale, each
strip's GPS shift and drift) gets

- its posterior sigma and its prior sigma, and the *prior's share* of its
  information, ``(sigma_post / sigma_prior)^2`` on the a priori (unscaled)
  covariance: 1 means the data add nothing, 0.25 means they carry three
  quarters of what is known;
- the same share with the GPS frame free to shift against the ground (a
  constant world-frame offset of all antenna positions, the translation of
  the seed's eq. 18): a lever arm component that every fix sees as the same
  world-frame vector is then free, and what the adjustment knew about it
  came from the control points, not from the GPS geometry;
- its correlations above :data:`CORRELATION_LIMIT` with the other calibration
  components and with the fixes (summarised per strip and fix quantity);
- a verdict (:data:`VERDICTS`) with the reasons in words, naming the seed's
  known cases (ORIMA paper, section 3.5): the lever arm x/y needs strips of
  opposite heading, the lever arm z can hardly be separated from the GPS
  heights and the fix heights, the misalignment is tied to the fix attitudes,
  the datum rests on the number and spread of the control points, the common
  parts of the camera parameters are the misalignment's.

Design: a variable is a :class:`CalibrationVariable`
(components, units, prior sigmas, columns in the joint covariance of fixes
and calibration); a free effect the model does not estimate is a
:class:`Nuisance` (its whitened Jacobian columns against fixes and
calibration). :func:`assess` only works on these two lists, so a new variable
adds an entry to :func:`calibration_variables` and, if it has a known case,
a reason function to :data:`KNOWN_CASES`. A nuisance that a variable
estimates (the GPS shift, estimated by a datum or strip GPS shifts) is then
not added.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ads40tri.geometry.rotation import matrix_to_opk
from ads40tri.quality._nuisances import Nuisance, nuisances, variances_with_nuisances_free
from ads40tri.quality.precision import CORRELATION_WARNING
from ads40tri.solve.layout import Layout
from ads40tri.solve.problem import Problem, State
from ads40tri.solve.residuals import evaluate

if TYPE_CHECKING:
    from ads40tri.report.results import Results
    from ads40tri.solve.covariances import Covariances

VERDICTS = ("determined", "weakly determined", "not determinable")
PRIOR_ONLY_SHARE = 0.8
"""Prior's share of the information at or above which a component counts as determined by its prior only.

The data then add less than a quarter of the prior's information
(``1 / 0.8 - 1 = 0.25``); the posterior sigma is at least 0.89 of the prior
sigma. On the acceptance blocks of the tests (``demo`` at 1,500 m) a lever
arm x/y flown in one heading sits at 0.98-0.99 with the GPS free to shift
(the yaw and roll wobble allow at least 0.93), and the same block with
opposite headings at 0.07 and 0.24, so the limit is far from both."""
WEAK_SHARE = 0.5
"""Prior's share at or above which a component is only weakly determined: the prior knows as much as the data.

The lever arm y of the ``demo`` block at 2,500 m with opposite headings sits
at 0.6 (tied to the misalignment omega: a shift across the flight and a roll
move the footprint alike), the same block at 1,500 m at 0.24."""
CORRELATION_LIMIT = CORRELATION_WARNING
"""|rho| above which a correlation is reported (the warning limit of :mod:`ads40tri.quality.precision`)."""
ONE_HEADING_DEG = 30.0
"""Strips whose headings differ by less than this (degrees) count as flown in one heading."""
UP_TILT_DEG = 10.0
"""The sensor z axis counts as pointing up in every strip if it never tilts more than this (degrees)."""


@dataclass(frozen=True)
class CalibrationVariable:
    """One estimated calibration variable, as :func:`assess` sees it.

    Attributes
    ----------
    name : str
        ``"lever arm"``, ``"misalignment"``, ...
    components : tuple of str
        Component names (``"x"``, ``"omega"``, ...).
    unit : str
        Unit of the reported estimate and sigmas (``"m"``, ``"deg"``).
    to_unit : float
        Factor from the internal unit (m, rad) of the covariance to ``unit``.
    estimate : numpy.ndarray
        Estimated components, in ``unit``.
    prior_sigma : numpy.ndarray
        Prior sigmas, internal unit (m, rad).
    columns : numpy.ndarray of int
        Columns of the components in the joint covariance of fixes and calibration.
    kind : str
        The key of its known case in :data:`KNOWN_CASES` ("": the name).
    """

    name: str
    components: tuple[str, ...]
    unit: str
    to_unit: float
    estimate: np.ndarray
    prior_sigma: np.ndarray
    columns: np.ndarray
    kind: str = ""

    @property
    def case(self) -> str:
        """Which known case explains it (:data:`KNOWN_CASES`)."""
        return self.kind or self.name


@dataclass
class ComponentAssessment:
    """Determinability of one calibration component (sigmas in the variable's unit).

    ``sigma`` is scaled like the results' covariances; ``prior_share`` and
    ``prior_share_free`` are on the a priori (unscaled) covariance, the
    second with the nuisances free (None without nuisances).
    """

    variable: str
    component: str
    unit: str
    estimate: float
    sigma: float
    prior_sigma: float
    prior_share: float
    prior_share_free: float | None
    sigma_free: float | None
    verdict: str = "determined"
    reasons: list[str] = field(default_factory=list)
    correlations: list[tuple[str, float]] = field(default_factory=list)  # (name, rho) above the limit, strongest first

    @property
    def name(self) -> str:
        """``"<variable> <component>"``."""
        return f"{self.variable} {self.component}"

    def as_dict(self) -> dict[str, object]:
        """The entry of ``summary.json``."""
        return {"name": self.name, "variable": self.variable, "component": self.component, "unit": self.unit,
                "estimate": self.estimate, "sigma": self.sigma, "prior_sigma": self.prior_sigma,
                "sigma_over_prior": float(np.sqrt(self.prior_share)), "prior_share": self.prior_share,
                "sigma_with_free_gps_shift": self.sigma_free, "prior_share_with_free_gps_shift": self.prior_share_free,
                "verdict": self.verdict, "reasons": list(self.reasons),
                "correlations": [{"with": n, "rho": r} for n, r in self.correlations]}


@dataclass
class Context:
    """What the reasons need: strip headings, the tilt of the sensor z axis, fix attitudes and strip names."""

    headings_deg: dict[str, float]  # strip name -> mean heading of the sensor x axis, degrees ccw from world x
    max_up_tilt_deg: float  # largest angle between the sensor z axis and the world z axis over all fixes
    world_R_fix: np.ndarray  # (K, 3, 3)
    fix_strip_names: np.ndarray  # (K,) strip name of each fix
    control: dict[str, float] = field(default_factory=dict)  # counts of control points observing xy and z, their spread


def calibration_variables(problem: Problem, state: State) -> list[CalibrationVariable]:
    """The estimated calibration variables of ``problem`` (see :class:`CalibrationVariable`)."""
    layout = Layout.of(problem)
    sto = problem.block.settings.stochastic
    fo = layout.fix_offset
    out: list[CalibrationVariable] = []
    if layout.lever:
        out.append(CalibrationVariable("lever arm", ("x", "y", "z"), "m", 1.0, np.array(state.lever_arm_m, float),
                                       np.asarray(sto.lever_arm_sigma_m, float), layout.lever_offset - fo + np.arange(3)))
    if layout.misalignment:
        out.append(CalibrationVariable("misalignment", ("omega", "phi", "kappa"), "deg", float(np.degrees(1.0)),
                                       matrix_to_opk(state.sensor_R_imu),
                                       np.radians(np.asarray(sto.misalignment_sigma_deg, float)),
                                       layout.mis_offset - fo + np.arange(3)))
    out += _additional_variables(problem, state, layout)
    return out


def _additional_variables(problem: Problem, state: State, layout: Layout) -> list[CalibrationVariable]:
    """Camera, datum and strip GPS variables (:mod:`ads40tri.model.addparams`), one per kind of parameter."""
    ap = layout.extra
    if ap is None:
        return []
    from ads40tri.model.addparams import display_unit, reported

    sto = problem.block.settings.stochastic
    base = layout.extra_offset - layout.fix_offset
    assert state.extra is not None, "a state of a problem with additional parameters holds their values"
    values, _ = reported(ap, state.extra, None)
    prior = ap.prior_sigmas(sto)
    labels, units = ap.labels(), ap.units()

    def variable(name: str, components: tuple[str, ...], idx: np.ndarray, kind: str = "") -> CalibrationVariable:
        unit, to = display_unit(labels[idx[0]], units[idx[0]])
        value = values[idx]
        if units[idx[0]] == "log scale":  # the scale itself, not its logarithm
            value = np.expm1(value)
        return CalibrationVariable(name, components, unit, to, value * to, prior[idx], base + idx, kind)

    out: list[CalibrationVariable] = []
    cam = ap.camera
    # with several cameras a component names its camera: the common ones by the camera, the others "A line F"
    owner = [f"{cam.camera_names[c]} " if cam.camera_names else "" for c in cam.line_cameras()]
    for name in cam.common:
        idx = np.array([cam.index(name, camera=c) for c in range(cam.n_cameras)])
        out.append(variable(f"camera {name}", tuple(cam.camera_names) or ("common",), idx, "camera"))
    for name in cam.per_line:
        idx = np.array([cam.index(name, li) for li in range(len(cam.line_names))])
        out.append(variable(f"camera {name}", tuple(f"{o}line {n}" for o, n in zip(owner, cam.line_names)), idx,
                            "camera"))
    if ap.datum:
        o = ap.datum_offset
        xyz = ("x", "y", "z")
        out.append(variable("datum rotation", xyz, o + np.arange(3)))
        out.append(variable("datum shift", xyz, o + 3 + np.arange(3)))
        out.append(variable("datum scale", ("lambda",), np.array([o + 6])))
    for i, strip in enumerate(ap.strip_names if ap.per_strip else ()):
        cols = ap.strip_columns(np.array([i]))[0]
        out.append(variable(f"GPS shift of strip {strip}", ("x", "y", "z"), cols[:3], "strip GPS"))
        if ap.per_strip == 6:
            out.append(variable(f"GPS drift of strip {strip}", ("x", "y", "z"), cols[3:], "strip GPS"))
    return out


FIX_QUANTITIES = ("x", "y", "z", "attitude about sensor x", "attitude about sensor y", "attitude about sensor z")


def fix_correlations(s_inv: np.ndarray, column: int | np.ndarray, world_R_fix: np.ndarray) -> np.ndarray:
    """Correlations (K, 6) of a calibration column with every fix: world position x, y, z, attitude about sensor x, y, z.

    ``column`` may be an array of columns (C,); the result is then (C, K, 6)
    and the fixes' variances are formed once for all of them.
    """
    cols = np.atleast_1d(column)
    k = world_R_fix.shape[0]
    blocks = s_inv[: 6 * k, : 6 * k].reshape(k, 6, k, 6)[np.arange(k), :, np.arange(k)]  # (K, 6, 6)
    pos_var = np.einsum("kij,kjl,kil->ki", world_R_fix, blocks[:, 3:, 3:], world_R_fix)
    att_var = np.einsum("kii->ki", blocks[:, :3, :3])
    var = np.concatenate([pos_var, att_var], axis=1)  # (K, 6)
    cross = s_inv[cols, : 6 * k].reshape(cols.size, k, 6)
    pos_cross = np.einsum("ckj,kij->cki", cross[:, :, 3:], world_R_fix)  # cov(c, R v)
    num = np.concatenate([pos_cross, cross[:, :, :3]], axis=2)
    rho = num / np.sqrt(np.maximum(var[None] * s_inv[cols, cols][:, None, None], 1e-300))
    return rho if np.ndim(column) else rho[0]


def fix_correlation_summary(rho: np.ndarray, strip_names: np.ndarray) -> list[tuple[str, float]]:
    """``(text, rho)`` per strip and fix quantity whose strongest |rho| exceeds the limit, strongest first."""
    out: list[tuple[str, float]] = []
    for strip in dict.fromkeys(strip_names):
        sel = strip_names == strip
        for q, quantity in enumerate(FIX_QUANTITIES):
            r = rho[sel, q]
            above = np.abs(r) > CORRELATION_LIMIT
            if above.any():
                i = int(np.argmax(np.abs(r)))
                out.append((f"fix {quantity} of strip {strip} ({int(above.sum())} of {r.size} fixes)", float(r[i])))
    return sorted(out, key=lambda t: -abs(t[1]))


def context(problem: Problem, state: State) -> Context:
    """Strip headings and the tilt of the sensor z axis, from the fix attitudes."""
    r = state.world_R_fix
    names = np.array(problem.block.strip_names, dtype=object)[problem.fix_strip]
    heading = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    headings: dict[str, float] = {}
    for strip in dict.fromkeys(names):
        h = heading[names == strip]
        headings[strip] = float(np.degrees(np.arctan2(np.sin(h).mean(), np.cos(h).mean())))
    tilt = np.degrees(np.arccos(np.clip(r[:, 2, 2], -1.0, 1.0)))
    return Context(headings, float(tilt.max()) if tilt.size else 0.0, r, names, _control_spread(problem, state))


def _control_spread(problem: Problem, state: State) -> dict[str, float]:
    """How many control points observe plan and height, and how far their plan positions spread.

    ``spread`` is the largest distance between two plan control points over
    the block's largest extent (the points' bounding box diagonal).
    """
    ctrl = problem.block.control
    m = ctrl.mask() if len(ctrl) else np.zeros((0, 3), bool)
    plan, height = m[:, 0] & m[:, 1], m[:, 2]
    pts = state.points_m
    diag = float(np.linalg.norm(pts[:, :2].max(axis=0) - pts[:, :2].min(axis=0))) if pts.size else 0.0
    xy = ctrl.xyz_m[plan, :2]
    far = float(np.max(np.linalg.norm(xy[:, None] - xy[None], axis=2))) if xy.shape[0] > 1 else 0.0
    return {"plan": int(plan.sum()), "height": int(height.sum()), "spread": far / diag if diag > 0 else 0.0}


def heading_spread_deg(headings: dict[str, float]) -> float:
    """Largest angle (degrees, 0..180) between the headings of two strips."""
    h = np.radians(list(headings.values()))
    if h.size < 2:
        return 0.0
    d = np.abs(np.angle(np.exp(1j * (h[:, None] - h[None, :]))))
    return float(np.degrees(d.max()))


def _lever_arm_case(a: ComponentAssessment, ctx: Context) -> list[str]:
    """The seed's cases of the lever arm: x/y need opposite headings, z hardly ever separates from the heights."""
    if a.prior_share_free is None or a.prior_share_free < WEAK_SHARE:
        return []
    if a.prior_share >= PRIOR_ONLY_SHARE:
        tail = f"nothing else ties the fixes to the ground, so the estimate is its prior (sigma {a.sigma:.4f} m)"
    else:
        tail = (f"its sigma {a.sigma:.4f} m comes from the control points and its prior; with the GPS frame free to "
                f"shift against the ground it would be {a.sigma_free:.4f} m (prior {a.prior_sigma:.4f} m), so any "
                "GPS offset would go into it")
    if a.component == "z" and ctx.max_up_tilt_deg < UP_TILT_DEG:
        return [f"the sensor z axis points up in every strip (tilt at most {ctx.max_up_tilt_deg:.1f} degrees): the "
                "lever arm z moves every GPS antenna by the same height, so it cannot be told from the fix heights "
                "or a GPS height offset, in any heading (ORIMA paper, section 3.5.2: the dependency in Z can hardly "
                "be resolved)", tail]
    spread = heading_spread_deg(ctx.headings_deg)
    if a.component in ("x", "y") and spread < ONE_HEADING_DEG:
        shown = ", ".join(f"{s} {round(h) + 0:d}" for s, h in ctx.headings_deg.items())
        return [f"no strip of opposite heading (all {len(ctx.headings_deg)} strips fly one heading, degrees: {shown}): "
                f"the lever arm {a.component} moves every GPS antenna by the same world-frame vector, which cannot be "
                "told from a shift of all fixes (ORIMA paper, section 3.5.2: strips with different kappa, preferably "
                "by 180 degrees)", tail]
    return [f"the lever arm {a.component} hardly separates from a common shift of the GPS positions, although "
            f"the strips differ in heading by up to {spread:.0f} degrees", tail]


def _misalignment_case(a: ComponentAssessment, ctx: Context) -> list[str]:
    """Misalignment against the fix attitudes: the IMU observes only their product."""
    tied = [n for n, _ in a.correlations if n.startswith("fix attitude")]
    if not tied and a.prior_share < WEAK_SHARE:
        return []
    return [f"the IMU observes the fix attitude and the misalignment only together (R_k M): the misalignment "
            f"{a.component} is known only as well as the images fix the attitudes"
            + (f", and it follows the {tied[0]}" if tied else "")]


def _datum_case(a: ComponentAssessment, ctx: Context) -> list[str]:
    """The datum transformation rests on the control points: their number and spread decide."""
    if a.prior_share < WEAK_SHARE and not a.correlations:
        return []
    c = ctx.control
    need = {"datum shift": "one plan and one height point",
            "datum rotation": "three plan and three height points not in a line",
            "datum scale": "two plan points far apart"}[a.variable]
    return [f"the datum between the GPS frame and the ground rests on the control points: {c.get('plan', 0)} observe "
            f"plan, {c.get('height', 0)} height, spread over {100 * c.get('spread', 0.0):.0f}% of the block's extent; "
            f"the {a.variable} needs at least {need}, spread over the whole block (ORIMA paper, eq. 18)"]


def _camera_case(a: ComponentAssessment, ctx: Context) -> list[str]:
    """Camera parameters against the misalignment and each other."""
    if a.prior_share < WEAK_SHARE and not a.correlations:
        return []
    what = {"camera offset_y": "a common shift of all lines across track is a roll of the misalignment",
            "camera offset_x": "a common shift of all lines along track is nearly a pitch of the misalignment",
            "camera rotation": "a common rotation of the lines is nearly a change of heading of every fix",
            "camera focal": "the focal length scales the image like a change of the flying height",
            "camera focal_per_line": "the focal length scales the image like a change of the flying height",
            "camera bending": "the bending is seen only in points near the ends of the lines"}.get(a.variable, "")
    return [what + "; only the priors and the differences between the lines separate them"] if what else []


def _strip_gps_case(a: ComponentAssessment, ctx: Context) -> list[str]:
    """A strip's GPS shift or drift against the ground: control points and the other strips."""
    if a.prior_share < WEAK_SHARE and not a.correlations:
        return []
    c = ctx.control
    return [f"a strip's GPS error is seen only against the ground (control: {c.get('plan', 0)} plan, "
            f"{c.get('height', 0)} height points) and against the strips it overlaps; a drift also needs "
            "the strip's ends tied"]


KNOWN_CASES = {"lever arm": _lever_arm_case, "misalignment": _misalignment_case,
               "datum shift": _datum_case, "datum rotation": _datum_case, "datum scale": _datum_case,
               "camera": _camera_case, "strip GPS": _strip_gps_case}
"""Reason functions of the seed's known cases, per variable kind (``CalibrationVariable.case``).

Each is ``f(assessment, context) -> list of str``.
"""


def _verdict(a: ComponentAssessment, known: list[str]) -> tuple[str, list[str]]:
    """The verdict and its reasons, the basis of the verdict first."""
    pct = 100.0 * a.prior_share
    correlated = [f"correlated with {n} (rho {r:+.2f})" for n, r in a.correlations]
    if a.prior_share >= PRIOR_ONLY_SHARE:
        return VERDICTS[2], [f"determined by the prior only: its posterior sigma is {np.sqrt(a.prior_share):.2f} "
                             f"of the prior sigma (the prior carries {pct:.0f}% of the information)"] + known + correlated
    free = a.prior_share_free
    if free is not None and free >= PRIOR_ONLY_SHARE:
        basis = known or [f"not determinable from the GPS/IMU geometry: with the GPS free to shift against the "
                          f"ground the prior would carry {100 * free:.0f}% of the information"]
        return VERDICTS[2], basis + correlated
    reasons = list(known)
    if a.prior_share >= WEAK_SHARE:
        reasons.insert(0, f"the prior still carries {pct:.0f}% of the information (posterior sigma "
                          f"{np.sqrt(a.prior_share):.2f} of the prior sigma)")
    if free is not None and free >= WEAK_SHARE and not known:
        reasons.append(f"with the GPS free to shift against the ground the prior would carry {100 * free:.0f}% "
                       "of the information")
    if reasons or correlated:
        return VERDICTS[1], reasons + correlated
    share = f"{pct:.0f}%" if pct >= 1.0 else "less than 1%"
    return VERDICTS[0], [f"determined by the data: the prior carries {share} of the information"]


@dataclass
class CalibrationDeterminability:
    """Determinability of every estimated calibration component (see module docstring)."""

    components: list[ComponentAssessment]
    headings_deg: dict[str, float]  # strip -> heading of the sensor x axis, degrees counter-clockwise from world x
    scaled_by_sigma0: bool
    nuisances: list[str]  # names of the effects freed for the ``*_free`` figures
    stage: str = "after solving"  # or "before solving" (initial values, unit sigma0)

    def component(self, name: str) -> ComponentAssessment:
        """The assessment of ``"lever arm x"``, ``"misalignment kappa"``, ..."""
        for a in self.components:
            if a.name == name:
                return a
        raise KeyError(f"{name!r} is not an estimated calibration component; "
                       f"valid: {', '.join(a.name for a in self.components)}")

    def as_dict(self) -> dict[str, object]:
        """The ``determinability`` section of ``summary.json``."""
        return {"assessed": True, "stage": self.stage, "scaled_by_sigma0": self.scaled_by_sigma0,
                "headings_deg": self.headings_deg,
                "freed_for_comparison": self.nuisances,
                "thresholds": {"prior_only_share": PRIOR_ONLY_SHARE, "weak_share": WEAK_SHARE,
                               "correlation": CORRELATION_LIMIT, "one_heading_deg": ONE_HEADING_DEG},
                "parameters": [a.as_dict() for a in self.components]}

    def lines(self) -> list[str]:
        """One line per component: estimate, sigma and verdict (for the command line)."""
        return [f"{a.name}: {a.estimate:.4f} ± {a.sigma:.4f} {a.unit} — {a.verdict}"
                + ("" if a.verdict == VERDICTS[0] else f" ({a.reasons[0]})") for a in self.components]


def assess(problem: Problem, state: State, s_inv: np.ndarray, scale: float, nuisances: list[Nuisance],
           stage: str = "after solving") -> CalibrationDeterminability:
    """Determinability of the calibration from the unscaled joint covariance of fixes and calibration.

    Parameters
    ----------
    problem : Problem
        The adjusted problem.
    state : State
        The values the covariance belongs to.
    s_inv : numpy.ndarray, shape (F, F)
        A priori (unscaled) covariance of fixes (6 each, ``[w, v]`` body
        frame) and calibration, in the order of :class:`~ads40tri.solve.layout.Layout`.
    scale : float
        Factor of the reported sigmas' variances (sigma0^2 or 1).
    nuisances : list of Nuisance
        Effects freed for the comparison figures.
    """
    ctx = context(problem, state)
    variables = calibration_variables(problem, state)
    cols = np.concatenate([v.columns for v in variables]) if variables else np.zeros(0, int)
    names = [f"{v.name} {c}" for v in variables for c in v.components]
    free = variances_with_nuisances_free(s_inv, nuisances, cols)
    sd = np.sqrt(np.diag(s_inv)[cols])
    rho = s_inv[np.ix_(cols, cols)] / np.outer(sd, sd)  # among the calibration components
    rho_fix = fix_correlations(s_inv, cols, ctx.world_R_fix)  # (C, K, 6), with the fixes
    out, i = [], 0
    for var in variables:
        for j in range(len(var.components)):
            a = _component(var, j, s_inv, scale, None if free is None else float(free[i]))
            a.correlations = _correlations(rho[i], rho_fix[i], int(cols[i]), cols, names, ctx)
            case = KNOWN_CASES.get(var.case)
            known = case(a, ctx) if case is not None else []
            a.verdict, a.reasons = _verdict(a, known)
            out.append(a)
            i += 1
    return CalibrationDeterminability(out, ctx.headings_deg, scale != 1.0, [n.name for n in nuisances], stage)


def _component(var: CalibrationVariable, j: int, s_inv: np.ndarray, scale: float,
               free_var: float | None) -> ComponentAssessment:
    """The sigmas and shares of component ``j`` of ``var`` (``free_var``: its variance with the nuisances free)."""
    col = int(var.columns[j])
    prior = float(var.prior_sigma[j])
    var_post = float(s_inv[col, col])
    return ComponentAssessment(
        var.name, var.components[j], var.unit, float(var.estimate[j]), float(np.sqrt(scale * var_post) * var.to_unit),
        prior * var.to_unit, var_post / prior**2, None if free_var is None else free_var / prior**2,
        None if free_var is None else float(np.sqrt(scale * free_var) * var.to_unit))


def _correlations(rho: np.ndarray, rho_fix: np.ndarray, col: int, cols: np.ndarray, names: list[str],
                  ctx: Context) -> list[tuple[str, float]]:
    """``(name, rho)`` above the limit with the other calibration components and the fixes, strongest first.

    ``rho`` (C,) are the column's correlations with the calibration columns
    ``cols``, ``rho_fix`` (K, 6) those with the fixes.
    """
    out = [(n, float(r)) for n, r, c in zip(names, rho, cols) if c != col and abs(r) > CORRELATION_LIMIT]
    out += fix_correlation_summary(rho_fix, ctx.fix_strip_names)
    return sorted(out, key=lambda t: -abs(t[1]))


def of_results(results: Results) -> CalibrationDeterminability | None:
    """Determinability from an adjustment's results (None without covariances or calibration).

    Needs the joint covariance of fixes and calibration: available from the
    numpy Schur covariances (the default); with ``gtsam.Marginals`` it is
    queried as one joint marginal.
    """
    cov = results.covariances
    problem, solution = results.problem, results.solution
    layout = Layout.of(problem)
    if cov is None or not (layout.lever or layout.misalignment or layout.n_extra):
        return None
    s_inv = _joint_fix_calibration(cov, problem, layout)
    lin = solution.linearization  # the solver's, at the state with these weights (robust or not: least squares)
    if lin is None or lin.image_jp is None:
        lin = evaluate(problem, solution.state, True, solution.weights)
    gps_w = None if solution.weights is None else solution.weights.gps
    return assess(problem, solution.state, s_inv, cov.scale, nuisances(problem, lin, layout, gps_w))


def _joint_fix_calibration(cov: Covariances, problem: Problem, layout: Layout) -> np.ndarray:
    """The unscaled joint covariance of fixes and calibration from :class:`~ads40tri.solve.covariances.Covariances`."""
    from ads40tri.solve.elimination import SchurSystem

    if cov.method == "schur":
        assert isinstance(cov.source, SchurSystem)
        f = layout.size - layout.fix_offset  # with added factors, the user's variables follow the model's columns
        return cov.source.s_inv[:f, :f]
    import gtsam

    from ads40tri.solve.covariances import joint_marginal

    assert isinstance(cov.source, gtsam.Marginals)
    return joint_marginal(cov.source, layout.reduced_keys())


def before_solving(problem: Problem) -> CalibrationDeterminability | None:
    """Determinability at the initial values, before any adjustment (unit sigma0; one factorization).

    Raises
    ------
    SingularDesignError
        If the design is singular (then :func:`ads40tri.solve.lm.solve` would say so too).
    """
    from ads40tri.solve.elimination import factor_schur

    layout = Layout.of(problem)
    if not (layout.lever or layout.misalignment or layout.n_extra):
        return None
    lin = evaluate(problem, problem.initial, True)
    system = factor_schur(problem, lin, layout)
    return assess(problem, problem.initial, system.s_inv, 1.0, nuisances(problem, lin, layout), "before solving")


def summary_section(results: Results) -> dict[str, dict[str, object]]:
    """``{"determinability": ...}`` for ``summary.json``; ``assessed`` false (and why) without covariances or calibration."""
    found = of_results(results)
    if found is not None:
        return {"determinability": found.as_dict()}
    why = "covariances were not computed" if results.covariances is None else "no calibration variable is estimated"
    return {"determinability": {"assessed": False, "reason": why, "parameters": []}}


__all__ = [
    "CORRELATION_LIMIT",
    "PRIOR_ONLY_SHARE",
    "VERDICTS",
    "WEAK_SHARE",
    "CalibrationDeterminability",
    "CalibrationVariable",
    "ComponentAssessment",
    "assess",
    "before_solving",
    "calibration_variables",
    "of_results",
    "summary_section",
]
