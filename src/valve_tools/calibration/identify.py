"""Weighted least squares of one candidate family against the published figures.

``fit(family, starts, pool)`` runs ``scipy.optimize.least_squares`` (trust-region
reflective, bounds = the plausibility bounds of ``families``) from fixed start points and
keeps the best. The unknowns are scaled to [0, 1] between their bounds (log scale for
those spanning more than a decade), the Jacobian is taken by forward differences whose
columns are evaluated in parallel (``pool``: a ``multiprocessing`` pool, or None), and
every evaluation is cached, so a rerun takes the same path: deterministic.
"""

import math
import sys
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from valve_tools.calibration import families, objective

DIFF_STEP = 1e-4  # forward-difference step in the scaled unknowns
#: Termination: a relative change of the cost below FTOL, or of the unknowns below XTOL
#: (in the scaled unknowns), or MAX_NFEV evaluations of the residuals.
FTOL, XTOL, MAX_NFEV = 1e-8, 1e-8, 40


def _log_scaled(u):
    return u.upper / u.lower > 10.0


def to_unit(family, theta):
    """Scaled unknowns z in [0, 1] from SI values."""
    out = []
    for u, x in zip(families.unknowns(family), theta):
        if _log_scaled(u):
            out.append(math.log(x / u.lower) / math.log(u.upper / u.lower))
        else:
            out.append((x - u.lower) / (u.upper - u.lower))
    return np.array(out)


def from_unit(family, z):
    """SI values from scaled unknowns z (clipped to [0, 1]), the inverse of ``to_unit``."""
    out = []
    for u, s in zip(families.unknowns(family), z):
        s = min(max(float(s), 0.0), 1.0)
        out.append(u.lower * (u.upper / u.lower) ** s if _log_scaled(u)
                   else u.lower + s * (u.upper - u.lower))
    return np.array(out)


def evaluate(args):
    """The figures (SI, ``objective.case_figures``) of (family, theta SI); None where the
    model refuses the candidate. For pools."""
    family, theta = args
    try:
        cand = families.candidate(family, theta)
        return objective.case_figures(cand.params, cand.history)[0]
    except ValueError:
        return None


def residuals_for(figures, keys):
    """Residual vector (half printed digits) of ``figures`` for the targets ``keys``;
    ``objective.FAILED`` throughout where there are no figures."""
    targets = [objective.TARGETS_BY_KEY[k] for k in keys]
    if figures is None:
        return np.full(len(targets), objective.FAILED)
    return np.array(objective.residuals_of(figures, targets))


@dataclass
class FitResult:
    family: str
    theta: np.ndarray
    residuals: np.ndarray
    figures: dict
    cost: float
    jacobian: np.ndarray  # d residual / d scaled unknown, at the optimum
    evaluations: int
    message: str
    start: tuple
    keys: tuple
    history: list = field(default_factory=list)  # (cost, theta) of each start

    @property
    def values(self):
        """{unknown: value (SI)} at the optimum."""
        return {u.name: float(x) for u, x in zip(families.unknowns(self.family), self.theta)}

    def on_bound(self, tol=1e-3):
        """Names of unknowns at (within ``tol`` of the scaled range) a plausibility bound."""
        z = to_unit(self.family, self.theta)
        return [u.name for u, s in zip(families.unknowns(self.family), z)
                if s < tol or s > 1.0 - tol]


class Evaluator:
    """Cached evaluations of one family's residuals, the Jacobian columns in parallel.

    The cache holds figures by point, so evaluators of the same family with other
    targets (``keys``: the cross-validation's folds) can share it (``cache``).
    """

    def __init__(self, family, keys=objective.TARGET_KEYS, pool=None, verbose=False,
                 scale=None, cache=None):
        self.family, self.keys, self.pool, self.verbose = family, tuple(keys), pool, verbose
        self.scale = None if scale is None else np.asarray(scale, dtype=float)
        self.cache = {} if cache is None else cache
        self.calls = 0

    def _key(self, z):
        return tuple(np.round(np.asarray(z, dtype=float), 14))

    def many(self, zs):
        """[(residuals, figures)] at the scaled points ``zs``; new ones in parallel."""
        todo = list({self._key(z): z for z in zs if self._key(z) not in self.cache}.values())
        jobs = [(self.family, from_unit(self.family, z)) for z in todo]
        if self.pool is not None and len(jobs) > 1:
            results = self.pool.map(evaluate, jobs)
        else:
            results = [evaluate(job) for job in jobs]
        for z, res in zip(todo, results):
            self.cache[self._key(z)] = res
            self.calls += 1
        return [(residuals_for(self.cache[self._key(z)], self.keys), self.cache[self._key(z)])
                for z in zs]

    def residuals(self, z):
        """Residuals (half printed digits, times ``scale`` if given) at the scaled point z."""
        r, _ = self.many([z])[0]
        if self.scale is not None:
            r = r * self.scale
        if self.verbose:
            print(f"  {self.family}: eval {self.calls:4d} cost {0.5 * float(r @ r):.6g} at "
                  + " ".join(f"{x:.6g}" for x in from_unit(self.family, z)),
                  file=sys.stderr, flush=True)
        return r

    def jacobian(self, z):
        """d residual / d z by forward differences (``DIFF_STEP``, inwards at a bound)."""
        z = np.asarray(z, dtype=float)
        steps = []
        for j in range(z.size):
            step = np.zeros_like(z)
            # step inwards at the upper bound, so every point stays inside
            step[j] = DIFF_STEP if z[j] + DIFF_STEP <= 1.0 else -DIFF_STEP
            steps.append(step)
        points = [z] + [z + s for s in steps]
        values = self.many(points)
        scale = 1.0 if self.scale is None else self.scale
        r0 = values[0][0] * scale
        return np.column_stack([(values[j + 1][0] * scale - r0) / steps[j][j]
                                for j in range(z.size)])

    def figures(self, z):
        """The figures (SI, keyed as ``objective.case_figures``) at the scaled point z."""
        return self.many([z])[0][1]


def fit(family, starts, pool=None, keys=objective.TARGET_KEYS, verbose=False,
        max_nfev=MAX_NFEV, scale=None, cache=None):
    """Best least-squares fit of ``family`` over the start points (SI vectors).

    ``scale``: factors on the residuals (a reweighted fit, e.g. for a Pareto front); the
    result's residuals and Jacobian include them. ``cache``: a figure cache shared with
    other fits of the family (``Evaluator``).
    """
    ev = Evaluator(family, keys, pool, verbose, scale, cache)
    best, tried = None, []
    for start in starts:
        z0 = to_unit(family, np.asarray(start, dtype=float))
        result = least_squares(ev.residuals, z0, jac=ev.jacobian, bounds=(0.0, 1.0),
                               method="trf", ftol=FTOL, xtol=XTOL, gtol=1e-10,
                               max_nfev=max_nfev)
        tried.append((float(result.cost), from_unit(family, result.x).tolist()))
        if verbose:
            print(f"{family}: start {list(start)} -> cost {result.cost:.6g} "
                  f"({result.message})", file=sys.stderr, flush=True)
        if best is None or result.cost < best[0].cost:
            best = (result, tuple(start))
    result, start = best
    z = result.x
    theta = from_unit(family, z)
    return FitResult(family=family, theta=theta, residuals=ev.residuals(z),
                     figures=ev.figures(z), cost=float(result.cost),
                     jacobian=ev.jacobian(z), evaluations=ev.calls, message=result.message,
                     start=start, keys=tuple(keys), history=tried)


def information_criteria(fit):
    """(chi2, AIC, BIC) of a fit: chi2 = 3 sum r^2 (rounding errors uniform within half a
    digit, variance 1/3), AIC = chi2 + 2 p, BIC = chi2 + p ln n."""
    n, p = fit.residuals.size, fit.theta.size
    chi2 = 3.0 * float(fit.residuals @ fit.residuals)
    return chi2, chi2 + 2.0 * p, chi2 + p * math.log(n)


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

