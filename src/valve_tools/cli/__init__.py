"""The console commands: argument parsing, console output and exit codes.

``table1`` (``valve-table1``), ``report`` (``valve-report``), ``study`` (``valve-study``),
``step_study`` (``valve-step-study``), ``calibrate`` (``valve-calibrate``: the calibration
computes in ``calibration``, its documents are rendered in ``reporting``). Commands whose
module also does the work keep their main there: ``valve-build`` (``packaging.build``).

The top layer: may import every other layer of ``valve_tools``; nothing imports it.
"""
