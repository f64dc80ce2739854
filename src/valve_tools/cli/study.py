"""``valve-study``: parameter studies of the valve FMU from the command line.

Cases from ``studies.cases`` (``--vary``, ``--grid``), run by ``studies.execution``, written
by ``reporting.study_output``; the Markdown is printed too.
"""

import argparse
import sys
from pathlib import Path

from valve_tools.reporting.study_output import tornado_note, write_outputs
from valve_tools.studies.cases import Reference, grid, one_at_a_time, parse_variation
from valve_tools.studies.execution import DEFAULT_CSV, STOP_TIME, STUDY_INTERVAL, run_study
from valve_tools.studies.results import FIGURES
from valve_tools.studies.worker import ProvenanceError

def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="valve-study",
        description="Parameter studies of the valve FMU, one case per FMU run, distributed "
                    "with Dask.",
        # argparse %-formats help strings and the usage, not the description or the epilog
        epilog="Levels: -10% (fraction of the reference), 0.002 (SI), 2mm or 4.5bar (display "
               "unit). Example: valve-study --vary x_air=-10%,-30%,-50% --vary "
               "k=-10%,-30%,-50% --spring-hold preload")
    parser.add_argument("--fmu", default="valve.fmu", help="FMU to run (default ./valve.fmu)")
    parser.add_argument("--input", default=str(DEFAULT_CSV),
                        help="command-pressure CSV (time,p_command; Pa absolute)")
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=LEVELS",
                        help="one at a time: each level of NAME with the rest at the reference")
    parser.add_argument("--grid", action="append", default=[], metavar="NAME=LEVELS",
                        help="cartesian product of all --grid quantities' levels")
    parser.add_argument("--spring-hold", choices=("x_c", "preload"), default="x_c",
                        help="varying k holds the pre-compression x_c (default: preload and "
                             "crack pressure change) or the preload k x_c (x_c adjusted)")
    parser.add_argument("--upstream-basis", choices=("absolute", "gauge"), default="absolute",
                        help="fractions of p_upstream apply to the absolute pressure (default, "
                             "5 bar abs) or to the gauge pressure (4 bar gauge)")
    parser.add_argument("--step", type=float, default=STUDY_INTERVAL,
                        help="communication step, s (default %(default)g; 1e-5 as valve-table1)")
    parser.add_argument("--stop-time", type=float, default=STOP_TIME,
                        help="stop time, s (default %(default)g; runs end at full stroke)")
    parser.add_argument("--scheduler", default=None,
                        help="address of a running Dask scheduler (tcp://host:8786), or "
                             "'serial' to run in this process; default: a local cluster")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes of the local cluster (default: CPU count)")
    parser.add_argument("--out", default="study-out", help="output folder (default %(default)s)")
    parser.add_argument("--name", default="study", help="file name stem (default %(default)s)")
    parser.add_argument("--figure", default="duration", choices=[f[0] for f in FIGURES],
                        help="figure of the tornado plot (default %(default)s)")
    parser.add_argument("--no-plot", action="store_true",
                        help="no tornado plot (an earlier NAME-tornado.png is removed)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    args = parser.parse_args(argv)
    if not args.vary and not args.grid:
        parser.error("nothing to vary: give --vary NAME=LEVELS and/or --grid NAME=LEVELS")
    if not Path(args.fmu).is_file():
        parser.error(f"{args.fmu} does not exist: build it first with `python build_fmu.py`")
    conventions = {"k": f"hold_{args.spring_hold}", "p_upstream": args.upstream_basis}
    try:
        reference = Reference(args.fmu)
        cases = one_at_a_time(reference, [parse_variation(v, conventions) for v in args.vary])
        if args.grid:
            cases += grid(reference, [parse_variation(v, conventions) for v in args.grid])[1:]
        result = run_study(args.fmu, cases, command_csv=args.input, output_interval=args.step,
                           stop_time=args.stop_time, scheduler=args.scheduler,
                           n_workers=args.workers, progress=not args.quiet)
    except (ValueError, ProvenanceError) as exc:
        parser.error(str(exc))
    stale = Path(args.out) / f"{args.name}-tornado.png"
    stale = stale if stale.is_file() else None
    paths = write_outputs(result, args.out, name=args.name, plot=not args.no_plot,
                          figure=args.figure)
    sys.stdout.write(paths["markdown"].read_text(encoding="utf-8"))
    written = "\nwritten: " + ", ".join(str(p) for p in paths.values())
    if "plot" not in paths:
        written += "; " + tornado_note(result, not args.no_plot, args.name, args.figure)
        if stale is not None:
            written += f"; removed {stale}, left by an earlier run"
    print(written)
    return 1 if result.failures else 0


if __name__ == "__main__":  # python -m valve_tools.cli.study
    sys.exit(main())
