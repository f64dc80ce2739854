"""Run the plain model (no FMU) on the same communication grid as an FMU run.

``run_sampled`` reproduces what an FMI master does: at each communication point it holds
the inputs at their current values for the next step. ``run_continuous`` instead gives
the model the command-pressure history as a function of time (used by the calibration).
"""

import numpy as np

from valve_model import FULLY_OPEN, ValveModel

from .fmu_run import communication_grid  # the grid fmpy's co-simulation loop uses
from .metrics import Trajectory


def _record(model, p_c, p_u, rows):
    rows.append((model.t, model.x, model.v, model.phase, p_c, p_u, model.x_max))


def _trajectory(rows, params, source):
    arr = np.array(rows, dtype=float)
    return Trajectory(time=arr[:, 0], x=arr[:, 1], v=arr[:, 2], phase=arr[:, 3].astype(int),
                      p_command=arr[:, 4], p_upstream=arr[:, 5], p_ambient=params.p_ambient,
                      x_air=params.x_air, x_stroke=params.x_stroke, source=source,
                      x_max=arr[:, 6])


def run_sampled(params, p_command, p_upstream, stop_time, step):
    """Plain model with inputs held over each communication step (like the FMU).

    ``p_command`` and ``p_upstream`` are functions of t (s) giving absolute Pa, sampled at
    the communication points; numbers are held constant.
    """
    pc = p_command if callable(p_command) else (lambda t: p_command)
    pu = p_upstream if callable(p_upstream) else (lambda t: p_upstream)
    model = ValveModel(params)
    grid = communication_grid(stop_time, step)
    rows = []
    for t_now, t_next in zip(grid[:-1], grid[1:]):
        held_c, held_u = float(pc(t_now)), float(pu(t_now))
        _record(model, held_c, held_u, rows)
        model.advance(t_next, held_c, held_u)
    _record(model, float(pc(grid[-1])), float(pu(grid[-1])), rows)
    return _trajectory(rows, params, "plain model, held inputs"), model


def run_continuous(params, p_command, p_upstream, stop_time, step, until_open=False):
    """Plain model with the pressure histories applied continuously; samples every ``step``.

    With ``until_open`` the run ends two samples after the poppet reaches full stroke.
    """
    model = ValveModel(params)
    grid = communication_grid(stop_time, step)
    pc = p_command if callable(p_command) else (lambda t: p_command)
    pu = p_upstream if callable(p_upstream) else (lambda t: p_upstream)
    rows = []
    after_open = 0
    for t_next in grid[1:]:
        _record(model, pc(model.t), pu(model.t), rows)
        model.advance(t_next, p_command, p_upstream)
        if until_open and model.phase == FULLY_OPEN:
            after_open += 1
            if after_open > 2:
                break
    _record(model, pc(model.t), pu(model.t), rows)
    return _trajectory(rows, params, "plain model, continuous inputs"), model
