"""Ranges that include the model's form: rounding, misfit and the spread over alternatives.

A figure q the calibration predicts (a withheld Table 3 entry, or in the cross-validation
a published figure left out of the fit) gets a 95 % range from three parts:

1. **rounding**: the published figures are rounded. The bootstrap of
   ``uncertainty.bootstrap`` (every fitted figure redrawn uniformly within half its last
   printed digit, a linearised refit each) carried through q's own sensitivity d q / d ln
   theta gives replicates dq_R;
2. **misfit**: the model misses the figures it is fitted to by more than their rounding,
   and a figure it predicts is missed alike. The miss delta of q's class (``CLASSES``:
   Table 3's effects in percentage points; every other figure relative to its value) is
   drawn as s_C t_n: s_C the root-mean-square miss of the fitted figures of that class
   (the held Table 1 durations and the text's constancy not counted), t_n Student's t with
   n_C degrees of freedom, n_C the number of those figures (s_C is estimated from them);
3. **model form**: the alternatives (``alternatives``): every command-history family's
   best fit, the chosen family's points along the Pareto front and along the combination
   the figures leave free that stay within the cost threshold. Each gives its own q_a.

How they combine: around one model the range is the central 95 % of q + dq_R + delta
(Monte Carlo: the bootstrap's replicates, each with its own t draw, seeded); for the
relative class delta scales with q. The range is the envelope of those intervals over the
chosen fit and every alternative: [min_a (q_a + lo_a), max_a (q_a + hi_a)]. It covers q
if any one of the alternatives is right to within its misfit.
"""

import numpy as np

from valve_tools.calibration import objective

LEVEL = 0.95
SEED = 20240921
#: The classes of figures and how their misses are measured: Table 3's effects (fractions)
#: by their difference, every other figure relative to its value.
CLASSES = {"table3": "difference", "relative": "relative"}


def figure_class(key):
    """The class (``CLASSES``) of a figure key (``row:reading`` keys by their row)."""
    return "table3" if key.startswith("table3_") else "relative"


def _counted(key):
    target = objective.TARGETS_BY_KEY[key]
    return target.source != "text" and key not in ("duration_4mm", "duration_2mm")


def misses(fit):
    """{key: the fit's miss of each counted target in its class's measure}."""
    out = {}
    for key in fit.keys:
        if not _counted(key) or fit.figures is None or fit.figures.get(key) is None:
            continue
        paper = objective.TARGETS_BY_KEY[key].value
        ours = fit.figures[key]
        out[key] = ours - paper if figure_class(key) == "table3" else (ours - paper) / paper
    return out


def discrepancy(fit):
    """{class: {"scale": s_C, "n": n_C, "keys": [...]}}: the root-mean-square miss of the
    fitted figures of each class (fractions: pp / 100 for Table 3, relative otherwise)."""
    out = {}
    for klass in CLASSES:
        m = {k: v for k, v in misses(fit).items() if figure_class(k) == klass}
        values = np.array(list(m.values()))
        out[klass] = {"scale": float(np.sqrt(np.mean(values ** 2))) if values.size else 0.0,
                      "n": int(values.size), "keys": sorted(m)}
    return out


def _quantiles(samples, level=LEVEL):
    lo, hi = np.percentile(samples, [50.0 * (1.0 - level), 50.0 * (1.0 + level)])
    return float(lo), float(hi)


def draws(replicates, gradient, klass, disc, seed=SEED):
    """(dq_R, delta): rounding replicates of q's change (its unit) and misfit draws (its
    class's measure), one each per bootstrap replicate."""
    dq = np.asarray(replicates) @ np.asarray(gradient, dtype=float)
    spec = disc[klass]
    rng = np.random.default_rng(seed)
    t = rng.standard_t(spec["n"], size=dq.size) if spec["n"] > 0 else np.zeros(dq.size)
    return dq, spec["scale"] * t


def interval(value, dq, delta, klass):
    """Central 95 % of value + dq + delta (delta relative to value for the relative class)."""
    shift = delta * abs(value) if klass == "relative" else delta
    return _quantiles(value + dq + shift)


def predict(value, gradient, replicates, klass, disc, alternatives, seed=SEED):
    """The prediction of one figure with its ranges (the figure's unit; see the module).

    ``gradient``: d q / d ln theta at the chosen fit; ``replicates``: the bootstrap's;
    ``disc``: ``discrepancy`` of the chosen fit; ``alternatives``: {name: q_a}.
    """
    dq, delta = draws(replicates, gradient, klass, disc, seed)
    misfit = interval(value, dq, delta, klass)
    others = {name: q for name, q in alternatives.items() if q is not None}
    spans = [misfit] + [interval(q, dq, delta, klass) for q in others.values()]
    spread = [value] + list(others.values())
    return {"value": value, "class": klass, "discrepancy": disc[klass]["scale"],
            "dof": disc[klass]["n"], "range_rounding": list(_quantiles(value + dq)),
            "range_misfit": list(misfit), "alternatives": others,
            "range_model_form": [min(spread), max(spread)],
            "range": [min(s[0] for s in spans), max(s[1] for s in spans)]}
