"""The stored calibration is what the model gives, and the default step is fine enough."""

import pytest

from valve_model import DEFAULT_INTERNAL_STEP, ValveParameters, load_calibration
from valve_tools import calibrate
from valve_tools.reference import ALL_FIGURES

TABLE_1_KEYS = ("crack_pressure_4mm", "crack_pressure_2mm", "duration_4mm", "duration_2mm")


@pytest.fixture(scope="module")
def stored():
    return load_calibration()


def _figures(cal, h=None):
    theta = [cal["unknowns"][u.name] for u in calibrate.UNKNOWNS]
    params = calibrate.parameters_from(theta, h=h)
    return calibrate.case_figures(params, calibrate.command_from(theta))[0]


def test_stored_figures_are_what_the_model_gives(stored):
    figures = _figures(stored, h=stored["internal_step"])  # the calibration's step
    for key in ALL_FIGURES:
        assert figures[key] == pytest.approx(stored["figures"][key], rel=1e-12), key


def test_defaults_are_the_identified_values(stored):
    params = ValveParameters.reference()
    for name, value in stored["identified"].items():
        assert getattr(params, name) == value
    assert params.h == DEFAULT_INTERNAL_STEP  # chosen by the accuracy study, not fitted
    assert params.crack_pressure_gauge() == pytest.approx(18.32e5, rel=1e-12)


def test_default_step_agrees_with_the_papers_step_on_every_figure(stored):
    """The criterion for the default h: every figure of Tables 1, 2 and 4 within 0.05 % of
    h = 5e-6 s (here with the calibration's continuous command history and exact events;
    tests/test_step_accuracy.py checks it as the FMU runs)."""
    ours, paper_step = _figures(stored), _figures(stored, h=5e-6)
    for key in ALL_FIGURES:
        assert ours[key] == pytest.approx(paper_step[key], rel=5e-4), key


@pytest.mark.slow
def test_rerunning_the_identification_finds_the_stored_values(stored):
    result, _ = calibrate.identify(stored["internal_step"], verbose=False)
    for unknown, value in zip(calibrate.UNKNOWNS, result.x):
        assert value == pytest.approx(stored["unknowns"][unknown.name], rel=1e-3), unknown.name


@pytest.mark.parametrize("h", [2e-4, 1e-3])
def test_coarse_steps_stay_stable_in_the_stiff_oil_phase(stored, h):
    """With a 2 mm orifice the oil damping is stiff (|da/dv| up to ~1e5 1/s); the step cap
    keeps RK4 stable for any h, including a first step from rest after the reset. Unstable,
    these figures were off by 17 %; stable, they stay within the accuracy the default step
    is chosen for (docs/internal-step.md: 1e-4; measured here 1.3e-5 at most)."""
    from valve_tools.step_accuracy import CRITERION, MARGIN
    coarse, fine = _figures(stored, h=h), _figures(stored, h=5e-6)
    for key in ("duration_4mm", "duration_2mm", "duration_full_oil", "rate_phase2_2mm"):
        assert coarse[key] == pytest.approx(fine[key], rel=MARGIN * CRITERION), key
