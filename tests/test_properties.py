"""Properties over random command histories, communication steps and parameter sets
(hypothesis): the state stays physical, a valve below its crack pressure never moves, the
energy balances, the FMU is the plain model, and splitting a step changes nothing."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from valve_model import LEFT_SEAT, ValveModel, ValveParameters
from valve_model.motion import FULL_STROKE, OIL_REACHED, SEAT_REACHED
from valve_tools.running.fmu_run import FmuInstance

REFERENCE = ValveParameters.reference()
UPSTREAM = 5e5

designs = st.fixed_dictionaries({
    "m": st.floats(2.0, 20.0), "k": st.floats(4e4, 1.2e5), "d_orifice": st.floats(1.5e-3, 6e-3),
    "x_air": st.floats(0.0, 0.04), "rho_oil": st.floats(400.0, 2500.0),
    "p_vapour": st.floats(0.0, 5e4)})
#: held command levels (Pa abs) and how long each lasts (s): opens, holds, closes, bounces
histories = st.lists(st.tuples(st.floats(0.005, 0.1), st.floats(1e5, 60e5)), min_size=1,
                     max_size=4)
steps = st.sampled_from([3.3e-4, 1e-3, 4e-3])
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
#: Always among the examples: the paper's valve opened, held and closed again.
PAPER = {"m": REFERENCE.m, "k": REFERENCE.k, "d_orifice": 4e-3, "x_air": 15e-3,
         "rho_oil": 1960.0, "p_vapour": REFERENCE.p_vapour}
CYCLE = [(0.4, 30e5), (0.1, 1e5)]


def command_of(history):
    ends = np.cumsum([d for d, _ in history])

    def command(t):
        i = int(np.searchsorted(ends, t, side="right"))
        return history[min(i, len(history) - 1)][1]
    return command, float(ends[-1]) + 0.05


def held_run(params, command, stop, step):
    """The plain model as an FMI master drives it: inputs held over each step."""
    model, rows, t = ValveModel(params), [], 0.0
    n = int(math.ceil(stop / step))
    for k in range(n):
        t0 = k * step
        p_c = command(t0)
        model.advance(t0 + step, p_c, UPSTREAM)  # the end time as the FMU computes it
        rows.append(model.readout(p_c, UPSTREAM))
    return model, rows


@settings(max_examples=25, **SETTINGS)
@given(design=designs, history=histories, step=steps)
@example(design=PAPER, history=CYCLE, step=1e-3)
def test_the_state_stays_physical(design, history, step):
    params = REFERENCE.with_changes(**design)
    command, stop = command_of(history)
    model, rows = held_run(params, command, stop, step)
    for r in rows:
        assert 0.0 <= r["x"] <= params.x_stroke and r["x"] <= r["x_max"] <= params.x_stroke
        assert all(math.isfinite(value) for value in r.values()), r
        assert r["p_oil"] >= params.p_vapour * (1 - 1e-12)


@settings(max_examples=25, **SETTINGS)
@given(design=designs, below=st.floats(0.0, 0.99), step=steps)
def test_a_valve_below_its_crack_pressure_never_moves(design, below, step):
    params = REFERENCE.with_changes(**design)
    crack = params.p_ambient + params.crack_pressure_gauge(UPSTREAM)
    model, rows = held_run(params, lambda t: params.p_ambient + below * (crack - params.p_ambient),
                           0.3, step)
    assert all(r["x"] == 0.0 and r["phase"] == 0 for r in rows) and model.events == []


@settings(max_examples=10, **SETTINGS)
@given(design=designs, history=histories)
@example(design=PAPER, history=CYCLE)
def test_the_energy_balances(design, history):
    """Work of the pressures and the weight = kinetic + spring energy + what damping and
    friction dissipate + what the stops take (the velocity resets), to the integrator's and
    this quadrature's error (trapezoids over 10 us samples)."""
    dt = 1e-5
    params = REFERENCE.with_changes(h=1e-5, **design)
    command, stop = command_of(history)
    model, x0, t = ValveModel(params), 0.0, 0.0
    drive_work = dissipated = 0.0
    previous = model.readout(command(0.0), UPSTREAM)
    scale = 0.0
    for k in range(int(math.ceil(stop / dt))):
        p_c = command(k * dt)
        drive = model.driving_force(p_c, UPSTREAM)  # held over the step: its work is F dx
        model.advance((k + 1) * dt, p_c, UPSTREAM)
        now = model.readout(p_c, UPSTREAM)
        drive_work += drive * (now["x"] - previous["x"])
        scale += abs(drive * (now["x"] - previous["x"]))
        # damping and friction power; mid-step stops have v = 0 on one side: the
        # trapezoid takes the sample before them
        before = (previous["F_damping"] + previous["F_friction"]) * previous["v"]
        after = (now["F_damping"] + now["F_friction"]) * now["v"]
        dissipated -= 0.5 * (before + after) * dt
        previous = now
    stops = sum(0.5 * params.m * v * v for _, name, v in model.events
                if name in (OIL_REACHED, FULL_STROKE, SEAT_REACHED))
    energy = 0.5 * params.m * model.v ** 2 + 0.5 * params.k * model.x ** 2
    residual = drive_work - energy - dissipated - stops
    if history == CYCLE:  # the paper's cycle opens and closes: every term is at work
        assert dissipated > 0.0 and stops > 0.0 and model.openings == 1
    assert abs(residual) <= 2e-3 * max(scale, 1.0), (residual, drive_work, energy, dissipated,
                                                      stops)


@pytest.fixture(scope="module")
def fmu(valve_fmu):
    with FmuInstance(valve_fmu) as instance:
        yield instance


@settings(max_examples=10, **SETTINGS)
@given(design=designs, history=histories, step=steps)
@example(design=PAPER, history=CYCLE, step=1e-3)
# a rest at full stroke that the front completes alone, whose catch-up step ends an ulp
# before the host's next communication point (found by hypothesis)
@example(design={"m": 2.0, "k": 4e4, "d_orifice": 0.00390625, "x_air": 0.03125,
                 "rho_oil": 400.0, "p_vapour": 0.0},
         history=[(0.0234375, 2714217.0), (0.0625, 1e5)], step=3.3e-4)
def test_the_fmu_is_the_plain_model(fmu, design, history, step):
    params = REFERENCE.with_changes(**design)
    command, stop = command_of(history)
    _, rows = held_run(params, command, stop, step)
    assert fmu.reset() == "OK"
    assert fmu.initialize(**design) == "OK"
    for k, row in enumerate(rows):
        assert fmu.set(p_command=command(k * step)) == "OK"
        assert fmu.do_step(k * step, step) == "OK"
        assert fmu.get("x", "v") == (row["x"], row["v"]), k
    assert fmu.get("openings", "t_seat") == (rows[-1]["openings"], rows[-1]["t_seat"])


@settings(max_examples=15, **SETTINGS)
@given(design=designs, history=histories, split=st.floats(0.05, 0.95))
@example(design=PAPER, history=CYCLE, split=0.3)
def test_splitting_a_step_in_two_changes_nothing(design, history, split):
    """With the internal step much shorter than the communication step, a split only moves
    where one RK4 step is shortened. In the air phase that changes nothing but round-off;
    in the stiff oil phase the cap sets each step from the state, so the split moves the
    grid, and the results differ by the integrator's error there: about 1e-9 relative,
    held here to 1e-7. (At the default h = 2e-3 s, longer than the halves of a 2e-3 s
    step, they agree to the integrator's error instead: tests/test_fmu.py.)"""
    step = 2e-3
    params = REFERENCE.with_changes(h=2e-5, **design)
    command, stop = command_of(history)
    whole, halves = ValveModel(params), ValveModel(params)
    for k in range(int(math.ceil(stop / step))):
        t0, p_c = k * step, command(k * step)
        whole.advance(t0 + step, p_c, UPSTREAM)
        halves.advance(t0 + split * step, p_c, UPSTREAM)
        halves.advance(t0 + step, p_c, UPSTREAM)
        assert halves.x == pytest.approx(whole.x, rel=1e-7, abs=1e-12)
        assert halves.v == pytest.approx(whole.v, rel=1e-7, abs=1e-9)
    assert [e[1] for e in halves.events] == [e[1] for e in whole.events]
