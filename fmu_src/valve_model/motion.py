"""Motion of the poppet assembly: forces, phases and event-exact integration.

The equation of motion is the paper's Eq. (11),

    m x'' + c x'|x'| + k x = F(t) - f sgn(x'),

with the driving force of Eq. (12) written without the friction term,

    F_drive(t) = p_cg(t) A_piston - p_upstream,g(t) A_poppet - m g - k x_c,

so that the O-ring friction f opposes the motion in either direction (Coulomb friction;
the paper only opens the valve, where this is its "- f"). ``c = 0`` below the oil level
(air phase, Eq. 1) and ``c = c_oil`` of Eq. (8) once oil reaches the orifice (Eq. 10).

Events are located to round-off by shortening the RK4 step that crosses them:

- *leaving the seat* when F_drive(t) exceeds f (the crack condition, F(t) > 0 in Eq. 12);
- *oil reaches the orifice* at x = x_air moving up: the velocity is reset to 0, as the
  paper argues (an incompressible oil column meeting the top wall);
- *full stroke* at x = x_stroke: the collar stops the poppet (v = 0) and holds it while
  the net force does not pull it back by more than f;
- *seated* at x = 0 moving down, and *stopped* where the velocity passes through zero.

Closing is outside the paper's scope; this model closes the valve with the same
equations (oil damping above x_air, none below, no velocity reset on the way down).

Standard library only: this module is bundled into the FMU.
"""

import math

from .integrator import find_root, rk4_step
from .parameters import INPUT_SPECS, ValveParameters

SEATED, AIR_PHASE, OIL_PHASE, FULLY_OPEN = 0, 1, 2, 3
PHASE_NAMES = {SEATED: "seated", AIR_PHASE: "air-controlled", OIL_PHASE: "oil-controlled",
               FULLY_OPEN: "fully open"}

# Event names recorded in ValveModel.events as (time s, name, velocity just before, m/s).
LEFT_SEAT, OIL_REACHED, FULL_STROKE = "left_seat", "oil_reached", "full_stroke"
SEAT_REACHED, LEFT_FULL_STROKE, STOPPED, STARTED, AIR_REGION = (
    "seated", "left_full_stroke", "stopped", "started", "air_region")


def _as_function(value, spec):
    """A pressure as a function of t: a history (callable) checked at every evaluation, or a
    held number checked once."""
    if not callable(value):
        value = spec.check(value)
        return lambda t: value
    lo, hi = spec.minimum, spec.maximum

    def checked(t):  # every evaluation, not just the interval's ends
        pressure = value(t)
        if lo <= pressure <= hi:  # False for NaN
            return pressure
        return spec.check(pressure)  # raises ValueError naming the quantity

    return checked


#: What each event means, for messages (the keys are every event name the model records).
EVENT_DESCRIPTIONS = {
    LEFT_SEAT: "left the seat (crack)",
    OIL_REACHED: "oil reached the orifice: phase 2 starts, velocity reset to 0",
    FULL_STROKE: "reached full stroke at the collar",
    LEFT_FULL_STROKE: "left the collar",
    SEAT_REACHED: "reached the seat",
    STOPPED: "stopped mid-stroke",
    STARTED: "started to move from rest mid-stroke",
    AIR_REGION: "left the oil region on the way down",
}
EVENT_NAMES = frozenset(EVENT_DESCRIPTIONS)

#: Largest |h da/dv| = 2 c s h / m allowed in the oil phase: RK4's stability interval on
#: the negative real axis ends at 2.785. 2 keeps a margin and every figure of Tables 1, 2
#: and 4 within 2e-5 of the paper's h = 5e-6 s (docs/internal-step.md); 2.5 did not.
STIFFNESS_LIMIT = 2.0


def _finite(value, label, unit):
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{label} = {value!r} is not a number") from None
    if not math.isfinite(number):
        raise ValueError(f"{label} = {number!r} {unit} is not finite")
    return number


def _checked_state(state, x_stroke):
    """(t, x, v, direction, x_max, events) of a ``get_state`` dict, or ValueError."""
    if not isinstance(state, dict):
        raise ValueError(f"state must be a dict, not {type(state).__name__}")
    missing = {"t", "x", "v", "direction", "x_max", "events"} - set(state)
    if missing:
        raise ValueError(f"state lacks {sorted(missing)}")
    t, x = _finite(state["t"], "state t", "s"), _finite(state["x"], "state x", "m")
    v, x_max = _finite(state["v"], "state v", "m/s"), _finite(state["x_max"], "state x_max", "m")
    if not 0.0 <= x <= x_stroke:
        raise ValueError(f"state x = {x!r} m is outside [0, x_stroke = {x_stroke!r}] m")
    if not x <= x_max <= x_stroke:
        raise ValueError(f"state x_max = {x_max!r} m is outside [x = {x!r}, "
                         f"x_stroke = {x_stroke!r}] m")
    direction = state["direction"]
    if type(direction) is not int or direction not in (-1, 0, 1):
        raise ValueError(f"state direction = {direction!r} must be -1, 0 or +1")
    if (direction == 0 and v != 0.0) or v * direction < 0.0:
        raise ValueError(f"state v = {v!r} m/s does not match direction = {direction}")
    events = state["events"]
    if not isinstance(events, list):
        raise ValueError(f"state events = {events!r} must be a list")
    restored = []
    for event in events:
        if not (isinstance(event, (list, tuple)) and len(event) == 3
                and event[1] in EVENT_NAMES):
            raise ValueError(f"state event {event!r} is not (time, known name, velocity)")
        e_t = _finite(event[0], f"state {event[1]} time", "s")
        e_v = _finite(event[2], f"state {event[1]} velocity", "m/s")
        if e_t > t:
            raise ValueError(f"state event {event!r} lies after the state's time t = {t!r} s")
        restored.append((e_t, event[1], e_v))
    return t, x, v, direction, x_max, restored


class ValveModel:
    """State and integration of the valve (SI units).

    >>> model = ValveModel()
    >>> model.advance(0.1, p_command=30e5, p_upstream=5e5)   # a held 29 bar gauge command
    True
    >>> model.phase == OIL_PHASE, round(model.x * 1e3, 3)    # mm
    (True, 22.901)
    >>> model.advance(0.4, p_command=30e5, p_upstream=5e5), model.phase == FULLY_OPEN
    (True, True)
    >>> model.advance(0.5, p_command=30e5, p_upstream=5e5)   # at rest: only the time moves
    False
    """

    def __init__(self, params=None, t0=0.0):
        self.params = ValveParameters.reference() if params is None else params
        self.t = float(t0)
        self.x = 0.0          # m, displacement from the seat
        self.v = 0.0          # m/s, upward positive
        self.direction = 0    # 0 at rest, +1 opening, -1 closing
        self.x_max = 0.0      # m, largest displacement so far (peak hold, sees events in a step)
        self.events = []      # [(time s, event name, velocity just before the event m/s)]
        p = self.params  # fixed for the model's life: what the loop needs, computed once
        self._constants = (p.k, p.f, 1.0 / p.m, p.h, p.x_air, p.x_stroke, p.c_oil)  # Eq. (8)
        self._held, self._held_force = None, 0.0  # last held (p_command, p_upstream), F(t)
        self._rests_under = None  # held (p_command, p_upstream) under which it rests

    # --- state --------------------------------------------------------------------------
    @property
    def phase(self):
        p = self.params
        if self.direction == 0 and self.x <= 0.0:
            return SEATED
        if self.direction == 0 and self.x >= p.x_stroke:
            return FULLY_OPEN
        if p.x_air < p.x_stroke and self.x >= p.x_air and not (self.direction < 0 and self.x == p.x_air):
            return OIL_PHASE
        return AIR_PHASE

    def rests_under(self, p_command, p_upstream):
        """True if the poppet rests, and stays at rest, under these held pressures (as the
        last ``advance`` found): ``advance`` with them only moves the time."""
        return (p_command, p_upstream) == self._rests_under

    @property
    def opening(self):
        """x / x_stroke (1)."""
        return self.x / self.params.x_stroke

    def get_state(self):
        return {"t": self.t, "x": self.x, "v": self.v, "direction": self.direction,
                "x_max": self.x_max,
                "events": [list(e) for e in self.events]}

    def set_state(self, state):
        """Restore a state from ``get_state`` after checking it (ValueError naming the field).

        The state must be one this model can be in: finite, x within [0, x_stroke], x_max
        within [x, x_stroke], direction -1, 0 or +1 and consistent with the sign of v (0 at
        rest), events of known names. On error nothing changes.
        """
        checked = _checked_state(state, self.params.x_stroke)
        self.t, self.x, self.v, self.direction, self.x_max, self.events = checked
        self._rests_under = None

    def event_time(self, name):
        """Time of the first event called ``name``, or None."""
        for time, event, _ in self.events:
            if event == name:
                return time
        return None

    def event_velocity(self, name):
        """Velocity (m/s) just before the first event called ``name`` (the arrival speed), or None."""
        for _, event, velocity in self.events:
            if event == name:
                return velocity
        return None

    # --- forces -------------------------------------------------------------------------
    def driving_force(self, p_command, p_upstream):
        """F_drive in N for absolute pressures in Pa: Eq. (12) without the friction term."""
        p = self.params
        return (p.A_piston * (p_command - p.p_ambient) - p.A_poppet * (p_upstream - p.p_ambient)
                - p.m * p.g - p.k * p.x_c)

    def _break_away(self, net):
        """Direction the poppet starts to move in, at rest with net force ``net`` (0: stays)."""
        f = self.params.f
        if net > f and self.x < self.params.x_stroke:
            return 1
        if net < -f and self.x > 0.0:
            return -1
        return 0

    # --- integration --------------------------------------------------------------------
    def advance(self, t_end, p_command, p_upstream):
        """Integrate to ``t_end`` (s) under absolute pressures in Pa.

        Each pressure is either a number, held over the interval (FMI co-simulation), or a
        function of time. Returns True if the state changed beyond the time (the poppet
        moved, or an event happened), False if it rested. On any error the state is left
        as it was before the call.

        A poppet found at rest under held pressures stays at rest while they stay the
        same: the next call with the same numbers only moves the time, at no cost.
        """
        if (p_command, p_upstream) == self._rests_under and self.t <= t_end < math.inf:
            self.t = t_end
            return False
        t_end = float(t_end)
        if not math.isfinite(t_end) or t_end < self.t - 1e-12 * max(1.0, abs(self.t)):
            raise ValueError(f"t_end = {t_end!r} s must be finite and not before the current "
                             f"time {self.t!r} s")
        held = not (callable(p_command) or callable(p_upstream))
        if held:
            if (p_command, p_upstream) != self._held:  # checked and F(t) computed once
                force = self.driving_force(INPUT_SPECS["p_command"].check(p_command),
                                           INPUT_SPECS["p_upstream"].check(p_upstream))
                self._held, self._held_force = (p_command, p_upstream), force
            force = self._held_force
            drive = lambda t: force  # noqa: E731
        else:
            pc = _as_function(p_command, INPUT_SPECS["p_command"])
            pu = _as_function(p_upstream, INPUT_SPECS["p_upstream"])
            for when in (self.t, t_end):  # a history may be bad at either end
                pc(when), pu(when)
            driving_force = self.driving_force
            drive = lambda t: driving_force(pc(t), pu(t))  # noqa: E731
        # Events are only ever appended, so their count is enough to roll them back.
        snapshot = (self.t, self.x, self.v, self.direction, self.x_max, len(self.events))
        self._rests_under = None
        try:
            rested = self._integrate(t_end, drive, held)
            if not (math.isfinite(self.x) and math.isfinite(self.v)):
                raise ArithmeticError(f"the integration diverged (x = {self.x!r} m, "
                                      f"v = {self.v!r} m/s); reduce h = {self.params.h!r} s")
        except BaseException:
            self.t, self.x, self.v, self.direction, self.x_max, n_events = snapshot
            del self.events[n_events:]
            raise
        self.t = t_end  # no drift: the end time is the requested one
        if rested:
            self._rests_under = self._held
        return snapshot[1:] != (self.x, self.v, self.direction, self.x_max, len(self.events))

    def _integrate(self, t_end, drive, held):
        """The event-exact RK4 loop; True if it ended at rest under a constant force."""
        k, f, inv_m, h, x_air, x_stroke, c_oil = self._constants
        has_oil = x_air < x_stroke
        rested = False
        sliver = 1e-12 * max(1.0, abs(t_end))
        events = self.events
        t, x, v, d = self.t, self.x, self.v, self.direction
        x_max = self.x_max
        while t < t_end:
            if x > x_max:
                x_max = x
            remaining = t_end - t
            step = remaining if remaining - h <= sliver else h  # no sliver of a step at the end
            if d == 0:  # at rest: seated, at full stroke, or stopped mid-stroke
                self.x = x
                d = self._break_away(drive(t) - k * x)
                if d == 0:
                    if held:  # constant force: it stays at rest for the whole interval
                        t, rested = t_end, True
                        break
                    d_end = self._break_away(drive(t + step) - k * x)
                    if d_end == 0:
                        t = t_end if step == remaining else t + step
                        continue
                    threshold = f * d_end
                    g = lambda s: drive(t + s) - k * x - threshold  # noqa: E731
                    t += find_root(g, 0.0, step, g(0.0), g(step))
                    d = d_end
                if x <= 0.0:
                    events.append((t, LEFT_SEAT, 0.0))
                elif x >= x_stroke:
                    events.append((t, LEFT_FULL_STROKE, 0.0))
                elif not (events and events[-1][0] == t):  # not the restart after a reset
                    events.append((t, STARTED, 0.0))
                continue
            # moving in direction d: damping and the next boundary are fixed for the step
            if d > 0:
                c = c_oil if (has_oil and x >= x_air) else 0.0
                bound = x_air if (has_oil and x < x_air) else x_stroke
            else:
                c = c_oil if (has_oil and x > x_air) else 0.0
                bound = x_air if (has_oil and x > x_air and x_air > 0.0) else 0.0
            friction = f * d
            if c > 0.0:
                # Keep |h da/dv| = 2 c |v| h / m <= STIFFNESS_LIMIT, inside RK4's stability
                # interval, for the larger of |v| and the speed sqrt(|F|/c) that the present
                # net force F drives it towards (from rest, |v| alone would allow any step).
                net = drive(t) - k * x - c * v * abs(v) - friction  # N
                speed = max(abs(v), math.sqrt(abs(net) / c))
                stiff = 2.0 * c * speed * inv_m * step / STIFFNESS_LIMIT
                if stiff > 1.0:
                    step /= stiff

            def accel(tt, xx, vv):  # Eq. (14) with Coulomb friction
                return (drive(tt) - k * xx - c * vv * abs(vv) - friction) * inv_m

            x1, v1 = rk4_step(accel, t, x, v, step)
            crosses = (x1 - bound) * d >= 0.0
            reverses = v1 * d <= 0.0
            if reverses and v == 0.0 and not crosses:
                # started from rest but the force fell away within the step: retry shorter
                if step > 1e-15:
                    h_retry = 0.5 * step
                    x1, v1 = rk4_step(accel, t, x, v, h_retry)
                    if v1 * d > 0.0:
                        t, x, v = t + h_retry, x1, v1
                        continue
                t = t_end if step == remaining else t + step
                d = 0
                continue
            if not (crosses or reverses):
                t, x, v = (t_end if step == remaining else t + step), x1, v1
                continue
            s_event, kind = step, None
            if crosses:
                g = lambda s: rk4_step(accel, t, x, v, s)[0] - bound  # noqa: E731
                s_event, kind = find_root(g, 0.0, step, x - bound, x1 - bound), "position"
            if reverses and v != 0.0:
                gv = lambda s: rk4_step(accel, t, x, v, s)[1]  # noqa: E731
                s_v = find_root(gv, 0.0, step, v, v1)
                if kind is None or s_v < s_event:
                    s_event, kind = s_v, "velocity"
            x_e, v_e = rk4_step(accel, t, x, v, s_event)
            t += s_event
            if kind == "velocity":
                x, v, d = min(max(x_e, 0.0), x_stroke), 0.0, 0
                events.append((t, STOPPED, v_e))
            elif d > 0 and bound == x_stroke:
                x, v, d = x_stroke, 0.0, 0
                events.append((t, FULL_STROKE, v_e))
            elif d > 0:  # oil meets the top wall: v = 0 at the onset of phase 2 (paper)
                x, v, d = x_air, 0.0, 0
                events.append((t, OIL_REACHED, v_e))
            elif bound == 0.0:
                x, v, d = 0.0, 0.0, 0
                events.append((t, SEAT_REACHED, v_e))
            else:
                x, v = x_air, v_e
                events.append((t, AIR_REGION, v_e))
        self.t, self.x, self.v, self.direction = t, x, v, d
        self.x_max = max(x_max, x)
        return rested
