"""``valve-calibrate``: run the calibration and write what it found.

``valve_tools.calibration.calibrate.run`` computes (plain data); this command writes

- ``fmu_src/valve_model/reference_calibration.json`` (``calibrate.calibration_record``): the
  identified values, the model's and the FMU's defaults, the figure table, the predictions
  with their ranges, the hardware checks and the derivations' numbers;
- ``examples/reference_command_pressure.csv`` (``calibrate.write_command_csv``): the
  reference command-pressure history for ``fmpy simulate --input-file``;
- ``docs/calibration-results.md`` and the plots ``docs/img/calibration-*.png``, the generated
  derivations in ``docs/calibration.md`` and the summary in ``README.md``
  (``calibration_report``);
- with ``--cross-validate`` (long: about half an hour on 2 cores) also
  ``docs/calibration-cross-validation.json``; without, the stored one is shown, marked
  stale if it started from other fits than this calibration's.
"""

import argparse
import json
import sys
import time
from pathlib import Path

from valve_model.command import reference_history
from valve_model.parameters import CALIBRATION_FILE, load_calibration

from valve_tools.calibration import calibrate, crossval, identify
from valve_tools.reporting import calibration_report, readme

REPO = Path(__file__).resolve().parents[3]  # src/valve_tools/cli/calibrate.py
RESULTS_MD = REPO / "docs" / "calibration-results.md"
METHOD_MD = REPO / "docs" / "calibration.md"
README = REPO / "README.md"
CROSS_VALIDATION = calibration_report.CROSS_VALIDATION
IMG = REPO / "docs" / "img"


def _parser():
    parser = argparse.ArgumentParser(description=calibrate.__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2,
                        help="processes evaluating the model (default %(default)s)")
    parser.add_argument("--quiet", action="store_true",
                        help="print no progress (the documents are written all the same)")
    parser.add_argument("--generic-starts", action="store_true",
                        help="fit from the generic start points (GENERIC_STARTS) with up to "
                             f"{identify.MAX_NFEV} evaluations each: how STARTS were found "
                             "(about an hour)")
    parser.add_argument("--csv-only", action="store_true",
                        help="only rewrite the example CSV from the stored JSON")
    parser.add_argument("--cross-validate", action="store_true",
                        help="also cross-validate the ranges on the published figures "
                             f"(leave one out, refit, predict; writes {CROSS_VALIDATION.name})")
    parser.add_argument("--cross-validate-only", action="store_true",
                        help="cross-validate the stored calibration (no refit) and rewrite "
                             "the documents")
    parser.add_argument("--render-only", action="store_true",
                        help="rewrite the documents (not the plots) from the stored files")
    return parser


def write_history_csv(record):
    """Write the record's reference history to ``calibrate.EXAMPLE_CSV`` (Pa, s)."""
    history = reference_history(record)
    calibrate.write_command_csv(history, calibrate.EXAMPLE_CSV,
                                times=getattr(history, "times", None))


def write_documents(record, cv, result=None):
    """The results document (and its plots when ``result`` is given), the derivations in
    docs/calibration.md and the README's summary, from the record and the stored CV."""
    current = crossval.is_current(cv, record)
    if result is not None:
        calibration_report.write_plots(result, IMG)
    RESULTS_MD.write_text(calibration_report.render(record, cv, current), encoding="utf-8")
    _rewrite(METHOD_MD, {"derivations": "\n" + calibration_report.render_derivations(record)})
    _rewrite(README, {"calibration_summary": readme.calibration_summary(record)})


def _rewrite(path, facts):
    """Rewrite the spans ``<!--fact:NAME-->...<!--/fact-->`` of ``facts`` in the file."""
    path.write_text(readme.rewrite(path.read_text(encoding="utf-8"), facts), encoding="utf-8")


def _store_cv(cv):
    CROSS_VALIDATION.write_text(json.dumps(calibrate.plain(cv), indent=2) + "\n",
                                encoding="utf-8")


def main(argv=None):
    """Console entry point of ``valve-calibrate`` (exit status 0)."""
    args = _parser().parse_args(argv)
    log = (lambda _m: None) if args.quiet else calibrate._log
    if args.csv_only:
        write_history_csv(load_calibration())
        return 0
    if args.render_only or args.cross_validate_only:
        record = load_calibration()
        if args.cross_validate_only:
            _store_cv(calibrate.cross_validate_stored(record, args.workers, log))
        write_documents(record, calibration_report.load_cross_validation())
        return 0
    started = time.perf_counter()
    starts = calibrate.GENERIC_STARTS if args.generic_starts else None
    nfev = identify.MAX_NFEV if args.generic_starts else calibrate.MAX_NFEV
    result = calibrate.run(args.workers, log, max_nfev=nfev, starts=starts,
                           cross_validate=args.cross_validate)
    record = calibrate.calibration_record(result)
    Path(CALIBRATION_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    write_history_csv(record)
    if result["cross_validation"] is not None:
        _store_cv(result["cross_validation"])
    write_documents(record, calibration_report.load_cross_validation(), result)
    log(f"valve-calibrate: {time.perf_counter() - started:.0f} s; timings "
        + ", ".join(f"{k} {v:.0f} s" for k, v in result["timing"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
