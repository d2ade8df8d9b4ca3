"""The summary of an adjustment as the lines the command line prints."""

from __future__ import annotations

from ads40tri.report.epochs import epoch_lines


def with_verdict(value: float, sigma: float | None, verdict: str) -> str:
    """``value±sigma``, with the verdict when the component is not determined."""
    text = f"{value:.4f}" + ("" if sigma is None else f"±{sigma:.4f}")
    return text if verdict == "determined" else f"{text} ({verdict})"


def summary_text(s: dict) -> str:
    """The lines ``adjust`` prints about a summary (``summary.json``'s content)."""
    cp = s["check_points"]
    lines = [
        f"sigma0 {s['sigma0']:.3f} ({'converged' if s['converged'] else 'NOT converged'} after "
        f"{s['iterations']} iterations), redundancy {s['redundancy']}",
        f"{s['n_image_observations']} image observations, {s['n_points']} points, {s['n_fixes']} fixes, "
        f"GSD {s['gsd_m']:.3f} m",
    ]
    held = s.get("heights_held")
    if held:
        lines.append(f"heights held: {held['points']} points held in height alone (vertical control, median sigma "
                     f"{held['sigma_m']:g} m), e.g. at their a priori heights as jigsaw's radius=no")
    lines += epoch_lines(s)  # sigmas per fix and GPS outages
    if cp["count"]:
        r = cp["rmse_m"]
        g = cp["rmse_gsd"]
        lines.append(f"check points ({cp['count']}): RMSE x {r[0]:.3f} y {r[1]:.3f} z {r[2]:.3f} m "
                     f"({g[0]:.2f} / {g[1]:.2f} / {g[2]:.2f} GSD)")
    verdicts = {p["name"]: p["verdict"] for p in s.get("determinability", {}).get("parameters", [])}
    for key, unit, comps in (("misalignment_deg", "deg", ("omega", "phi", "kappa")), ("lever_arm_m", "m", "xyz")):
        c = s[key]
        if c["estimated"]:
            name = key.split('_')[0].replace('lever', 'lever arm')
            vals = ", ".join(with_verdict(v, e, verdicts.get(f"{name} {n}", "determined"))
                             for v, e, n in zip(c["values"], c["sigmas"], comps))
            lines.append(f"{name} ({unit}): {vals}")
    extra = s.get("additional_parameters", {}).get("parameters", [])
    if extra:
        lines.append(f"additional parameters ({len(extra)}): summary.json, 'additional_parameters'")
        datum = s["additional_parameters"].get("datum")
        if datum is not None:
            def shown(v: float, e: float | None, k: float, fmt: str) -> str:
                if e is None or e != e:  # None or NaN without covariances
                    return f"{v * k:{fmt}}"
                return f"{v * k:{fmt}}±{e * k:{fmt}}"

            rot, sh, sc = datum["rotation_rad"], datum["shift_m"], datum["scale_ppm"]
            lines.append("datum: rotation (urad) "
                         + ", ".join(shown(v, e, 1e6, ".1f") for v, e in zip(rot["values"], rot["sigmas"]))
                         + "; shift (m) " + ", ".join(shown(v, e, 1.0, ".3f") for v, e in zip(sh["values"], sh["sigmas"]))
                         + f"; scale {shown(sc['value'], sc['sigma'], 1.0, '.1f')} ppm")
    for p in s.get("determinability", {}).get("parameters", []):
        if p["verdict"] != "determined":
            lines.append(f"{p['name']} {p['verdict']}: {p['reasons'][0]} (summary.json, 'determinability')")
    vc = s.get("variance_components")
    if vc:
        parts = [f"{g} {v['sigma_factor']:.3f}" + ("" if v["estimated"] else " (not estimated)")
                 for g, v in vc.items() if g != "_meta"]
        lines.append("variance components (sigma factors): " + ", ".join(parts))
    gm = s.get("gps_imu_errors_estimated")
    if gm:
        lines.append("GPS/IMU errors estimated: " + "; ".join(markov_text(g, gm[g]) for g in ("gps", "imu")))
    if s.get("blunders_flagged"):
        k = s["blunders_by_kind"]
        lines.append(f"flagged as blunders: {s['blunders_flagged']} (image {k['image']}, GPS {k['gps']}, "
                     f"IMU {k['imu']}, control {k['control']}); see blunders.csv")
    if "results" in s:
        lines.append(f"results in {s['results']}")
    return "\n".join(lines)


def markov_text(group: str, e: dict) -> str:
    """One group's selected GPS/IMU error model: sigma factor, correlation time with their precision, the test of tau -> 0."""
    sd = e.get("sigma_factor_sd")
    text = f"{group.upper()} sigma x {e['sigma_factor']:.3f}" + (f"±{sd:.3f}" if sd is not None else "")
    test = e.get("tau_test")
    if test is not None and not test["correlated"]:
        return text + (f", white: tau -> 0 not rejected (-2 log L_R gain {test['gain']:.1f} < {test['critical_value']:.2f}"
                       f" at {test['size']:g}; estimated tau {e['correlated_estimate']['tau_s']:.2g} s not used)")
    if e.get("tau_at_lower_bound"):
        return text + f", tau {e['tau_s']:.2g} s (lower end of the search: independent from fix to fix)"
    iv = e.get("tau_interval_95_s")
    text += f", tau {e['tau_s']:.1f} s" + (f" (95% {iv[0]:.1f}..{iv[1]:.1f} s)" if iv else " (not determined)")
    if test is not None:
        text += f", gain over white {test['gain']:.1f} >= {test['critical_value']:.2f}"
    return text


MARKOV_INTRO = ("GPS/IMU errors as Gauss-Markov processes, sigma and correlation time estimated (restricted likelihood), "
                "then per group the test of tau -> 0 (gain in -2 log L_R of the group correlated over it white, against "
                "the critical value of the 50:50 mixture of chi2(0) and chi2(1)); a group not significantly correlated "
                "is white (tau 0):")
MARKOV_HEADER = ("group", "model", "sigma factor", "std error", "tau (s)", "tau 95% (s)", "gain", "critical value")


def markov_rows(gm: dict) -> list[list[str]]:
    """The rows of the report's table of the estimated GPS/IMU error models (``gps_imu_errors_estimated``)."""
    def num(v: object, fmt: str) -> str:
        return "n/a" if v is None else format(float(v), fmt)  # type: ignore[arg-type]

    rows = []
    for g in ("gps", "imu"):
        e, test = gm[g], gm[g].get("tau_test") or {}
        iv = e.get("tau_interval_95_s")
        interval = ("white (not estimated)" if e.get("model") == "white" else "lower end: white"
                    if e.get("tau_at_lower_bound") else "{:.1f}..{:.1f}".format(*iv) if iv else "n/a")
        rows.append([g, e.get("model", "n/a"), num(e["sigma_factor"], ".3f"), num(e.get("sigma_factor_sd"), ".3f"),
                     num(e["tau_s"], ".2f"), interval, num(test.get("gain"), ".1f"), num(test.get("critical_value"), ".2f")])
    return rows


__all__ = ["MARKOV_HEADER", "MARKOV_INTRO", "markov_rows", "markov_text", "summary_text", "with_verdict"]
