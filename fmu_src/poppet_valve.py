"""FMI 2.0 co-simulation slave of the poppet valve (pythonfmu 0.7.0).

A thin adapter: it holds no physics. It stores the FMI variables, builds a
``valve_model.ValveModel`` from ``valve_model.ValveParameters`` when initialization ends,
and in each ``doStep`` advances it with the inputs held at the values set before the
step. Names, defaults, descriptions and bounds come from ``valve_model.parameters``
(``SPECS``, ``INPUT_SPECS``, ``ValveParameters.reference()``); units, bounds and the
model structure are added to ``modelDescription.xml`` after the build by
``valve_tools.fmu_description``.

Interface
---------
- inputs (Real, continuous, absolute Pa): ``p_command`` (start p_ambient), ``p_upstream``
  (start 5e5);
- outputs, computed in ``doStep`` only: ``x`` (m), ``v`` (m/s), ``phase`` (Integer:
  0 seated, 1 air-controlled, 2 oil-controlled, 3 fully open), ``opening`` (x / x_stroke),
  ``x_max`` (m, the largest displacement so far);
- parameters (Real, fixed): ``m k x_c f A_piston A_poppet A_stem A_piston1 d_orifice C_d
  rho_oil x_air x_stroke p_ambient g h``; calculated parameter ``c_oil`` (Eq. 8).

Errors
------
Measured with pythonfmu 0.7.0 under fmpy 0.3.32: a Python exception that escapes any
slave method (setter, getter, ``exit_initialization_mode``, ``do_step``, FMU-state hooks)
becomes ``fmi2Fatal`` with ``repr(exc)`` (from a setter even that is lost: "unknown
error"); the binary then releases its reference to the Python instance, and a second
exception in ``do_step`` followed by one more call crashed the host with a segmentation
fault. An exception while the slave script runs or the class is constructed (in
``fmi2Instantiate``) crashed the host at once. ``do_step`` returning False gives
``fmi2Discard`` and sets the ``fmi2Terminated`` status (fmpy's ``simulate_fmu`` then stops
quietly and returns the samples so far), and the instance stays usable. Messages queued with ``self.log`` reach the importer after the
call returns, and only when the instance was created with logging on.

So no exception ever leaves this class. Every problem is logged with status
``fmi2Error`` and a message naming the quantity, its value and the allowed range, and is
reported to the master as ``fmi2Discard`` from ``doStep``:

- an invalid input (NaN, out of range): that ``doStep`` returns ``fmi2Discard`` and the
  model state is unchanged (``ValveModel.advance`` restores it). pythonfmu also sets the
  ``fmi2Terminated`` status, so a master that honours it (fmpy does) ends the run there;
  a master that drives the instance itself can set a valid input and repeat the step;
- an invalid parameter (NaN, out of range, or a cross-check of ``ValveParameters`` such as
  A_stem < A_piston): logged when set (range of the single quantity) and when
  initialization ends (the full check); then every ``doStep`` returns ``fmi2Discard``
  until ``fmi2Reset`` or a successful ``fmi2SetFMUstate``;
- a ``doStep`` whose start time is not the FMU's time (1e-9 relative): that ``doStep``
  returns ``fmi2Discard``, nothing changes;
- a request that has to be ignored (setting a fixed parameter after initialization,
  setting an output or ``c_oil``, an unknown value reference, a state that cannot be
  restored): logged, ignored, and then, as after an invalid parameter, every ``doStep``
  returns ``fmi2Discard``, because the master's idea of the FMU is no longer true.

fmpy reads ``fmi2Discard`` with ``fmi2Terminated`` as the end of the run and returns the
samples so far without raising (``fmpy simulate`` exits 0); ``valve_tools.fmu_run``
checks the end time and the messages and raises.

FMU state
---------
``fmi2GetFMUstate``/``SetFMUstate`` and serialization cover the whole instance: the
parameter and input values, the error flag and the ValveModel state (t, x, v, direction,
events). ``fmi2Reset`` re-runs ``__init__``, which is cheap and gives the defaults.
"""

import math
import os

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from valve_model import (INPUT_SPECS, SEATED, SPECS, STANDARD_UPSTREAM_PRESSURE, ValveModel,
                         ValveParameters, load_calibration)

PARAMETER_NAMES = tuple(SPECS)
_DEFAULTS_CACHE = {}  # calibration file -> (defaults, error)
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
_STATE_VERSION = 1


class PoppetValve(Fmi2Slave):
    """Pneumatically operated poppet valve with air/oil damping (see the module docstring)."""

    author = "poppet-valve-fmu"
    description = ("Pneumatically operated poppet valve with two-fluid (air/oil) damping: "
                   "paper's Eqs. 8-30, event-exact RK4 inside doStep")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults, self._error = _defaults(self.resources)  # error: every doStep discards
        self._params = dict(defaults)
        self._inputs = {"p_command": self._params["p_ambient"],
                        "p_upstream": STANDARD_UPSTREAM_PRESSURE}
        self._outputs = {"x": 0.0, "v": 0.0, "phase": SEATED, "opening": 0.0, "x_max": 0.0}
        self._start_time = 0.0
        self._model = None   # built at the end of initialization
        if self._error:
            self._log_error(self._error)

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
        def setter(value):
            if self._model is not None:
                self._fail(f"{name} is a fixed parameter and cannot change after "
                           f"initialization (it stays {self._params[name]!r}); "
                           f"use fmi2Reset to start again")
                return
            self._params[name] = _as_float(value)
            try:
                SPECS[name].check(value)
            except ValueError as exc:
                self._log_error(f"invalid parameter: {exc}")
        return setter

    def _input_setter(self, name):
        def setter(value):  # checked by ValveModel.advance at the next doStep
            self._inputs[name] = _as_float(value)
        return setter

    def _read_only_setter(self, name):
        def setter(value):
            self._fail(f"{name} is not settable (value {value!r} ignored)")
        return setter

    def _get(self, vrs, kind, cast, fallback):
        values = []
        for vr in vrs:
            var = self.vars.get(vr)
            if isinstance(var, kind):
                values.append(cast(var.getter()))
            else:
                self._log_error(f"there is no {kind.__name__} variable with valueReference {vr}")
                values.append(fallback)
        return values

    def _set(self, vrs, values, kind):
        for vr, value in zip(vrs, values):
            var = self.vars.get(vr)
            if isinstance(var, kind):
                var.setter(value)
            else:
                self._fail(f"there is no {kind.__name__} variable with valueReference {vr} "
                           f"(value {value!r} ignored)")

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
            self._log_error(f"c_oil cannot be computed: {exc}")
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
        except (ValueError, ArithmeticError) as exc:
            self._fail(f"invalid parameters: {exc}")
            return
        except Exception as exc:  # an escaping exception would be fmi2Fatal
            self._fail(f"initialization failed: {exc!r}")
            return
        self._model = model
        self._publish()

    def do_step(self, current_time, step_size):
        model = self._model
        if self._error is not None:
            self._log_error(f"doStep at t = {current_time!r} s refused: {self._error}")
            return False
        if model is None:
            self._log_error("doStep before the end of initialization")
            return False
        if abs(current_time - model.t) > 1e-9 * max(1.0, abs(model.t)):
            self._log_error(f"doStep from t = {current_time!r} s, but the FMU is at "
                            f"t = {model.t!r} s (use fmi2SetFMUstate to go back)")
            return False
        try:
            model.advance(current_time + step_size, self._inputs["p_command"],
                          self._inputs["p_upstream"])
        except (ValueError, ArithmeticError) as exc:  # the model state is unchanged
            self._log_error(f"doStep from t = {current_time!r} s over {step_size!r} s "
                            f"refused: {exc}")
            return False
        except Exception as exc:  # an escaping exception would be fmi2Fatal, see above
            self._log_error(f"doStep failed: {exc!r}")
            return False
        self._publish()
        return True

    def _publish(self):
        model, out = self._model, self._outputs
        out["x"], out["v"], out["phase"], out["opening"], out["x_max"] = (
            model.x, model.v, int(model.phase), model.opening, model.x_max)

    # --- FMU state ----------------------------------------------------------------------------
    def _get_fmu_state(self):
        return {
            "version": _STATE_VERSION,
            "parameters": dict(self._params),
            "inputs": dict(self._inputs),
            "start_time": self._start_time,
            "error": self._error,
            "model": None if self._model is None else self._model.get_state(),
        }

    def _set_fmu_state(self, state):
        try:
            if "invalid" in state:
                raise ValueError(state["invalid"])
            if state.get("version") != _STATE_VERSION:
                raise ValueError(f"not a state of this FMU (version {state.get('version')!r})")
            params = {name: float(state["parameters"][name]) for name in PARAMETER_NAMES}
            inputs = {name: float(state["inputs"][name]) for name in INPUT_NAMES}
            model = None
            if state["model"] is not None:
                model = ValveModel(ValveParameters(**params))
                model.set_state(state["model"])
            error = state["error"]
            start_time = float(state["start_time"])
        except Exception as exc:
            self._fail(f"fmi2SetFMUstate: the state cannot be restored ({exc}); "
                       f"the FMU kept its previous state")
            return
        self._params.update(params)  # in place: the getters hold these dicts
        self._inputs.update(inputs)
        self._start_time, self._model, self._error = start_time, model, error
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

    # --- errors -------------------------------------------------------------------------------
    def _log_error(self, message):
        self.log(message, Fmi2Status.error)

    def _fail(self, message):
        """Log ``message`` and make every following doStep discard (fmi2Error semantics)."""
        self._log_error(message)
        if self._error is None:
            self._error = message


def _defaults(resources):
    """Parameter defaults from the calibration file bundled next to this script.

    Read from this FMU's own ``resources/`` and not through ``valve_model``'s default
    path: the host may hold a ``valve_model`` imported earlier, from another folder (or
    from an extraction of this FMU that has been deleted since; pythonfmu compiles the
    slave script afresh for every instance, but its imports come from ``sys.modules``).
    An exception here would crash the host (pythonfmu 0.7.0), hence the error value.
    """
    path = os.path.join(resources or "", "valve_model", "reference_calibration.json")
    try:
        key = (path, os.stat(path).st_mtime_ns) if os.path.isfile(path) else None
        if key not in _DEFAULTS_CACHE:
            calibration = load_calibration(path) if key else load_calibration()
            _DEFAULTS_CACHE[key] = (ValveParameters.reference(calibration).as_dict(), None)
        return _DEFAULTS_CACHE[key]
    except Exception as exc:
        return ({name: math.nan for name in PARAMETER_NAMES},
                f"the reference calibration {path} cannot be read: {exc!r}")


def _as_float(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan
