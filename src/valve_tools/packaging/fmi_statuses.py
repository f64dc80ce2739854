"""What the FMU returns when it cannot accept a value or a call (FMI 2.0, section 2.1.3).

One row per case: the situation, the call that returns the status, the status, and what
the instance can do afterwards. The README and the FMU's ``documentation/index.html`` show
this table; ``tests/test_statuses.py`` drives every row through the built FMU, and checks
that the README's table is this one.

The rules behind the choices:

- ``fmi2Error`` "the FMU encountered an error": the instance is then in FMI's *error*
  state, in which only ``fmi2Get*`` (values for diagnosis), ``fmi2SetFMUstate`` (a valid
  state), ``fmi2Reset`` and ``fmi2FreeInstance`` are allowed.
- ``fmi2Discard`` from ``fmi2SetReal`` is the standard's answer to an input outside its
  validity range (section 2.1.3, footnote): the value is not taken and the instance goes on.
- A step that cannot be carried out at all is ``fmi2Error`` (section 4.2.2); the FMU never
  computes only part of a step, so ``fmi2DoStep`` never returns ``fmi2Discard``.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Row:
    situation: str
    call: str
    status: str
    afterwards: str


ERROR_STATE = "error state"
STATUS_TABLE = (
    Row("a parameter that is not a finite number within its [min, max]", "fmi2SetReal",
        "fmi2Error", f"the value is not taken; {ERROR_STATE}"),
    Row("parameters that do not fit together (D_stem >= D_piston, p_vapour > p_ambient)",
        "fmi2ExitInitializationMode (fmi2SetReal for a tunable one after it)", "fmi2Error",
        ERROR_STATE),
    Row("liquid inventory (x_air, oil_thickness, layer2_thickness) set while the poppet is "
        "not seated", "fmi2SetReal", "fmi2Warning", "the value waits and takes effect when "
        "the poppet is next seated"),
    Row("x_air longer than x_stroke: the liquid never reaches the orifice (x_air = x_stroke "
        "is the no-oil case without a note)", "fmi2SetReal (of x_air or x_stroke)",
        "fmi2Warning", "the value is taken: the valve runs as the no-oil case, and the "
        "message says so"),
    Row("a fixed parameter set to a new value after initialization (its present value is "
        "accepted; d_orifice and the liquid inventory are tunable)", "fmi2SetReal",
        "fmi2Error", f"the value is not taken; {ERROR_STATE}"),
    Row("a set of an output, of c_oil, or of a value reference the FMU does not have",
        "fmi2SetReal (and the other fmi2Set/fmi2Get)", "fmi2Error", ERROR_STATE),
    Row("an input that is not a finite number within its [min, max]", "fmi2SetReal",
        "fmi2Discard", "the value is not taken; the instance goes on, and its next "
        "fmi2DoStep is refused until a valid value is set"),
    Row("an input pressure (p_command, p_upstream) below 0.1 bar absolute or below p_vapour: "
        "almost surely bar entered as Pa, or gauge as absolute", "fmi2SetReal (the first "
        "such value of each input)", "fmi2Warning", "the value is taken and the run goes on; "
        "the message names the value and the likely mistake"),
    Row("a step while an input's last value was refused", "fmi2DoStep", "fmi2Error",
        f"nothing is computed; {ERROR_STATE}"),
    Row("a step from a time that is not the FMU's time (relative 1e-9)", "fmi2DoStep",
        "fmi2Error", f"nothing is computed; {ERROR_STATE}"),
    Row("a step size that is not finite and positive", "fmi2DoStep", "fmi2Error",
        f"nothing is computed; {ERROR_STATE}"),
    Row("a serialized state of another FMU (GUID) or not a state at all",
        "fmi2DeSerializeFMUstate", "fmi2Error", f"no state is made; {ERROR_STATE}"),
    Row("a state whose values are not finite, out of range or inconsistent (x outside "
        "[0, x_stroke], direction not -1/0/+1, ...)", "fmi2SetFMUstate", "fmi2Error",
        f"the previous state is kept; {ERROR_STATE}"),
    Row("a call the FMI 2.0 co-simulation state machine does not allow now (section 4.2.4)",
        "that call", "fmi2Error", ERROR_STATE),
    Row("a GUID or fmuType that is not this FMU's, a resource location that is not a local "
        "file URI of its resources folder, no usable libpython", "fmi2Instantiate", "NULL",
        "a message says what was expected"),
)


def markdown_table(rows=STATUS_TABLE):
    """The table in Markdown, as the README shows it."""
    lines = ["| situation | returned by | status | afterwards |", "|---|---|---|---|"]
    lines += [f"| {r.situation} | {r.call} | `{r.status}` | {r.afterwards} |" for r in rows]
    return "\n".join(lines)
