"""Tooling around the valve FMU, in layers; each imports only from the layers below it.

::

    reporting     documents and plots (Markdown, HTML, PNG) of what the layers below compute
    studies       Table 1 validation, the step study, parameter studies (Dask)
    calibration   recovering the paper's unknowns (valve-calibrate)
    packaging     building valve.fmu: bundle, native front, model description, documentation
    running       running a built FMU through fmpy (fresh process, provenance), the plain model
    figures       what a figure is (metrics) and what the paper publishes (reference)

The physics is in ``valve_model`` (``fmu_src/valve_model``), below all of them.
"""
