"""Documents and plots of what the layers below compute.

The validation report: ``report`` (runs the studies in order, writes the folder),
``report_figures`` (which PNG is drawn from what) with ``plots``, ``tables`` (table cells),
``render`` (Jinja2: ``templates/report/*.j2`` with the block macros of ``markdown.j2`` and
``html.j2``). A parameter study's CSV, Markdown (``templates/study.md.j2``) and tornado
plot: ``study_output``, ``study_plots``. The calibration's document and figures:
``calibration_report``, ``calibration_plots``.

May import every layer below (``studies``, ``calibration``, ``packaging``, ``running``,
``figures``); not ``valve_tools.cli``.
"""
