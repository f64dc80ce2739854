"""Documents and plots: the validation report (``report``, ``plots``) and the calibration's
document and figures (``calibration_report``, ``calibration_plots``).

The top layer: may import every other layer of ``valve_tools``.
"""
