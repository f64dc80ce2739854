"""Motion of the poppet assembly: forces, phases and event-exact integration.

The equation of motion is the paper's Eq. (11),

    m x'' + c x'|x'| + k x = F(t) - f sgn(x'),

with the driving force of Eq. (12) written without the friction term,

    F_drive(t) = p_cg(t) A_piston - p_upstream,g(t) A_poppet - m g - k x_c,

so that the O-ring friction f opposes the motion in either direction (Coulomb friction;
the paper only opens the valve, where this is its "- f"). ``c = 0`` while air passes the
orifice (air phase, Eq. 1) and ``c`` of Eq. (8) once a liquid does (Eq. 10): the paper's
oil, or up to three immiscible layers (``ValveParameters.layers``: each reaches the
orifice at its own displacement, with its own c, giving one opening rate per layer).

Events are located to round-off by shortening the RK4 step that crosses them:

- *leaving the seat* when F_drive(t) exceeds f (the crack condition, F(t) > 0 in Eq. 12);
- *oil reaches the orifice* at x = x_air moving up: the velocity is reset to 0, as the
  paper argues (an incompressible oil column meeting the top wall);
- *a further layer reaches the orifice*: c changes, the velocity does not (the column
  already moves);
- *full stroke* at x = x_stroke: the collar stops the poppet (v = 0) and holds it while
  the net force does not pull it back by more than f;
- *seated* at x = 0 moving down: the seat stops the poppet at once (a perfectly inelastic
  stop; the seat's compliance is not modelled), the arrival speed and energy 1/2 m v^2 are
  reported; *stopped* where the velocity passes through zero.

Closing is outside the paper's scope. The command pressure is the host's input (the
piston's motion does not compress the command chamber); the liquid that left chamber 2
is drawn back through the orifice, the last out first back, with the same quadratic
resistance, except that chamber 2 cannot be pulled below ``p_vapour``: the suction force
on the piston is at most ``(p_ambient - p_vapour) A_piston1`` (cavitation; the liquid that
cannot follow leaves a vapour cavity, assumed refilled before the next opening). There is
no velocity reset on the way down.

Standard library only: this module is bundled into the FMU.
"""

import math

from .integrator import find_root, rk4_step
from .parameters import INPUT_SPECS, KV_PER_AREA, KV_PER_CV, ValveParameters

SEATED, AIR_PHASE, OIL_PHASE, FULLY_OPEN = 0, 1, 2, 3
PHASE_NAMES = {SEATED: "seated", AIR_PHASE: "air-controlled", OIL_PHASE: "oil-controlled",
               FULLY_OPEN: "fully open"}

# Event names recorded in ValveModel.events as (time s, name, velocity just before, m/s).
LEFT_SEAT, OIL_REACHED, FULL_STROKE = "left_seat", "oil_reached", "full_stroke"
SEAT_REACHED, LEFT_FULL_STROKE, STOPPED, STARTED, AIR_REGION = (
    "seated", "left_full_stroke", "stopped", "started", "air_region")
LAYER_REACHED, LAYER_LEFT = "layer_reached", "layer_left"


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
    LAYER_REACHED: "a further liquid layer reached the orifice",
    LAYER_LEFT: "drew a liquid layer back on the way down",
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
    >>> model.phase == OIL_PHASE, model.params.x_air < model.x < model.params.x_stroke
    (True, True)
    >>> model.advance(0.4, p_command=30e5, p_upstream=5e5), model.phase == FULLY_OPEN
    (True, True)
    >>> model.advance(0.5, p_command=30e5, p_upstream=5e5)   # at rest: only the time moves
    False
    """

    def __init__(self, params=None, t0=0.0):
        self.t = float(t0)
        self.x = 0.0          # m, displacement from the seat
        self.v = 0.0          # m/s, upward positive
        self.direction = 0    # 0 at rest, +1 opening, -1 closing
        self.x_max = 0.0      # m, largest displacement since the poppet last left the seat
        self.events = []      # [(time s, event name, velocity just before the event m/s)]
        self._account_from_events()
        self._configure(ValveParameters.reference() if params is None else params)

    def _configure(self, params):
        """What the loop needs from the parameters, computed once per parameter set."""
        self.params = p = params
        self._constants = (p.k, p.f, 1.0 / p.m, p.h, p.x_stroke)
        layers = p.layers  # Eq. (8) for each liquid layer
        self._boundaries = tuple(x for x, _ in layers)
        self._dampings = tuple(c for _, c in layers)
        self._cavitation = p.cavitation_force
        self._held, self._held_force = None, 0.0  # last held (p_command, p_upstream), F(t)
        self._rests_under = None  # held (p_command, p_upstream) under which it rests

    def retune(self, params):
        """Go on from the present state with other parameters (an actuated orifice, a new
        liquid inventory). The state must be possible under them (ValueError otherwise)."""
        if params.x_stroke != self.params.x_stroke:
            raise ValueError(f"x_stroke cannot change during a run ({params.x_stroke!r} m, "
                             f"it is {self.params.x_stroke!r} m)")
        self._configure(params)

    # --- state --------------------------------------------------------------------------
    @property
    def phase(self):
        if self.direction == 0 and self.x <= 0.0:
            return SEATED
        if self.direction == 0 and self.x >= self.params.x_stroke:
            return FULLY_OPEN
        return OIL_PHASE if self.layer else AIR_PHASE

    @property
    def layer(self):
        """The fluid at the orifice: 0 air, 1, 2, 3 the liquid layers from the top. At a
        boundary it is the layer below when moving down (that is what is drawn back)."""
        x, count = self.x, 0
        for boundary in self._boundaries:
            if boundary < x or (boundary == x and self.direction >= 0):
                count += 1
        return count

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
        self._account_from_events()
        self._rests_under = None

    # --- what happened: the latest of each event, counted -------------------------------
    def _account(self, t, name, velocity):
        self.last[name] = (t, velocity)
        if name == LEFT_SEAT:
            self.openings += 1
            self.opening_since = t
        elif name == FULL_STROKE and self.opening_since is not None:
            self.last_opening = t - self.opening_since  # the first arrival after the crack
            self.opening_since = None

    def _account_from_events(self):
        self.last = {}             # event name -> (time s, velocity just before m/s)
        self.openings = 0          # times the poppet left the seat
        self.opening_since = None  # crack instant of an opening not yet at full stroke
        self.last_opening = None   # s, duration of the last opening that reached full stroke
        for event in self.events:
            self._account(*event)

    def _record(self, t, name, velocity):
        self.events.append((t, name, velocity))
        self._account(t, name, velocity)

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

    def readout(self, p_command, p_upstream):
        """Every output (``OUTPUT_SPECS``) at the present state under these absolute
        pressures (Pa): what a plant model connects and why the poppet moves."""
        p, x, v, d = self.params, self.x, self.v, self.direction
        layer = self.layer
        c = self._dampings[layer - 1] if layer else 0.0
        damping, flow, p_oil = 0.0, 0.0, p.p_ambient  # c v|v|, its flow, chamber 2
        if d and c:
            damping, flow = c * v * abs(v), p.A_piston1 * v  # Eqs. (6), (7)
            p_oil = p.p_ambient + damping / p.A_piston1  # Eq. (2)
            if d < 0 and damping < -self._cavitation:  # drawn back as fast as it can follow
                damping, p_oil = -self._cavitation, p.p_vapour
                flow = -p.A_piston1 * math.sqrt(self._cavitation / c)
        forces = {"F_command": p.A_piston * (p_command - p.p_ambient),
                  "F_upstream": -p.A_poppet * (p_upstream - p.p_ambient),
                  "F_spring": -p.k * (x + p.x_c), "F_gravity": -p.m * p.g,
                  "F_damping": -damping}
        active = sum(forces.values())
        friction, contact = -p.f * d, 0.0
        if d == 0:  # static friction holds what it can; the seat or the collar the rest
            friction = -max(-p.f, min(p.f, active))
            if x <= 0.0 and active + friction < 0.0 or x >= p.x_stroke and active + friction > 0.0:
                contact = -(active + friction)
        forces.update(F_friction=friction, F_contact=contact,
                      F_net=active + friction + contact)
        area = p.flow_area(x)
        seat_t, seat_v = self.last.get(SEAT_REACHED, (-1.0, 0.0))
        out = {"x": x, "v": v, "phase": self.phase, "layer": layer, "opening": self.opening,
               "x_max": self.x_max, "A_flow": area, "A_eff": p.C_d_valve * area,
               "Kv": KV_PER_AREA * p.C_d_valve * area,
               "Cv": KV_PER_AREA * p.C_d_valve * area / KV_PER_CV,
               "p_oil": p_oil, "Q_oil": flow,
               "p_command_applied": p_command, "openings": self.openings,
               "t_crack": self.last.get(LEFT_SEAT, (-1.0,))[0],
               "t_oil": self.last.get(OIL_REACHED, (-1.0,))[0],
               "t_full": self.last.get(FULL_STROKE, (-1.0,))[0], "t_seat": seat_t,
               "duration_opening": self.last_opening or 0.0, "v_seat": abs(seat_v),
               "E_seat": 0.5 * p.m * seat_v * seat_v}
        out.update(forces)
        return out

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
            if len(self.events) != n_events:
                del self.events[n_events:]
                self._account_from_events()
            raise
        self.t = t_end  # no drift: the end time is the requested one
        if rested:
            self._rests_under = self._held
        return snapshot[1:] != (self.x, self.v, self.direction, self.x_max, len(self.events))

    def _integrate(self, t_end, drive, held):
        """The event-exact RK4 loop; True if it ended at rest under a constant force."""
        k, f, inv_m, h, x_stroke = self._constants
        boundaries, dampings, cavitation = self._boundaries, self._dampings, self._cavitation
        record = self._record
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
                    record(t, LEFT_SEAT, 0.0)
                    x_max = 0.0  # a new opening: the peak hold starts again
                elif x >= x_stroke:
                    record(t, LEFT_FULL_STROKE, 0.0)
                elif not (events and events[-1][0] == t):  # not the restart after a reset
                    record(t, STARTED, 0.0)
                continue
            # moving in direction d: the fluid at the orifice and the next boundary are fixed
            # for the step (moving down, a boundary at x belongs to the region above)
            n = 0
            for boundary in boundaries:
                if boundary < x or (boundary == x and d > 0):
                    n += 1
            c = dampings[n - 1] if n else 0.0
            if d > 0:
                bound = boundaries[n] if n < len(boundaries) else x_stroke
            else:
                bound = boundaries[n - 1] if n and boundaries[n - 1] > 0.0 else 0.0
            friction = f * d
            suction = cavitation if (d < 0 and c > 0.0) else None
            if c > 0.0:
                # Keep |h da/dv| = 2 c |v| h / m <= STIFFNESS_LIMIT, inside RK4's stability
                # interval, for the larger of |v| and the speed sqrt(|F|/c) that the present
                # net force F drives it towards (from rest, |v| alone would allow any step);
                # beyond the cavitation limit the force no longer depends on v.
                damping = c * v * abs(v)
                if suction is not None and damping < -suction:
                    damping = -suction
                net = drive(t) - k * x - damping - friction  # N
                speed = max(abs(v), math.sqrt(abs(net) / c))
                if suction is not None:
                    speed = min(speed, math.sqrt(suction / c))
                stiff = 2.0 * c * speed * inv_m * step / STIFFNESS_LIMIT
                if stiff > 1.0:
                    step /= stiff

            if suction is None:
                def accel(tt, xx, vv):  # Eq. (14) with Coulomb friction
                    return (drive(tt) - k * xx - c * vv * abs(vv) - friction) * inv_m
            else:
                def accel(tt, xx, vv):  # closing: the suction is limited by cavitation
                    damping = c * vv * abs(vv)
                    if damping < -suction:
                        damping = -suction
                    return (drive(tt) - k * xx - damping - friction) * inv_m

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
                record(t, STOPPED, v_e)
            elif d > 0 and bound == x_stroke:
                x, v, d = x_stroke, 0.0, 0
                record(t, FULL_STROKE, v_e)
            elif d > 0 and bound == boundaries[0]:
                # oil meets the top wall: v = 0 at the onset of phase 2 (paper)
                x, v, d = bound, 0.0, 0
                record(t, OIL_REACHED, v_e)
            elif d > 0:  # one liquid follows another: the column moves on
                x, v = bound, v_e
                record(t, LAYER_REACHED, v_e)
            elif bound == 0.0:
                x, v, d = 0.0, 0.0, 0
                record(t, SEAT_REACHED, v_e)
            elif bound == boundaries[0]:
                x, v = bound, v_e
                record(t, AIR_REGION, v_e)
            else:
                x, v = bound, v_e
                record(t, LAYER_LEFT, v_e)
        self.t, self.x, self.v, self.direction = t, x, v, d
        self.x_max = max(x_max, x)
        return rested
