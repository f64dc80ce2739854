"""Is an identified valve buildable? The hardware a 175 mm-seat valve allows.

Three checks, each computed from the identified geometry (SI inside; every function
returns plain data):

- **the spring** (k = 77 kN/m, measured): a helical compression spring around the stem
  inside the piston's bore (chamber 2). ``spring_design`` finds the shortest one that fits
  the annulus (coil outer diameter D + d below the bore less ``CLEARANCE``, inner D - d
  above the stem plus ``CLEARANCE``), has at least 3 active coils n = G d^4 / (8 D^3 k),
  closed and ground ends (n + 2 coils, solid length (n + 2) d), a free length of solid
  length + x_c + x_stroke + ``CLASH`` (the coils still apart at full stroke), and whose
  Wahl-corrected shear stress tau = 8 F D K_W / (pi d^3) stays at or below
  ``TAU_ADMISSIBLE`` **at solid height** (F = k (L_free - L_solid)), hence at full stroke
  (F = k (x_c + x_stroke)) too;
- **the mass** of the poppet assembly: ``mass_bound`` adds up, with the generous
  dimensions of ``ASSEMBLY``, the steel poppet disc over the 175 mm seat, the seat and its
  retainer, the stem through chamber 2 to the poppet, the piston ring, the fastener, a
  third of the spring (its effective moving mass) and the oil column above the piston,
  which moves with it while air passes the orifice (phase 1). The fit keeps m at or below
  it (``families``: m is a share of this bound);
- **the command history**: ``valve_tools.calibration.pneumatics``.

The piston's lower limit (82.2 mm) is the positive preload at the crack condition (x_c > 0
in Eq. 12 needs A_piston p_crack > A_poppet 4 bar + f + m g).
"""

import math
from dataclasses import dataclass

import numpy as np

G_STEEL = 79.3e9  # Pa, shear modulus of spring steel
TAU_ADMISSIBLE = 700e6  # Pa, about 0.45 of the tensile strength of oil-tempered wire
FREE_LENGTH_MAX = 0.30  # m, a spring housing at most about 1.7 seat diameters long
CLEARANCE = 2e-3  # m, diametral play to the bore and to the stem
CLASH = 3e-3  # m, the coils' distance from solid at full stroke (10 % of the stroke)
STEEL_DENSITY = 7850.0  # kg/m3
PTFE_DENSITY = 2200.0  # kg/m3, the seat (Teflon, the paper)
MIN_COILS = 3.0


def wahl(index):
    """Wahl factor K_W of a spring index D / d (1)."""
    return (4.0 * index - 1.0) / (4.0 * index - 4.0) + 0.615 / index


def spring_design(k, x_c, x_stroke, bore, stem):
    """The shortest spring within the limits (module docstring), else the least stressed
    one that fits; None if no coil fits between stem and bore.

    Lengths in m, k in N/m, stresses in Pa, forces in N, mass in kg. Keys: d, D, coils
    (active), total_coils, solid_length, free_length, installed_length (at x = 0),
    full_stroke_length, force (at full stroke), force_solid, stress (at full stroke),
    stress_solid, mass, ok.
    """
    d = np.arange(10, 401)[:, None] * 5e-5  # 0.5 to 20 mm wire
    lo, hi = stem + CLEARANCE + d, bore - CLEARANCE - d
    D = lo + (hi - lo) * np.arange(41)[None, :] / 40.0
    with np.errstate(divide="ignore", invalid="ignore"):
        index = D / d
        coils = G_STEEL * d ** 4 / (8.0 * D ** 3 * k)
        solid = (coils + 2.0) * d
        free = solid + x_c + x_stroke + CLASH
        force_solid = k * (free - solid)
        stress_solid = 8.0 * force_solid * D * wahl(index) / (math.pi * d ** 3)
    fits = (hi > lo) & (index >= 3.0)
    ok = fits & (stress_solid <= TAU_ADMISSIBLE) & (coils >= MIN_COILS) & (free <= FREE_LENGTH_MAX)
    if not fits.any():
        return None
    if ok.any():
        i, j = np.unravel_index(np.argmin(np.where(ok, free, np.inf)), free.shape)
    else:
        i, j = np.unravel_index(np.argmin(np.where(fits, stress_solid, np.inf)), free.shape)
    dd, DD, n = float(d[i, 0]), float(D[i, j]), float(coils[i, j])
    force = k * (x_c + x_stroke)
    return {"d": dd, "D": DD, "coils": n, "total_coils": n + 2.0,
            "solid_length": float(solid[i, j]), "free_length": float(free[i, j]),
            "installed_length": float(free[i, j]) - x_c,
            "full_stroke_length": float(free[i, j]) - x_c - x_stroke,
            "force": force, "force_solid": float(force_solid[i, j]),
            "stress": 8.0 * force * DD * wahl(DD / dd) / (math.pi * dd ** 3),
            "stress_solid": float(stress_solid[i, j]),
            "mass": STEEL_DENSITY * math.pi * dd ** 2 / 4.0 * math.pi * DD * (n + 2.0),
            "ok": bool(ok[i, j])}


@dataclass(frozen=True)
class AssemblyDimensions:
    """The generous (heavy-end) dimensions of the poppet assembly's parts (m), for the
    upper bound of its mass; the diameters of piston and stem are the identified ones."""

    disc_overhang: float = 5e-3  # poppet disc radius beyond the 175 mm seat (Fig. 1c)
    #: 2.5 times what plate theory asks: 4 bar on a simply supported 175 mm steel disc at
    #: 200 MPa needs t = sqrt(3 (3 + nu) p a^2 / (8 sigma)) = 6 mm
    disc_thickness: float = 15e-3
    retainer_width: float = 15e-3  # radial, inside the seat diameter
    retainer_thickness: float = 10e-3
    seat_section: float = 10e-3 * 6e-3  # m2, the PTFE seat ring's cross-section
    #: beyond chamber 2: top wall with the stem's O-ring gland, and the poppet's hub
    stem_extra: float = 80e-3
    piston_thickness: float = 25e-3  # two O-ring grooves (O-rings 3 and 4)
    fastener: float = 0.2  # kg, nut and washer


ASSEMBLY = AssemblyDimensions()


def _ring(outer, inner, thickness, density=STEEL_DENSITY):
    return density * math.pi / 4.0 * (outer ** 2 - inner ** 2) * thickness


def mass_terms(params, spring, dims=ASSEMBLY):
    """[(part, mass kg, how)] of the mass bound for ``params`` (its D_seat, D_piston,
    D_stem, x_air, rho_oil) and its ``spring_design``."""
    seat = params.D_seat
    disc = seat + 2.0 * dims.disc_overhang
    chamber = spring["installed_length"]  # chamber 2 at x = 0: the installed spring
    stem_length = chamber + dims.piston_thickness + dims.stem_extra
    annulus = params.A_piston - params.A_stem
    oil = max(annulus * (chamber - params.x_air) - spring["mass"] / STEEL_DENSITY, 0.0)
    return [
        ("poppet disc", _ring(disc, 0.0, dims.disc_thickness),
         f"steel, {disc * 1e3:.0f} mm x {dims.disc_thickness * 1e3:.0f} mm"),
        ("seat retainer", _ring(seat, seat - 2.0 * dims.retainer_width, dims.retainer_thickness),
         f"steel ring {seat * 1e3:.0f}/{(seat - 2 * dims.retainer_width) * 1e3:.0f} mm x "
         f"{dims.retainer_thickness * 1e3:.0f} mm"),
        ("seat", PTFE_DENSITY * math.pi * seat * dims.seat_section,
         f"PTFE ring on {seat * 1e3:.0f} mm, {dims.seat_section * 1e6:.0f} mm2 section"),
        ("stem", _ring(params.D_stem, 0.0, stem_length),
         f"steel, {params.D_stem * 1e3:.1f} mm x {stem_length * 1e3:.0f} mm (chamber 2, "
         f"piston, {dims.stem_extra * 1e3:.0f} mm to the poppet)"),
        ("piston", _ring(params.D_piston, params.D_stem, dims.piston_thickness),
         f"steel ring {params.D_piston * 1e3:.1f}/{params.D_stem * 1e3:.1f} mm x "
         f"{dims.piston_thickness * 1e3:.0f} mm"),
        ("fastener", dims.fastener, "nut and washer"),
        ("spring, a third", spring["mass"] / 3.0,
         f"third of {spring['mass']:.2f} kg (the designed spring)"),
        ("oil moving with the piston", params.rho_oil * oil,
         f"{oil * 1e6:.0f} cm3: annulus x ({chamber * 1e3:.0f} - {params.x_air * 1e3:.0f}) mm "
         "less the spring's wire"),
    ]


def _spring_for(params):
    bore = math.sqrt(4.0 * params.A_piston / math.pi)
    stem = math.sqrt(4.0 * params.A_stem / math.pi)
    return spring_design(params.k, params.x_c, params.x_stroke, bore, stem)


def mass_bound(params, dims=ASSEMBLY):
    """(m_max kg, terms, spring) for ``params`` (x_c as given); None if no spring fits."""
    spring = _spring_for(params)
    if spring is None:
        return None
    terms = mass_terms(params, spring, dims)
    return sum(t[1] for t in terms), terms, spring


def check(params):
    """{check: dict with "ok" and its values (SI)} for a ValveParameters set: the mass
    against its bound (with the terms), the piston's limits, the preload, the spring."""
    bore = math.sqrt(4.0 * params.A_piston / math.pi)
    bound = mass_bound(params)
    spring = None if bound is None else bound[2]
    return {
        "mass": {"ok": bound is not None and params.m <= bound[0] * (1.0 + 1e-9),
                 "m": params.m, "bound": None if bound is None else bound[0],
                 "terms": [] if bound is None else bound[1]},
        "piston": {"ok": 0.0822 <= bore <= 0.160, "D_piston": bore, "lower": 0.0822,
                   "upper": 0.160},
        "preload": {"ok": params.x_c > 0.0, "x_c": params.x_c, "preload": params.k * params.x_c},
        "spring": {"ok": False, "fits": False} if spring is None else dict(
            spring, fits=True, limit=TAU_ADMISSIBLE),
    }
