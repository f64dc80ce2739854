"""Command-pressure histories p_c(t) (absolute Pa, t in s): the paper's Fig. 6 is not published.

The paper drives every case with one command-pressure history, "the variation of command
pressure with time ... remains same as that shown in Fig. 6", measured on the command
pressurization module. Three families are candidates for it (``docs/calibration.md``
compares them):

``FirstOrderRise``
    A first-order rise from p_0 towards a supply pressure p_s with time constant tau:

        p_c(t) = p_s - (p_s - p_0) exp(-(t - t_0) / tau),  t >= t_0.

``TwoStageRise``
    A fast fill of the command chamber's dead volume towards p_1 (time constant tau_1)
    followed by a slower rise towards p_s (tau_2), the sum of two first-order rises:

        p_c(t) = p_0 + (p_1 - p_0) (1 - exp(-t'/tau_1)) + (p_s - p_1) (1 - exp(-t'/tau_2)),

    t' = t - t_0 >= 0.

``ChamberFilling``
    The command chamber (chamber 1, paper Fig. 1c) as a gas volume V = V_0 + A_piston x
    fed from a supply at p_s, T_s through a restriction of effective area C A (the line
    and the inlet valve). The paper notes the coupling: "the pressure suddenly drops a
    little as volume of the command chamber starts to increase". Energy and mass balance
    of an adiabatic chamber whose inflow arrives at T_s (perfect gas, R, gamma):

        dp/dt = gamma / V (R T_s mdot - p dV/dt),   dV/dt = A_piston v,

    with the isentropic nozzle flow of the restriction (r = p / p_s, b the critical
    ratio (2 / (gamma + 1))^(gamma / (gamma - 1)), 0.528 for gamma = 1.4):

        mdot = C A p_s sqrt(gamma / (R T_s)) (2 / (gamma + 1))^((gamma + 1) / (2 (gamma - 1)))
                                                                       (choked, r <= b),
        mdot = C A p_s sqrt(2 gamma / ((gamma - 1) R T_s) (r^(2/gamma) - r^((gamma+1)/gamma)))
                                                                       (subsonic, r > b).

    (e.g. Beater, *Pneumatic Drives*, Springer 2007, ch. 2 and 3). The history depends on
    the piston's motion, so it is computed once for the reference test (4 mm orifice, the
    paper's standard reference: ``coupled_history``) and then frozen as a function of
    time (``TabulatedHistory``), which drives every case, as the paper's one Fig. 6 does.

``TabulatedHistory``
    A frozen history: linear interpolation between stored (t, p) points, the first value
    before them and the last value after them. ``fmpy`` interpolates an input CSV linearly
    too, so the same points give the FMU the same history.

``reference_history(calibration)`` turns the ``command_pressure`` block of the stored
calibration (``reference_calibration.json``) into the callable p_c(t) that every tool and
the FMU use.

Standard library only: this module is bundled into the FMU.
"""

import bisect
import math
from dataclasses import dataclass

N2_GAS_CONSTANT = 296.8  # J/(kg K), nitrogen (the paper's test gas)
SUPPLY_TEMPERATURE = 293.15  # K
GAMMA = 1.4  # ratio of specific heats of nitrogen


def _check_pressure(name, value):
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} = {value!r} Pa must be a non-negative absolute pressure")


def _check_positive(name, value, unit):
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} = {value!r} {unit} must be positive")


def _first_time(history, pressure, t_start, t_max=100.0):
    """First time in [t_start, t_max] (s) at which a monotone ``history`` reaches ``pressure``."""
    if history(t_start) >= pressure:
        return t_start
    if history(t_max) < pressure:
        raise ValueError(f"pressure = {pressure!r} Pa is not reached by t = {t_max} s")
    lo, hi = t_start, t_max
    while hi - lo > 1e-15 * max(1.0, hi):
        mid = 0.5 * (lo + hi)
        if history(mid) >= pressure:
            hi = mid
        else:
            lo = mid
    return hi


@dataclass(frozen=True)
class FirstOrderRise:
    """First-order rise of the command pressure (absolute Pa, time in s).

    >>> rise = FirstOrderRise(p_supply=41e5, tau=0.1, p_initial=1e5)
    >>> rise(0.0), round(rise(0.1) / 1e5, 4)   # bar: 41 - 40 / e
    (100000.0, 26.2848)
    """

    p_supply: float
    tau: float
    p_initial: float = 1.0e5
    t_start: float = 0.0

    def __post_init__(self):
        _check_positive("tau", self.tau, "s")
        _check_pressure("p_supply", self.p_supply)
        _check_pressure("p_initial", self.p_initial)

    def __call__(self, t):
        if t <= self.t_start:
            return self.p_initial
        return self.p_supply - (self.p_supply - self.p_initial) * math.exp(
            -(t - self.t_start) / self.tau)

    def time_at(self, pressure):
        """Time (s) at which the rise reaches ``pressure`` (absolute Pa)."""
        if not self.p_initial <= pressure < self.p_supply:
            raise ValueError(f"pressure = {pressure!r} Pa is not reached by this rise "
                             f"([{self.p_initial:g}, {self.p_supply:g}) Pa)")
        return self.t_start - self.tau * math.log(
            (self.p_supply - pressure) / (self.p_supply - self.p_initial))


@dataclass(frozen=True)
class TwoStageRise:
    """Fast fill towards ``p_mid`` (``tau_fast``) plus a slow rise towards ``p_supply``.

    Absolute Pa, time in s. At t_0 + tau_fast the fast stage has covered 1 - 1/e of its
    step; the slow one adds (p_s - p_1)(1 - exp(-t'/tau_2)):

    >>> rise = TwoStageRise(p_mid=21e5, tau_fast=0.01, p_supply=41e5, tau_slow=1.0)
    >>> rise(0.0), round(rise(0.01) / 1e5, 4)   # 1 + 20 (1 - 1/e) + 20 (1 - e^-0.01)
    (100000.0, 13.8414)
    """

    p_mid: float
    tau_fast: float
    p_supply: float
    tau_slow: float
    p_initial: float = 1.0e5
    t_start: float = 0.0

    def __post_init__(self):
        _check_positive("tau_fast", self.tau_fast, "s")
        _check_positive("tau_slow", self.tau_slow, "s")
        for name in ("p_mid", "p_supply", "p_initial"):
            _check_pressure(name, getattr(self, name))

    def __call__(self, t):
        if t <= self.t_start:
            return self.p_initial
        s = t - self.t_start
        return (self.p_initial + (self.p_mid - self.p_initial) * -math.expm1(-s / self.tau_fast)
                + (self.p_supply - self.p_mid) * -math.expm1(-s / self.tau_slow))

    def time_at(self, pressure):
        """First time (s) at which the rise reaches ``pressure`` (absolute Pa), by bisection
        (the rise is monotone when p_initial <= p_mid <= p_supply)."""
        return _first_time(self, pressure, self.t_start)


@dataclass(frozen=True)
class ChamberFilling:
    """Adiabatic command chamber V_0 + A_piston x fed through a restriction C A.

    ``p_supply`` (Pa absolute), ``volume`` V_0 (m3: the dead volume at x = 0),
    ``conductance`` C A (m2: discharge coefficient times area of the restriction),
    ``p_initial`` (Pa absolute at t_0). ``rate(p, x, v, A_piston)`` is dp/dt in Pa/s.

    Choked inflow from 40 bar through C A = 1 mm2 into 1 l at 1 bar, at rest:
    mdot = C A p_s sqrt(gamma / (R T_s)) (2 / 2.4)^3 and dp/dt = gamma R T_s mdot / V_0:

    >>> ch = ChamberFilling(p_supply=40e5, volume=1e-3, conductance=1e-6)
    >>> round(ch.mass_flow(1e5), 6)   # kg/s
    0.009285
    >>> round(ch.rate(1e5, 0.0, 0.0, 5e-3) / 1e5, 2)   # bar/s
    11.31

    At 30 bar (subsonic) with the piston (5000 mm2) at 10 mm moving at 1 m/s the growing
    volume wins: the pressure falls.

    >>> round(ch.rate(30e5, 0.01, 1.0, 5e-3) / 1e5, 1)   # bar/s
    -190.5
    """

    p_supply: float
    volume: float
    conductance: float
    p_initial: float = 1.0e5
    t_start: float = 0.0
    gamma: float = GAMMA
    gas_constant: float = N2_GAS_CONSTANT
    temperature: float = SUPPLY_TEMPERATURE

    def __post_init__(self):
        _check_pressure("p_supply", self.p_supply)
        _check_pressure("p_initial", self.p_initial)
        _check_positive("volume", self.volume, "m3")
        _check_positive("conductance", self.conductance, "m2")
        if not self.gamma > 1.0:
            raise ValueError(f"gamma = {self.gamma!r} must exceed 1")

    def mass_flow(self, p):
        """Inflow through the restriction (kg/s) at chamber pressure ``p`` (Pa absolute)."""
        g, rt = self.gamma, self.gas_constant * self.temperature
        r = p / self.p_supply
        if r >= 1.0:
            return 0.0  # the supply does not drain the chamber (a check valve)
        critical = (2.0 / (g + 1.0)) ** (g / (g - 1.0))
        scale = self.conductance * self.p_supply
        if r <= critical:
            return scale * math.sqrt(g / rt) * (2.0 / (g + 1.0)) ** ((g + 1.0) / (2.0 * (g - 1.0)))
        return scale * math.sqrt(2.0 * g / ((g - 1.0) * rt)
                                 * (r ** (2.0 / g) - r ** ((g + 1.0) / g)))

    def rate(self, p, x, v, A_piston):
        """dp/dt (Pa/s) of the chamber at pressure p (Pa), piston at x (m) moving at v (m/s)."""
        volume = self.volume + A_piston * x
        inflow = self.gas_constant * self.temperature * self.mass_flow(p)
        return self.gamma / volume * (inflow - p * A_piston * v)


@dataclass(frozen=True)
class TabulatedHistory:
    """A frozen history: linear interpolation in (``times`` s, ``pressures`` Pa absolute).

    Before the first point the first pressure, after the last the last one.

    >>> table = TabulatedHistory(times=(0.0, 0.1, 0.3), pressures=(1e5, 11e5, 13e5))
    >>> table(-1.0), table(0.05), table(0.2), table(5.0)
    (100000.0, 600000.0, 1200000.0, 1300000.0)
    """

    times: tuple
    pressures: tuple

    def __post_init__(self):
        times = tuple(float(t) for t in self.times)
        pressures = tuple(float(p) for p in self.pressures)
        if len(times) != len(pressures) or not times:
            raise ValueError("times and pressures must be non-empty and of equal length")
        if any(b <= a for a, b in zip(times, times[1:])) or not all(map(math.isfinite, times)):
            raise ValueError("times must be finite and strictly increasing")
        for p in pressures:
            _check_pressure("pressure", p)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "pressures", pressures)

    def __call__(self, t):
        times, ps = self.times, self.pressures
        if t <= times[0]:
            return ps[0]
        if t >= times[-1]:
            return ps[-1]
        j = bisect.bisect_right(times, t)
        t0, t1 = times[j - 1], times[j]
        w = (t - t0) / (t1 - t0)
        return ps[j - 1] + w * (ps[j] - ps[j - 1])

    def time_at(self, pressure):
        """First time (s) at which the table reaches ``pressure`` (absolute Pa), exact on
        its linear segments.

        >>> TabulatedHistory(times=(0.0, 0.1, 0.3), pressures=(1e5, 11e5, 13e5)).time_at(12e5)
        0.2
        """
        times, ps = self.times, self.pressures
        if ps[0] >= pressure:
            return times[0]
        for j in range(1, len(ps)):
            if ps[j] >= pressure:
                w = (pressure - ps[j - 1]) / (ps[j] - ps[j - 1])
                return times[j - 1] + w * (times[j] - times[j - 1])
        raise ValueError(f"pressure = {pressure!r} Pa is not reached by this table "
                         f"(largest {max(ps):g} Pa)")


def thin_points(times, pressures, tolerance):
    """Fewest of the points (t, p) whose linear interpolation stays within ``tolerance`` (Pa)
    of every dropped point (greedy, from the first point on). Returns two tuples.

    >>> thin_points([0, 1, 2, 3, 4], [0.0, 1.0, 2.0, 2.5, 3.0], 1e-9)
    ((0, 2, 4), (0.0, 2.0, 3.0))
    """
    n = len(times)
    keep = [0]
    start = 0
    while start < n - 1:
        end = start + 1
        # extend the segment while every point in between stays within tolerance
        while end + 1 < n:
            t0, p0, t1, p1 = times[start], pressures[start], times[end + 1], pressures[end + 1]
            slope = (p1 - p0) / (t1 - t0)
            if any(abs(p0 + slope * (times[i] - t0) - pressures[i]) > tolerance
                   for i in range(start + 1, end + 1)):
                break
            end += 1
        keep.append(end)
        start = end
    return tuple(times[i] for i in keep), tuple(pressures[i] for i in keep)


FAMILIES = {"first_order_rise": FirstOrderRise, "two_stage_rise": TwoStageRise}


def reference_history(calibration):
    """The reference command-pressure history p_c(t) (absolute Pa, t in s) of a calibration.

    ``calibration`` is the stored calibration (a dict, ``parameters.load_calibration()``);
    its ``command_pressure`` block names the family (``model``) and gives its parameters.
    A coupled chamber (``chamber_filling``) is evaluated from its frozen table.

    >>> block = {"model": "first_order_rise", "p_supply": 41e5, "tau": 0.1}
    >>> round(reference_history({"command_pressure": block})(0.1) / 1e5, 4)
    26.2848
    >>> table = {"model": "chamber_filling", "table": {"time": [0, 1], "p_command": [1e5, 3e5]}}
    >>> reference_history({"command_pressure": table})(0.25)
    150000.0
    """
    block = dict(calibration["command_pressure"])
    model = block.pop("model", "first_order_rise")
    if model == "chamber_filling":
        table = block["table"]
        return TabulatedHistory(times=table["time"], pressures=table["p_command"])
    if model not in FAMILIES:
        raise ValueError(f"unknown command-pressure model {model!r}; known: "
                         f"{sorted(FAMILIES) + ['chamber_filling']}")
    names = FAMILIES[model].__dataclass_fields__
    return FAMILIES[model](**{k: v for k, v in block.items() if k in names})


def coupled_history(chamber, model, p_upstream, t_end, max_dp=2.0e3, max_dx=2.0e-4,
                    max_step=1.0e-3, min_step=1.0e-6):
    """Pressure of ``chamber`` while it drives ``model`` (a ``motion.ValveModel``) to ``t_end``.

    Co-simulation of the chamber (``ChamberFilling.rate``) and the poppet: over each step
    the model is driven by the pressure extrapolated linearly from the step's start, then
    the chamber is advanced with Heun's method using the piston's state at both ends.
    Steps keep the pressure change below ``max_dp`` (Pa) and the piston travel below
    ``max_dx`` (m). While the poppet is at rest and stays so over a step (seated below the
    crack pressure, or held at the collar) the model gets the pressure held, which skips
    its step-by-step break-away check. ``p_upstream``: absolute Pa, held. Returns (times,
    pressures) from the chamber's t_0 to ``t_end``; the model is left at ``t_end``.
    """
    params = model.params
    area, k, f = params.A_piston, params.k, params.f
    t, p = float(chamber.t_start), float(chamber.p_initial)
    if model.t < t:
        model.advance(t, p, p_upstream)
    times, pressures = [t], [p]

    def stays(pressure):  # at rest, the net force does not exceed the friction
        return abs(model.driving_force(pressure, p_upstream) - k * model.x) <= f

    while t < t_end - 1e-12:
        x0, v0 = model.x, model.v
        r0 = chamber.rate(p, x0, v0, area)
        step = max_step
        if r0 != 0.0:
            step = min(step, max_dp / abs(r0))
        if model.direction != 0:
            step = min(step, max_dx / max(abs(v0), 1e-3))
        step = min(max(step, min_step), t_end - t)
        t_next = t + step
        p_pred = max(p + r0 * step, 0.0)
        if model.direction == 0 and stays(p) and stays(p_pred):
            model.advance(t_next, p, p_upstream)
        else:
            model.advance(t_next, lambda tt, p=p, t=t, r0=r0: max(p + r0 * (tt - t), 0.0),
                          p_upstream)
        r1 = chamber.rate(p_pred, model.x, model.v, area)
        p = max(p + 0.5 * step * (r0 + r1), 0.0)
        t = t_next
        times.append(t)
        pressures.append(p)
    return times, pressures
