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


def test_variables_of_other_types_and_unknown_references_are_refused(unit):
    """The slave has Reals and Integers only: a Boolean or String access, or an unknown
    value reference, is refused with fmi2Error and a neutral value."""
    unit.initialize()
    unit.messages()
    vr = unit.refs["x"]
    assert unit.slave.get_boolean([vr]) == [False] and unit.slave.get_string([vr]) == [""]
    unit.slave.set_boolean([vr], [True])
    unit.slave.set_string([vr], ["a"])
    unit.slave.set_integer([unit.refs["x"]], [1])  # x is a Real
    assert unit.slave.get_integer([unit.refs["n_layers"]]) == [1]
    assert math.isnan(unit.slave.get_real([10 ** 6])[0])
    texts = [text for status, _, text in unit.messages() if status == ERROR]
    assert len(texts) == 6
    for kind in ("Boolean", "String", "Boolean", "String", "Integer", "Real"):
        assert any(f"there is no {kind} variable with valueReference" in t for t in texts)
    unit.slave.set_integer([unit.refs["n_layers"]], [2])  # before initialization: taken
    other = Slave()
    other.slave.set_integer([other.refs["n_layers"]], [2])
    assert other.slave.get_integer([other.refs["n_layers"]]) == [2]


def test_before_the_first_step_the_outputs_follow_the_reference_history(unit):
    """Read before any step, with no command set, the outputs are those of the state at the
    start time under the reference history there."""
    unit.slave.setup_experiment(0.05, None, None)
    unit.slave.enter_initialization_mode()
    history = reference_history(load_calibration())
    assert unit.get("p_command_applied") == history(0.05)
    unit.slave.exit_initialization_mode()
    assert unit.get("p_command_applied", "x") == (history(0.05), 0.0)


def test_every_variable_is_declared_as_the_specs_say(unit):
    """Causality, variability, type and description of every registered variable, from
    valve_model's specs (the FMU's modelDescription.xml is written from these)."""
    from pythonfmu import Fmi2Causality as C, Fmi2Variability as V, Integer, Real
    from valve_model import CALCULATED, INPUT_SPECS, OUTPUT_SPECS, SPECS
    by_name = {var.name: var for var in unit.slave.vars.values()}
    assert list(by_name) == [*SPECS, *CALCULATED, *INPUT_SPECS, *OUTPUT_SPECS]
    expected = {}
    for name, spec in SPECS.items():
        expected[name] = (C.parameter, V.tunable if spec.tunable else V.fixed,
                          Integer if spec.integer else Real, spec.description)
    for name, calc in CALCULATED.items():
        expected[name] = (C.calculatedParameter, V.tunable if calc.tunable else V.fixed, Real,
                          calc.description)
    for name, spec in INPUT_SPECS.items():
        expected[name] = (C.input, V.continuous, Real, spec.description)
    for name, spec in OUTPUT_SPECS.items():
        expected[name] = (C.output, V.discrete if spec.integer else V.continuous,
                          Integer if spec.integer else Real, spec.description)
    for name, (causality, variability, kind, description) in expected.items():
        var = by_name[name]
        assert (var.causality, var.variability, type(var), var.description) == (
            causality, variability, kind, description), name
    assert V.tunable in {by_name[n].variability for n in CALCULATED}  # c_oil follows d_orifice
    defaults = ValveParameters.reference().as_dict()
    for name in SPECS:  # the getters give the defaults before anything is set
        getter = unit.slave.get_integer if SPECS[name].integer else unit.slave.get_real
        assert getter([unit.refs[name]]) == [defaults[name]], name
    assert unit.get("p_command", "p_upstream") == (1e5, 5e5)  # ambient, 5 bar until set
    for name in ("x", "c_oil"):  # outputs and calculated parameters cannot be set
        unit.messages()
        unit.set(**{name: 1.0})
        assert f"{name} is not settable (value 1.0 refused)" in unit.messages(ERROR)[0][2]


def _state(unit):
    """A valid state of a slave that has opened and closed once, as plain data."""
    import json
    unit.initialize(p_command=P_OPEN)
    for k in range(300):
        unit.set(p_command=P_OPEN if k < 250 else 1e5)
        unit.slave.do_step(k * 1e-3, 1e-3)
    return json.loads(json.dumps(unit.slave._get_fmu_state()))


#: A change to a valid state and the refusal it must meet (the model's and the slave's
#: checks, ValveModel.set_state and poppet_valve._checked_fmu_state).
BROKEN = [
    (lambda s: s.update(model=[]), "the state's 'model' is a list"),
    (lambda s: s["model"].pop("accounts"), "state lacks ['accounts']"),
    (lambda s: s["model"].update(x="a"), "state x = 'a' is not a number"),
    (lambda s: s["model"].update(v=math.inf), "state v = inf m/s is not finite"),
    (lambda s: s["model"].update(step=0.0), "state step = 0.0 s must be positive"),
    (lambda s: s["model"].update(x=-1e-9), "state x = -1e-09 m is outside"),
    (lambda s: s["model"].update(x_max=1.0), "state x_max = 1.0 m is outside"),
    (lambda s: s["model"].update(direction=1.0), "state direction = 1.0 must be -1, 0 or +1"),
    (lambda s: s["model"].update(v=0.5), "does not match direction = 0"),
    (lambda s: s["model"].update(events={}), "must be a list"),
    (lambda s: s["model"]["events"].append([0.1, "nope", 0.0]), "is not (time, known name"),
    (lambda s: s["model"]["events"].append([0.1, "seated"]), "is not (time, known name"),
    (lambda s: s["model"]["events"].append([math.nan, "seated", 0.0]), "time = nan s is not"),
    (lambda s: s["model"]["events"].insert(0, [0.29, "seated", 0.0]), "not in time order"),
    (lambda s: s["model"].update(accounts=[]), "state accounts = [] must be a dict"),
    (lambda s: s["model"]["accounts"].update(left_seat=[1, 0.0, 0.0]), "are not (count >= 1"),
    (lambda s: s["model"]["accounts"].update(left_seat=[True, 0.0, 0.0, 0.0, 0.0]),
     "are not (count >= 1"),
    (lambda s: s["model"]["accounts"]["seated"].__setitem__(1, 9.0), "do not fit together"),
    (lambda s: s["model"]["accounts"]["seated"].__setitem__(3, 9.0), "do not fit together"),
    (lambda s: s["model"]["accounts"]["left_seat"].__setitem__(2, 0.5), "do not fit together"),
    (lambda s: s["model"]["accounts"]["left_seat"].__setitem__(2, math.nan), "is not finite"),
    (lambda s: s["model"].update(opening_since=0.1), "is not the last crack"),
    (lambda s: s["model"].update(last_opening=-1.0), "without an arrival at full stroke"),
    (lambda s: s.update(pending={"x_air": -1.0}), "x_air = -1.0 m is outside"),
    (lambda s: s.update(refused={"p_command": 7}), None),  # taken as text
    (lambda s: s.update(tolerance=1.0), "tolerance = 1.0 is outside"),
    (lambda s: s.update(tolerance=math.nan), "tolerance = nan is outside"),
    (lambda s: s.update(start_time=math.inf), "start_time = inf s is not finite"),
    (lambda s: s.update(error=3), "the state's 'error' is a int"),
    (lambda s: s.update(invalid="broken"), "broken"),
    (lambda s: s.pop("parameters"), "the state has no 'parameters'"),
    (lambda s: s["parameters"].pop("m"), "the state lacks the values of ['m']"),
    (lambda s: s["inputs"].pop("p_upstream"), "the state lacks the values of ['p_upstream']"),
    (lambda s: s["parameters"].update(m=True), "the state's parameters 'm' = True is not a"),
    (lambda s: s["parameters"].update(D_stem=1.0), "must be smaller than D_piston"),
    (lambda s: s.update(command_set="yes"), "the state's 'command_set' is a str"),
]


@pytest.mark.parametrize("change, expected", BROKEN)
def test_a_state_that_cannot_be_restored_is_refused_and_changes_nothing(unit, change,
                                                                         expected):
    import json
    good = _state(unit)
    state = json.loads(json.dumps(good))
    change(state)
    before = unit.get("x", "v", "t_seat")
    unit.messages()
    unit.slave._set_fmu_state(state)
    errors = unit.messages(ERROR)
    if expected is None:  # a harmless variant: restored
        assert errors == []
        return
    assert len(errors) == 1 and expected in errors[0][2], errors
    assert "kept its previous state" in errors[0][2]
    assert unit.get("x", "v", "t_seat") == before
    assert unit.slave.do_step(unit.slave._model.t, 1e-3) is True  # not latched: goes on
    assert "invalid" in PoppetValve._fmu_state_from_bytes(json.dumps(state).encode())


def test_the_model_refuses_a_state_that_is_not_a_dict():
    model = ValveModel()
    with pytest.raises(ValueError, match="state must be a dict, not list"):
        model.set_state([])


def test_steps_from_another_time_are_refused_within_a_relative_tolerance(unit):
    unit.initialize(p_command=P_OPEN)
    assert unit.slave.do_step(0.0, 1e-3) is True
    assert unit.slave.do_step(1e-3 + 0.9e-9, 1e-3) is True  # within 1e-9 s of the FMU's time
    unit.messages()
    assert unit.slave.do_step(2e-3 + 5e-9, 1e-3) is False  # 3e-9 s off: refused, nothing moves
    [(status, _, text)] = unit.messages()
    assert status == ERROR and "doStep from t = 0.002000005 s, but the FMU is at" in text
    late = Slave()  # far from 0 the tolerance is relative: 1e-9 of the time
    late.slave.setup_experiment(1000.0, None, None)
    late.set(p_command=P_OPEN)
    late.slave.enter_initialization_mode()
    late.slave.exit_initialization_mode()
    assert late.slave.do_step(1000.0 + 5e-7, 1e-3) is True  # 5e-10 relative
    assert late.slave.do_step(1000.001 + 5e-6, 1e-3) is False  # 5e-9 relative
    before = Slave()
    assert before.slave.do_step(0.0, 1e-3) is False
    assert "doStep before the end of initialization" in before.messages(ERROR)[0][2]


def test_the_outputs_follow_a_new_command_at_rest(unit):
    unit.initialize(p_command=5e5)  # seated, below the crack
    for k in range(3):
        assert unit.slave.do_step(k * 1e-3, 1e-3) is True
    area = ValveParameters.reference().A_piston
    assert unit.get("F_command") == pytest.approx(area * 4e5, rel=1e-12)
    unit.set(p_command=10e5)
    assert unit.slave.do_step(3e-3, 1e-3) is True
    assert unit.get("F_command", "x") == (pytest.approx(area * 9e5, rel=1e-12), 0.0)


def test_the_parameter_setters_take_values_as_the_fmi_allows(unit):
    p = ValveParameters.reference()
    unit.set(D_stem=0.5, D_piston=0.6)  # inconsistent for a moment: checked at the end
    unit.set(D_stem=p.D_stem, D_piston=p.D_piston)
    unit.messages()
    unit.set(x_air=0.04)  # longer than the stroke: accepted, with a warning
    [(status, _, text)] = unit.messages()
    assert status == WARNING and "never reaches the orifice" in text
    unit.set(d_orifice=3e-3)
    assert unit.messages() == []  # no second warning for another parameter
    unit.set(x_air=15e-3)
    unit.initialize(p_command=P_OPEN)
    assert unit.messages(ERROR) == [] and unit.get("d_orifice") == 3e-3
    unit.set(m=p.m)  # a fixed parameter set to the value it has: nothing to refuse
    assert unit.messages() == []
    for _ in range(5):
        unit.slave.do_step(unit.slave._model.t, 1e-3)
    unit.set(x_air=5e-3)  # open: waits
    unit.slave.do_step(unit.slave._model.t, 1e-3)
    assert unit.get("x_air") == 15e-3  # still waiting while open
    unit.set(p_command=1e5)
    while unit.slave.get_integer([unit.refs["phase"]]) != [0]:
        unit.slave.do_step(unit.slave._model.t, 1e-3)
    assert unit.get("x_air") == 5e-3
    unit.set(x_air=8e-3)  # seated: at once, and the pending value is gone
    unit.slave.do_step(unit.slave._model.t, 1e-3)
    assert unit.get("x_air") == 8e-3 and unit.slave._pending == {}


def test_a_start_time_and_the_hosts_tolerance_carry_through_states(unit):
    unit.slave.setup_experiment(0.05, None, 1e-6)
    unit.set(tolerance=1e-5, p_command=P_OPEN)  # the host's tolerance wins: a warning
    unit.slave.enter_initialization_mode()
    unit.slave.exit_initialization_mode()
    [warning] = unit.messages(WARNING)
    assert "the parameter tolerance = 1e-05 is not used" in warning[2]
    assert unit.slave.do_step(0.05, 1e-3) is True  # the model starts at the start time
    state = unit.slave._get_fmu_state()
    second = Slave()
    second.slave._set_fmu_state(state)
    third = Slave()
    third.slave._set_fmu_state(second.slave._get_fmu_state())
    assert third.slave._model.tolerance == 1e-6 and third.messages(ERROR) == []
    assert third.slave.do_step(0.051, 1e-3) is True
    same = Slave()  # the parameter equal to the default: nothing to say
    same.slave.setup_experiment(0.0, None, 1e-6)
    same.slave.enter_initialization_mode()
    same.slave.exit_initialization_mode()
    assert same.messages(WARNING) == []


def test_a_state_saved_before_the_command_was_set_restores(unit):
    unit.initialize()
    state = unit.slave._get_fmu_state()
    assert state["command_set"] is False
    other = Slave()
    other.slave._set_fmu_state(state)
    assert other.messages(ERROR) == [] and other.slave.do_step(0.0, 1e-3) is True


def test_an_implausibly_low_pressure_is_taken_with_one_warning_per_input(unit):
    unit.initialize()
    unit.messages()
    unit.set(p_command=19.32)  # bar entered as Pa
    [(status, _, text)] = unit.messages()
    assert status == WARNING and text.startswith("p_command = 19.32 Pa (absolute)")
    assert "19.32 bar is 1.932e+06 Pa" in text and "(100000 Pa)" in text
    unit.set(p_command=20.0)
    assert unit.messages() == []  # once for this input
    unit.set(p_upstream=4.0)
    [(status, _, text)] = unit.messages()
    assert status == WARNING and text.startswith("p_upstream = 4 Pa (absolute)")
    assert unit.get("p_command", "p_upstream") == (20.0, 4.0)  # taken


def test_without_the_front_messages_go_to_pythonfmus_queue():
    plain = PoppetValve(instance_name="plain")  # not the front's: pythonfmu logs
    assert plain.front_messages is None
    plain.log("hello", 1, "logStatusWarning")
    [record] = plain.log_queue
    assert (record.msg, record.status, record.category) == ("hello", 1, "logStatusWarning")


def test_a_model_that_cannot_be_loaded_refuses_everything(monkeypatch):
    import poppet_valve
    monkeypatch.setattr(poppet_valve, "_LOAD_ERROR", "the valve model cannot be loaded: X")
    broken = Slave()
    assert "cannot be loaded" in broken.messages(ERROR)[0][2]
    broken.slave.exit_initialization_mode()
    assert broken.slave._model is None
    assert broken.slave.do_step(0.0, 1e-3) is False
