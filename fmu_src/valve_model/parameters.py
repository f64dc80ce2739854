"""Parameters of the valve model: one table with value, unit, bounds, meaning and source.

Every quantity is SI. The table is the single source of truth for the defaults, the
allowed ranges, the FMU's variable descriptions and units, and the documentation.

Sources
-------
- *paper*: the standard reference condition of the paper (k, f, d_orifice, C_d, rho_oil,
  x_air, x_stroke, upstream 5 bar absolute, ambient 1 bar) and its Fig. 1 (seat 175 mm).
- *identified*: not published; recovered by ``valve-calibrate`` (see
  ``docs/calibration.md``) and stored in ``reference_calibration.json`` beside this file.
- *derived*: follows from other entries (noted in the description).

Standard library only: this module is bundled into the FMU.
"""

import json
import math
import os
from dataclasses import dataclass, fields, replace

_HERE = os.path.dirname(os.path.abspath(__file__))
CALIBRATION_FILE = os.path.join(_HERE, "reference_calibration.json")

SEAT_DIAMETER = 0.175  # m, paper Fig. 1c (D_seat)
STANDARD_UPSTREAM_PRESSURE = 5.0e5  # Pa absolute, paper's standard reference
STANDARD_AMBIENT_PRESSURE = 1.0e5  # Pa absolute (downstream and chamber 3), paper
CRACK_PRESSURE_GAUGE = 18.32e5  # Pa gauge, paper Table 1 (simulation)
#: s, the default internal RK4 step: the largest of the accuracy study's steps that keeps
#: every figure of Tables 1, 2 and 4 within 5e-5 (relative) of the paper's h = 5e-6 s
#: (``valve-step-study``, docs/internal-step.md; the criterion is 5e-4).
DEFAULT_INTERNAL_STEP = 1e-3


@dataclass(frozen=True)
class Spec:
    """Metadata of one model quantity."""

    name: str
    unit: str
    minimum: float
    maximum: float
    description: str
    source: str
    display_unit: str = ""

    def check(self, value):
        """Raise ValueError naming the quantity if ``value`` is not finite or out of range."""
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name} = {value!r} is not a number "
                             f"(allowed: {self.range_text()})") from None
        if not math.isfinite(value) or not self.minimum <= value <= self.maximum:
            raise ValueError(f"{self.name} = {value!r} {self.unit} is outside the allowed range "
                             f"{self.range_text()}")
        return value

    def range_text(self):
        return f"[{self.minimum:g}, {self.maximum:g}] {self.unit}"


_SPECS = (
    Spec("m", "kg", 1e-3, 1e4, "Mass of the poppet assembly (poppet, seat, retainer, stem, piston)",
         "identified"),
    Spec("k", "N/m", 0.0, 1e9, "Spring stiffness", "paper (measured 77,000 N/m)"),
    Spec("x_c", "m", 0.0, 1.0, "Initial spring compression at the seat (pre-compression)",
         "identified; derived from the crack condition at 18.32 bar gauge", "mm"),
    Spec("f", "N", 0.0, 1e6, "O-ring friction (Coulomb, opposes motion)", "paper (38 N)"),
    Spec("A_piston", "m2", 1e-6, 1.0, "Piston area on which the command pressure acts",
         "identified"),
    Spec("A_poppet", "m2", 0.0, 1.0, "Poppet area on which the upstream pressure acts",
         "derived: seat diameter 175 mm (paper Fig. 1c), pi/4 D_seat^2"),
    Spec("A_stem", "m2", 0.0, 1.0, "Cross-sectional area of the valve stem (Eqs. 5, 6, 8)",
         "identified"),
    Spec("A_piston1", "m2", 0.0, 1.0, "Piston area on which the oil pressure acts (Eqs. 7-9)",
         "derived: A_piston - A_stem (the annulus facing chamber 2)"),
    Spec("d_orifice", "m", 1e-5, 0.1, "Orifice diameter between chamber 2 and chamber 3",
         "paper (4 mm standard, 2 mm)", "mm"),
    Spec("C_d", "1", 1e-3, 1.0, "Orifice discharge coefficient", "paper (0.9)"),
    Spec("rho_oil", "kg/m3", 0.0, 2e4, "Oil density", "paper (1960 kg/m3)"),
    Spec("x_air", "m", 0.0, 1.0,
         "Initial air-column length: displacement at which oil reaches the orifice "
         "(x_air >= x_stroke: no oil)", "paper (15 mm)", "mm"),
    Spec("x_stroke", "m", 1e-4, 1.0, "Piston stroke to full opening (collar)", "paper (30 mm)",
         "mm"),
    Spec("p_ambient", "Pa", 0.0, 1e8, "Ambient pressure (downstream side, chamber 3), absolute",
         "paper (1 bar)", "bar"),
    Spec("g", "m/s2", 0.0, 100.0, "Gravitational acceleration (valve stem vertical)",
         "standard gravity"),
    Spec("h", "s", 1e-9, 1e-2, "Internal RK4 step (a step is shortened to end on an event, "
         "and in the oil phase where the damping is stiff)",
         "chosen by an accuracy study (docs/internal-step.md): Tables 1, 2 and 4 within "
         "0.005 % of the paper's 5e-6 s"),
)
SPECS = {spec.name: spec for spec in _SPECS}

#: Inputs of the model (absolute pressures).
INPUT_SPECS = {
    "p_command": Spec("p_command", "Pa", 0.0, 1e9, "Command-chamber pressure, absolute", "input",
                      "bar"),
    "p_upstream": Spec("p_upstream", "Pa", 0.0, 1e9, "Valve upstream pressure, absolute", "input",
                       "bar"),
}


def load_calibration(path=CALIBRATION_FILE):
    """The identified quantities and the reference command-pressure curve (a dict)."""
    with open(path, encoding="utf-8") as stream:
        return json.load(stream)


@dataclass(frozen=True)
class ValveParameters:
    """All parameters of the model, SI units (see ``SPECS`` for units and bounds).

    ``ValveParameters()`` is the paper's standard reference plus the identified values.
    Use ``with_changes(name=value, ...)`` for variants; it validates like the constructor.
    """

    m: float
    k: float
    x_c: float
    f: float
    A_piston: float
    A_poppet: float
    A_stem: float
    A_piston1: float
    d_orifice: float
    C_d: float
    rho_oil: float
    x_air: float
    x_stroke: float
    p_ambient: float
    g: float
    h: float

    def __post_init__(self):
        for spec in _SPECS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        if self.A_stem >= self.A_piston:
            raise ValueError(f"A_stem = {self.A_stem!r} m2 must be smaller than "
                             f"A_piston = {self.A_piston!r} m2")
        if self.A_piston1 > self.A_piston:
            raise ValueError(f"A_piston1 = {self.A_piston1!r} m2 must not exceed "
                             f"A_piston = {self.A_piston!r} m2")

    @classmethod
    def reference(cls, calibration=None):
        """The standard reference: paper values plus the identified quantities."""
        cal = load_calibration() if calibration is None else calibration
        ident = cal["identified"]
        return cls(
            m=ident["m"],
            k=77_000.0,
            x_c=ident["x_c"],
            f=38.0,
            A_piston=ident["A_piston"],
            A_poppet=math.pi / 4.0 * SEAT_DIAMETER ** 2,
            A_stem=ident["A_stem"],
            A_piston1=ident["A_piston1"],
            d_orifice=4e-3,
            C_d=0.9,
            rho_oil=1960.0,
            x_air=15e-3,
            x_stroke=30e-3,
            p_ambient=STANDARD_AMBIENT_PRESSURE,
            g=9.80665,
            h=DEFAULT_INTERNAL_STEP,
        )

    def with_changes(self, **changes):
        unknown = set(changes) - set(SPECS)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; known: {sorted(SPECS)}")
        return replace(self, **changes)

    def as_dict(self):
        return {fld.name: getattr(self, fld.name) for fld in fields(self)}

    # --- derived quantities -------------------------------------------------------------
    @property
    def orifice_area(self):
        """A_or = pi/4 d_orifice^2 (m2)."""
        return math.pi / 4.0 * self.d_orifice ** 2

    @property
    def c_oil(self):
        """Quadratic damping coefficient of the oil phase, N s2/m2 (Eq. 8)."""
        return oil_damping_coefficient(self.rho_oil, self.A_piston1, self.A_piston, self.A_stem,
                                       self.C_d, self.orifice_area)

    def crack_pressure_gauge(self, p_upstream=STANDARD_UPSTREAM_PRESSURE):
        """Command pressure (gauge, Pa) at which the poppet leaves the seat: F(t) = 0 in Eq. (12)."""
        return ((p_upstream - self.p_ambient) * self.A_poppet + self.f + self.m * self.g
                + self.k * self.x_c) / self.A_piston


def oil_damping_coefficient(rho_oil, A_piston1, A_piston, A_stem, C_d, A_orifice):
    """c_oil = rho_oil A_piston1 / 2 ((A_piston - A_stem) / (C_d A_or))^2 (paper Eq. 8).

    >>> round(oil_damping_coefficient(1960.0, 0.005, 0.0055, 0.0005, 0.9, 1.2566e-5))
    957761
    """
    return 0.5 * rho_oil * A_piston1 * ((A_piston - A_stem) / (C_d * A_orifice)) ** 2


def spring_precompression_for_crack(m, k, f, A_piston, A_poppet, g,
                                    crack_gauge=CRACK_PRESSURE_GAUGE,
                                    p_upstream_gauge=STANDARD_UPSTREAM_PRESSURE
                                    - STANDARD_AMBIENT_PRESSURE):
    """x_c that makes F(t) of Eq. (12) vanish at the crack pressure (m)."""
    return (crack_gauge * A_piston - p_upstream_gauge * A_poppet - f - m * g) / k
