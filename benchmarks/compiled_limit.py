"""The limit, for the record: the model's RK4 and events compiled (numba), for the reference
opening under held inputs. Used by ``benchmarks/speed.py`` only; never part of the FMU.

The loop is a transcription of ``valve_model.motion.ValveModel._integrate`` for an opening
(the same driving force, Coulomb friction, break-away test, oil-phase step cap, velocity
reset at x_air, stop at the collar, Illinois root finding on the step length), so that its
opening duration equals the Python model's to round-off: speed.py prints the difference.
"""

import numpy as np

try:
    from numba import njit
except ImportError:  # the benchmark says the limit was not measured
    njit = None


def _define():
    @njit(cache=False)
    def accel(x, v, force, k, c, friction, inv_m):
        return (force - k * x - c * v * abs(v) - friction) * inv_m

    @njit(cache=False)
    def rk4(x0, v0, h, force, k, c, friction, inv_m):
        half = 0.5 * h
        k1x, k1v = v0, accel(x0, v0, force, k, c, friction, inv_m)
        k2x = v0 + k1v * half
        k2v = accel(x0 + k1x * half, k2x, force, k, c, friction, inv_m)
        k3x = v0 + k2v * half
        k3v = accel(x0 + k2x * half, k3x, force, k, c, friction, inv_m)
        k4x = v0 + k3v * h
        k4v = accel(x0 + k3x * h, k4x, force, k, c, friction, inv_m)
        return (x0 + (k1x + 2.0 * (k2x + k3x) + k4x) * h / 6.0,
                v0 + (k1v + 2.0 * (k2v + k3v) + k4v) * h / 6.0)

    @njit(cache=False)
    def crossing(x0, v0, step, bound, force, k, c, friction, inv_m):
        lo, hi, f_lo = 0.0, step, x0 - bound
        f_hi = rk4(x0, v0, step, force, k, c, friction, inv_m)[0] - bound
        side = 0
        for _ in range(200):
            width = hi - lo
            if width <= 4e-16 * max(abs(lo), abs(hi)) or f_hi == 0.0:
                break
            mid = hi - f_hi * width / (f_hi - f_lo) if f_lo != f_hi else lo + 0.5 * width
            if not lo < mid < hi:
                mid = lo + 0.5 * width
            f_mid = rk4(x0, v0, mid, force, k, c, friction, inv_m)[0] - bound
            if f_mid == 0.0:
                return mid
            if (f_mid > 0.0) == (f_hi > 0.0):
                hi, f_hi = mid, f_mid
                if side == 1:
                    f_lo *= 0.5
                side = 1
            else:
                lo, f_lo = mid, f_mid
                if side == -1:
                    f_hi *= 0.5
                side = -1
        return hi

    @njit(cache=False)
    def opening(forces, comm, k, f, inv_m, h, x_air, x_stroke, c_oil, limit):
        """(crack instant, first arrival at full stroke) under per-step held forces."""
        x, v, d, t, t_open = 0.0, 0.0, 0, 0.0, -1.0
        for n in range(forces.size):
            force, t_end = forces[n], (n + 1) * comm
            while t < t_end:
                remaining = t_end - t
                step = remaining if remaining - h <= 1e-12 * max(1.0, t_end) else h
                if d == 0:
                    if force - k * x > f and x < x_stroke:
                        d = 1
                        if x == 0.0 and t_open < 0.0:
                            t_open = t
                    else:
                        t = t_end
                        break
                c = c_oil if x >= x_air else 0.0
                bound = x_air if x < x_air else x_stroke
                if c > 0.0:
                    net = force - k * x - c * v * abs(v) - f
                    stiff = 2.0 * c * max(abs(v), np.sqrt(abs(net) / c)) * inv_m * step / limit
                    if stiff > 1.0:
                        step /= stiff
                x1, v1 = rk4(x, v, step, force, k, c, f, inv_m)
                if x1 - bound >= 0.0:
                    s = crossing(x, v, step, bound, force, k, c, f, inv_m)
                    t += s
                    if bound == x_stroke:
                        return t_open, t
                    x, v, d = x_air, 0.0, 0  # oil meets the top wall: v = 0 (paper)
                    continue
                t, x, v = (t_end if step == remaining else t + step), x1, v1
        return t_open, -1.0

    return opening


def compiled_opening():
    """The compiled function, or None without numba."""
    return None if njit is None else _define()
