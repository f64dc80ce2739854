"""A gas feed system around the valve FMU: a tank of fixed volume at 5 bar empties through
the opening valve to ambient, co-simulated at a fixed communication step.

    .venv/bin/python examples/feed_system.py --fmu valve.fmu [--volume 2.0] [--output DIR]

The tank is a Python model here (the other side of the coupling); the valve is valve.fmu,
driven call by call through fmpy (``valve_tools.running.fmu_run.FmuInstance``). At each
communication point the master sets the valve's upstream pressure to the tank pressure and
reads the valve's effective flow area back; both are held over the step (a Jacobi
co-simulation). The valve's command pressure is left to the FMU, which applies the
reference history until a host sets it.

The tank (nitrogen, ideal gas, adiabatic: no heat exchange during the fraction of a
second it takes, so p/rho^gamma stays constant) loses the mass flow through the valve's
effective area A_eff = C_d_valve A_flow (the FMU's output) as through a nozzle: choked
while p_ambient / p is below the critical ratio (2 / (gamma + 1))^(gamma / (gamma - 1)) =
0.528, subsonic above it (the isentropic nozzle flow of any gas-dynamics text, e.g. Shapiro,
The Dynamics and Thermodynamics of Compressible Fluid Flow, 1953, chapter 4):

    choked:    mdot = A_eff p sqrt(gamma / (R T)) (2 / (gamma + 1))^((gamma + 1) / (2 (gamma - 1)))
    subsonic:  mdot = A_eff p sqrt(2 gamma / ((gamma - 1) R T) (r^(2/gamma) - r^((gamma+1)/gamma))),
               r = p_ambient / p.

The paper estimates 16.73 kg/s for the fully open valve at 5 bar (its "Experimental
determination"); the script prints ours. Plots: tank pressure, mass flow, displacement and
phase against time (``feed_system.png``), and the rows as CSV.
"""

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from valve_tools.running.fmu_run import FmuInstance  # noqa: E402

GAMMA, R_N2, T0 = 1.4, 296.8, 293.15  # nitrogen: heat capacity ratio, J/(kg K), K
P_TANK, P_AMBIENT = 5e5, 1e5  # Pa absolute


def mass_flow(area, p, temperature, p_out=P_AMBIENT, gamma=GAMMA, gas_constant=R_N2):
    """Mass flow (kg/s) of an ideal gas at (p, T) through an effective area (m2) to p_out."""
    if area <= 0.0 or p <= p_out:
        return 0.0
    ratio = p_out / p
    critical = (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
    if ratio <= critical:  # choked
        return area * p * math.sqrt(gamma / (gas_constant * temperature)) * (
            2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))
    return area * p * math.sqrt(2.0 * gamma / ((gamma - 1.0) * gas_constant * temperature) * (
        ratio ** (2.0 / gamma) - ratio ** ((gamma + 1.0) / gamma)))


class Tank:
    """A gas volume that empties adiabatically: state the mass m (kg) in V (m3)."""

    def __init__(self, volume, pressure=P_TANK, temperature=T0):
        self.volume = volume
        self.mass0 = pressure * volume / (R_N2 * temperature)
        self.p0, self.t0, self.mass = pressure, temperature, self.mass0

    @property
    def pressure(self):  # p / rho^gamma constant
        return self.p0 * (self.mass / self.mass0) ** GAMMA

    @property
    def temperature(self):  # T / rho^(gamma - 1) constant
        return self.t0 * (self.mass / self.mass0) ** (GAMMA - 1.0)

    def advance(self, area, dt, substeps=4):
        """Empty through a held effective area over dt (explicit midpoint substeps)."""
        h = dt / substeps
        for _ in range(substeps):
            half = self.mass - 0.5 * h * mass_flow(area, self.pressure, self.temperature)
            p_half = self.p0 * (half / self.mass0) ** GAMMA
            t_half = self.t0 * (half / self.mass0) ** (GAMMA - 1.0)
            self.mass -= h * mass_flow(area, p_half, t_half)


def run(fmu, volume, stop, step):
    tank, rows = Tank(volume), []
    with FmuInstance(fmu) as valve:
        if valve.initialize(p_upstream=tank.pressure) != "OK":
            raise RuntimeError(f"the FMU refused to start: {valve.messages}")
        t = 0.0
        for k in range(int(round(stop / step))):
            area = valve.get("A_eff")
            rows.append({"time": t, "p_tank": tank.pressure, "T_tank": tank.temperature,
                         "mass_flow": mass_flow(area, tank.pressure, tank.temperature),
                         "x": valve.get("x"), "phase": valve.get("phase"), "A_eff": area,
                         "p_command": valve.get("p_command_applied")})
            tank.advance(area, step)  # the two sides over the same step, inputs held
            if valve.set(p_upstream=tank.pressure) != "OK" or valve.do_step(t, step) != "OK":
                raise RuntimeError(f"the FMU refused a step at t = {t} s: {valve.messages}")
            t = (k + 1) * step
    return rows


def plot(rows, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    time = np.array([r["time"] for r in rows])
    fig = Figure(figsize=(8.0, 8.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1, sharex=True)
    series = (("p_tank", 1e-5, "tank pressure (bar abs)"), ("mass_flow", 1.0, "mass flow (kg/s)"),
              ("x", 1e3, "displacement (mm)"), ("phase", 1.0, "phase"))
    for ax, (name, scale, label) in zip(axes, series):
        ax.plot(time, [r[name] * scale for r in rows], lw=1.2)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_yticks([0, 1, 2, 3], ["seated", "air", "oil", "open"])
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("A 5 bar nitrogen tank emptying through the opening valve (valve.fmu)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--fmu", default=str(ROOT / "valve.fmu"),
                        help="FMU to run (default: valve.fmu in the repository)")
    parser.add_argument("--volume", type=float, default=2.0,
                        help="tank volume, m3 (default %(default)g)")
    parser.add_argument("--stop", type=float, default=1.0,
                        help="stop time, s (default %(default)g)")
    parser.add_argument("--step", type=float, default=1e-4,
                        help="communication step, s (default %(default)g)")
    parser.add_argument("--output", type=Path, default=Path("feed-system-out"),
                        help="folder for the CSV and the plot (default %(default)s)")
    args = parser.parse_args(argv)
    rows = run(args.fmu, args.volume, args.stop, args.step)
    args.output.mkdir(parents=True, exist_ok=True)
    with open(args.output / "feed_system.csv", "w", newline="", encoding="utf-8") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, args.output / "feed_system.png")
    peak = max(rows, key=lambda r: r["mass_flow"])
    crack = next(r for r in rows if r["x"] > 0.0)
    print(f"tank {args.volume:g} m3 at 5 bar: the valve cracks at t = {crack['time']:.4f} s, "
          f"peak mass flow {peak['mass_flow']:.2f} kg/s at t = {peak['time']:.3f} s "
          f"(tank {peak['p_tank'] / 1e5:.2f} bar; the paper estimates 16.73 kg/s for the open "
          f"valve at 5 bar), tank at {rows[-1]['p_tank'] / 1e5:.2f} bar after "
          f"{rows[-1]['time'] + args.step:.2f} s")
    print(f"wrote {args.output / 'feed_system.csv'} and {args.output / 'feed_system.png'}")


if __name__ == "__main__":
    main()
