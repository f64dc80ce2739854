"""The built FMU: description, bundling, agreement with the plain model, errors, state.

The FMU is built once per session (``conftest.valve_fmu``). Which model code a test runs
depends on the process the FMU runs in, because Python caches modules by name:

- In a fresh process (``fresh_process=True``, ``run_fresh``, the ``fmpy`` command line) the
  FMU imports everything from its own ``resources/``: the bundled ``valve_model`` runs. The
  provenance tests and the equality of the bundled model with the plain model are these.
- In this pytest process (``FmuInstance``, ``fmu_run.simulate`` without ``fresh_process``)
  ``valve_model`` is already imported from ``fmu_src/`` (conftest's path, the imports
  below), so the FMU's adapter (``resources/poppet_valve.py``) and binary drive *that*
  copy. These tests exercise the adapter and the FMI behaviour in-process: inputs, step
  sizes, statuses and messages, state, reset (see
  ``test_in_process_runs_use_this_process_valve_model``).
"""

import csv
import functools
import json
import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from valve_model import (AIR_PHASE, FULL_STROKE, FULLY_OPEN, INPUT_SPECS, LEFT_SEAT, OIL_PHASE,
                         OIL_REACHED, SEATED, SPECS, ValveParameters, load_calibration)
from valve_model.command import reference_history
from valve_tools import fmu_run, plain
from valve_tools.fmu_run import FmuInstance, FmuRunError

REFERENCE = ValveParameters.reference()
HIGH_COMMAND = 30e5  # Pa absolute, held: well above the crack pressure


def reference_rise():
    return reference_history(load_calibration())


@functools.lru_cache(maxsize=None)
def reference_events(d_orifice=4e-3, step=1e-4):
    """Event times of the plain model's reference opening (so that the tests follow the
    calibration): crack, oil reached, full stroke, and the stop time of a whole opening."""
    params = REFERENCE.with_changes(d_orifice=d_orifice)
    _, model = plain.run_sampled(params, reference_rise(), 5e5, 2.0, step)
    events = {name: model.event_time(name) for name in (LEFT_SEAT, OIL_REACHED, FULL_STROKE)}
    assert all(time is not None for time in events.values()), events
    events["stop"] = round(events[FULL_STROKE] + 0.05, 2)
    return events


def assert_same_run(fmu_traj, plain_traj, rel=1e-12, abs_=1e-15):
    # both use fmu_run.communication_grid, the grid of fmpy's co-simulation loop
    np.testing.assert_array_equal(fmu_traj.time, plain_traj.time)
    np.testing.assert_allclose(fmu_traj.x, plain_traj.x, rtol=rel, atol=abs_)
    np.testing.assert_allclose(fmu_traj.v, plain_traj.v, rtol=rel, atol=abs_)
    np.testing.assert_array_equal(fmu_traj.phase, plain_traj.phase)
    np.testing.assert_allclose(fmu_traj.x_max, plain_traj.x_max, rtol=rel, atol=abs_)


def state_json(fmu):
    state = fmu.get_state()
    try:
        return json.loads(fmu.serialize(state))
    finally:
        fmu.free_state(state)


# --- description and bundling ------------------------------------------------------------
def test_fmpy_validate_is_clean(valve_fmu):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(valve_fmu)) == []


def test_description_has_units_bounds_and_exact_defaults(valve_fmu):
    root = ET.fromstring(zipfile.ZipFile(valve_fmu).read("modelDescription.xml"))
    units = {u.get("name"): u for u in root.find("UnitDefinitions")}
    assert units["Pa"].find("DisplayUnit").attrib == {"name": "bar", "factor": "1e-05"}
    assert units["m"].find("DisplayUnit").attrib == {"name": "mm", "factor": "1000.0"}
    cosim = root.find("CoSimulation").attrib
    assert cosim["canGetAndSetFMUstate"] == cosim["canSerializeFMUstate"] == "true"
    variables = {v.get("name"): v for v in root.find("ModelVariables")}
    for name, spec in SPECS.items():
        var = variables[name]
        real = var.find("Real")
        assert (var.get("causality"), var.get("variability")) == ("parameter", "fixed")
        assert real.get("unit") == spec.unit and var.get("description") == spec.description
        assert real.get("displayUnit", "") == spec.display_unit
        assert (float(real.get("min")), float(real.get("max"))) == (spec.minimum, spec.maximum)
        assert float(real.get("start")) == getattr(REFERENCE, name)  # round-trip exact
    for name, spec in INPUT_SPECS.items():
        assert variables[name].get("causality") == "input"
        assert variables[name].find("Real").get("unit") == "Pa"
    assert float(variables["p_command"].find("Real").get("start")) == REFERENCE.p_ambient
    assert float(variables["p_upstream"].find("Real").get("start")) == 5e5
    assert variables["phase"].find("Integer") is not None
    assert variables["opening"].find("Real").get("unit") == "1"
    assert variables["x_max"].find("Real").get("displayUnit") == "mm"
    assert variables["c_oil"].get("causality") == "calculatedParameter"
    index = {v.get("name"): str(i) for i, v in enumerate(root.find("ModelVariables"), 1)}
    outputs = root.find("ModelStructure/Outputs")
    assert {u.get("index"): u.get("dependencies") for u in outputs} == {
        index[n]: "" for n in ("x", "v", "phase", "opening", "x_max")}
    initial = {u.get("index") for u in root.find("ModelStructure/InitialUnknowns")}
    assert initial == {index[n] for n in ("x", "v", "phase", "opening", "x_max", "c_oil")}
    experiment = root.find("DefaultExperiment").attrib
    assert float(experiment["stopTime"]) > 0 and float(experiment["stepSize"]) > 0


def test_bundle_holds_model_package_without_caches(valve_fmu):
    names = zipfile.ZipFile(valve_fmu).namelist()
    for required in ("resources/poppet_valve.py", "resources/valve_model/__init__.py",
                     "resources/valve_model/motion.py",
                     "resources/valve_model/reference_calibration.json",
                     "binaries/linux64/PoppetValve.so"):
        assert required in names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]


def fmpy_cli_simulate(fmu, folder, *options):
    """Rows of the CSV written by ``fmpy simulate FMU --output-file ... OPTIONS``."""
    out = folder / "result.csv"
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "fmpy", "simulate", str(fmu),
                           "--output-file", str(out), *options],
                          cwd=folder, env=env, capture_output=True, text=True, timeout=120)
    # fmpy exits with 0 even when the FMU discards every step: the output must be checked
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with open(out, encoding="utf-8", newline="") as stream:
        return [{name: float(value) for name, value in row.items()}
                for row in csv.DictReader(stream)]


def test_fmpy_cli_simulate(valve_fmu, tmp_path):
    from fmpy import read_model_description
    stop = float(read_model_description(str(valve_fmu)).defaultExperiment.stopTime)
    # without arguments: the default experiment, p_command held at its start (ambient)
    rows = fmpy_cli_simulate(valve_fmu, tmp_path)
    times = [row["time"] for row in rows]
    assert len(rows) > 10 and times[-1] == pytest.approx(stop, rel=1e-12)
    assert all(a < b for a, b in zip(times, times[1:]))  # no repeated (refused) steps
    assert all(row["x"] == 0.0 and row["phase"] == SEATED for row in rows)
    # with the reference command-pressure CSV: a whole opening, to the collar
    command = fmu_run.REFERENCE_CSV
    if not command.is_file():
        rise, grid = reference_rise(), np.linspace(0.0, stop, 1001)
        command = tmp_path / "command.csv"
        np.savetxt(command, np.column_stack([grid, [rise(t) for t in grid]]), delimiter=",",
                   header="time,p_command", comments="", fmt="%.17g")
    rows = fmpy_cli_simulate(valve_fmu, tmp_path, "--input-file", str(command))
    assert rows[-1]["time"] == pytest.approx(stop, rel=1e-12)
    assert max(row["x"] for row in rows) == REFERENCE.x_stroke
    assert rows[-1]["x_max"] == REFERENCE.x_stroke and rows[-1]["phase"] == FULLY_OPEN


# --- agreement with the plain model (fresh process: the bundled valve_model) ---------------
def test_fresh_process_run_uses_bundled_modules_and_matches_plain_model(valve_fmu):
    rise, stop = reference_rise(), reference_events()["stop"]
    traj = fmu_run.simulate(valve_fmu, rise, 5e5, stop_time=stop, output_interval=1e-4,
                            start_values={"d_orifice": 4e-3}, fresh_process=True)
    assert traj.extra["preloaded"] == []
    modules = traj.extra["modules"]
    slave = Path(modules["poppet_valve"])
    package = Path(modules["valve_model"])
    assert slave.name == "poppet_valve.py" and slave.parent.name == "resources"
    assert package.name == "__init__.py" and package.parent.name == "valve_model"
    assert package.parent.parent == slave.parent  # the same extracted resources/ folder
    reference, _ = plain.run_sampled(REFERENCE.with_changes(d_orifice=4e-3), rise, 5e5,
                                     stop, 1e-4)
    assert_same_run(traj, reference)
    np.testing.assert_allclose(traj.p_command, reference.p_command, rtol=1e-15, atol=0.0)
    assert set(traj.phase) >= {SEATED, AIR_PHASE, OIL_PHASE, FULLY_OPEN}


# --- in this process: the adapter and FMI behaviour with fmu_src's valve_model ------------
def test_csv_input_equals_callable_input(valve_fmu, tmp_path):
    rise = reference_rise()
    stop = round(reference_events()[LEFT_SEAT] + 0.01, 3)
    grid = fmu_run.communication_grid(stop, 1e-4)
    csv = tmp_path / "command.csv"
    np.savetxt(csv, np.column_stack([grid, [rise(t) for t in grid]]), delimiter=",",
               header="time,p_command", comments="", fmt="%.17g")
    from_csv = fmu_run.simulate(valve_fmu, csv, stop_time=stop, output_interval=1e-4)
    from_callable = fmu_run.simulate(valve_fmu, rise, stop_time=stop, output_interval=1e-4)
    assert_same_run(from_csv, from_callable, rel=0.0, abs_=0.0)
    assert from_csv.x[-1] > 0.0


# --- communication step sizes (in this process, see the module docstring) ------------------
@pytest.mark.parametrize("stop_time, step", [
    (0.05, 1e-4),      # multiple of h = 5e-6
    (0.05, 3.3e-5),    # not a multiple of h
    (0.05, 0.05),      # one huge step
    (2e-3, 1.7e-7),    # tiny steps, 0.03 h
])
def test_any_step_size_matches_plain_model(valve_fmu, stop_time, step):
    traj = fmu_run.simulate(valve_fmu, HIGH_COMMAND, stop_time=stop_time,
                            output_interval=step)
    reference, _ = plain.run_sampled(REFERENCE, HIGH_COMMAND, 5e5, stop_time, step)
    assert traj.time[-1] == stop_time
    assert_same_run(traj, reference)


def test_step_sizes_agree_with_each_other(valve_fmu):
    results = {}
    for step in (1e-4, 3.3e-5, 0.01, 0.05):
        traj = fmu_run.simulate(valve_fmu, HIGH_COMMAND, stop_time=0.05, output_interval=step)
        results[step] = (traj.x[-1], traj.v[-1], traj.phase[-1])
    x_ref, v_ref, phase_ref = results[1e-4]
    for x, v, phase in results.values():
        assert phase == phase_ref
        assert x == pytest.approx(x_ref, rel=1e-7) and v == pytest.approx(v_ref, rel=1e-6)


def test_fmu_time_is_exactly_the_requested_end_time(valve_fmu):
    with FmuInstance(valve_fmu) as fmu:
        assert fmu.initialize(p_command=HIGH_COMMAND) == "OK"
        t = 0.0
        for step in (1e-4, 1e-13, 3.3e-5, 0.0123, 7e-10):
            assert fmu.do_step(t, step) == "OK"
            t = t + step
            assert state_json(fmu)["model"]["t"] == t
        assert fmu.messages == []


# --- errors (in this process: the adapter's checks, statuses and messages) -----------------
@pytest.mark.parametrize("changes, expected", [
    ({"m": -1.0}, "m = -1.0 kg is outside the allowed range [0.001, 10000] kg"),
    ({"h": math.nan}, "h = nan s is outside the allowed range [1e-09, 0.01] s"),
    ({"A_stem": 0.01}, "A_stem = 0.01 m2 must be smaller than A_piston"),
])
def test_invalid_parameter_is_reported_and_discards(valve_fmu, changes, expected):
    with pytest.raises(FmuRunError) as info:
        fmu_run.simulate(valve_fmu, HIGH_COMMAND, stop_time=0.01, output_interval=1e-3,
                         start_values=changes)
    assert expected in str(info.value)
    assert any(status == "ERROR" and expected in text for status, text in info.value.messages)
    with FmuInstance(valve_fmu) as fmu:  # the statuses and messages, call by call
        assert fmu.initialize(**changes) == "OK"
        for _ in range(2):  # refused, and refused again: no crash, and no step taken
            fmu.messages.clear()
            assert fmu.do_step(0.0, 1e-3) == "DISCARD" and fmu.terminated()
            [(status, text)] = fmu.messages
            assert status == "ERROR" and text.startswith("doStep at t = 0.0 s refused")
            assert expected in text  # the quantity, its value and what it violates
            assert fmu.get("x", "v", "phase") == (0.0, 0.0, SEATED)  # outputs unchanged
        assert fmu.reset() == "OK" and fmu.initialize() == "OK"  # reset: the defaults
        assert fmu.do_step(0.0, 1e-3) == "OK"


def test_nan_input_discards_and_leaves_the_state_unchanged(valve_fmu):
    with FmuInstance(valve_fmu) as fmu:
        fmu.initialize(p_command=HIGH_COMMAND)
        assert fmu.do_step(0.0, 1e-3) == "OK"
        before = state_json(fmu)
        for bad in (math.nan, -1.0, math.inf):
            fmu.messages.clear()
            fmu.set(p_command=bad)
            assert fmu.do_step(1e-3, 1e-3) == "DISCARD"
            assert state_json(fmu)["model"] == before["model"]
            [(status, text)] = fmu.messages
            assert status == "ERROR" and f"p_command = {bad!r} Pa" in text
            assert "[0, 1e+09] Pa" in text
        fmu.set(p_command=HIGH_COMMAND)  # a valid input: the step is repeated
        assert fmu.do_step(1e-3, 1e-3) == "OK"
        x, v = fmu.get("x", "v")
    reference, _ = plain.run_sampled(REFERENCE, HIGH_COMMAND, 5e5, 2e-3, 1e-3)
    assert (x, v) == (reference.x[-1], reference.v[-1])


def test_nan_input_through_simulate_raises(valve_fmu):
    def command(t):
        return math.nan if t > 0.005 else HIGH_COMMAND
    with pytest.raises(FmuRunError, match="stopped at t = 0.006 s") as info:
        fmu_run.simulate(valve_fmu, command, stop_time=0.01, output_interval=1e-3)
    assert "p_command = nan Pa is outside the allowed range" in str(info.value)


def test_misuse_is_reported(valve_fmu):
    with FmuInstance(valve_fmu) as fmu:
        fmu.initialize(p_command=HIGH_COMMAND)
        assert fmu.do_step(0.5, 1e-3) == "DISCARD"  # not the FMU's time
        assert "the FMU is at t = 0.0 s" in fmu.messages[-1][1]
        assert fmu.do_step(0.0, 1e-3) == "OK"
        fmu.set(m=5.0)  # fixed parameter after initialization
        assert fmu.get("m") == REFERENCE.m
        assert "m is a fixed parameter" in fmu.messages[-1][1]
        assert fmu.do_step(1e-3, 1e-3) == "DISCARD"


# --- FMU state (in this process) ------------------------------------------------------------
def _continue(fmu, t, steps, step, command):
    rows = []
    for _ in range(steps):
        fmu.set(p_command=command(t))
        assert fmu.do_step(t, step) == "OK"
        t += step
        rows.append(fmu.get("x", "v", "phase", "opening"))
    return rows


def test_fmu_state_round_trip_reproduces_the_continuation(valve_fmu):
    rise, step = reference_rise(), 1e-4
    events = reference_events(3e-3)
    n1 = int(events[LEFT_SEAT] / step) + 20  # 2 ms into the air phase
    n2 = int(events[OIL_REACHED] / step) + 50 - n1  # on into the oil phase
    with FmuInstance(valve_fmu) as fmu:
        fmu.initialize(d_orifice=3e-3)
        _continue(fmu, 0.0, n1, step, rise)
        t1 = n1 * step
        state = fmu.get_state()
        saved = fmu.serialize(state)
        first = _continue(fmu, t1, n2, step, rise)
        assert {row[2] for row in first} >= {AIR_PHASE, OIL_PHASE}
        assert fmu.set_state(state) == "OK"
        assert _continue(fmu, t1, n2, step, rise) == first
        fmu.free_state(state)
    with FmuInstance(valve_fmu, "second") as other:  # serialized into a fresh instance
        restored = other.deserialize(saved)
        assert other.set_state(restored) == "OK"
        assert other.get("d_orifice") == 3e-3
        assert _continue(other, t1, n2, step, rise) == first
        assert other.messages == []


def test_reset_gives_the_default_state(valve_fmu):
    with FmuInstance(valve_fmu) as fmu:
        fmu.initialize(p_command=HIGH_COMMAND, x_air=0.02)
        first = _continue(fmu, 0.0, 20, 1e-3, lambda t: HIGH_COMMAND)
        assert fmu.reset() == "OK"
        assert fmu.get("x", "v", "phase", "p_command") == (0.0, 0.0, SEATED, REFERENCE.p_ambient)
        assert all(fmu.get(name) == value for name, value in REFERENCE.as_dict().items())
        fmu.initialize(p_command=HIGH_COMMAND, x_air=0.02)
        assert _continue(fmu, 0.0, 20, 1e-3, lambda t: HIGH_COMMAND) == first


def test_x_air_beyond_the_stroke_is_valid_and_means_no_oil(valve_fmu):
    traj = fmu_run.simulate(valve_fmu, HIGH_COMMAND, stop_time=0.05, output_interval=1e-4,
                            start_values={"x_air": 0.04})
    assert OIL_PHASE not in set(traj.phase) and traj.phase[-1] == FULLY_OPEN


# --- the host process ----------------------------------------------------------------------
FRESH = "import sys; sys.path.insert(0, {src!r}); "


def run_fresh(code, timeout=120):
    src = str(Path(fmu_run.__file__).resolve().parents[1])
    return subprocess.run([sys.executable, "-I", "-c", FRESH.format(src=src) + code],
                          capture_output=True, text=True, timeout=timeout)


def test_in_process_runs_use_this_process_valve_model(valve_fmu):
    # what the module docstring says of the in-process tests: the bundled adapter drives
    # the valve_model this process imported from fmu_src/, not the FMU's copy
    import valve_model
    with FmuInstance(valve_fmu) as fmu:
        assert fmu.initialize(p_command=HIGH_COMMAND) == "OK"
        assert fmu.do_step(0.0, 1e-3) == "OK"
        origins = fmu_run.module_origins()
    root = Path(__file__).resolve().parents[1]
    model = Path(origins["valve_model"])
    assert model.resolve() == Path(valve_model.__file__).resolve()
    assert "resources" not in model.parts  # not an FMU's copy
    adapter = Path(origins["poppet_valve"])  # an extraction's resources/ (the first one)
    assert adapter.parent.name == "resources" and not adapter.resolve().is_relative_to(root)


def test_importing_fmu_run_does_not_import_valve_model():
    proc = run_fresh("import valve_tools.fmu_run; print('valve_model' in sys.modules)")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"


def test_repeated_loads_in_one_fresh_process(valve_fmu):
    # fmpy extracts the FMU for every run and deletes the folder afterwards, while the
    # process keeps the first extraction's valve_model cached: this used to crash the host
    code = ("from fmpy import simulate_fmu\n"
            "for _ in range(3):\n"
            f"    r = simulate_fmu({str(valve_fmu)!r}, stop_time=0.02, output_interval=1e-3,\n"
            "                     start_values={'p_command': 3e6})\n"
            "print(float(r['x'][-1]) > 0.0, sys.modules['valve_model'].__file__)")
    proc = run_fresh(code)
    assert proc.returncode == 0, proc.stderr[-2000:]
    ok, origin = proc.stdout.split()
    assert ok == "True" and Path(origin).parent.parent.name == "resources"
