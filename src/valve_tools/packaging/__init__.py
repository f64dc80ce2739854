"""Building ``valve.fmu``: the build (``build``), the native front's compilation (``native``),
the model description (``fmu_description``), the FMU's own documentation
(``fmu_documentation``, templates in ``templates/``), the FMI status table
(``fmi_statuses``) and the cross-check folder (``cross_check``).

May import ``valve_tools.running`` and ``valve_tools.figures``.
"""
