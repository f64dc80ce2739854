"""Tooling around the valve FMU: build, run through fmpy, measure, calibrate, validate."""
