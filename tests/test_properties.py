"""Properties over random command histories, communication steps, internal steps and
parameter sets (hypothesis): the state stays physical, a valve below its crack pressure
never moves, the energy balances and is never created, commands oscillating around the
crack pressure (as functions of time, fully filled chambers, any h, communication steps up
to 1e-2 s) agree with a tight-tolerance reference, the FMU is the plain model, and
splitting a step changes nothing."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from valve_model import FULLY_OPEN, LEFT_SEAT, SEATED, ValveModel, ValveParameters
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
#: the largest internal step, up to its maximum; communication steps up to 1e-2 s
largest_steps = st.one_of(st.just(1e-2), st.floats(1e-5, 1e-2))
comm_steps = st.one_of(st.just(1e-2), st.floats(2e-4, 1e-2))
#: chambers from fully filled (x_air = 0) to no liquid in the stroke
fillings = st.one_of(st.just(0.0), st.floats(0.0, 0.04))
#: commands oscillating around the crack pressure: (offset from it Pa, amplitude Pa, Hz)
oscillations = st.tuples(st.floats(-2e5, 2e5), st.floats(0.5e5, 4e5), st.floats(1.0, 20.0))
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


def assert_possible(model, rows, params):
    """No state a valve cannot have: x within the stroke, phase and layer what x and the
    liquid inventory make them, an opening for every seating (and one more if open)."""
    boundaries = [x for x, _ in params.layers]
    for r in rows:
        assert 0.0 <= r["x"] <= params.x_stroke and r["x"] <= r["x_max"] <= params.x_stroke
        assert all(math.isfinite(value) for value in r.values()), r
        assert r["p_oil"] >= params.p_vapour * (1 - 1e-12)
        assert r["layer"] == sum(1 for b in boundaries if b <= r["x"]) or (
            r["x"] in boundaries and r["v"] < 0.0), r  # at a boundary moving down: below
        if r["phase"] == SEATED:
            assert r["x"] == 0.0 and r["v"] == 0.0
        if r["phase"] == FULLY_OPEN:
            assert r["x"] == params.x_stroke and r["v"] == 0.0
    cracks = [e[1] for e in model.events if e[1] in (LEFT_SEAT, SEAT_REACHED)]
    assert cracks[::2] == [LEFT_SEAT] * len(cracks[::2])  # they alternate, from a crack
    assert cracks[1::2] == [SEAT_REACHED] * len(cracks[1::2])
    if not boundaries or boundaries[0] == 0.0:  # no air column: the oil never "reaches"
        assert OIL_REACHED not in [e[1] for e in model.events]


@settings(max_examples=25, **SETTINGS)
@given(design=designs, history=histories, step=steps, h=largest_steps)
@example(design=PAPER, history=CYCLE, step=1e-3, h=REFERENCE.h)
@example(design=dict(PAPER, x_air=0.0), history=CYCLE, step=1e-2, h=1e-2)
def test_the_state_stays_physical(design, history, step, h):
    params = REFERENCE.with_changes(h=h, **design)
    command, stop = command_of(history)
    model, rows = held_run(params, command, stop, step)
    assert_possible(model, rows, params)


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


class Oscillating:
    """A command oscillating around the crack pressure, a function of time (Pa absolute)."""

    def __init__(self, params, offset, amplitude, frequency):
        self.mean = params.p_ambient + params.crack_pressure_gauge(UPSTREAM) + offset
        self.amplitude, self.omega = amplitude, 2.0 * math.pi * frequency

    def __call__(self, t):
        return max(self.mean + self.amplitude * math.sin(self.omega * t), 0.0)


def function_run(params, command, stop, step, **numerics):
    """The plain model given the command as a function of time, read every ``step``."""
    model, rows = ValveModel(params.with_changes(**numerics)), []
    for k in range(int(math.ceil(stop / step))):
        model.advance(k * step + step, command, UPSTREAM)
        rows.append(model.readout(command(model.t), UPSTREAM))
    return model, rows


@settings(max_examples=8, **SETTINGS)
@given(design=designs, filling=fillings, oscillation=oscillations, h=largest_steps,
       step=comm_steps)
@example(design=PAPER, filling=5e-3, oscillation=(-0.1e5, 2e5, 5.0), h=1e-2,
         step=1e-2)  # the issue's: 19.3 +- 2 bar, x_air 5 mm, one read per 10 ms ...
@example(design=dict(PAPER, d_orifice=2e-3), filling=0.0, oscillation=(0.0, 2e5, 5.0),
         h=1e-2, step=1e-2)  # ... and fully filled, 2 mm
def test_oscillating_commands_agree_with_a_tight_reference(design, filling, oscillation, h,
                                                          step):
    """Commands as functions of time around the crack pressure, any h, any communication
    step: a state a valve can have, the same events as a run at tolerance 1e-10, and
    within the accuracy the default tolerance is chosen for (|dx| <= 1e-4 of the stroke,
    |dv| <= 1 % of the peak speed, docs/step-control.md)."""
    params = REFERENCE.with_changes(h=h, **dict(design, x_air=filling))
    command = Oscillating(params, *oscillation)
    model, rows = function_run(params, command, 0.6, step)
    assert_possible(model, rows, params)
    ref_model, ref_rows = function_run(params, command, 0.6, step, tolerance=1e-10)
    assert [e[1] for e in model.events] == [e[1] for e in ref_model.events]
    peak = max(abs(r["v"]) for r in ref_rows)
    for r, ref in zip(rows, ref_rows):
        assert abs(r["x"] - ref["x"]) <= 1e-4 * params.x_stroke
        assert abs(r["v"] - ref["v"]) <= 1e-2 * peak


@settings(max_examples=12, **SETTINGS)
@given(design=designs, filling=fillings, oscillation=oscillations, h=largest_steps,
       step=comm_steps)
@example(design=PAPER, filling=5e-3, oscillation=(-0.1e5, 2e5, 5.0), h=2e-3, step=1e-2)
def test_energy_is_never_created(design, filling, oscillation, h, step):
    """Held inputs, so the work of the pressures is exact (F_drive dx over each step): it is
    at least the kinetic and spring energy gained at every communication point, to the
    tolerance (of the work done so far)."""
    params = REFERENCE.with_changes(h=h, **dict(design, x_air=filling))
    command = Oscillating(params, *oscillation)
    model, work, scale = ValveModel(params), 0.0, 0.0
    for k in range(int(math.ceil(0.6 / step))):
        p_c, x0 = command(k * step), model.x
        model.advance(k * step + step, p_c, UPSTREAM)
        dw = model.driving_force(p_c, UPSTREAM) * (model.x - x0)
        work, scale = work + dw, scale + abs(dw)
        gained = 0.5 * params.m * model.v ** 2 + 0.5 * params.k * model.x ** 2
        assert gained - work <= model.tolerance * scale, (k, gained, work)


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
