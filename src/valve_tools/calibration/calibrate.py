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

The console command ``valve-calibrate`` (``valve_tools.reporting.calibration_cli``) runs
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

from valve_tools.calibration import families, identify, lp_bound, objective, plausibility, uncertainty
from valve_tools.running.fmu_run import REFERENCE_CSV
from valve_tools.figures.reference import TABLE_3, TABLE_3_WITHHELD

EXAMPLE_CSV = REFERENCE_CSV
INTERNAL_STEP = families.CALIBRATION_STEP  # s, the RK4 step of the calibration's runs

#: Fixed start points per family (SI, in the order of ``families.unknowns``): where
#: exploratory fits from ``GENERIC_STARTS`` and earlier runs of this command ended
#: (``valve-calibrate --generic-starts`` fits from the generic ones, about an hour), so
#: that the default run polishes from there within its time budget.
STARTS = {
    "first_order_rise": ([6.80672, 0.0853958, 0.0462132, 3.9842e+06, 0.215765],),
    "two_stage_rise": ([10.2311, 0.0926171, 0.0375869, 1.68332e+06, 0.00436602, 7.38675e+06, 0.379816],),
    "chamber_filling": ([3.61866, 0.0926642, 0.0485946, 4.35652e+06, 0.000461856, 7.57907e-06],),
}
GENERIC_STARTS = {
    "first_order_rise": ([4.17, 0.0900, 0.0464, 49.4e5, 0.285],),
    "two_stage_rise": ([5.0, 0.086, 0.045, 25e5, 0.05, 40e5, 0.4],),
    "chamber_filling": ([4.0, 0.095, 0.045, 38e5, 2e-4, 1.86e-5],),
}
MAX_NFEV = 20  # residual evaluations per family from STARTS (each with its Jacobian)
PARETO_WEIGHTS = (0.3, 3.0, 10.0, 30.0)  # weight of the first figure of the front
PARETO_NFEV = 3  # evaluations of each reweighted refit, from the optimum
SLOPE_CAPS = (150.0, 200.0, 300.0, 500.0, 1000.0, 2000.0, 5000.0)  # bar/s, LP table


def _log(message):
    print(message, file=sys.stderr, flush=True)


def information_criteria(fit):
    """(chi2, AIC, BIC): chi2 = 3 sum r^2, rounding errors uniform within half a digit."""
    n, p = fit.residuals.size, fit.theta.size
    chi2 = 3.0 * float(fit.residuals @ fit.residuals)
    return chi2, chi2 + 2.0 * p, chi2 + p * math.log(n)


def predictions(fit, pool, log=_log):
    """Withheld Table 3 rows: value at the optimum, d value / d ln theta, both readings."""
    family = fit.family
    z0 = identify.to_unit(family, fit.theta)
    points = [z0] + [z0 + np.eye(z0.size)[j] * (identify.DIFF_STEP if z0[j] + identify.DIFF_STEP
                                                 <= 1.0 else -identify.DIFF_STEP)
                     for j in range(z0.size)]
    jobs = [(family, identify.from_unit(family, z)) for z in points]
    results = pool.map(_withheld_figures, jobs) if pool is not None else [
        _withheld_figures(job) for job in jobs]
    base = results[0]
    dz = np.array([points[j + 1][j] - z0[j] for j in range(z0.size)])
    dlog_dz = uncertainty.dlog_dz(family, fit.theta)
    out = {}
    for key in base:
        grad = np.array([(results[j + 1][key] - base[key]) / dz[j] for j in range(z0.size)])
        out[key] = {"value": base[key], "gradient_log": (grad / dlog_dz).tolist()}
    log(f"  predictions: {len(jobs)} evaluations")
    return out


def _withheld_figures(job):
    """Every Table 3 row that is withheld or has a second reading, at one point (SI theta)."""
    family, theta = job
    try:
        cand = families.candidate(family, theta)
    except ValueError:  # outside what the model accepts (e.g. no preload): no figures
        return {}
    base = objective.opening(cand.params, cand.history)
    figs = {}
    springs = [r for r in TABLE_3_WITHHELD if r.quantity == "k"]
    for hold in ("x_c", "preload"):
        for key, value in objective.table3_effects(cand.params, cand.history, springs,
                                                   spring_hold=hold, base=base).items():
            figs[f"{key}:{hold}"] = value
    upstream = [r for r in TABLE_3 if r.quantity == "p_upstream"]
    for basis in ("absolute", "gauge"):
        for key, value in objective.table3_effects(cand.params, cand.history, upstream,
                                                   upstream_basis=basis, base=base).items():
            figs[f"{key}:{basis}"] = value
    others = [r for r in TABLE_3_WITHHELD if r.quantity in ("x_air", "rho_oil")]
    figs.update(objective.table3_effects(cand.params, cand.history, others, base=base))
    return figs


def _reweighted_step(fit, index, weight):
    """Linearised refit from the optimum with residual ``index`` weighted by ``weight``
    (combinations the figures leave free, ``uncertainty.CUTOFF``, are not moved)."""
    scale = np.ones(fit.residuals.size)
    scale[index] = math.sqrt(weight)
    dlog = uncertainty.dlog_dz(fit.family, fit.theta)
    J = fit.jacobian / dlog[None, :] * scale[:, None]
    s = np.linalg.svd(J, compute_uv=False)
    step_log = -np.linalg.pinv(J, rcond=min(1.0, uncertainty.CUTOFF / s[0])) @ (
        fit.residuals * scale)
    return np.clip(identify.to_unit(fit.family, fit.theta) + step_log / dlog, 0.0, 1.0)


#: The figure whose trade-off the Pareto front shows: Table 2's 1.31 m/s, the figure that
#: the linear programme says a smooth history cannot meet together with Table 4's 0.024 s.
PARETO_FIGURE = "rate_end_phase1_4mm"


def pareto_keys(fit, first=PARETO_FIGURE):
    """``first`` and the figure whose residual grows most (linearised) when ``first`` is
    weighted ten times: the one it pulls hardest against at the optimum."""
    keys = list(fit.keys)
    free = [i for i, k in enumerate(keys) if not k.startswith("duration_4mm")
            and not k.startswith("duration_2mm")]
    a = keys.index(first)
    dz = _reweighted_step(fit, a, 10.0) - identify.to_unit(fit.family, fit.theta)
    grown = np.abs(fit.residuals + fit.jacobian @ dz) - np.abs(fit.residuals)
    b = max((i for i in free if i != a), key=lambda i: grown[i])
    return keys[a], keys[b]


def pareto(fit, pool, weights=PARETO_WEIGHTS, max_nfev=PARETO_NFEV):
    """Points of the trade-off between the two figures of ``pareto_keys``: the fit rerun
    from its optimum with the first figure's residual weighted (``identify.fit``, at most
    ``max_nfev`` evaluations each): [(A, B, weight of A)], and the keys."""
    ka, kb = pareto_keys(fit)
    index = list(fit.keys).index(ka)
    points = [(fit.figures[ka], fit.figures[kb], 1.0)]
    for w in weights:
        scale = np.ones(len(fit.keys))
        scale[index] = math.sqrt(w)
        refit = identify.fit(fit.family, [fit.theta], pool=pool, keys=fit.keys,
                             max_nfev=max_nfev, scale=scale)
        if refit.figures is not None:
            points.append((refit.figures[ka], refit.figures[kb], w))
    return points, (ka, kb)


NULL_POINTS = (-0.2, -0.06, -0.02, 0.02, 0.06, 0.2)  # fractions of the span inside the bounds


def cost_threshold(fit):
    """Largest cost rise still compatible with the figures: 1.92 s^2 (a chi-square of one
    degree of freedom at 95 %, 3.84 / 2, in residuals scaled by the misfit s >= 1)."""
    return 1.92 * max(uncertainty.misfit_scale(fit), 1.0) ** 2


def null_scan(fit, evaluator, pool):
    """The full model along the weakest combination the figures leave free (if any):
    [{"t": move of ln theta, "theta": SI, "cost": cost, "withheld": {key: value}}]."""
    null = uncertainty.null_directions(fit)
    if not null.size:
        return []
    direction = null[-1]
    lo, hi = uncertainty.null_span(fit, direction)
    ts = [f * (hi if f > 0 else -lo) for f in NULL_POINTS]
    thetas = [fit.theta * np.exp(t * direction) for t in ts]
    thetas = [np.clip(th, [u.lower for u in families.unknowns(fit.family)],
                      [u.upper for u in families.unknowns(fit.family)]) for th in thetas]
    results = evaluator.many([identify.to_unit(fit.family, th) for th in thetas])
    jobs = [(fit.family, th) for th in thetas]
    withheld = pool.map(_withheld_figures, jobs) if pool is not None else [
        _withheld_figures(j) for j in jobs]
    limit = fit.cost + cost_threshold(fit)
    return [{"t": float(t), "theta": th.tolist(), "cost": 0.5 * float(r @ r),
             "figures": figs, "withheld": w, "refused": figs is None,
             "valid": figs is not None and 0.5 * float(r @ r) <= limit}
            for t, th, (r, figs), w in zip(ts, thetas, results, withheld)]


def lp_table(fit, caps=SLOPE_CAPS):
    """[(slope cap bar/s, smallest rate at 15 mm m/s)] for the fit's m, A_piston, supply."""
    params = families.candidate(fit.family, fit.theta).params
    w = math.sqrt(params.k / params.m)
    p_supply = fit.values.get("p_supply", 50e5)
    p_crack = params.p_ambient + params.crack_pressure_gauge()
    u_max = params.A_piston * (p_supply - p_crack) / params.m
    rows = []
    for cap in caps + (math.inf,):
        rate = None if math.isinf(cap) else params.A_piston * cap * 1e5 / params.m
        v, t1, _ = lp_bound.minimum_rate(w, dt=2.5e-4, rate_cap=rate, u_max=u_max,
                                         t1_grid=np.arange(0.010, 0.0236, 0.0005))
        rows.append((cap, v, t1))
    return rows, {"m": params.m, "A_piston": params.A_piston, "p_supply": p_supply,
                  "u_max": u_max, "omega": w}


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


def compare_families(fits):
    """({family: cost, chi2, AIC, BIC, unknowns, figures, ...}, the family of least BIC)."""
    comparison = {}
    for family, fit in fits.items():
        chi2, aic, bic = information_criteria(fit)
        comparison[family] = {"cost": fit.cost, "chi2": chi2, "aic": aic, "bic": bic,
                              "unknowns": fit.values, "on_bound": fit.on_bound(),
                              "figures": fit.figures, "residuals": fit.residuals.tolist(),
                              "evaluations": fit.evaluations, "message": fit.message,
                              "starts": fit.history}
    return comparison, min(fits, key=lambda f: comparison[f]["bic"])


def _timed(timing, name, function, *args):
    t0 = time.perf_counter()
    out = function(*args)
    timing[name] = time.perf_counter() - t0
    return out


def analyse_chosen(fit, pool, log=_log, timing=None):
    """Profiles, Pareto front, withheld predictions and the free combination's scan of the
    chosen fit (the full model at every point), as a dict."""
    timing = {} if timing is None else timing
    evaluator = identify.Evaluator(fit.family, fit.keys, pool)
    prof = _timed(timing, "profiles", uncertainty.profiles, fit, evaluator)
    front, front_keys = _timed(timing, "pareto", pareto, fit, pool)
    preds = _timed(timing, "predictions", predictions, fit, pool, log)
    scan = _timed(timing, "unidentified combination", null_scan, fit, evaluator, pool)
    return {"profiles": prof, "pareto": front, "pareto_keys": front_keys,
            "predictions": preds, "null_scan": scan}


def uncertainty_summary(fit, profiles, scan):
    """(uncertainty dict, bootstrap replicates of delta ln theta, misfit scale) of a fit:
    singular values, verdicts, ranges of the unknowns (rounding, misfit, along the free
    combination; SI), the profiles and the scan."""
    _, sv, vt = uncertainty.sensitivity(fit)
    reps = uncertainty.bootstrap(fit)
    scale = uncertainty.misfit_scale(fit)
    unc = {
        "singular_values": sv.tolist(), "right_singular_vectors": vt.tolist(),
        "linear_std_log": uncertainty.linear_std(fit).tolist(),
        "verdicts": uncertainty.verdicts(fit), "misfit_scale": scale,
        "ranges_rounding": uncertainty.ranges(fit, reps),
        "ranges_misfit": uncertainty.ranges(fit, reps, scale=max(scale, 1.0)),
        "profiles": profiles, "bootstrap": {"replicates": uncertainty.N_BOOTSTRAP,
                                            "seed": uncertainty.SEED},
    }
    return unc, reps, scale


def attach_prediction_ranges(preds, reps, scale, scan):
    """Add to each prediction its ranges (fractions): rounding, misfit, along the free
    combination (the scan's valid points) and all of them together."""
    for key, pred in preds.items():
        grad = np.array(pred["gradient_log"])
        pred["range_rounding"] = [pred["value"] + d for d in uncertainty.propagate(grad, reps)]
        pred["range_misfit"] = [pred["value"] + d for d in
                                uncertainty.propagate(grad, reps, max(scale, 1.0))]
        # along the combination the figures leave free, as far as the bounds allow
        along = [pred["value"]] + [p["withheld"][key] for p in scan
                                   if p["valid"] and p["withheld"].get(key) is not None]
        pred["range_unidentified"] = [min(along), max(along)]
        pred["range"] = [min(pred["range_misfit"][0], min(along) + pred["range_misfit"][0]
                             - pred["value"]),
                         max(pred["range_misfit"][1], max(along) + pred["range_misfit"][1]
                             - pred["value"])]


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


def plot_data(fits, chosen, candidate):
    """What the plots need that takes the model to compute: each family's history (chosen
    first as computed) and the chosen 4 mm run's event instants (s)."""
    curves = []
    for family, fit in fits.items():
        cand = candidate if family == chosen else families.candidate(family, fit.theta)
        curves.append((families.FAMILY_TITLES[family], family, cand.history, family == chosen))
    per = objective.opening(candidate.params, candidate.history)
    events = [("crack", per["t_open"]), ("oil reaches orifice", per["t_switch"]),
              ("full stroke (4 mm)", per["t_full"])]
    return {"curves": curves, "events": events,
            "t_end": min(1.2, (per["t_full"] or 0.4) + 0.45)}


def run(workers=2, log=_log, families_to_fit=families.FAMILIES, max_nfev=MAX_NFEV,
        starts=None):
    """Everything valve-calibrate computes, as a dict (no files written)."""
    started = time.perf_counter()
    timing = {}
    with Pool(workers) as pool:
        fits = fit_families(pool, families_to_fit, starts, max_nfev, log, timing)
        comparison, chosen = compare_families(fits)
        fit = fits[chosen]
        analysis = analyse_chosen(fit, pool, log, timing)
    t0 = time.perf_counter()
    scan, preds = analysis["null_scan"], analysis["predictions"]
    unc, reps, scale = uncertainty_summary(fit, analysis["profiles"], scan)
    attach_prediction_ranges(preds, reps, scale, scan)
    unc.update(scan_summary(fit, scan))
    lp_rows, lp_setting = lp_table(fit)
    timing["uncertainty and LP"] = time.perf_counter() - t0
    cand = families.candidate(chosen, fit.theta)
    plaus = {family: plausibility.check(families.candidate(family, f.theta).params)
             for family, f in fits.items()}
    plots = plot_data(fits, chosen, cand)
    timing["total"] = time.perf_counter() - started
    return {"fits": fits, "comparison": comparison, "chosen": chosen, "candidate": cand,
            "uncertainty": unc, "predictions": preds, "pareto": analysis["pareto"],
            "pareto_keys": analysis["pareto_keys"], "pareto_nfev": PARETO_NFEV,
            "cost_threshold": cost_threshold(fit), "lp": lp_rows, "lp_setting": lp_setting,
            "plausibility": plaus, "plot_data": plots, "timing": timing}


def calibration_record(result):
    """The JSON written to reference_calibration.json (defaults of the model and the FMU)."""
    fit = result["fits"][result["chosen"]]
    cand = result["candidate"]
    params = cand.params
    unknowns = families.unknowns(fit.family)
    return {
        "about": "Identified by valve-calibrate (src/valve_tools/calibration/calibrate.py); see "
                 "docs/calibration.md and docs/calibration-results.md",
        "identified": {"m": params.m, "A_piston": params.A_piston, "A_stem": params.A_stem,
                       "A_piston1": params.A_piston1, "x_c": params.x_c},
        "family": fit.family,
        "unknowns": fit.values,
        "bounds": {u.name: [u.lower, u.upper] for u in unknowns},
        "on_bound": fit.on_bound(),
        "derived": {"D_piston": fit.values["D_piston"], "D_stem": fit.values["D_stem"],
                    "x_c": params.x_c, "preload": params.k * params.x_c},
        "command_pressure": cand.command_block(),
        "internal_step": INTERNAL_STEP,
        "weights": {"rule": "residual = (ours - paper) / (half the last printed digit)",
                    "scales": {t.key: t.scale for t in objective.TARGETS}},
        "figures": fit.figures,
        "comparison": {f: {k: v for k, v in c.items() if k in ("cost", "chi2", "aic", "bic",
                                                              "unknowns", "on_bound")}
                       for f, c in result["comparison"].items()},
        "uncertainty": {k: v for k, v in result["uncertainty"].items()
                        if k not in ("profiles", "right_singular_vectors")},
        "predictions": {k: {kk: vv for kk, vv in v.items() if kk != "gradient_log"}
                        for k, v in result["predictions"].items()},
        "solver": {"method": "scipy.optimize.least_squares (trf), forward-difference "
                             "Jacobian", "message": fit.message,
                   "evaluations": fit.evaluations, "cost": fit.cost},
    }
