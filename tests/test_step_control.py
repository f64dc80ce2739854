"""The step control's accuracy study (``valve_tools.studies.step_control``, its document
``docs/step-control.md`` from ``valve_tools.reporting.step_control``): the default tolerance is its choice, its document shows its
figures, it can tell tolerances apart, and every case of its matrix meets the criteria at
the default tolerance, reproducing the stored figures (one regression test per case; the
whole matrix again, every communication step and h: ``pytest -m slow``). The issue's own
runs through the FMU with fmpy's command line are here too."""

import csv
import math
import subprocess
import sys

import pytest

from valve_model import DEFAULT_TOLERANCE, TOLERANCE_RANGE
from valve_tools.reporting import step_control as doc
from valve_tools.studies import step_control as sc


@pytest.fixture(scope="module")
def stored():
    return sc.stored()


def _same(row, expected):
    """A compared run equals the stored one: counts and names exactly, figures to 1e-9."""
    assert set(row) == set(expected)
    for key, value in row.items():
        if isinstance(value, float) and math.isfinite(value):
            assert value == pytest.approx(expected[key], rel=1e-9, abs=1e-300), key
        elif isinstance(value, dict):
            assert value == pytest.approx(expected[key], rel=1e-9, abs=1e-300), key
        elif isinstance(value, list):
            assert value == pytest.approx(expected[key], rel=1e-9, abs=1e-300), key
        else:
            assert value == expected[key], key


def test_the_default_tolerance_is_the_studys_choice(stored):
    assert sc.chosen_tolerance(stored) == DEFAULT_TOLERANCE
    assert stored["tolerances"] == [repr(t) for t in sc.TOLERANCES]
    assert float(stored["tolerances"][0]) == TOLERANCE_RANGE[1]  # from the loosest on
    assert stored["configs"] == [c.key for c in sc.configurations()]  # the whole matrix
    assert stored["criteria"] == sc.CRITERIA and stored["reference"] == sc.REFERENCE
    for tolerance in stored["tolerances"]:
        assert set(stored["rows"][tolerance]) == set(stored["configs"])


def test_the_document_is_the_studys_figures_without_timings(stored):
    assert doc.DOC.read_text(encoding="utf-8") == doc.markdown(stored)
    assert "timings" not in stored and "wall" not in doc.DOC.read_text(encoding="utf-8")


def test_the_readme_quotes_the_study(stored):
    from pathlib import Path
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert doc.readme_summary(stored) in readme
    assert "any\n  `h` stays stable" not in readme and "any h stays stable" not in readme


def test_the_matrix_is_the_issues():
    keys = [c.key for c in sc.configurations()]
    for case in sc.CASES:  # every case, held over 1 ms
        assert f"{case}, held, comm 0.001 s" in keys
    for comm in sc.COMM_STEPS:  # from 1e-5 s to 1e-2 s, held and as a function of time
        for inputs in ("held", "function"):
            assert f"4mm, {inputs}, comm {comm:g} s" in keys
    assert "full_4mm, held, comm 0.001 s, h 0.01 s" in keys  # h up to its maximum
    assert max(sc.H_STEPS) == 1e-2 and sc.COMM_STEPS[0] == 1e-5 and sc.COMM_STEPS[-1] == 1e-2


def test_the_study_tells_tolerances_apart(stored):
    summary = sc.summary(stored)
    loosest, tightest = summary[0], summary[-1]
    assert tightest["dv"][0] < 0.1 * loosest["dv"][0]
    assert tightest["figure_error"][0] < 0.1 * loosest["figure_error"][0]
    assert tightest["steps"] > loosest["steps"]  # accuracy costs steps
    chosen = sc.chosen_tolerance(stored)
    looser = [s for s in summary if s["tolerance"] > chosen]
    assert all(not s["passes"] for s in looser) and looser  # the next looser one fails


@pytest.mark.parametrize("case", list(sc.CASES))
def test_each_case_meets_the_criteria_at_the_default_tolerance(stored, case):
    config = sc.Config(case)
    reference = sc.run(config, **sc.REFERENCE)
    row = sc.compare(sc.run(config, tolerance=DEFAULT_TOLERANCE), reference)
    assert sc.passes(row), row
    assert row["in_stroke"] and row["openings_ok"] and row["same_events"]
    _same(row, stored["rows"][repr(DEFAULT_TOLERANCE)][config.key])


@pytest.mark.slow
def test_a_rerun_reproduces_the_stored_study(stored):
    result = sc.study(jobs=2, log=lambda message: None)
    for tolerance in stored["tolerances"]:
        for key in stored["configs"]:
            _same(result["rows"][tolerance][key], stored["rows"][tolerance][key])


# --- the issue's runs, through fmpy's command line --------------------------------------------
def _fmpy(fmu, folder, name, *options):
    out = folder / f"{name}.csv"
    proc = subprocess.run([sys.executable, "-m", "fmpy", "simulate", str(fmu), *options,
                           "--output-file", str(out)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with open(out, encoding="utf-8", newline="") as stream:
        rows = list(csv.DictReader(stream))
    return {key: [float(r[key]) for r in rows] for key in rows[0]}


@pytest.mark.parametrize("options", [
    ("--start-values", "x_air", "0", "d_orifice", "0.002", "--stop-time", "1.5",
     "--output-variables", "x", "v", "openings", "t_oil", "duration_opening"),
    ("--start-values", "x_air", "0", "h", "0.005", "--output-interval", "0.01",
     "--output-variables", "x", "v", "openings"),
], ids=["fully filled 2 mm", "h = 5e-3 s"])
def test_the_issues_runs_give_one_opening_within_the_stroke_and_the_papers_speeds(
        valve_fmu, tmp_path, options):
    run = _fmpy(valve_fmu, tmp_path, "run", *options)
    at_paper_step = list(options)
    if "h" in at_paper_step:
        at_paper_step[at_paper_step.index("h") + 1] = "5e-6"
    else:
        at_paper_step[1:1] = ["h", "5e-6"]
    paper = _fmpy(valve_fmu, tmp_path, "paper", *at_paper_step)
    assert run["openings"][-1] == paper["openings"][-1] == 1.0  # one opening
    assert min(run["x"]) >= 0.0 and max(run["x"]) <= 0.03  # within [0, x_stroke]
    peak = max(abs(v) for v in paper["v"])
    assert max(abs(a - b) for a, b in zip(run["v"], paper["v"])) <= 0.01 * peak
    if "t_oil" in run:
        assert run["t_oil"][-1] == -1.0  # no air column: the oil never "reaches" the orifice
        assert run["duration_opening"][-1] == pytest.approx(paper["duration_opening"][-1],
                                                            rel=1e-5)
