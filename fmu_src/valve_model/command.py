"""Reference command-pressure history (the paper's Fig. 6 is not published).

The command chamber is filled from a supply through a line and valve; the simplest
smooth model of that is a first-order rise from the initial pressure towards the supply
pressure with time constant ``tau``:

    p_c(t) = p_supply - (p_supply - p_initial) exp(-(t - t_start) / tau),  t >= t_start.

Its parameters are identified together with the valve's unknowns (``docs/calibration.md``).

Standard library only: this module is bundled into the FMU.
"""

import math
from dataclasses import dataclass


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
        if not (math.isfinite(self.tau) and self.tau > 0.0):
            raise ValueError(f"tau = {self.tau!r} s must be positive")
        for name in ("p_supply", "p_initial"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} = {value!r} Pa must be a non-negative absolute pressure")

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


def reference_history(calibration):
    """The reference command-pressure history of a calibration (``load_calibration()``): a
    callable p_command(t), absolute Pa, t in s."""
    curve = dict(calibration["command_pressure"])
    model = curve.pop("model")
    if model != "first_order_rise":
        raise ValueError(f"unknown command-pressure model {model!r}")
    return FirstOrderRise(**curve)
