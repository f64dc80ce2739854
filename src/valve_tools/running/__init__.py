"""Running a built FMU: through fmpy in this process or a fresh one (``fmu_run``), with the
FMU's layout and provenance (``bundle``), and the plain model on the same grid (``plain``).

May import ``valve_tools.figures``.
"""
