"""``valve-calibrate``: run the calibration and write what it found.

``valve_tools.calibration.calibrate.run`` computes (plain data); this command writes

- ``fmu_src/valve_model/reference_calibration.json`` (``calibrate.calibration_record``): the
  identified values, the model's and the FMU's defaults;
- ``examples/reference_command_pressure.csv`` (``calibrate.write_command_csv``): the
  reference command-pressure history for ``fmpy simulate --input-file``;
- ``docs/calibration-results.md`` and the plots ``docs/img/calibration-*.png``
  (``calibration_report``).
"""

import argparse
import json
import sys
import time
from pathlib import Path

from valve_model.command import reference_history
from valve_model.parameters import CALIBRATION_FILE, load_calibration

from valve_tools.calibration import calibrate, identify
from valve_tools.reporting import calibration_report

REPO = Path(__file__).resolve().parents[3]
RESULTS_MD = REPO / "docs" / "calibration-results.md"
IMG = REPO / "docs" / "img"


def _parser():
    parser = argparse.ArgumentParser(description=calibrate.__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2,
                        help="processes evaluating the model (default %(default)s)")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--generic-starts", action="store_true",
                        help="fit from the generic start points (GENERIC_STARTS) with up to "
                             f"{identify.MAX_NFEV} evaluations each: how STARTS were found "
                             "(about an hour)")
    parser.add_argument("--csv-only", action="store_true",
                        help="only rewrite the example CSV from the stored JSON")
    return parser


def write_history_csv(record):
    """Write the record's reference history to ``calibrate.EXAMPLE_CSV`` (Pa, s)."""
    history = reference_history(record)
    calibrate.write_command_csv(history, calibrate.EXAMPLE_CSV,
                                times=getattr(history, "times", None))


def main(argv=None):
    """Console entry point of ``valve-calibrate`` (exit status 0)."""
    args = _parser().parse_args(argv)
    log = (lambda _m: None) if args.quiet else calibrate._log
    if args.csv_only:
        write_history_csv(load_calibration())
        return 0
    started = time.perf_counter()
    if args.generic_starts:
        result = calibrate.run(args.workers, log, max_nfev=identify.MAX_NFEV,
                               starts=calibrate.GENERIC_STARTS)
    else:
        result = calibrate.run(args.workers, log)
    record = calibrate.calibration_record(result)
    Path(CALIBRATION_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    write_history_csv(record)
    calibration_report.write(result, record, RESULTS_MD, IMG)
    log(f"valve-calibrate: {time.perf_counter() - started:.0f} s; timings "
        + ", ".join(f"{k} {v:.0f} s" for k, v in result["timing"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
