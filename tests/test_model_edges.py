"""The one-step shortcut ``ValveModel._continue`` at the edge of the interval the loop
ends in one step: the loop's last step ends on ``t_end`` if what is left after it is
within a sliver of 1e-12 max(1, |t_end|) s, else it takes one more step; the shortcut
must do the same, bit for bit (tests/test_model_states.py checks it elsewhere). Fast: no
FMU."""

import math

import pytest

from valve_model import ValveModel, ValveParameters
from valve_model.integrator import RK4_DISC_LIMIT

P_UP = 5.0e5         # Pa absolute
P_OPEN = 30.0e5      # Pa absolute, well above the 18.32 bar gauge crack

#: what is left of the interval after the step the loop would take, in slivers
SLIVERS = (0.5, 0.99, 1.01, 1.2, 1.5, 3.0, 0.0)


def _air_phase_calls(params, t0, shortcut, monkeypatch):
    """States after calls, opening through the air, each ``min(step, h)`` (the step the
    loop takes: in the air the stable step is omega's, far above h) plus a multiple of the
    sliver; also the calls' intervals over the sliver and the step counts."""
    omega = math.sqrt(params.k / params.m)
    assert 0.97 * RK4_DISC_LIMIT / omega > params.h  # the stable step does not bind
    if not shortcut:
        monkeypatch.setattr(ValveModel, "_continue", lambda self, t_end, carry: None)
    model = ValveModel(params, t0=t0)
    model.advance(t0 + params.h, P_OPEN, P_UP)  # cracked, moving
    states, beyond = [], []
    for i in range(200):
        if not (0.0 < model.x < params.x_air and model.direction == 1):
            break
        first = min(model.step, params.h)
        sliver = 1e-12 * max(1.0, abs(model.t + first))
        t_end = model.t + first + SLIVERS[i % len(SLIVERS)] * sliver
        beyond.append((t_end - model.t - first) / sliver)
        model.advance(t_end, P_OPEN, P_UP)
        states.append(model.get_state())
    return states, list(model.step_counts), beyond


@pytest.mark.parametrize("t0", [0.0, 1.5])
def test_the_shortcut_ends_on_the_interval_only_within_the_loops_sliver(monkeypatch, t0):
    """Intervals just within and just beyond a sliver past the loop's step: within it the
    shortcut stretches its one step to t_end, as the loop does; beyond it the loop takes
    a second, tiny step and so must the model (one more step counted)."""
    params = ValveParameters.reference().with_changes(h=1e-4)
    shortcut = _air_phase_calls(params, t0, True, monkeypatch)
    loop = _air_phase_calls(params, t0, False, monkeypatch)
    assert shortcut[:2] == loop[:2]
    states, counts, beyond = shortcut
    assert len(states) >= 2 * len(SLIVERS)  # every multiple reached, in the air phase
    # the intervals are what they mean to be: the sliver's edge is not lost to rounding
    assert min(b for b in beyond if b > 1.0) > 1.005
    assert max(b for b in beyond if b < 1.0) < 0.995
