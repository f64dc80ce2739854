"""Identify what the paper leaves out, against the paper's own simulated figures.

The paper does not give the poppet-assembly mass, the piston and stem areas, the spring
pre-compression or the command-pressure history (its Fig. 6). This module recovers them
by weighted least squares (``scipy.optimize.least_squares``) from Tables 1, 2 and 4, and
writes what it finds where the rest of the project reads it:

- ``fmu_src/valve_model/reference_calibration.json``: the identified values, which become
  the model's (and the FMU's) defaults, and the reference command-pressure curve;
- ``examples/reference_command_pressure.csv``: that curve sampled for ``fmpy simulate``.

Unknowns (bounds for a 170 mm bore valve, see ``UNKNOWNS``): mass m, stem diameter, and
the command-pressure rise (supply pressure, time constant). The spring pre-compression
x_c is not free: it follows from holding the crack condition F(t) = 0 of Eq. (12) at
18.32 bar gauge exactly. A_poppet is the seat area (175 mm) and A_piston1 = A_piston -
A_stem. The piston diameter is chosen, not fitted (``D_PISTON``): the figures only see
A_piston (p_supply - p_crack) and A_piston - A_stem.

Run ``valve-calibrate`` (about 8 minutes on one core; deterministic: fixed start
points, no randomness).
"""

import argparse
import csv
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from valve_model import (FULL_STROKE, LEFT_SEAT, OIL_REACHED, FirstOrderRise,
                         STANDARD_UPSTREAM_PRESSURE, ValveModel, ValveParameters)
from valve_model.parameters import (CALIBRATION_FILE, load_calibration,
                                    spring_precompression_for_crack)

from .fmu_run import REFERENCE_CSV
from .reference import ALL_FIGURES, CASES

REPO = Path(__file__).resolve().parents[2]
EXAMPLE_CSV = REFERENCE_CSV
RESULTS_MD = REPO / "docs" / "calibration-results.md"


@dataclass(frozen=True)
class Unknown:
    name: str
    unit: str
    lower: float
    upper: float
    start: float
    meaning: str


UNKNOWNS = (
    Unknown("m", "kg", 2.0, 40.0, 6.0, "mass of the poppet assembly"),
    Unknown("D_stem", "m", 0.010, 0.080, 0.045, "stem diameter (A_stem = pi/4 D^2)"),
    Unknown("p_supply", "Pa", 20e5, 100e5, 45e5, "command supply pressure, absolute"),
    Unknown("tau", "s", 0.005, 2.0, 0.2, "time constant of the command-pressure rise"),
)

#: Further start points (fixed, so that a rerun takes the same path); the best fit wins.
EXTRA_STARTS = (
    (15.0, 0.030, 30e5, 0.05),
    (3.0, 0.060, 80e5, 0.8),
)

#: Not identifiable from the published figures, so chosen (docs/calibration.md). Along
#: the family A_piston (p_supply - p_crack) = const, A_piston - A_stem = const every
#: figure of Tables 1, 2 and 4 is the same; 90 mm lies inside the family found by free
#: fits (88-94 mm) and gives a plausible spring pre-compression (about 26 mm).
D_PISTON = 0.090  # m

#: Targets and their weights on the relative error. Table 1's durations are the figures
#: CI holds the FMU to, so they weigh most; the others weigh equally, which splits the
#: unavoidable conflict between Table 2's 1.31 m/s and Table 4's 0.024 s. The 2 mm
#: phase-two rate gets no weight: as a mean rate, 0.02 m/s over 15 mm takes 0.75 s, longer
#: than the whole published 2 mm opening (0.5776 s), so no model can match both; it is
#: reported, not fitted.
WEIGHTS = {
    "duration_4mm": 30.0,
    "duration_2mm": 30.0,
    "rate_end_phase1_4mm": 1.0,
    "rate_phase2_4mm": 1.0,
    "rate_phase2_2mm": 0.0,
    "duration_no_oil": 1.0,
    "duration_full_oil": 1.0,
}

MAX_OPENING_TIME = 3.0  # s after the crack instant; a case still closed by then fails
X_C_MAX = 0.2  # m: larger pre-compressions are not plausible for this spring


def parameters_from(theta, base=None, h=None):
    """Model parameters for a vector of unknowns (x_c from the crack condition)."""
    values = dict(zip((u.name for u in UNKNOWNS), theta))
    base = ValveParameters.reference() if base is None else base
    a_piston = math.pi / 4.0 * D_PISTON ** 2
    x_c = spring_precompression_for_crack(values["m"], base.k, base.f, a_piston, base.A_poppet,
                                          base.g)
    if not 0.0 <= x_c <= X_C_MAX:
        raise ValueError(f"x_c = {x_c!r} m outside [0, {X_C_MAX}] m")
    return base.with_changes(m=values["m"], D_piston=D_PISTON, D_stem=values["D_stem"],
                             x_c=x_c, h=base.h if h is None else h)


def command_from(theta, p_initial=1.0e5):
    values = dict(zip((u.name for u in UNKNOWNS), theta))
    return FirstOrderRise(p_supply=values["p_supply"], tau=values["tau"], p_initial=p_initial)


def opening_figures(params, command, p_upstream=STANDARD_UPSTREAM_PRESSURE):
    """Exact figures of one opening from the model's events.

    The definitions are those of ``metrics.measure_opening``, read from the exact event
    instants instead of a sampled trajectory (smooth in the unknowns, which the optimizer
    needs); tests/test_table1.py checks that the two agree to one communication step.
    """
    model = ValveModel(params)
    t_limit = command.time_at(0.999 * command.p_supply) + MAX_OPENING_TIME
    while model.x_max < params.x_stroke and model.t < t_limit:
        model.advance(model.t + 0.01, command, p_upstream)
    t_open, t_full = model.event_time(LEFT_SEAT), model.event_time(FULL_STROKE)
    t_switch = model.event_time(OIL_REACHED)
    out = {"t_open": t_open, "t_switch": t_switch, "t_full": t_full,
           "crack_pressure": None if t_open is None else command(t_open) - params.p_ambient,
           "duration": None if t_full is None or t_open is None else t_full - t_open,
           # as metrics.measure_opening: arrival at x_air, or at x_stroke with no oil;
           # no air phase (x_air = 0), no figure
           "rate_end_phase1": (None if params.x_air <= 0.0 else model.event_velocity(
               OIL_REACHED if t_switch is not None else FULL_STROKE)),
           "rate_phase2": None}
    if t_switch is not None and t_full is not None:
        out["rate_phase2"] = (params.x_stroke - params.x_air) / (t_full - t_switch)
    return out


def case_figures(params, command):
    """Figures of the published cases, keyed like reference.ALL_FIGURES."""
    per_case = {name: opening_figures(params.with_changes(**changes), command)
                for name, changes in CASES.items()}
    return {
        "crack_pressure_4mm": per_case["4mm"]["crack_pressure"],
        "crack_pressure_2mm": per_case["2mm"]["crack_pressure"],
        "duration_4mm": per_case["4mm"]["duration"],
        "duration_2mm": per_case["2mm"]["duration"],
        "rate_end_phase1_4mm": per_case["4mm"]["rate_end_phase1"],
        "rate_end_phase1_2mm": per_case["2mm"]["rate_end_phase1"],
        "rate_phase2_4mm": per_case["4mm"]["rate_phase2"],
        "rate_phase2_2mm": per_case["2mm"]["rate_phase2"],
        "duration_no_oil": per_case["no_oil"]["duration"],
        "duration_full_oil": per_case["full_oil"]["duration"],
    }, per_case


def residuals(theta, h):
    """Weighted relative errors against the paper's simulated values."""
    try:
        figures, _ = case_figures(parameters_from(theta, h=h), command_from(theta))
    except ValueError:
        return np.full(len(WEIGHTS), 10.0)
    res = []
    for key, weight in WEIGHTS.items():
        ours, paper = figures[key], ALL_FIGURES[key].simulation
        res.append(10.0 if ours is None else weight * (ours - paper) / paper)
    return np.array(res)


def identify(h, verbose=True):
    """Fit the unknowns from each start point; returns the best result and the call count."""
    lower = np.array([u.lower for u in UNKNOWNS])
    upper = np.array([u.upper for u in UNKNOWNS])
    calls = [0]

    def fun(theta):
        calls[0] += 1
        r = residuals(theta, h)
        if verbose:
            print(f"  eval {calls[0]:4d}  cost {0.5 * float(r @ r):.6g}  "
                  + " ".join(f"{v:.6g}" for v in theta), file=sys.stderr, flush=True)
        return r

    best = None
    for start in [tuple(u.start for u in UNKNOWNS)] + list(EXTRA_STARTS):
        start = np.array(start, dtype=float)
        result = least_squares(fun, start, bounds=(lower, upper), x_scale=start,
                               diff_step=1e-4, xtol=1e-10, ftol=1e-10, gtol=1e-10,
                               max_nfev=400)
        if verbose:
            print(f"start {start.tolist()} -> cost {result.cost:.8g} at {result.x.tolist()}",
                  file=sys.stderr, flush=True)
        if best is None or result.cost < best.cost:
            best = result
    return best, calls[0]


def write_results(theta, h, result, evaluations):
    params = parameters_from(theta, h=h)
    command = command_from(theta)
    figures, _ = case_figures(params, command)
    calibration = {
        "about": "Identified by valve-calibrate (src/valve_tools/calibrate.py); see docs/calibration.md",
        "identified": {"m": params.m, "A_piston": params.A_piston, "A_stem": params.A_stem,
                       "A_piston1": params.A_piston1, "x_c": params.x_c},
        "unknowns": {u.name: float(v) for u, v in zip(UNKNOWNS, theta)},
        "bounds": {u.name: [u.lower, u.upper] for u in UNKNOWNS},
        "chosen": {"D_piston": D_PISTON},
        "command_pressure": {"model": "first_order_rise", "p_supply": command.p_supply,
                             "tau": command.tau, "p_initial": command.p_initial,
                             "t_start": command.t_start},
        "internal_step": h,
        "weights": WEIGHTS,
        "figures": figures,
        "solver": {"method": "scipy.optimize.least_squares (trf)", "status": int(result.status),
                   "message": result.message, "evaluations": evaluations,
                   "cost": float(result.cost)},
    }
    Path(CALIBRATION_FILE).write_text(json.dumps(calibration, indent=2) + "\n", encoding="utf-8")
    write_command_csv(command, EXAMPLE_CSV)
    write_results_markdown(calibration, RESULTS_MD)
    return calibration


def write_results_markdown(cal, path):
    """The identified values and every target against the paper (docs/calibration-results.md)."""
    lines = ["# Calibration results", "",
             "Written by `valve-calibrate` from `fmu_src/valve_model/reference_calibration.json`;",
             "method and reasoning in [calibration.md](calibration.md). Figures here come from",
             "the plain model's exact event instants with the continuous command-pressure curve",
             f"and the internal step h = {cal['internal_step']:g} s.", "",
             "## Unknowns", "", "| unknown | meaning | bounds | identified |", "|---|---|---|---|"]
    units = {"Pa": (1e-5, "bar"), "m": (1e3, "mm"), "kg": (1.0, "kg"), "s": (1.0, "s")}
    for u in UNKNOWNS:
        scale, unit = units[u.unit]
        lines.append(f"| {u.name} | {u.meaning} | {u.lower * scale:g} to {u.upper * scale:g} "
                     f"{unit} | {cal['unknowns'][u.name] * scale:.5g} {unit} |")
    ident = cal["identified"]
    lines += ["", "## Model quantities that follow", "", "| quantity | value | how |", "|---|---|---|",
              f"| D_piston | {cal['chosen']['D_piston'] * 1e3:g} mm | chosen (not identifiable) |",
              f"| A_piston | {ident['A_piston'] * 1e6:.1f} mm2 | pi/4 D_piston^2 |",
              f"| A_stem | {ident['A_stem'] * 1e6:.1f} mm2 | pi/4 D_stem^2 |",
              f"| A_piston1 | {ident['A_piston1'] * 1e6:.1f} mm2 | A_piston - A_stem |",
              f"| x_c | {ident['x_c'] * 1e3:.3f} mm | crack at 18.32 bar gauge, Eq. (12) |",
              f"| m | {ident['m']:.4g} kg | identified |",
              "", "## Targets", "",
              "| figure | weight | paper (simulation) | ours | difference | relative |",
              "|---|---|---|---|---|---|"]
    for key, ref in ALL_FIGURES.items():
        ours = cal["figures"][key]
        scale, unit = {"Pa": (1e-5, "bar"), "s": (1.0, "s"), "m/s": (1.0, "m/s")}[ref.unit]
        weight = cal["weights"].get(key, "held exactly" if key.startswith("crack") else "same as 4 mm")
        diff = ours - ref.simulation
        lines.append(f"| {ref.table}: {ref.label} | {weight} | {ref.simulation * scale:.4g} {unit} | "
                     f"{ours * scale:.5g} {unit} | {diff * scale:+.3g} {unit} | "
                     f"{100 * diff / ref.simulation:+.2f} % |")
    solver = cal["solver"]
    lines += ["", f"Solver: {solver['method']}, {solver['evaluations']} model evaluations, "
              f"final cost {solver['cost']:.6g}; {solver['message']}", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines), encoding="utf-8")


def write_command_csv(command, path, stop_time=1.0, step=1e-3):
    """Sample the command-pressure curve for fmpy's --input-file (Pa absolute)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(["time", "p_command"])
        for t in np.round(np.arange(0.0, stop_time + step / 2, step), 9):
            writer.writerow([f"{t:.6f}", f"{command(float(t)):.3f}"])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--h", type=float, default=1e-5, help="internal RK4 step, s")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--markdown-only", action="store_true",
                        help="only rewrite docs/calibration-results.md from the stored JSON")
    args = parser.parse_args(argv)
    if args.markdown_only:
        write_results_markdown(load_calibration(), RESULTS_MD)
        return
    started = time.perf_counter()
    result, evaluations = identify(args.h, verbose=not args.quiet)
    print(f"identified in {time.perf_counter() - started:.0f} s", file=sys.stderr)
    cal = write_results(result.x, args.h, result, evaluations)
    print(json.dumps({k: cal[k] for k in ("unknowns", "identified", "command_pressure",
                                          "figures", "solver")}, indent=2))


if __name__ == "__main__":
    main()
