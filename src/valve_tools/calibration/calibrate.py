"""Identify what the paper leaves out, against everything it publishes from its simulation.

``run`` fits each candidate family (``families``: the valve's mass, piston and stem plus
one command-pressure history) to the published figures (``objective``: Tables 1, 2, 4,
Table 3's published rows and the "fairly constant" phase-2 rate), compares the families by
BIC, and for the chosen one analyses identifiability and uncertainty (``uncertainty``),
predicts the withheld part of Table 3 with ranges and traces the trade-off between the
figures that still conflict. It returns plain data; ``calibration_record`` turns it into
the JSON stored as ``fmu_src/valve_model/reference_calibration.json`` (the model's and the
FMU's defaults, with the reference command-pressure history ``command_pressure`` read by
``valve_model.command.reference_history``), and ``write_command_csv`` writes that history
for ``fmpy simulate --input-file`` (``examples/reference_command_pressure.csv``; columns
time, p_command, p_upstream; absolute Pa).

The console command ``valve-calibrate`` (``valve_tools.cli.calibrate``) runs
this, writes those files and renders ``docs/calibration-results.md`` with its plots.

Deterministic: fixed start points, a seeded bootstrap, cached evaluations. Both cores are
used (a ``multiprocessing`` pool of ``workers`` processes evaluates the Jacobian's
columns and the profiles' points).
"""

import csv
import math
import sys
import time
from multiprocessing import Pool

import numpy as np

from valve_model import STANDARD_UPSTREAM_PRESSURE

from valve_tools.calibration import (alternatives, crossval, derivations, families, figure_table,
                                     identify, model_form, objective, plausibility, pneumatics,
                                     uncertainty)
from valve_tools.running.fmu_run import REFERENCE_CSV

EXAMPLE_CSV = REFERENCE_CSV
INTERNAL_STEP = families.CALIBRATION_STEP  # s, the RK4 step of the calibration's runs

#: Fixed start points per family (SI, in the order of ``families.unknowns``): where
#: exploratory fits from ``GENERIC_STARTS`` and earlier runs of this command ended
#: (``valve-calibrate --generic-starts`` fits from the generic ones, about an hour), so
#: that the default run polishes from there within its time budget.
STARTS = {
    "first_order_rise": ([0.845546, 0.0853684, 0.0461625, 3.98557e+06, 0.215771],),
    "two_stage_rise": ([0.999406, 0.0977134, 0.047781, 1.73047e+06, 0.00305477, 7.00962e+06, 0.376726],),
    "chamber_filling": ([0.375578, 0.0927344, 0.0485654, 4.35245e+06, 0.000454483, 7.6732e-06],),
}
GENERIC_STARTS = {
    "first_order_rise": ([0.5, 0.0900, 0.0464, 49.4e5, 0.285],),
    "two_stage_rise": ([0.6, 0.086, 0.045, 25e5, 0.05, 40e5, 0.4],),
    "chamber_filling": ([0.5, 0.095, 0.045, 38e5, 2e-4, 1.86e-5],),
}
MAX_NFEV = 20  # residual evaluations per family from STARTS (each with its Jacobian)
SLOPE_CAPS = (150.0, 200.0, 300.0, 500.0, 1000.0, 2000.0, 5000.0)  # bar/s, LP table


def _log(message):
    print(message, file=sys.stderr, flush=True)


def write_command_csv(history, path, stop_time=1.5, step=1e-3, times=None):
    """The history for fmpy's --input-file: time, p_command, p_upstream (Pa absolute).

    Sampled every ``step`` plus at ``times`` (a table's own points, so that fmpy's linear
    interpolation reproduces a tabulated history exactly).
    """
    grid = set(float(t) for t in np.round(np.arange(0.0, stop_time + step / 2, step), 9))
    if times is not None:
        grid |= {float(t) for t in times if t <= stop_time}
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(["time", "p_command", "p_upstream"])
        for t in sorted(grid):
            writer.writerow([repr(t), repr(float(history(t))), f"{STANDARD_UPSTREAM_PRESSURE:.1f}"])


def fit_families(pool, families_to_fit=families.FAMILIES, starts=None, max_nfev=MAX_NFEV,
                 log=_log, timing=None):
    """{family: identify.FitResult}: each family fitted from its start points (SI)."""
    timing = {} if timing is None else timing
    fits = {}
    for family in families_to_fit:
        t0 = time.perf_counter()
        fits[family] = identify.fit(family, (starts or STARTS)[family], pool=pool,
                                    max_nfev=max_nfev)
        timing[f"fit {family}"] = time.perf_counter() - t0
        log(f"{family}: cost {fits[family].cost:.6g}, {fits[family].evaluations} "
            f"evaluations, {timing[f'fit {family}']:.0f} s")
    return fits


def _timed(timing, name, function, *args):
    t0 = time.perf_counter()
    out = function(*args)
    timing[name] = time.perf_counter() - t0
    return out


def analyse_chosen(fit, fits, pool, timing):
    """What the chosen fit is analysed with, the full model at every point: cost profiles,
    the Pareto front, the withheld predictions (values and sensitivities), the free
    combination's scan, and the withheld entries at every alternative."""
    evaluator = identify.Evaluator(fit.family, fit.keys, pool)
    prof = _timed(timing, "profiles", uncertainty.profiles, fit, evaluator)
    front, front_keys = _timed(timing, "pareto", alternatives.pareto_points, fit, evaluator)
    preds = _timed(timing, "predictions", alternatives.predictions, fit, pool)
    scan = _timed(timing, "unidentified combination", alternatives.null_scan, fit, evaluator,
                  pool)
    jobs = {f"family {f}": (f, other.theta) for f, other in fits.items() if f != fit.family}
    jobs.update({f"Pareto x{p['weight']:g}": (fit.family, np.array(p["theta"]))
                 for p in front[1:] if p["valid"]})
    values = _timed(timing, "alternatives", alternatives._map, pool,
                    alternatives.withheld_figures, list(jobs.values()))
    withheld = dict(zip(jobs, values))
    withheld.update({f"free {p['t']:+.3g}": p["withheld"] for p in scan if p["valid"]})
    return {"profiles": prof, "pareto_points": front, "pareto_keys": front_keys,
            "predictions": preds, "null_scan": scan, "alternatives": withheld}


def uncertainty_summary(fit, profiles, scan):
    """(uncertainty dict, bootstrap replicates of delta ln theta) of a fit: singular
    values, verdicts, ranges of the unknowns (rounding, misfit, along the free
    combination; SI), the discrepancy of each class of figures, the profiles."""
    _, sv, vt = uncertainty.sensitivity(fit)
    reps = uncertainty.bootstrap(fit)
    scale = uncertainty.misfit_scale(fit)
    unc = {
        "singular_values": sv.tolist(), "right_singular_vectors": vt.tolist(),
        "linear_std_log": uncertainty.linear_std(fit).tolist(),
        "verdicts": uncertainty.verdicts(fit), "misfit_scale": scale,
        "ranges_rounding": uncertainty.ranges(fit, reps),
        "ranges_misfit": uncertainty.ranges(fit, reps, scale=max(scale, 1.0)),
        "discrepancy": model_form.discrepancy(fit),
        "profiles": profiles, "bootstrap": {"replicates": uncertainty.N_BOOTSTRAP,
                                            "seed": uncertainty.SEED},
    }
    unc.update(scan_summary(fit, scan))
    return unc, reps


def prediction_ranges(fit, raw, reps, withheld):
    """{withheld key: ``model_form.predict``} from the values and sensitivities at the
    optimum (``raw``) and the withheld entries at every alternative (``withheld``)."""
    disc = model_form.discrepancy(fit)
    out = {}
    for key, pred in raw.items():
        others = {name: values.get(key) for name, values in withheld.items()}
        out[key] = model_form.predict(pred["value"], pred["gradient_log"], reps,
                                      model_form.figure_class(key), disc, others)
    return out


def scan_summary(fit, scan):
    """The free combination's scan for the record: its points (without figures), the
    direction (ln theta) and each unknown's range over the valid points (SI)."""
    null = uncertainty.null_directions(fit)
    ranges = {}
    for j, u in enumerate(families.unknowns(fit.family)):
        values = [fit.theta[j]] + [p["theta"][j] for p in scan if p["valid"]]
        ranges[u.name] = [min(values), max(values)]
    return {"null_scan": [{k: v for k, v in p.items() if k != "figures"} for p in scan],
            "null_direction": null[-1].tolist() if null.size else None,
            "ranges_unidentified": ranges}


def hardware(fits, candidates):
    """{family: {"plausibility": ..., "pneumatics": ...}} of every family's identified set
    (``plausibility.check``, ``pneumatics.check``; SI)."""
    return {f: {"plausibility": plausibility.check(candidates[f].params),
                "pneumatics": pneumatics.check(candidates[f].params, candidates[f].history,
                                               fit.values["p_supply"])}
            for f, fit in fits.items()}


def paper_derivations(fit, candidate, checks):
    """The numbers of docs/calibration.md's derivations (``derivations``), the linear
    programme for the chosen fit's m, A_piston and supply."""
    params, p_supply = candidate.params, fit.values["p_supply"]
    line = pneumatics.LINE
    at_air = line.dead_volume(params.A_piston) + params.A_piston * params.x_air
    line_slope = pneumatics.rise_rate_limit(line, p_supply, at_air)
    return {"1": derivations.phase2_rate_2mm(),
            "2": derivations.phase1_rate_no_oil(params, p_supply, SLOPE_CAPS,
                                                checks["history_rate_after_crack"], line_slope),
            "3": derivations.constant_phase2_rates(),
            "4": derivations.phase2_rate_4mm(params.m, params.A_piston)}


def plot_data(fits, chosen, candidates, front, front_keys):
    """What the plots need that takes the model to compute: each family's history and the
    chosen 4 mm run's event instants (s); the Pareto front's (A, B, weight) points."""
    curves = [(families.FAMILY_TITLES[f], f, candidates[f].history, f == chosen) for f in fits]
    per = objective.opening(candidates[chosen].params, candidates[chosen].history)
    events = [("crack", per["t_open"]), ("oil reaches orifice", per["t_switch"]),
              ("full stroke (4 mm)", per["t_full"])]
    ka, kb = front_keys
    return {"curves": curves, "events": events,
            "t_end": min(1.2, (per["t_full"] or 0.4) + 0.45),
            "pareto": [(p["figures"][ka], p["figures"][kb], p["weight"]) for p in front
                       if p["figures"] is not None]}


def cross_validate_stored(record, workers=2, log=_log):
    """``crossval.cross_validate`` from a stored calibration's fits (no refit of them)."""
    with Pool(workers) as pool:
        return crossval.cross_validate(crossval.starts_of(record), pool, log)


def run(workers=2, log=_log, families_to_fit=families.FAMILIES, max_nfev=MAX_NFEV,
        starts=None, cross_validate=False):
    """Everything valve-calibrate computes, as a dict (no files written); with
    ``cross_validate`` also ``crossval.cross_validate`` (long)."""
    started = time.perf_counter()
    timing = {}
    with Pool(workers) as pool:
        fits = fit_families(pool, families_to_fit, starts, max_nfev, log, timing)
        comparison, chosen = identify.compare_families(fits)
        fit = fits[chosen]
        analysis = analyse_chosen(fit, fits, pool, timing)
        cv = (_timed(timing, "cross-validation", crossval.cross_validate,
                     {f: other.theta for f, other in fits.items()}, pool, log)
              if cross_validate else None)
    t0 = time.perf_counter()
    unc, reps = uncertainty_summary(fit, analysis["profiles"], analysis["null_scan"])
    preds = prediction_ranges(fit, analysis["predictions"], reps, analysis["alternatives"])
    candidates = {f: families.candidate(f, other.theta) for f, other in fits.items()}
    checks = hardware(fits, candidates)
    derivs = paper_derivations(fit, candidates[chosen], checks[chosen]["pneumatics"])
    timing["uncertainty, hardware, derivations"] = time.perf_counter() - t0
    plots = plot_data(fits, chosen, candidates, analysis["pareto_points"],
                      analysis["pareto_keys"])
    timing["total"] = time.perf_counter() - started
    return {"fits": fits, "comparison": comparison, "chosen": chosen,
            "candidate": candidates[chosen], "uncertainty": unc, "predictions": preds,
            "pareto": plots["pareto"], "pareto_keys": analysis["pareto_keys"],
            "pareto_points": analysis["pareto_points"],
            "cost_threshold": alternatives.cost_threshold(fit), "derivations": derivs,
            "hardware": checks, "figure_table": figure_table.build(fit.figures, preds),
            "cross_validation": cv, "plot_data": plots, "timing": timing}

def plain(value):
    """``value`` with tuples as lists, numpy numbers as Python's and infinities as None
    (for JSON)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no infinity: "no limit", "infinite"
    return value


def calibration_record(result):
    """The JSON written to reference_calibration.json (defaults of the model and the FMU)."""
    fit = result["fits"][result["chosen"]]
    cand = result["candidate"]
    params = cand.params
    unknowns = families.unknowns(fit.family)
    bound = result["hardware"][fit.family]["plausibility"]["mass"]["bound"]
    return plain({
        "about": "Identified by valve-calibrate (src/valve_tools/calibration/calibrate.py); see "
                 "docs/calibration.md and docs/calibration-results.md",
        "identified": {"m": params.m, "A_piston": params.A_piston, "A_stem": params.A_stem,
                       "A_piston1": params.A_piston1, "x_c": params.x_c},
        "family": fit.family,
        "unknowns": fit.values,
        "bounds": {u.name: [u.lower, u.upper] for u in unknowns},
        "on_bound": fit.on_bound(),
        "derived": {"D_piston": fit.values["D_piston"], "D_stem": fit.values["D_stem"],
                    "x_c": params.x_c, "preload": params.k * params.x_c, "m_max": bound},
        "command_pressure": cand.command_block(),
        "internal_step": INTERNAL_STEP,
        "weights": {"rule": "residual = (ours - paper) / (half the last printed digit)",
                    "scales": {t.key: t.scale for t in objective.TARGETS}},
        "figures": fit.figures,
        "figure_table": result["figure_table"],
        "comparison": {f: {k: v for k, v in c.items() if k != "starts"}
                       for f, c in result["comparison"].items()},
        "pareto": {"keys": result["pareto_keys"], "points": [
            {"weight": p["weight"], "fraction": p["fraction"], "cost": p["cost"],
             "valid": p["valid"],
             "values": [None if p["figures"] is None else p["figures"][k]
                        for k in result["pareto_keys"]]} for p in result["pareto_points"]]},
        "cost_threshold": result["cost_threshold"],
        "run_seconds": result["timing"]["total"] - result["timing"].get("cross-validation", 0.0),
        "uncertainty": {k: v for k, v in result["uncertainty"].items()
                        if k not in ("profiles", "right_singular_vectors")},
        "predictions": result["predictions"],
        "hardware": result["hardware"],
        "derivations": result["derivations"],
        "solver": {"method": "scipy.optimize.least_squares (trf), forward-difference "
                             "Jacobian", "message": fit.message,
                   "evaluations": fit.evaluations, "cost": fit.cost},
    })
