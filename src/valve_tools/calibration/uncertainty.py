"""Identifiability and uncertainty of a fit, from its sensitivity matrix, profiles and a bootstrap.

Everything here works on a ``identify.FitResult``: residuals r_i = (ours - paper) / (half the
last printed digit) and their Jacobian with respect to the scaled unknowns.

- ``sensitivity``: the Jacobian with respect to ln(theta_j) (relative changes), its
  singular values and right singular vectors. A singular value well below 1 means a
  combination of unknowns that moves no figure by as much as half its printed digit per
  unit change of ln theta: not determined by the figures.
- ``bootstrap``: the published figures are rounded; their unrounded values lie anywhere in
  the rounding interval. Each replicate draws every target uniformly in its interval and
  refits by one Gauss-Newton step from the optimum (linearised refit, ``N_BOOTSTRAP``
  replicates, fixed seed). The spread of the refits is the range the figures' rounding
  allows. Where the model misses the figures by more than their rounding, the misfit is
  the larger uncertainty: the same replicates scaled by the root-mean-square residual
  (``misfit_scale``) give that range too.
- ``profiles``: the cost along each unknown, the others moved to their linearised
  conditional optimum, each point evaluated with the full model (``identify.Evaluator``):
  a profile that is flat over the plausibility bounds says the unknown is not determined.
- ``propagate``: ranges of any other figure (the withheld Table 3 values) from its own
  sensitivity and the bootstrap's replicates.
"""

import math

import numpy as np

from valve_tools.calibration import families, identify

N_BOOTSTRAP = 4000
SEED = 20240808
PROFILE_POINTS = (-2.0, -1.0, -0.5, 0.5, 1.0, 2.0)  # in units of the linearised std of ln theta


def dlog_dz(family, theta):
    """d ln(theta_j) / d z_j of the scaled unknowns (see ``identify.to_unit``)."""
    out = []
    for u, x in zip(families.unknowns(family), theta):
        if identify._log_scaled(u):
            out.append(math.log(u.upper / u.lower))
        else:
            out.append((u.upper - u.lower) / x)
    return np.array(out)


def sensitivity(fit):
    """(J_log, singular values, right singular vectors as rows) with J_log = dr / d ln theta."""
    J = fit.jacobian / dlog_dz(fit.family, fit.theta)[None, :]
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    return J, s, vt


def misfit_scale(fit):
    """Root-mean-square residual per degree of freedom (1: misses within rounding)."""
    n, p = fit.residuals.size, fit.theta.size
    return math.sqrt(float(fit.residuals @ fit.residuals) / max(n - p, 1))


#: Singular values below this (residual units per unit change of ln theta: moving along
#: the combination by a factor e changes no figure by half a printed digit) mark
#: combinations the figures do not determine; the linearised refits leave them out and
#: ``null_directions`` scans them with the full model instead.
CUTOFF = 1.0


def _pseudo_inverse(J):
    s = np.linalg.svd(J, compute_uv=False)
    return np.linalg.pinv(J, rcond=min(1.0, CUTOFF / s[0]) if s[0] > 0 else 1.0)


def null_directions(fit):
    """Right singular vectors (rows, in ln theta) whose singular value is below ``CUTOFF``."""
    _, s, vt = sensitivity(fit)
    return vt[s < CUTOFF]


def null_span(fit, direction):
    """(t_low, t_high): how far ln theta can move along ``direction`` inside the bounds."""
    lo, hi = -np.inf, np.inf
    for u, x, c in zip(families.unknowns(fit.family), fit.theta, direction):
        if abs(c) < 1e-12:
            continue
        a, b = math.log(u.lower / x) / c, math.log(u.upper / x) / c
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    return lo, hi


def bootstrap(fit, n=N_BOOTSTRAP, seed=SEED):
    """Replicates of delta ln theta (n x p) from targets redrawn within their rounding.

    Residual units are half a printed digit, so a target's unrounded value is the printed
    one plus U(-1, 1) in those units; a linearised refit moves ln theta by -J^+ delta.
    """
    J, _, _ = sensitivity(fit)
    rng = np.random.default_rng(seed)
    delta = rng.uniform(-1.0, 1.0, size=(n, J.shape[0]))
    # the target moves by +delta, so the residuals by -delta; the refit cancels that
    return delta @ _pseudo_inverse(J).T


def ranges(fit, replicates, scale=1.0, level=0.95):
    """{unknown: (low, high)} SI, the central ``level`` of theta exp(scale * replicate),
    clipped to the plausibility bounds."""
    lo_q, hi_q = 50.0 * (1.0 - level), 50.0 * (1.0 + level)
    out = {}
    for j, u in enumerate(families.unknowns(fit.family)):
        # a refit cannot leave the plausibility bounds
        values = np.clip(fit.theta[j] * np.exp(np.clip(scale * replicates[:, j], -50.0, 50.0)),
                         u.lower, u.upper)
        out[u.name] = (float(np.percentile(values, lo_q)), float(np.percentile(values, hi_q)))
    return out


def linear_std(fit):
    """Linearised standard deviation of each ln theta_j for uniform rounding (variance 1/3)."""
    J, _, _ = sensitivity(fit)
    pinv = _pseudo_inverse(J)  # the bootstrap's refit operator
    return np.sqrt(np.sum(pinv ** 2, axis=1) / 3.0)


def verdicts(fit, threshold=0.1):
    """{unknown: text}: determined or not, from the singular vectors and the linearised std.

    Not determined where the unknown takes part (component above 0.2) in a combination the
    figures do not determine (``null_directions``), or the rounding alone lets ln theta
    move across a quarter of its plausibility interval; weakly determined above
    ``threshold`` (about 10 %).
    """
    std = linear_std(fit)
    null = null_directions(fit)
    out = {}
    for j, (u, s, x) in enumerate(zip(families.unknowns(fit.family), std, fit.theta)):
        span = math.log(u.upper / u.lower)
        if null.size and np.max(np.abs(null[:, j])) > 0.2:
            out[u.name] = "not determined (in a combination the figures leave free)"
        elif s > 0.25 * span:
            out[u.name] = "not determined (flat over the bounds)"
        elif s > threshold:
            out[u.name] = f"weakly determined (+-{100 * s:.0f} % from rounding)"
        else:
            out[u.name] = f"determined (+-{100 * s:.2g} % from rounding)"
    return out


def propagate(gradient, replicates, scale=1.0, level=0.95):
    """(low, high) of a figure's change for replicates of delta ln theta (``gradient``:
    d figure / d ln theta)."""
    values = scale * replicates @ gradient
    lo_q, hi_q = 50.0 * (1.0 - level), 50.0 * (1.0 + level)
    return float(np.percentile(values, lo_q)), float(np.percentile(values, hi_q))


def profile_points(fit, j, steps=PROFILE_POINTS):
    """Scaled-unknown points of the profile of unknown ``j``: ln theta_j moved by steps x std,
    the others moved to cancel that move's change of the residuals (linearised)."""
    J, _, _ = sensitivity(fit)
    std = linear_std(fit)
    dz_dlog = 1.0 / dlog_dz(fit.family, fit.theta)
    z0 = identify.to_unit(fit.family, fit.theta)
    others = [i for i in range(J.shape[1]) if i != j]
    points, moves = [], []
    for step in steps:
        d = np.zeros(J.shape[1])
        d[j] = step * max(std[j], 0.01)
        # the others follow to cancel the change J_j d_j (free combinations left out)
        d[others] = _pseudo_inverse(J[:, others]) @ -(J[:, j] * d[j])
        z = np.clip(z0 + d * dz_dlog, 0.0, 1.0)
        points.append(z)
        moves.append(d[j])
    return points, moves


def profiles(fit, evaluator, steps=PROFILE_POINTS):
    """{unknown: [(value SI, cost), ...]} along each unknown, the full model at every point."""
    jobs, index = [], []
    for j, _ in enumerate(families.unknowns(fit.family)):
        points, _ = profile_points(fit, j, steps)
        for z in points:
            jobs.append(z)
            index.append(j)
    results = evaluator.many(jobs)
    out = {u.name: [(float(fit.theta[j]), float(fit.cost))]
           for j, u in enumerate(families.unknowns(fit.family))}
    for j, z, (r, _) in zip(index, jobs, results):
        name = families.unknowns(fit.family)[j].name
        value = float(identify.from_unit(fit.family, z)[j])
        out[name].append((value, 0.5 * float(r @ r)))
    for name in out:
        out[name].sort()
    return out
