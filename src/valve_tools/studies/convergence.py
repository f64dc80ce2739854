"""Observed order of convergence of a figure against the integration step.

``three_point_order`` solves for the order from three runs, ``observed_orders`` applies it
to successive runs and keeps the asymptotic ones, ``rounding_level`` estimates the floor set
by the accumulated rounding. Used by the report's step-size study (``step_size``).
"""

import numpy as np


def three_point_order(h, d):
    """Order p of D(h) = D* + C h^p from three runs h[0] > h[1] > h[2] (s) with D values d.

    Solves (D0 - D1) / (D1 - D2) = (h0^p - h1^p) / (h1^p - h2^p) (for a constant ratio r
    this is p = log(ratio) / log r); None if the differences do not shrink monotonically.
    """
    d01, d12 = d[0] - d[1], d[1] - d[2]
    if d01 == 0.0 or d12 == 0.0 or (d01 > 0) != (d12 > 0):
        return None
    ratio = d01 / d12
    a, b = h[0] / h[1], h[2] / h[1]

    def g(p):
        return (a ** p - 1.0) / (1.0 - b ** p) - ratio

    lo, hi = 1e-3, 30.0
    if g(lo) > 0.0 or g(hi) < 0.0:
        return None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if g(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def rounding_level(t_event, t_open, h):
    """Estimate of the accumulated rounding of an event instant (s): eps * t * N steps.

    ``t_event``, ``t_open``: the event and the crack instant (s); ``h``: the step (s).
    """
    if t_event is None or t_open is None:
        return None
    return float(np.finfo(float).eps * abs(t_event) * (t_event - t_open) / h)


def observed_orders(h, values, floors, h_limit=None):
    """Three-point orders of successive runs, and which of them are asymptotic.

    ``values[i]`` measured at ``h[i]`` (s, decreasing), ``floors[i]`` the rounding level
    of run i (same unit as the values). Triple (i-1, i, i+1) is *asymptotic* if its
    coarsest step is at most ``h_limit`` (s, if given) and both of its successive
    differences exceed the rounding level of the finer run. Returns (orders indexed by the
    middle run, indices used, median of the asymptotic orders or None).
    """
    orders, used = [None] * len(h), []
    for i in range(1, len(h) - 1):
        orders[i] = three_point_order(h[i - 1:i + 2], values[i - 1:i + 2])
        big = all(abs(values[j] - values[j + 1]) > floors[j + 1] for j in (i - 1, i))
        fine = h_limit is None or h[i - 1] <= h_limit * (1.0 + 1e-12)
        if orders[i] is not None and big and fine:
            used.append(i)
    median = float(np.median([orders[i] for i in used])) if used else None
    return orders, used, median
