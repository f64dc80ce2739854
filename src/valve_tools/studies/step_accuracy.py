"""The accuracy study behind the default internal RK4 step ``h`` (``valve-step-study``).

For each published case (``reference.CASES``: 4 mm, 2 mm, no oil, fully filled) and each
step of ``STEPS``, the plain model runs as the FMU does (inputs held over communication
steps of 10 ms, coarser than any h studied, so that h decides; the reference
command-pressure CSV; ``plain.run_sampled``) and every figure of Tables 1, 2 and 4 is
measured (``metrics.measure_opening``) and compared with the run at the paper's
h = 5e-6 s at the same communication step. The default is the largest step within
``MARGIN`` of the criterion (0.05 %) whose next larger step still meets the criterion
(``chosen_step``), so that other parameter sets keep room; the model's oil-phase cap
(``valve_model.motion.STIFFNESS_LIMIT``) keeps every step stable.

``valve-step-study`` prints the table and writes ``docs/internal-step.md``.
"""

import argparse
import sys
import time
from pathlib import Path

from valve_tools.figures.reference import ALL_FIGURES, CASES

REPO = Path(__file__).resolve().parents[3]
DOC = REPO / "docs" / "internal-step.md"
PAPER_STEP = 5e-6
STEPS = (1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)
CRITERION = 5e-4   # the issue's: every figure within 0.05 % of h = 5e-6 s
MARGIN = 0.2       # the default's worst difference is at most MARGIN * CRITERION
COMM_STEP, STOP_TIME = 1e-2, 1.0  # a coarse communication step: h decides within it

#: Which figure of which case: the keys of ``reference.ALL_FIGURES``.
FIGURE_CASES = {
    "crack_pressure_4mm": ("4mm", "crack_pressure"), "crack_pressure_2mm": ("2mm", "crack_pressure"),
    "duration_4mm": ("4mm", "duration"), "duration_2mm": ("2mm", "duration"),
    "rate_end_phase1_4mm": ("4mm", "rate_end_phase1"),
    "rate_end_phase1_2mm": ("2mm", "rate_end_phase1"),
    "rate_phase2_4mm": ("4mm", "rate_phase2"), "rate_phase2_2mm": ("2mm", "rate_phase2"),
    "duration_no_oil": ("no_oil", "duration"), "duration_full_oil": ("full_oil", "duration"),
}


def figures_at(h, command_csv=None):
    """Every published figure (keys of ``ALL_FIGURES``) with internal step ``h``, and the
    run time (s)."""
    from valve_model import ValveParameters

    from valve_tools.running import plain
    from valve_tools.running.fmu_run import REFERENCE_CSV, communication_grid, held_values, input_table
    from valve_tools.figures.metrics import measure_opening

    table = input_table(str(command_csv or REFERENCE_CSV), 5e5, STOP_TIME, COMM_STEP)
    grid = communication_grid(STOP_TIME, COMM_STEP)
    held = dict(zip(grid.tolist(), held_values(table, "p_command", grid).tolist()))
    base = ValveParameters.reference().with_changes(h=h)
    started, per_case = time.perf_counter(), {}
    for case, changes in CASES.items():
        traj, _ = plain.run_sampled(base.with_changes(**changes), held.__getitem__, 5e5,
                                    STOP_TIME, COMM_STEP)
        per_case[case] = measure_opening(traj).as_dict()
    figures = {key: per_case[case][name] for key, (case, name) in FIGURE_CASES.items()}
    return figures, time.perf_counter() - started


def study(steps=STEPS, log=print):
    """Rows (h, worst relative difference, its figure, run time) against h = 5e-6 s."""
    reference, ref_time = figures_at(PAPER_STEP)
    log(f"h = {PAPER_STEP:g} s: {ref_time:.1f} s")
    rows = []
    for h in steps:
        figures, elapsed = figures_at(h)
        rel = {k: abs(figures[k] - reference[k]) / abs(reference[k]) for k in reference}
        worst = max(rel, key=rel.get)
        rows.append({"h": h, "worst": rel[worst], "figure": worst, "time": elapsed,
                     "relative": rel})
        log(f"h = {h:g} s: worst {rel[worst]:.2e} ({worst}), {elapsed:.1f} s")
    return {"reference_time": ref_time, "rows": rows}


def chosen_step(result):
    """The largest step within ``MARGIN`` of the criterion, with one step of headroom: it and
    every smaller step are within the margin, and the next larger step of the grid still
    meets the criterion itself."""
    rows = sorted(result["rows"], key=lambda r: r["h"])
    best = None
    for i, row in enumerate(rows):
        if row["worst"] > MARGIN * CRITERION:
            break
        if i + 1 == len(rows) or rows[i + 1]["worst"] <= CRITERION:
            best = row["h"]
    return best


def first_failing(result):
    """The smallest step of the grid that misses the criterion, or "none" (text)."""
    failing = [r["h"] for r in result["rows"] if r["worst"] > CRITERION]
    return f"{min(failing):g} s" if failing else "none of the grid's steps"


def markdown(result):
    from valve_model import DEFAULT_INTERNAL_STEP
    from valve_model.motion import STIFFNESS_LIMIT
    chosen = chosen_step(result)
    lines = [
        "# The internal RK4 step", "",
        "Written by `valve-step-study` (`src/valve_tools/studies/step_accuracy.py`). Every figure of "
        "the paper's Tables 1, 2 and 4 (crack pressures, opening durations, opening rates; "
        "the four published cases) is measured on the plain model run as the FMU runs "
        f"(inputs held over {COMM_STEP:g} s communication steps, coarser than the steps "
        "studied, so that h decides; the reference "
        "command-pressure history) at each internal step h, and compared with the run at the "
        f"paper's h = {PAPER_STEP:g} s. The oil phase's step cap (|h da/dv| <= "
        f"{STIFFNESS_LIMIT:g}, `valve_model.motion.STIFFNESS_LIMIT`) is active in every run.",
        "", "| h (s) | worst relative difference | figure | run time (s) |", "|---|---|---|---|",
        f"| {PAPER_STEP:g} (paper) | - | - | {result['reference_time']:.2f} |"]
    for row in result["rows"]:
        lines.append(f"| {row['h']:g} | {row['worst']:.2e} | {ALL_FIGURES[row['figure']].label}"
                     f" | {row['time']:.2f} |")
    lines += ["", f"Criterion: every figure within {CRITERION:.2%} of h = {PAPER_STEP:g} s. "
              f"Chosen: the largest step within {MARGIN:g} of the criterion "
              f"({MARGIN * CRITERION:.0e}) whose next larger step still meets the criterion "
              f"(room for other parameter sets): h = {chosen:g} s. The model's default is "
              f"`DEFAULT_INTERNAL_STEP` = {DEFAULT_INTERNAL_STEP:g} s. Above about 2e-4 s the "
              f"difference no longer depends on h: the oil phase steps at the cap, and the "
              f"cap's own error ({STIFFNESS_LIMIT:g} against the paper's tiny steps) is what "
              f"is left; the first step that misses the criterion, h = "
              f"{first_failing(result)}, no longer resolves the air phase.", "",
              "The run time stops falling long before the accuracy does: below the cap the "
              "oil phase is stiff (its relaxation time m / (2 c v) is about 1e-5 s with the "
              "2 mm orifice), and explicit RK4 cannot step much beyond it. See "
              "`benchmarks/speed.py` for what that costs through the FMU.", ""]
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="valve-step-study", description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    result = study(log=lambda message: print(message, file=sys.stderr, flush=True))
    text = markdown(result)
    print(text)
    if not args.no_write:
        DOC.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
