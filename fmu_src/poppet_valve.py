"""FMI 2.0 co-simulation slave of the poppet valve (pythonfmu 0.7.0): a thin adapter.

It holds no physics. It stores the FMI variables, builds a ``valve_model.ValveModel`` from
``valve_model.ValveParameters`` when initialization ends, and in each ``doStep`` advances it
with the inputs held at the values set before the step. Names, defaults, descriptions and
bounds come from ``valve_model.parameters``; units, bounds and the model structure are added
to ``modelDescription.xml`` after the build by ``valve_tools.fmu_description``.

Interface
---------
- inputs (Real, continuous, absolute Pa): ``p_command`` (start p_ambient), ``p_upstream``
  (start 5e5);
- outputs, computed in ``doStep`` only: ``x`` (m), ``v`` (m/s), ``phase`` (Integer:
  0 seated, 1 air-controlled, 2 oil-controlled, 3 fully open), ``opening`` (x / x_stroke),
  ``x_max`` (m, the largest displacement so far);
- parameters (Real, fixed): ``m k x_c f A_piston A_poppet A_stem A_piston1 d_orifice C_d
  rho_oil x_air x_stroke p_ambient g h``; calculated parameter ``c_oil`` (Eq. 8).

How a refusal reaches the host
------------------------------
pythonfmu's binary returns fmi2OK from every call whose Python method returns, and
fmi2Fatal (or a crash) when it raises. So this class never raises: it reports a value or a
call it refuses by *logging* it, with the status the call must return, and the FMU's
native front (``fmu_src/native/valve_front.c``) returns the worst status logged during a
call as that call's status (and keeps FMI 2.0's state machine):

- ``fmi2Error``: a parameter that is not finite or outside its range (``fmi2SetReal``), a
  parameter set that is inconsistent (``fmi2ExitInitializationMode``), a fixed parameter
  set to a new value after initialization, a set of an output, of ``c_oil`` or of an
  unknown variable, a ``doStep`` that cannot be carried out (an input was refused, the
  start time is not the FMU's time, the integration fails), a state that cannot be
  restored. The model state is left as it was.
- ``fmi2Discard``: an input that is not finite or outside its range, at ``fmi2SetReal``
  (FMI 2.0, section 2.1.3): the value is not taken, and the next ``doStep`` is refused
  with fmi2Error until a valid value is set.

Messages carry the categories declared in ``log_categories``: ``logEvents`` (status OK)
reports the valve's events with their times; the others are named after their status.

Without the front (an FMU built on a machine without a C compiler, or the Windows binary)
the statuses are pythonfmu's own: every call returns fmi2OK and a refused value shows up as
fmi2Discard at the next ``doStep`` (the first error is latched in ``_error`` for that).

FMU state
---------
``fmi2GetFMUstate``/``SetFMUstate`` and serialization cover the whole instance: parameter
and input values, refused inputs, the error latch and the ValveModel state. A state to be
restored is checked like any input (``ValveParameters``, ``ValveModel.set_state``).
``fmi2Reset`` re-runs ``__init__``, which is cheap and gives the defaults.

Inside the FMU this module and ``valve_model`` live in a package named after the build's
content (``valve_fmu_<digest>``), so that several valve FMUs in one process each run their
own code (Python caches modules by name); in the source tree they are top-level modules.
"""

import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

try:  # never raise while pythonfmu's binary loads this module: that crashes the host
    if __package__:  # inside the FMU: the model bundled beside this module
        from .valve_model import (EVENT_DESCRIPTIONS, INPUT_SPECS, SEATED, SPECS,
                                  STANDARD_UPSTREAM_PRESSURE, ValveModel, ValveParameters)
    else:  # the source tree
        from valve_model import (EVENT_DESCRIPTIONS, INPUT_SPECS, SEATED, SPECS,
                                 STANDARD_UPSTREAM_PRESSURE, ValveModel, ValveParameters)
    # This build's defaults, read once: its extraction folder may be deleted later while
    # the process keeps the module.
    _DEFAULTS = ValveParameters.reference().as_dict()
    _LOAD_ERROR = None
except Exception as _exc:  # reported by every instance, see PoppetValve.__init__
    _LOAD_ERROR = f"the valve model cannot be loaded: {_exc!r}"
    SPECS, INPUT_SPECS, _DEFAULTS = {}, {}, {}

PARAMETER_NAMES = tuple(SPECS)
INPUT_NAMES = ("p_command", "p_upstream")
OUTPUT_DESCRIPTIONS = {
    "x": "Displacement of the poppet from the seat",
    "v": "Velocity of the poppet (opening positive)",
    "phase": "Phase: 0 seated, 1 air-controlled, 2 oil-controlled, 3 fully open",
    "opening": "Relative opening x / x_stroke",
    "x_max": "Largest displacement reached so far (peak hold: shows an arrival at full "
             "stroke even when the poppet leaves the collar within the same step)",
}
C_OIL_DESCRIPTION = ("Quadratic damping coefficient of the oil phase (Eq. 8), "
                     "rho_oil A_piston1 / 2 ((A_piston - A_stem) / (C_d A_or))^2")
EVENTS = "logEvents"
#: Private to the native front (never shown to the host): "I rest". After a step that
#: leaves the model resting under the held inputs, the front completes the next steps
#: itself, without calling this class, until a value is set to something new; before any
#: call that reads or changes the state it hands the elapsed time over in one step. The
#: contract this relies on: while the model rests, no output depends on time, and setting
#: a variable to the value it has changes nothing.
REST = "valveFrontRest"
_STATE_VERSION = 2
#: Relative tolerance on a doStep's start time against the FMU's time.
TIME_TOLERANCE = 1e-9


class PoppetValve(Fmi2Slave):
    """Pneumatically operated poppet valve with air/oil damping (see the module docstring)."""

    author = "poppet-valve-fmu"
    description = ("Pneumatically operated poppet valve with two-fluid (air/oil) damping: "
                   "paper's Eqs. 8-30, event-exact RK4 inside doStep")
    log_categories = {
        EVENTS: "Events of the valve with their times: leaving the seat, oil reaching the "
                "orifice, full stroke, seating, stops (status OK)",
        "logStatusWarning": "Messages with status fmi2Warning",
        "logStatusDiscard": "Refused input values (status fmi2Discard)",
        "logStatusError": "Refused values and calls (status fmi2Error)",
        "logStatusFatal": "Messages with status fmi2Fatal",
    }

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._error = _LOAD_ERROR  # the first fmi2Error: without the front, doStep refuses
        self._params = dict(_DEFAULTS)
        self._inputs = {"p_command": self._params.get("p_ambient", math.nan),
                        "p_upstream": STANDARD_UPSTREAM_PRESSURE if _DEFAULTS else math.nan}
        self._refused = {}  # input name -> why its last value was refused
        self._outputs = {"x": 0.0, "v": 0.0, "phase": 0, "opening": 0.0, "x_max": 0.0}
        self._start_time = 0.0
        self._model = None   # built at the end of initialization
        self._rest_told = False  # the front was told that the model rests (REST)
        if _LOAD_ERROR:
            self.log(_LOAD_ERROR, Fmi2Status.error)
            return

        for name in PARAMETER_NAMES:
            self.register_variable(Real(
                name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=SPECS[name].description,
                getter=self._getter(self._params, name), setter=self._parameter_setter(name)))
        self.register_variable(Real(
            "c_oil", causality=Fmi2Causality.calculatedParameter,
            variability=Fmi2Variability.fixed, description=C_OIL_DESCRIPTION,
            getter=self._c_oil, setter=self._read_only_setter("c_oil")))
        for name in INPUT_NAMES:
            self.register_variable(Real(
                name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                description=INPUT_SPECS[name].description,
                getter=self._getter(self._inputs, name), setter=self._input_setter(name)))
        for name, text in OUTPUT_DESCRIPTIONS.items():
            kind = Integer if name == "phase" else Real
            variability = Fmi2Variability.discrete if name == "phase" else Fmi2Variability.continuous
            self.register_variable(kind(
                name, causality=Fmi2Causality.output, variability=variability, description=text,
                getter=self._getter(self._outputs, name), setter=self._read_only_setter(name)))

    # --- variable access (never raises) ------------------------------------------------------
    @staticmethod
    def _getter(store, name):
        return lambda: store[name]

    def _parameter_setter(self, name):
        spec = SPECS[name]

        def setter(value):
            present = self._params[name]
            if self._model is not None:  # fixed: settable only until initialization ends
                if _as_float(value) == present:
                    return
                self._refuse(f"{name} is a fixed parameter: it can be set only before "
                             f"fmi2ExitInitializationMode ({value!r} refused, it stays "
                             f"{present!r} {spec.unit}); use fmi2Reset to start again")
                return
            try:
                self._params[name] = spec.check(value)
            except ValueError as exc:
                self._refuse(f"invalid parameter: {exc} (it stays {present!r} {spec.unit})")
        return setter

    def _input_setter(self, name):
        spec = INPUT_SPECS[name]

        def setter(value):
            self._rest_told = False  # a new value: the front steps through here again
            try:
                self._inputs[name] = spec.check(value)
            except ValueError as exc:
                self._refused[name] = str(exc)
                self.log(f"input refused: {exc}; the next fmi2DoStep is refused until a "
                         f"valid {name} is set", Fmi2Status.discard)
            else:
                self._refused.pop(name, None)
        return setter

    def _read_only_setter(self, name):
        def setter(value):
            self._refuse(f"{name} is not settable (value {value!r} refused)")
        return setter

    def _get(self, vrs, kind, cast, fallback):
        values = []
        for vr in vrs:
            var = self.vars.get(vr)
            if isinstance(var, kind):
                values.append(cast(var.getter()))
            else:
                self._refuse(f"there is no {kind.__name__} variable with valueReference {vr}")
                values.append(fallback)
        return values

    def _set(self, vrs, values, kind):
        for vr, value in zip(vrs, values):
            var = self.vars.get(vr)
            if isinstance(var, kind):
                var.setter(value)
            else:
                self._refuse(f"there is no {kind.__name__} variable with valueReference {vr} "
                             f"(value {value!r} refused)")

    def get_real(self, vrs):
        return self._get(vrs, Real, float, math.nan)

    def get_integer(self, vrs):
        return self._get(vrs, Integer, int, 0)

    def get_boolean(self, vrs):
        return self._get(vrs, Boolean, bool, False)

    def get_string(self, vrs):
        return self._get(vrs, String, str, "")

    def set_real(self, vrs, values):
        self._set(vrs, values, Real)

    def set_integer(self, vrs, values):
        self._set(vrs, values, Integer)

    def set_boolean(self, vrs, values):
        self._set(vrs, values, Boolean)

    def set_string(self, vrs, values):
        self._set(vrs, values, String)

    def _c_oil(self):
        if self._model is not None:
            return self._model.params.c_oil
        try:
            return ValveParameters(**self._params).c_oil
        except Exception as exc:
            self._refuse(f"c_oil cannot be computed: {exc}")
            return math.nan

    # --- FMI life cycle -----------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = _as_float(start_time)

    def exit_initialization_mode(self):
        if self._model is not None or self._error is not None:
            return
        try:
            params = ValveParameters(**self._params)
            if not math.isfinite(self._start_time):
                raise ValueError(f"start time = {self._start_time!r} s is not finite")
            model = ValveModel(params, t0=self._start_time)
        except Exception as exc:  # an escaping exception would be fmi2Fatal
            self._refuse(f"invalid parameters: {exc}")
            return
        self._model = model
        self._publish()

    def do_step(self, current_time, step_size):
        model, inputs = self._model, self._inputs
        if model is None or self._error is not None or self._refused:
            return self._refuse_step(self._why_no_step(current_time))
        if abs(current_time - model.t) > TIME_TOLERANCE * max(1.0, abs(model.t)):
            return self._refuse_step(f"doStep from t = {current_time!r} s, but the FMU is at "
                                     f"t = {model.t!r} s (use fmi2SetFMUstate to go back)")
        p_command, p_upstream = inputs["p_command"], inputs["p_upstream"]
        n_events, steady = len(model.events), model.rests_under(p_command, p_upstream)
        try:  # at rest under unchanged inputs this costs no integration (ValveModel.advance)
            moved = model.advance(current_time + step_size, p_command, p_upstream)
        except Exception as exc:  # the model state is unchanged (ValveModel.advance)
            return self._refuse_step(f"doStep from t = {current_time!r} s over {step_size!r} s "
                                     f"refused: {exc}")
        if moved:
            self._publish()
            if len(model.events) != n_events:
                self._log_events(n_events)
            self._rest_told = False
        if steady and not self._rest_told:
            # a second step at rest under the same inputs: the front may step alone now
            # (inputs that change at every step, a rising command, never get here)
            self.log("resting", Fmi2Status.ok, REST)
            self._rest_told = True
        return True

    def _why_no_step(self, current_time):
        if self._model is None:
            return "doStep before the end of initialization"
        if self._error is not None:
            return f"doStep at t = {current_time!r} s refused: {self._error}"
        why = "; ".join(self._refused.values())
        return (f"doStep at t = {current_time!r} s refused: an input was refused and no valid "
                f"value has been set since ({why})")

    def _publish(self):
        model, out = self._model, self._outputs
        out["x"], out["v"], out["phase"], out["opening"], out["x_max"] = (
            model.x, model.v, int(model.phase), model.opening, model.x_max)

    def _log_events(self, first):
        model = self._model
        for time, name, velocity in model.events[first:]:
            self.log(f"t = {time:.9g} s: {EVENT_DESCRIPTIONS[name]} (velocity just before "
                     f"{velocity:.6g} m/s)", Fmi2Status.ok, EVENTS)

    # --- FMU state ----------------------------------------------------------------------------
    def _get_fmu_state(self):
        return {
            "version": _STATE_VERSION,
            "build": __package__ or "source",
            "parameters": dict(self._params),
            "inputs": dict(self._inputs),
            "refused": dict(self._refused),
            "start_time": self._start_time,
            "error": self._error,
            "model": None if self._model is None else self._model.get_state(),
        }

    def _set_fmu_state(self, state):
        try:
            restored = _checked_fmu_state(state)
        except Exception as exc:
            self._refuse(f"fmi2SetFMUstate: the state cannot be restored ({exc}); the FMU "
                         f"kept its previous state", latch=False)
            return
        params, inputs, refused, start_time, error, model = restored
        self._params.update(params)  # in place: the getters hold these dicts
        self._inputs.update(inputs)
        self._refused = refused
        self._start_time, self._model, self._error = start_time, model, error
        self._rest_told = False
        if model is not None:
            self._publish()
        else:
            self._outputs.update(x=0.0, v=0.0, phase=SEATED, opening=0.0, x_max=0.0)

    @staticmethod
    def _fmu_state_from_bytes(state):
        try:
            return Fmi2Slave._fmu_state_from_bytes(state)
        except Exception as exc:  # reported by _set_fmu_state, which can log
            return {"invalid": f"the serialized FMU state is not readable: {exc}"}

    # --- refusals -----------------------------------------------------------------------------
    def _refuse(self, message, latch=True):
        """Log ``message`` with status fmi2Error: the call that caused it returns fmi2Error."""
        self.log(message, Fmi2Status.error)
        if latch and self._error is None:
            self._error = message

    def _refuse_step(self, message):
        self._refuse(message)
        return False


def _checked_fmu_state(state):
    """The parts of an FMU state, each checked like an input; ValueError says what is wrong."""
    if not isinstance(state, dict):
        raise ValueError(f"not an FMU state ({type(state).__name__})")
    if "invalid" in state:
        raise ValueError(state["invalid"])
    if state.get("version") != _STATE_VERSION or state.get("build") != (__package__ or "source"):
        raise ValueError(f"not a state of this FMU build (version {state.get('version')!r}, "
                         f"build {state.get('build')!r})")
    for key in ("parameters", "inputs", "refused", "start_time", "error", "model"):
        if key not in state:
            raise ValueError(f"the state has no {key!r}")
    missing = [n for n in PARAMETER_NAMES if n not in state["parameters"]] + [
        n for n in INPUT_NAMES if n not in state["inputs"]]
    if missing:
        raise ValueError(f"the state lacks the values of {missing}")
    params = {name: SPECS[name].check(state["parameters"][name]) for name in PARAMETER_NAMES}
    inputs = {name: INPUT_SPECS[name].check(state["inputs"][name]) for name in INPUT_NAMES}
    refused = {str(k): str(v) for k, v in dict(state["refused"]).items() if k in INPUT_NAMES}
    start_time = float(state["start_time"])
    if not math.isfinite(start_time):
        raise ValueError(f"start_time = {start_time!r} s is not finite")
    error = state["error"]
    if error is not None and not isinstance(error, str):
        raise ValueError(f"error = {error!r} is not a message")
    model = None
    if state["model"] is not None:
        model = ValveModel(ValveParameters(**params))
        model.set_state(state["model"])
    return params, inputs, refused, start_time, error, model


def _as_float(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan
