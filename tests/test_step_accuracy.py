"""The default internal step is the accuracy study's choice, and a resting valve costs no
integration (in the model and in the FMU)."""

import pytest

from valve_model import DEFAULT_INTERNAL_STEP, ValveModel
from valve_tools import step_accuracy
from valve_tools.fmu_run import FmuInstance


@pytest.fixture(scope="module")
def study():
    return step_accuracy.study(log=lambda message: None)


def test_the_default_step_is_the_studys_choice(study):
    assert step_accuracy.chosen_step(study) == DEFAULT_INTERNAL_STEP
    [at_default] = [r for r in study["rows"] if r["h"] == DEFAULT_INTERNAL_STEP]
    assert at_default["worst"] <= step_accuracy.CRITERION  # every figure within 0.05 %
    assert set(at_default["relative"]) == set(step_accuracy.FIGURE_CASES)


def test_the_study_can_tell_steps_apart(study):
    # the coarsest step misses the criterion: the study is sensitive to h
    assert max(study["rows"], key=lambda r: r["h"])["worst"] > step_accuracy.CRITERION


class _Counter:
    def __init__(self, function):
        self.function, self.calls = function, 0

    def __call__(self, *args):
        self.calls += 1
        return self.function(*args)


@pytest.mark.parametrize("p_command, where", [(1e5, "seated"), (30e5, "fully open")])
def test_a_resting_model_integrates_nothing(monkeypatch, p_command, where):
    from valve_model import motion
    model = ValveModel()
    assert model.advance(0.5, p_command, 5e5) is (where != "seated")
    counter = _Counter(motion.rk4_step)
    monkeypatch.setattr(motion, "rk4_step", counter)
    t = model.t
    for _ in range(1000):
        assert model.advance(t + 0.01, p_command, 5e5) is False
        t += 0.01
    assert counter.calls == 0 and model.t == t
    assert model.advance(t + 0.01, p_command + 1.0, 5e5) is False  # new inputs: checked
    assert counter.calls == 0  # still at rest: the break-away test needs no RK4 step


def test_a_resting_fmu_integrates_nothing(valve_fmu, monkeypatch):
    import sys
    with FmuInstance(valve_fmu) as fmu:
        assert fmu.initialize(p_command=30e5) == "OK"
        t = 0.0
        for _ in range(40):  # open to the collar
            assert fmu.do_step(t, 0.01) == "OK"
            t += 0.01
        assert fmu.get("phase") == 3
        motion = sys.modules[fmu.package + ".valve_model.motion"]  # the FMU's own copy
        counter = _Counter(motion.rk4_step)
        monkeypatch.setattr(motion, "rk4_step", counter)
        for _ in range(1000):
            assert fmu.do_step(t, 0.01) == "OK"
            t += 0.01
        assert counter.calls == 0 and fmu.get("x") == 0.03
