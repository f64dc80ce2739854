"""Studies through the FMU: Table 1 validation (``validate``), the internal step's accuracy
study (``step_accuracy``) and parameter studies distributed with Dask (``study``).

May import ``valve_tools.running``, ``valve_tools.packaging`` and ``valve_tools.figures``.
"""
