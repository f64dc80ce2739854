"""Reproduce the paper's Table 1 (and Table 2) through the built FMU.

``valve-table1`` runs ``valve.fmu`` through fmpy, in a fresh process so that the FMU uses
the model bundled in its ``resources/``, for the 4 mm and 2 mm orifices under the
reference command-pressure history (``examples/reference_command_pressure.csv``), measures
each opening (definitions in ``valve_tools.figures.metrics``) and prints the figures beside the
paper's simulation and experiment.

``run_cases`` runs every published case (Table 4's too) the same way for the report, with
the report's ``Settings`` (``FULL``, or ``QUICK`` for the tests).
"""

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from valve_tools.running.fmu_run import REFERENCE_CSV, simulate
from valve_tools.figures.metrics import RATE_DELAY, measure_opening
from valve_tools.figures.reference import ALL_FIGURES, CASES

REPO = Path(__file__).resolve().parents[3]
DEFAULT_CSV = REFERENCE_CSV
ORIFICES = {"4mm": 4e-3, "2mm": 2e-3}
#: Communication step of the reference runs: the poppet leaves the seat at a communication
#: point, so the crack instant and pressure are resolved to one step (dp/dt * 1e-5 s is
#: about 0.001 bar here).
REFERENCE_INTERVAL = 1e-5
REFERENCE_STOP_TIME = 1.0
#: Acceptance criteria for Table 1 through the FMU (CI and the tests hold it to these):
#: opening durations within 0.5 % of the paper's simulated values, crack pressure within
#: 0.01 bar of 18.32 bar gauge.
DURATION_REL_TOLERANCE = 5e-3
CRACK_ABS_TOLERANCE = 0.01e5  # Pa


def run_reference_cases(fmu_path, command_csv=DEFAULT_CSV, output_interval=REFERENCE_INTERVAL,
                        stop_time=REFERENCE_STOP_TIME):
    """Measured figures keyed like ``reference.ALL_FIGURES`` (SI units), and the runs."""
    figures, runs = {}, {}
    for case, diameter in ORIFICES.items():
        traj = simulate(fmu_path, str(command_csv), stop_time=stop_time,
                        output_interval=output_interval, start_values={"d_orifice": diameter},
                        fresh_process=True)
        runs[case] = traj
        fig = measure_opening(traj)
        figures[f"crack_pressure_{case}"] = fig.crack_pressure
        figures[f"duration_{case}"] = fig.duration
        figures[f"rate_end_phase1_{case}"] = fig.rate_end_phase1
        figures[f"rate_phase2_{case}"] = fig.rate_phase2_after_switch  # Table 2's reading
        figures[f"rate_phase2_mean_{case}"] = fig.rate_phase2
    return figures, runs


@dataclass(frozen=True)
class Settings:
    """How finely the report runs the FMU."""

    mode: str
    reference_step: float  # communication step of the published cases, s
    stop_time: float  # of the published cases, s
    study_comm_step: float  # communication step of the step study, s (the largest h)
    study_max_n: int  # the finest h is study_comm_step / study_max_n
    comm_steps: tuple  # communication steps of the input-hold check (4 mm, default h), s

    @property
    def study_divisions(self):
        """n with h = study_comm_step / n: about 2^(k/2), integers so that h divides the step."""
        out, k = [], 0
        while True:
            n = int(round(2.0 ** (k / 2.0)))
            if n > self.study_max_n:
                return out
            if not out or n != out[-1]:
                out.append(n)
            k += 1

    @property
    def study_steps(self):
        """The internal steps h (s) of the step study, decreasing."""
        return [self.study_comm_step / n for n in self.study_divisions]


FULL = Settings("full", REFERENCE_INTERVAL, REFERENCE_STOP_TIME, 1e-3, 8192,
                (1e-3, 1e-4, 1e-5))
QUICK = Settings("quick", 1e-4, REFERENCE_STOP_TIME, 1e-3, 1024, (1e-3, 1e-4))


def _log(message):
    print(message, file=sys.stderr, flush=True)


def run_cases(fmu, command_csv, settings, log=_log):
    """Figures keyed like ``reference.ALL_FIGURES`` (SI), the runs and their ``OpeningFigures``.

    Tables 1 and 2 come from ``run_reference_cases``; the cases it does not run (Table 4's)
    are run here the same way (fresh process, same CSV and steps).
    """
    started = time.perf_counter()
    figures, runs = run_reference_cases(fmu, command_csv, output_interval=settings.reference_step,
                                        stop_time=settings.stop_time)
    log(f"  reference cases {sorted(runs)}: {time.perf_counter() - started:.1f} s")
    for case, changes in CASES.items():
        if case not in runs:
            started = time.perf_counter()
            runs[case] = simulate(fmu, str(command_csv), stop_time=settings.stop_time,
                                  output_interval=settings.reference_step,
                                  start_values=dict(changes), fresh_process=True)
            log(f"  case {case}: {time.perf_counter() - started:.1f} s")
    per_case = {case: measure_opening(runs[case]) for case in CASES}
    figures = dict(figures)
    figures.setdefault("duration_no_oil", per_case["no_oil"].duration)
    figures.setdefault("duration_full_oil", per_case["full_oil"].duration)
    return figures, runs, per_case


def acceptance_failures(figures):
    """Table 1 figures outside the acceptance criteria, as sentences (empty: all met)."""
    failures = []
    for case in ORIFICES:
        key = f"duration_{case}"
        ours, paper = figures.get(key), ALL_FIGURES[key].simulation
        if ours is None or not abs(ours - paper) <= DURATION_REL_TOLERANCE * paper:
            failures.append(f"{key} = {ours!r} s is not within {DURATION_REL_TOLERANCE:.1%} of "
                            f"the paper's {paper} s")
        key = f"crack_pressure_{case}"
        ours, paper = figures.get(key), ALL_FIGURES[key].simulation
        if ours is None or not abs(ours - paper) <= CRACK_ABS_TOLERANCE:
            failures.append(f"{key} = {ours!r} Pa is not within {CRACK_ABS_TOLERANCE:g} Pa of "
                            f"the paper's {paper:g} Pa")
    return failures


def _fmt(value, scale, digits):
    return "-" if value is None else f"{value * scale:.{digits}f}"


def comparison_rows(figures, keys):
    """(label, paper experiment, paper simulation, ours, difference, relative) rows."""
    rows = []
    for key in keys:
        ref = ALL_FIGURES[key]
        ours = figures.get(key)
        scale, digits, unit = {"Pa": (1e-5, 3, "bar"), "s": (1.0, 4, "s"),
                               "m/s": (1.0, 3, "m/s")}[ref.unit]
        diff = None if ours is None else ours - ref.simulation
        rel = None if diff is None else 100.0 * diff / ref.simulation
        rows.append((f"{ref.label} ({unit})", _fmt(ref.experiment, scale, digits),
                     _fmt(ref.simulation, scale, digits), _fmt(ours, scale, digits + 1),
                     _fmt(diff, scale, digits + 1), "-" if rel is None else f"{rel:+.2f} %"))
    return rows


def format_table(title, rows):
    header = ("figure", "paper exp.", "paper sim.", "this FMU", "diff.", "rel. diff.")
    widths = [max(len(str(r[i])) for r in rows + [header]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).rjust(w) if i else str(c).ljust(w)  # noqa: E731
                               for i, (c, w) in enumerate(zip(r, widths)))
    return "\n".join([title, line(header), line(["-" * w for w in widths])]
                     + [line(r) for r in rows])


TABLE_1_KEYS = ("crack_pressure_4mm", "crack_pressure_2mm", "duration_4mm", "duration_2mm")
TABLE_2_KEYS = ("rate_end_phase1_4mm", "rate_end_phase1_2mm", "rate_phase2_4mm",
                "rate_phase2_2mm")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fmu", default="valve.fmu", help="FMU to run (default ./valve.fmu)")
    parser.add_argument("--input", default=str(DEFAULT_CSV),
                        help="command-pressure CSV (columns time,p_command; Pa absolute)")
    parser.add_argument("--output-interval", type=float, default=REFERENCE_INTERVAL,
                        help="communication step, s (default %(default)g)")
    args = parser.parse_args(argv)
    if not Path(args.fmu).is_file():
        parser.error(f"{args.fmu} does not exist: build it first with `python build_fmu.py`")
    figures, runs = run_reference_cases(args.fmu, args.input, args.output_interval)
    origins = runs["4mm"].extra.get("modules", {})
    print(f"FMU: {Path(args.fmu).resolve()}  (model loaded from "
          f"{origins.get('valve_model', 'unknown')})")
    print(f"command pressure: {args.input}; communication step {args.output_interval:g} s\n")
    print(format_table("Table 1: crack pressure (gauge) and opening duration",
                       comparison_rows(figures, TABLE_1_KEYS)))
    print()
    print(format_table(f"Table 2: opening rates (phase 2: the velocity {RATE_DELAY * 1e3:g} ms "
                       f"after the switch, as the calibration reads it)",
                       comparison_rows(figures, TABLE_2_KEYS)))
    means = ", ".join(f"{_fmt(figures[f'rate_phase2_mean_{c}'], 1.0, 4)} m/s ({c})"
                      for c in ORIFICES)
    print(f"mean phase-2 rates, x_air -> x_stroke: {means} (docs/calibration.md: why Table 2's "
          f"are not means)")
    failures = acceptance_failures(figures)
    print()
    if failures:
        print("Table 1 NOT reproduced:\n  " + "\n  ".join(failures))
        return 1
    print(f"Table 1 reproduced: durations within {DURATION_REL_TOLERANCE:.1%} of the paper's "
          f"simulation, crack pressure within {CRACK_ABS_TOLERANCE * 1e-5:g} bar.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
