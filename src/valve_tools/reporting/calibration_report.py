"""Write what ``calibrate.run`` found: ``docs/calibration-results.md`` and its plots.

Formatting only: every number comes from the result of ``calibrate.run`` and the record
written to ``reference_calibration.json``.
"""

import math
from pathlib import Path

from valve_model import CRACK_PRESSURE_GAUGE

from valve_tools.reporting import calibration_plots
from valve_tools.calibration import families, objective
from valve_tools.figures.reference import TABLE_3, TABLE_3_WITHHELD

PLOTS = {"fig6": "calibration-fig6.png", "profiles": "calibration-profiles.png",
         "pareto": "calibration-pareto.png", "lp": "calibration-lp.png",
         "misfit": "calibration-misfit.png"}


def _fmt_value(target, value):
    if value is None:
        return "-"
    if target.unit == "1" and target.source == "Table 3":
        return f"{100 * value:+.2f} %"
    if target.unit == "1":
        return f"{value:.3f}"
    return f"{value:.5g} {target.unit}"


def _diff(target, value):
    if value is None:
        return "-"
    if target.source == "Table 3":
        return f"{100 * (value - target.value):+.2f} pp"
    if target.source == "text":
        return f"{value - target.value:+.3f}"
    return f"{100 * (value - target.value) / target.value:+.2f} %"


def _table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out


def write_plots(result, img):
    img = Path(img)
    img.mkdir(parents=True, exist_ok=True)
    fits, chosen = result["fits"], result["chosen"]
    curves = []
    for family, fit in fits.items():
        cand = result["candidate"] if family == chosen else families.candidate(family, fit.theta)
        curves.append((families.FAMILY_TITLES[family], family, cand.history, family == chosen))
    per = objective.opening(result["candidate"].params, result["candidate"].history)
    events = [("crack", per["t_open"]), ("oil reaches orifice", per["t_switch"]),
              ("full stroke (4 mm)", per["t_full"])]
    t_end = min(1.2, (per["t_full"] or 0.4) + 0.45)
    calibration_plots.histories_figure(curves, CRACK_PRESSURE_GAUGE, events,
                                       img / PLOTS["fig6"], t_end)
    fit = fits[chosen]
    calibration_plots.profiles_figure(result["uncertainty"]["profiles"],
                                      families.unknowns(chosen), fit.theta, fit.on_bound(),
                                      img / PLOTS["profiles"])
    ka, kb = result["pareto_keys"]
    calibration_plots.pareto_figure(result["pareto"], (objective.TARGETS_BY_KEY[ka].label,
                                                      objective.TARGETS_BY_KEY[kb].label),
                                    img / PLOTS["pareto"],
                                    (objective.TARGETS_BY_KEY[ka].value,
                                     objective.TARGETS_BY_KEY[kb].value))
    calibration_plots.lp_figure([(c, v) for c, v, _ in result["lp"]], img / PLOTS["lp"])
    labels = [t.label for t in objective.TARGETS]
    calibration_plots.misfit_figure(
        [(f, families.FAMILY_TITLES[f], fits[f].residuals) for f in fits], labels,
        img / PLOTS["misfit"])


def write(result, record, path, img):
    """Write the Markdown results and the plots."""
    write_plots(result, img)
    path = Path(path)
    fits, chosen, comparison = result["fits"], result["chosen"], result["comparison"]
    fit = fits[chosen]
    unc = result["uncertainty"]
    lines = ["# Calibration results", "",
             "Written by `valve-calibrate` (`src/valve_tools/calibration/calibrate.py`); method and "
             "reasoning in [calibration.md](calibration.md). Figures come from the plain model "
             "(`valve_model`) with its exact event instants, the command-pressure history as a "
             f"function of time and the internal step h = {record['internal_step']:g} s.", "",
             f"Chosen command-pressure family: **{families.FAMILY_TITLES[chosen]}** "
             f"(`{chosen}`), by the smallest BIC.", ""]

    # --- model comparison
    lines += ["## Model comparison", "",
              "Residual r = (ours - paper) / (half the last printed digit); cost = sum r^2 / 2; "
              "chi2 = 3 sum r^2 (rounding errors uniform within half a digit, variance 1/3); "
              f"AIC = chi2 + 2 p, BIC = chi2 + p ln n, n = {fit.residuals.size} figures.", ""]
    rows = []
    for family, c in comparison.items():
        rows.append((families.FAMILY_TITLES[family], len(c["unknowns"]), f"{c['cost']:.6g}",
                     f"{c['aic']:.6g}", f"{c['bic']:.6g}",
                     ", ".join(c["on_bound"]) or "none", c["evaluations"]))
    lines += _table(("family", "unknowns p", "cost", "AIC", "BIC", "on a bound", "evaluations"),
                    rows)
    lines += ["", f"![Residuals of each family](img/{PLOTS['misfit']})", ""]

    # --- figure table
    lines += ["## Every published figure against ours (chosen family)", ""]
    rows = [("Table 1: crack pressure (gauge), 4 mm and 2 mm", "held exactly", "18.32 bar",
             f"{fit.figures['crack_pressure_4mm'] * 1e-5:.4f} bar", "+0.00 %", "-")]
    for target, r in zip(objective.TARGETS, fit.residuals):
        rows.append((target.label, f"{target.scale:.3g}" + ("" if target.unit == "1" else
                                                              f" {target.unit}"),
                     _fmt_value(target, target.value), _fmt_value(target, fit.figures[target.key]),
                     _diff(target, fit.figures[target.key]), f"{r:+.1f}"))
    lines += _table(("figure", "residual unit (half a digit)", "paper", "ours", "difference",
                     "r"), rows)
    extra = fit.figures
    lines += ["", "Reported, not fitted: the rate at the end of phase 1 with the 2 mm orifice "
              f"{extra['rate_end_phase1_2mm']:.4g} m/s (the same air phase as 4 mm); mean "
              f"phase-2 rates {extra['rate_phase2_mean_4mm']:.4g} m/s (4 mm) and "
              f"{extra['rate_phase2_mean_2mm']:.4g} m/s (2 mm); arrival at the collar with "
              f"2 mm {extra['rate_collar_2mm']:.4g} m/s.", ""]
    for family, f in fits.items():
        if family == chosen:
            continue
        lines.append(f"- {families.FAMILY_TITLES[family]}: " + ", ".join(
            f"{t.key} {_fmt_value(t, f.figures.get(t.key))}" for t in objective.TARGETS))
    lines.append("")

    # --- identified values
    lines += ["## Identified values", "",
              "Ranges: 95 % of a bootstrap over the figures' rounding (each target redrawn "
              f"uniformly within half its last digit, {unc['bootstrap']['replicates']} "
              f"replicates, seed {unc['bootstrap']['seed']}, linearised refits) and the same "
              f"scaled by the misfit (root-mean-square residual {unc['misfit_scale']:.3g}: "
              "where the model misses the figures by more than their rounding, the misfit is "
              "the larger uncertainty).", ""]
    rows = []
    for u in families.unknowns(chosen):
        value = fit.values[u.name]
        lo, hi = unc["ranges_rounding"][u.name]
        lo2, hi2 = unc["ranges_misfit"][u.name]
        bound = " **(on a bound)**" if u.name in fit.on_bound() else ""
        lo3, hi3 = unc.get("ranges_unidentified", {}).get(u.name, (value, value))
        rows.append((u.name, u.meaning, f"{u.show(u.lower)} to {u.show(u.upper)}",
                     u.show(value, 5) + bound, f"{u.show(lo)} to {u.show(hi)}",
                     f"{u.show(lo2)} to {u.show(hi2)}", f"{u.show(lo3)} to {u.show(hi3)}",
                     unc["verdicts"][u.name]))
    lines += _table(("unknown", "meaning", "plausibility bounds", "identified",
                     "range (rounding)", "range (misfit)", "along the free combination",
                     "identifiability"), rows)
    ident = record["identified"]
    lines += ["", "Model quantities that follow:", ""]
    lines += _table(("quantity", "value", "how"), [
        ("A_piston", f"{ident['A_piston'] * 1e6:.1f} mm2", "pi/4 D_piston^2"),
        ("A_stem", f"{ident['A_stem'] * 1e6:.1f} mm2", "pi/4 D_stem^2"),
        ("A_piston1", f"{ident['A_piston1'] * 1e6:.1f} mm2", "A_piston - A_stem"),
        ("x_c", f"{ident['x_c'] * 1e3:.3f} mm", "crack at 18.32 bar gauge, Eq. (12)"),
        ("preload k x_c", f"{record['derived']['preload']:.0f} N", "k = 77,000 N/m"),
    ])
    sv = unc["singular_values"]
    lines += ["", "Singular values of the sensitivity matrix dr / d ln(theta) (residual units "
              "per unit change of ln theta): " + ", ".join(f"{s:.3g}" for s in sv)
              + f" (condition number {sv[0] / sv[-1]:.3g}). The weakest combination "
              "(right singular vector of the smallest): " + ", ".join(
                  f"{u.name} {c:+.2f}" for u, c in zip(families.unknowns(chosen),
                                                      unc["right_singular_vectors"][-1])) + ".",
              "", f"![Cost profiles](img/{PLOTS['profiles']})", ""]
    scan = unc.get("null_scan") or []
    if scan:
        names = [u.name for u in families.unknowns(chosen)]
        lines += ["The combination the figures leave free (singular value below "
                  "1: moving along it by a factor e changes no figure by half a printed digit), "
                  "scanned with the full model towards the plausibility bounds (cost at the "
                  f"optimum {fit.cost:.6g}; points within {result['cost_threshold']:.4g} of it "
                  "count for the ranges: a chi-square of one degree of freedom at 95 % with "
                  "the residuals scaled by the misfit):", ""]
        rows = [("0 (optimum)",) + tuple(families.unknowns(chosen)[j].show(fit.theta[j])
                                         for j in range(len(names))) + (f"{fit.cost:.6g}",)]
        for p in scan:
            rows.append((f"{p['t']:+.3g}",) + tuple(families.unknowns(chosen)[j].show(
                p["theta"][j]) for j in range(len(names)))
                + ("model refuses (no preload)" if p.get("refused") else
                   f"{p['cost']:.6g}" + ("" if p["valid"] else " (beyond the threshold)"),))
        lines += _table(("move of ln theta",) + tuple(names) + ("cost",), rows)
        lines.append("")

    # --- plausibility
    lines += ["## Plausibility of every identified set", ""]
    rows = []
    for family, checks in result["plausibility"].items():
        for name, (ok, text) in checks.items():
            rows.append((families.FAMILY_TITLES[family], name, "ok" if ok else "**fails**", text))
    lines += _table(("family", "check", "verdict", "values"), rows)
    lines.append("")

    # --- predictions
    lines += ["## Prediction of the withheld Table 3 values", "",
              "Written before anyone compares them with the paper. Relative change of the 4 mm "
              "opening duration; ranges as for the identified values (rounding / misfit). "
              "Readings adopted: spring row with x_c held (same hardware), upstream row as "
              "absolute pressure; the other reading beside it.", ""]
    preds = result["predictions"]
    rows = []
    for row in TABLE_3_WITHHELD:
        if row.quantity == "k":
            main_key, alt_key, alt = f"{row.key}:x_c", f"{row.key}:preload", "preload held"
        elif row.quantity == "p_upstream":
            main_key, alt_key, alt = f"{row.key}:absolute", f"{row.key}:gauge", "gauge"
        else:
            main_key, alt_key, alt = row.key, None, None
        p = preds[main_key]

        def span(pair):
            return f"{100 * pair[0]:+.2f} to {100 * pair[1]:+.2f} %"

        rows.append((row.label, f"**{100 * p['value']:+.2f} %**", span(p["range_rounding"]),
                     span(p["range_misfit"]), span(p["range_unidentified"]),
                     f"**{span(p['range'])}**",
                     "-" if alt_key is None else f"{alt}: {100 * preds[alt_key]['value']:+.2f} %"))
    lines += _table(("row", "prediction", "range (rounding)", "range (misfit)",
                     "along the free combination", "range (all)", "other reading"), rows)
    lines += ["", "Range (all): the misfit range widened by the spread along the combination "
              "of unknowns the figures leave free (see *Identified values*), each point of that "
              "scan evaluated with the full model.", ""]
    rows = []
    for row in TABLE_3:
        if row.quantity == "p_upstream" and not row.withheld:
            rows.append((row.label, f"{100 * row.effect:+.2f} %",
                         f"{100 * preds[row.key + ':absolute']['value']:+.2f} %",
                         f"{100 * preds[row.key + ':gauge']['value']:+.2f} %"))
    lines += ["", "Published upstream rows under both readings (the adopted one is fitted):", ""]
    lines += _table(("row", "paper", "absolute (fitted)", "gauge"), rows)
    lines.append("")

    # --- conflicts
    ka, kb = result["pareto_keys"]
    lines += ["## Where the figures still pull against each other", "",
              f"{objective.TARGETS_BY_KEY[ka].label} weighted more or less than its digits "
              "say (the fit rerun from the optimum with that residual multiplied by the square "
              f"root of the weight, {result['pareto_nfev']} evaluations each), against the "
              f"figure it pushes away most, {objective.TARGETS_BY_KEY[kb].label}:", ""]
    ta, tb = objective.TARGETS_BY_KEY[ka], objective.TARGETS_BY_KEY[kb]
    lines += _table(("weight", ka, kb), [
        (f"{w:g}", _fmt_value(ta, a), _fmt_value(tb, b))
        for a, b, w in sorted(result["pareto"], key=lambda p: p[2])])
    lines += ["", f"![Pareto front](img/{PLOTS['pareto']})", ""]

    # --- LP
    st = result["lp_setting"]
    lines += ["## The linear programme: 1.31 m/s at 15 mm and 0.024 s without oil", "",
              f"Smallest rate at 15 mm for a no-oil opening of 0.024 s, for the chosen m = "
              f"{st['m']:.3g} kg, A_piston = {st['A_piston'] * 1e6:.0f} mm2 and a command "
              f"pressure at most the supply {st['p_supply'] * 1e-5:.3g} bar, against the "
              "largest slope of the command pressure (`valve_tools.calibration.lp_bound`):", ""]
    lines += _table(("largest slope (bar/s)", "smallest rate at 15 mm (m/s)", "at t1 (s)"), [
        ("no limit" if math.isinf(c) else f"{c:g}", "infeasible" if v is None else f"{v:.3f}",
         "-" if t1 is None else f"{t1:.4f}") for c, v, t1 in result["lp"]])
    lines += ["", f"![LP bound](img/{PLOTS['lp']})", "",
              f"![Reconstructed Fig. 6](img/{PLOTS['fig6']})", ""]

    # --- timing
    lines += ["## Run", "", "Solver: " + record["solver"]["method"] + "; " + ", ".join(
        f"{family} {c['evaluations']} evaluations ({c['message']})"
        for family, c in comparison.items()) + ".", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
