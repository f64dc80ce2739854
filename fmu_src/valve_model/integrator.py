"""Classic fourth-order Runge-Kutta step for a second-order system (paper Eqs. 13-30).

The equation of motion m x'' = ... is split into x' = v (Eq. 13) and v' = a(t, x, v)
(Eq. 14). One step of length ``h`` uses the classic tableau

    c = (0, 1/2, 1/2, 1),  a21 = a32 = 1/2,  a43 = 1,  b = (1/6, 1/3, 1/3, 1/6)

which is the paper's Eqs. (15)-(30) written with the weights of Eqs. (15)/(16) read as
(K1 + 2 K2 + 2 K3 + K4) / 6, the standard RK4 weights (the printed (K1 + K2 + K3 + K4) / 6
is a misprint: it would not even reproduce uniform motion).

Standard library only: this module is bundled into the FMU.
"""


def rk4_step(accel, t0, x0, v0, h):
    """Advance ``(x, v)`` from ``t0`` by ``h`` with classic RK4 (paper Eqs. 15-30).

    ``accel(t, x, v)`` returns the acceleration in m/s^2 (Eq. 14). Returns ``(x1, v1)``.

    >>> # x'' = -x from x = 1, v = 0: one step of 0.1 s against cos(0.1) = 0.99500416527...
    >>> x1, v1 = rk4_step(lambda t, x, v: -x, 0.0, 1.0, 0.0, 0.1)
    >>> round(x1, 8), round(v1, 8)
    (0.99500417, -0.09983333)
    """
    half = 0.5 * h
    k1x = v0                                   # Eq. (17)
    k1v = accel(t0, x0, v0)                    # Eq. (18)
    xm = x0 + k1x * half                       # Eq. (19)
    vm = v0 + k1v * half                       # Eq. (20)
    k2x = vm                                   # Eq. (21)
    k2v = accel(t0 + half, xm, vm)             # Eq. (22)
    xm = x0 + k2x * half                       # Eq. (23)
    vm = v0 + k2v * half                       # Eq. (24)
    k3x = vm                                   # Eq. (25)
    k3v = accel(t0 + half, xm, vm)             # Eq. (26)
    xe = x0 + k3x * h                          # Eq. (27)
    ve = v0 + k3v * h                          # Eq. (28)
    k4x = ve                                   # Eq. (29)
    k4v = accel(t0 + h, xe, ve)                # Eq. (30)
    x1 = x0 + (k1x + 2.0 * (k2x + k3x) + k4x) * h / 6.0   # Eq. (15)
    v1 = v0 + (k1v + 2.0 * (k2v + k3v) + k4v) * h / 6.0   # Eq. (16)
    return x1, v1


def find_root(func, lo, hi, f_lo, f_hi, xtol=0.0, maxiter=200):
    """Root of ``func`` in ``[lo, hi]`` where ``f_lo`` and ``f_hi`` differ in sign.

    Illinois (modified regula falsi) with a bisection fallback; stops when the bracket
    is down to round-off (or ``xtol``). Returns the end of the final bracket on the
    ``f_hi`` side, so that the event has certainly been reached there.

    >>> r = find_root(lambda z: z * z - 2.0, 1.0, 2.0, -1.0, 2.0)
    >>> abs(r - 2.0 ** 0.5) < 1e-15
    True
    """
    side = 0
    for _ in range(maxiter):
        width = hi - lo
        if width <= xtol or width <= 4e-16 * max(abs(lo), abs(hi)) or f_hi == 0.0:
            break
        if f_lo == f_hi:
            mid = lo + 0.5 * width
        else:
            mid = hi - f_hi * width / (f_hi - f_lo)
            if not lo < mid < hi:
                mid = lo + 0.5 * width
        f_mid = func(mid)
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
