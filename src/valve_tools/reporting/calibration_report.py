"""Render what ``calibrate.run`` found: ``docs/calibration-results.md`` and its plots.

Presentation only: every number comes from the result of ``calibrate.run`` and the record
written to ``reference_calibration.json``. ``context`` formats them into the cells and
phrases of the Jinja2 template ``templates/calibration-results.md.j2``, which holds the
document's text; ``write_plots`` hands the data to ``calibration_plots``. Nothing here runs
the model.
"""

import math
from pathlib import Path

from jinja2 import Environment, PackageLoader, StrictUndefined

from valve_model import CRACK_PRESSURE_GAUGE

from valve_tools.calibration import families, objective
from valve_tools.figures.reference import TABLE_3, TABLE_3_WITHHELD
from valve_tools.reporting import calibration_plots

PLOTS = {"fig6": "calibration-fig6.png", "profiles": "calibration-profiles.png",
         "pareto": "calibration-pareto.png", "lp": "calibration-lp.png",
         "misfit": "calibration-misfit.png"}
TEMPLATE = "calibration-results.md.j2"
_ENVIRONMENT = Environment(loader=PackageLoader("valve_tools.reporting", "templates"),
                           autoescape=False, undefined=StrictUndefined, trim_blocks=True,
                           lstrip_blocks=True, keep_trailing_newline=True)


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


def _span(pair):
    return f"{100 * pair[0]:+.2f} to {100 * pair[1]:+.2f} %"


def write_plots(result, img):
    """The PNGs of ``PLOTS`` in the folder ``img`` (created if missing)."""
    img = Path(img)
    img.mkdir(parents=True, exist_ok=True)
    fits, chosen = result["fits"], result["chosen"]
    plot = result["plot_data"]
    calibration_plots.histories_figure(plot["curves"], CRACK_PRESSURE_GAUGE, plot["events"],
                                       img / PLOTS["fig6"], plot["t_end"])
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


def _comparison(result):
    rows = []
    for family, c in result["comparison"].items():
        rows.append((families.FAMILY_TITLES[family], len(c["unknowns"]), f"{c['cost']:.6g}",
                     f"{c['aic']:.6g}", f"{c['bic']:.6g}",
                     ", ".join(c["on_bound"]) or "none", c["evaluations"]))
    return rows


def _figures(result):
    fits, chosen = result["fits"], result["chosen"]
    fit = fits[chosen]
    rows = [("Table 1: crack pressure (gauge), 4 mm and 2 mm", "held exactly", "18.32 bar",
             f"{fit.figures['crack_pressure_4mm'] * 1e-5:.4f} bar", "+0.00 %", "-")]
    for target, r in zip(objective.TARGETS, fit.residuals):
        rows.append((target.label, f"{target.scale:.3g}" + ("" if target.unit == "1" else
                                                              f" {target.unit}"),
                     _fmt_value(target, target.value), _fmt_value(target, fit.figures[target.key]),
                     _diff(target, fit.figures[target.key]), f"{r:+.1f}"))
    extra = fit.figures
    others = [f"{families.FAMILY_TITLES[family]}: " + ", ".join(
        f"{t.key} {_fmt_value(t, f.figures.get(t.key))}" for t in objective.TARGETS)
        for family, f in fits.items() if family != chosen]
    return {"rows": rows, "others": others,
            "rate_end_phase1_2mm": f"{extra['rate_end_phase1_2mm']:.4g}",
            "rate_phase2_mean_4mm": f"{extra['rate_phase2_mean_4mm']:.4g}",
            "rate_phase2_mean_2mm": f"{extra['rate_phase2_mean_2mm']:.4g}",
            "rate_collar_2mm": f"{extra['rate_collar_2mm']:.4g}"}


def _identified(result, record):
    chosen = result["chosen"]
    fit = result["fits"][chosen]
    unc = result["uncertainty"]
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
    ident = record["identified"]
    derived = [
        ("A_piston", f"{ident['A_piston'] * 1e6:.1f} mm2", "pi/4 D_piston^2"),
        ("A_stem", f"{ident['A_stem'] * 1e6:.1f} mm2", "pi/4 D_stem^2"),
        ("A_piston1", f"{ident['A_piston1'] * 1e6:.1f} mm2", "A_piston - A_stem"),
        ("x_c", f"{ident['x_c'] * 1e3:.3f} mm", "crack at 18.32 bar gauge, Eq. (12)"),
        ("preload k x_c", f"{record['derived']['preload']:.0f} N", "k = 77,000 N/m"),
    ]
    sv = unc["singular_values"]
    return {"rows": rows, "derived": derived, "replicates": unc["bootstrap"]["replicates"],
            "seed": unc["bootstrap"]["seed"], "misfit_scale": f"{unc['misfit_scale']:.3g}",
            "singular_values": ", ".join(f"{s:.3g}" for s in sv),
            "condition": f"{sv[0] / sv[-1]:.3g}",
            "weakest": ", ".join(f"{u.name} {c:+.2f}" for u, c in zip(
                families.unknowns(chosen), unc["right_singular_vectors"][-1]))}


def _scan(result):
    chosen = result["chosen"]
    fit = result["fits"][chosen]
    scan = result["uncertainty"].get("null_scan") or []
    unknowns = families.unknowns(chosen)
    rows = [("0 (optimum)",) + tuple(u.show(x) for u, x in zip(unknowns, fit.theta))
            + (f"{fit.cost:.6g}",)]
    for p in scan:
        rows.append((f"{p['t']:+.3g}",) + tuple(u.show(x) for u, x in zip(unknowns, p["theta"]))
                    + ("model refuses (no preload)" if p.get("refused") else
                       f"{p['cost']:.6g}" + ("" if p["valid"] else " (beyond the threshold)"),))
    return {"points": bool(scan), "rows": rows, "header": tuple(u.name for u in unknowns),
            "cost": f"{fit.cost:.6g}", "threshold": f"{result['cost_threshold']:.4g}"}


def _plausibility(result):
    return [(families.FAMILY_TITLES[family], name, "ok" if ok else "**fails**", text)
            for family, checks in result["plausibility"].items()
            for name, (ok, text) in checks.items()]


def _prediction_keys(row):
    """(key adopted, key of the other reading, name of the other reading) of a Table 3 row."""
    if row.quantity == "k":
        return f"{row.key}:x_c", f"{row.key}:preload", "preload held"
    if row.quantity == "p_upstream":
        return f"{row.key}:absolute", f"{row.key}:gauge", "gauge"
    return row.key, None, None


def _predictions(result):
    preds = result["predictions"]
    rows = []
    for row in TABLE_3_WITHHELD:
        main_key, alt_key, alt = _prediction_keys(row)
        p = preds[main_key]
        rows.append((row.label, f"**{100 * p['value']:+.2f} %**", _span(p["range_rounding"]),
                     _span(p["range_misfit"]), _span(p["range_unidentified"]),
                     f"**{_span(p['range'])}**",
                     "-" if alt_key is None else f"{alt}: {100 * preds[alt_key]['value']:+.2f} %"))
    upstream = [(row.label, f"{100 * row.effect:+.2f} %",
                 f"{100 * preds[row.key + ':absolute']['value']:+.2f} %",
                 f"{100 * preds[row.key + ':gauge']['value']:+.2f} %")
                for row in TABLE_3 if row.quantity == "p_upstream" and not row.withheld]
    return {"rows": rows, "upstream": upstream}


def _pareto(result):
    ka, kb = result["pareto_keys"]
    ta, tb = objective.TARGETS_BY_KEY[ka], objective.TARGETS_BY_KEY[kb]
    return {"label_a": ta.label, "label_b": tb.label, "key_a": ka, "key_b": kb,
            "nfev": result["pareto_nfev"],
            "rows": [(f"{w:g}", _fmt_value(ta, a), _fmt_value(tb, b))
                     for a, b, w in sorted(result["pareto"], key=lambda p: p[2])]}


def _lp(result):
    st = result["lp_setting"]
    return {"m": f"{st['m']:.3g}", "A_piston": f"{st['A_piston'] * 1e6:.0f}",
            "p_supply": f"{st['p_supply'] * 1e-5:.3g}",
            "rows": [("no limit" if math.isinf(c) else f"{c:g}",
                      "infeasible" if v is None else f"{v:.3f}",
                      "-" if t1 is None else f"{t1:.4f}") for c, v, t1 in result["lp"]]}


def context(result, record):
    """The template's variables: every number of the document, formatted (dict)."""
    chosen = result["chosen"]
    fit = result["fits"][chosen]
    return {
        "plots": PLOTS, "internal_step": f"{record['internal_step']:g}",
        "chosen": chosen, "chosen_title": families.FAMILY_TITLES[chosen],
        "n_figures": fit.residuals.size, "comparison": _comparison(result),
        "figures": _figures(result), "identified": _identified(result, record),
        "scan": _scan(result), "plausibility": _plausibility(result),
        "predictions": _predictions(result), "pareto": _pareto(result), "lp": _lp(result),
        "solver": record["solver"]["method"],
        "runs": ", ".join(f"{family} {c['evaluations']} evaluations ({c['message']})"
                          for family, c in result["comparison"].items()),
    }


def render(result, record):
    """``docs/calibration-results.md`` as text."""
    return _ENVIRONMENT.get_template(TEMPLATE).render(context(result, record))


def write(result, record, path, img):
    """Write the Markdown results to ``path`` and the plots to the folder ``img``."""
    write_plots(result, img)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(result, record), encoding="utf-8")
    return path
