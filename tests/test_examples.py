"""The plant examples run and show what they claim: a tank that empties through the
opening valve, and a duty cycle whose changes (a smaller orifice, more oil) take effect."""

import importlib.util
import math
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_nozzle_flow_is_choked_below_the_critical_ratio():
    feed = load("feed_system")
    gamma, r, t = feed.GAMMA, feed.R_N2, feed.T0
    choked = 1e-2 * 5e5 * math.sqrt(gamma / (r * t)) * (2 / (gamma + 1)) ** 3.0  # gamma = 1.4
    assert feed.mass_flow(1e-2, 5e5, t) == pytest.approx(choked, rel=1e-12)
    critical = 1e5 / ((2 / (gamma + 1)) ** (gamma / (gamma - 1)))  # p where the ratio is 0.528
    assert feed.mass_flow(1e-2, critical, t) == pytest.approx(
        feed.mass_flow(1e-2, critical * (1 + 1e-9), t), rel=1e-6)  # continuous there
    assert feed.mass_flow(1e-2, 1e5, t) == 0.0 and feed.mass_flow(0.0, 5e5, t) == 0.0


def test_the_tank_empties_through_the_valve_and_keeps_its_mass(valve_fmu):
    feed = load("feed_system")
    rows = feed.run(valve_fmu, volume=2.0, stop=0.5, step=1e-3)
    pressure = [r["p_tank"] for r in rows]
    crack = next(i for i, r in enumerate(rows) if r["x"] > 0.0)
    assert pressure[0] == 5e5 and all(p == 5e5 for p in pressure[:crack + 1])
    assert all(b <= a for a, b in zip(pressure[crack:], pressure[crack + 1:]))
    assert pressure[-1] < 3.5e5 and max(r["mass_flow"] for r in rows) > 5.0
    # the mass that left (explicit midpoint in the tank) against the flow the rows show
    tank = feed.Tank(2.0)
    left = tank.mass0 - (pressure[-1] / 5e5) ** (1 / feed.GAMMA) * tank.mass0
    shown = sum(r["mass_flow"] for r in rows[:-1]) * 1e-3
    assert left == pytest.approx(shown, rel=0.02)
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
    coupled = next(r["time"] for r in rows if r["x"] >= 0.03)
    assert rows[-1]["phase"] == 3 and coupled < t - 5e-3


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
