"""The slave (``fmu_src/poppet_valve.py``) in this process, driven as the native front
drives it: value references, ``do_step``, the messages it leaves for the front. The FMU's
own tests (test_fmu.py, test_statuses.py) run the copy bundled in the FMU; these run the
source tree's, so that mutation testing (benchmarks/mutation.py) sees the slave's code.
"""

import math

import pytest

import front_channel
from poppet_valve import EVENTS, REST, PoppetValve
from valve_model import ValveModel, ValveParameters, load_calibration, reference_history

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
P_OPEN, P_UP = 30e5, 5e5


class Slave:
    """A PoppetValve made for the front (its messages in ``front_messages``), by name."""

    def __init__(self):
        name = front_channel.PREFIX + "unit"
        self.slave = PoppetValve(instance_name=name)
        front_channel.INSTANCES.pop(name, None)  # the front would take it
        self.refs = {var.name: vr for vr, var in self.slave.vars.items()}

    def set(self, **values):
        for name, value in values.items():
            self.slave.set_real([self.refs[name]], [value])

    def get(self, *names):
        out = [self.slave.get_real([self.refs[n]])[0] for n in names]
        return out[0] if len(out) == 1 else tuple(out)

    def initialize(self, tolerance=None, **values):
        self.slave.setup_experiment(0.0, None, tolerance)
        self.set(**values)
        self.slave.enter_initialization_mode()
        self.slave.exit_initialization_mode()

    def messages(self, status=None):
        """The messages since the last call (the front empties the list after each call)."""
        taken, self.slave.front_messages[:] = list(self.slave.front_messages), []
        return [m for m in taken if status is None or m[0] == status]


@pytest.fixture
def unit():
    return Slave()


def test_the_slave_steps_as_the_plain_model_and_logs_its_events(unit):
    """Parameters, a held command that opens and closes the valve, every output read after
    each step: the plain model's readout bit for bit, and each event logged once."""
    params = ValveParameters.reference().with_changes(d_orifice=3e-3, x_air=10e-3)
    unit.initialize(d_orifice=3e-3, x_air=10e-3)
    assert unit.messages(ERROR) == []
    model, t, logged = ValveModel(params), 0.0, []
    for k in range(700):
        command = P_OPEN if k < 600 else 1e5
        unit.set(p_command=command)
        assert unit.slave.do_step(t, 1e-3) is True
        model.advance(t + 1e-3, command, P_UP)
        t += 1e-3
        expected = model.readout(command, P_UP)
        for name in ("x", "v", "p_oil", "F_damping", "t_seat", "E_seat"):
            assert unit.get(name) == expected[name], (k, name)
        logged += [text for status, category, text in unit.messages() if category == EVENTS]
    assert unit.slave.get_integer([unit.refs["openings"]]) == [1]
    assert unit.slave.get_integer([unit.refs["phase"]]) == [0]
    assert len(logged) == model.event_count == 6
    for (time, name, velocity), text in zip(model.events, logged):
        assert text.startswith(f"t = {time:.9g} s: ") and f"{velocity:.6g} m/s" in text


def test_until_it_is_set_the_command_is_the_reference_history(unit):
    unit.initialize()
    history = reference_history(load_calibration())
    model = ValveModel()
    for k in range(300):
        assert unit.slave.do_step(k * 1e-3, 1e-3) is True
        model.advance((k + 1) * 1e-3, history, P_UP)
    assert unit.get("x", "p_command_applied") == (model.x, history(0.3))
    unit.set(p_command=1e5)  # from now on the host's value
    assert unit.slave.do_step(0.3, 1e-3) is True and unit.get("p_command_applied") == 1e5


def test_refused_values_and_calls_say_so_and_change_nothing(unit):
    unit.initialize(p_command=P_OPEN)
    assert unit.slave.do_step(0.0, 1e-3) is True
    x = unit.get("x")
    unit.messages()
    unit.set(p_command=math.nan)  # an input out of range: fmi2Discard, not taken
    [(status, _, text)] = unit.messages()
    assert status == DISCARD and "p_command = nan Pa is outside" in text
    assert unit.get("p_command") == P_OPEN
    assert unit.slave.do_step(1e-3, 1e-3) is False and unit.get("x") == x
    assert "an input was refused" in unit.messages(ERROR)[0][2]


def test_a_fixed_parameter_after_initialization_is_refused_and_a_tunable_one_taken(unit):
    unit.initialize(p_command=P_OPEN)
    unit.messages()
    unit.set(m=5.0)
    [(status, _, text)] = unit.messages()
    assert status == ERROR and "m is a fixed parameter" in text and unit.get("m") != 5.0
    other = Slave()
    other.initialize(p_command=P_OPEN)
    other.set(d_orifice=2e-3)
    assert other.messages(ERROR) == [] and other.get("d_orifice") == 2e-3
    assert other.get("c_oil") == pytest.approx(
        ValveParameters.reference().with_changes(d_orifice=2e-3).c_oil, rel=1e-15)


def test_liquid_set_while_open_waits_for_the_seat(unit):
    unit.initialize(p_command=P_OPEN)
    t = 0.0
    for _ in range(5):
        assert unit.slave.do_step(t, 1e-3) is True
        t += 1e-3
    unit.messages()
    unit.set(x_air=5e-3)
    [(status, _, text)] = unit.messages()
    assert status == WARNING and "takes effect when the poppet is next seated" in text
    assert unit.get("x_air") == 15e-3
    unit.set(p_command=1e5)
    while unit.slave.get_integer([unit.refs["phase"]]) != [0]:
        assert unit.slave.do_step(t, 1e-3) is True
        t += 1e-3
    assert unit.get("x_air") == 5e-3
    assert any("the liquid inventory set earlier takes effect" in text
               for _, _, text in unit.messages(OK))


def test_a_state_restored_goes_on_as_the_run_it_came_from(unit):
    unit.initialize(p_command=P_OPEN)
    for k in range(20):
        unit.slave.do_step(k * 1e-3, 1e-3)
    state = unit.slave._get_fmu_state()
    ahead = []
    for k in range(20, 60):
        unit.slave.do_step(k * 1e-3, 1e-3)
        ahead.append(unit.get("x", "v"))
    unit.slave._set_fmu_state(state)
    assert unit.messages(ERROR) == []
    for k in range(20, 60):
        unit.slave.do_step(k * 1e-3, 1e-3)
        assert unit.get("x", "v") == ahead[k - 20]
    # serialized and back: the same state, checked whole
    assert PoppetValve._fmu_state_from_bytes(PoppetValve._fmu_state_to_bytes(state)) == state
    broken = dict(state, model=dict(state["model"], direction=2))
    assert "invalid" in PoppetValve._fmu_state_from_bytes(PoppetValve._fmu_state_to_bytes(broken))


def test_the_hosts_tolerance_applies_and_is_checked(unit):
    unit.initialize(tolerance=1e-6, p_command=P_OPEN)
    assert unit.slave._model.tolerance == 1e-6 and unit.messages(ERROR) == []
    loose = Slave()
    loose.slave.setup_experiment(0.0, None, 0.5)
    [(status, _, text)] = loose.messages()
    assert status == WARNING and "0.01 is used" in text
    bad = Slave()
    bad.slave.setup_experiment(0.0, None, -1.0)
    assert "is not a finite positive number" in bad.messages(ERROR)[0][2]


def test_a_rest_under_unchanged_inputs_is_told_to_the_front_once(unit):
    unit.initialize(p_command=1e5)
    told = []
    for k in range(5):
        assert unit.slave.do_step(k * 1e-3, 1e-3) is True
        told += [m for m in unit.messages() if m[1] == REST]
    assert len(told) == 1  # from the second step at rest on, and once
    unit.set(p_command=P_OPEN)
    assert unit.slave.do_step(5e-3, 1e-3) is True and unit.get("x") > 0.0
