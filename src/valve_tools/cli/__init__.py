"""The console commands: argument parsing, console output and exit codes.

``study`` (``valve-study``). The top layer: may import every other layer of
``valve_tools``; nothing imports it.
"""
