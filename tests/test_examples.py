"""The plant examples run and show what they claim: a tank that empties through the
opening valve, and a duty cycle whose changes (a smaller orifice, more oil) take effect."""

import importlib.util
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_feed_system_example_runs_the_ssp_three_ways(valve_fmu, tmp_path):
    feed = load("feed_system")
    ssp, runs = feed.run(valve_fmu, tmp_path, stop=0.25, step=1e-3)
    assert ssp.is_file() and (tmp_path / "tank.fmu").is_file()
    assert set(runs) == set(feed.ENGINES.values())
    for name in ("libcosim", "ecos"):
        assert feed.cosim.agreement(runs["fmpy"], runs[name])[2] == 0.0
    feed.plot(runs, tmp_path / "feed.png")
    assert (tmp_path / "feed.png").stat().st_size > 10_000
    # the coupling matters: the falling tank pressure lowers the force that holds the
    # poppet shut, so it opens faster than at a constant 5 bar (by 9 ms with the reference
    # calibration; required: more than five communication steps)
    from valve_tools.running.fmu_run import FmuInstance
    with FmuInstance(valve_fmu) as valve:
        assert valve.initialize(p_upstream=5e5) == "OK"
        t = 0.0
        while valve.get("x") < 0.03:
            assert valve.do_step(t, 1e-3) == "OK"
            t += 1e-3
    run = runs["fmpy"]
    coupled = run["time"][np.flatnonzero(run["valve.x"] >= 0.03)[0]]
    assert coupled < t + 1e-3 - 5e-3


def test_the_duty_cycles_changes_take_effect(valve_fmu, tmp_path):
    duty = load("duty_cycle")
    rows, notes = duty.run(valve_fmu)
    durations = [float(n.split(": ")[1].split(" s")[0]) for n in notes
                 if n.startswith("opening")]
    assert len(durations) == 3
    assert durations[1] > 2.5 * durations[0]  # 2 mm: the oil phase is slower
    assert durations[2] > durations[1]        # more oil: a longer oil phase
    assert sum(n.startswith("seated") for n in notes) == 3
    duty.plot(rows, tmp_path / "duty.png")
    assert (tmp_path / "duty.png").stat().st_size > 10_000
