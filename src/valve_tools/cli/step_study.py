"""``valve-step-study``: the step control's accuracy study (``valve_tools.studies.step_control``),
its figures stored in ``docs/step-control.json``, rendered as ``docs/step-control.md``
(``valve_tools.reporting.step_control``), the run times in the untracked
``study-out/step-control-timings.csv``. ``--render`` writes the document from the stored
figures without running anything."""

import argparse
import json
import sys

from valve_tools.reporting.step_control import DOC, markdown
from valve_tools.studies import step_control

TIMINGS = step_control.REPO / "study-out" / "step-control-timings.csv"


def write_timings(result, path=TIMINGS):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as out:
        out.write("configuration,tolerance,wall_time_s\n")
        for key, tol, seconds in result["timings"]:
            out.write(f"\"{key}\",{tol},{seconds:.6f}\n")


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="valve-step-study", description="The step control's accuracy study on whole "
        "trajectories: every configuration of its matrix at every tolerance against the "
        "paper's step, stored in docs/step-control.json and rendered as "
        "docs/step-control.md (run times to study-out/).")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--no-write", action="store_true", help="print only")
    parser.add_argument("--render", action="store_true",
                        help="write docs/step-control.md from the stored figures, no runs")
    args = parser.parse_args(argv)
    if args.render:
        text = markdown(step_control.stored())
        DOC.write_text(text, encoding="utf-8")
        print(text)
        return 0
    result = step_control.study(jobs=args.jobs, log=lambda message: print(
        message, file=sys.stderr, flush=True))
    text = markdown(result)
    print(text)
    if not args.no_write:
        DOC.write_text(text, encoding="utf-8")
        data = {k: v for k, v in result.items() if k != "timings"}
        step_control.DATA.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n",
                                     encoding="utf-8")
        write_timings(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
