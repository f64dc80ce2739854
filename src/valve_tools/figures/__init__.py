"""What a figure of an opening is and what the paper publishes.

``metrics``: the one definition of every measured figure (crack, durations, rates) on a
sampled trajectory. ``reference``: the paper's published figures (Tables 1-4) and its cases.
The bottom layer of the tooling: imports ``valve_model`` and nothing else of ``valve_tools``.
"""
