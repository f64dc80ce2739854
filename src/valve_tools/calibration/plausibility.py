"""Is an identified valve buildable? Checks of the hardware a 175 mm-seat valve allows.

The fit's bounds (``families.VALVE_UNKNOWNS``) already encode the simplest limits; this
module states the reasoning and checks the spring, which couples several unknowns:

- poppet-assembly mass m: 1.5 to 15 kg. A steel poppet for a 175 mm seat (a disc of about
  180 mm, 10 mm thick, 2 kg) with stem, piston, seat and retainer is "a few kilograms";
- piston diameter: at least 82.2 mm, so that the spring has a positive preload at the crack
  condition (x_c > 0 in Eq. 12 needs A_piston p_crack > A_poppet 4 bar + f + m g), at most
  160 mm (the valve's bore is 170 mm; the housing around the piston is not much larger);
- stem diameter 10 to 70 mm, thinner than the piston;
- the spring (k = 77 kN/m, measured): a helical compression spring around the stem inside
  the piston's bore (chamber 2), loaded to F_max = k (x_c + x_stroke) at full stroke. It
  must fit the annulus (coil outer diameter D + d below the bore less 2 mm, inner D - d
  above the stem plus 2 mm), carry F_max at an admissible shear stress
  tau = 8 F_max D K_W / (pi d^3) <= ``TAU_ADMISSIBLE`` (K_W the Wahl factor), have at
  least 3 active coils for k = G d^4 / (8 D^3 n), and a free length (solid length
  (n + 2) d plus x_c, the stroke and 10 % of it as clash allowance) of at most
  ``FREE_LENGTH_MAX``.
"""

import math

G_STEEL = 79.3e9  # Pa, shear modulus of spring steel
TAU_ADMISSIBLE = 700e6  # Pa, about 0.45 of the tensile strength of oil-tempered wire
FREE_LENGTH_MAX = 0.30  # m, a spring housing at most about 1.7 seat diameters long
CLEARANCE = 2e-3  # m, radial play to the bore and to the stem (each side, on diameter)


def wahl(index):
    """Wahl factor K_W (1) of a spring index D / d."""
    return (4.0 * index - 1.0) / (4.0 * index - 4.0) + 0.615 / index


def spring_design(k, x_c, x_stroke, bore, stem):
    """The shortest spring that fits within the limits (else the least-stressed one that
    fits), as a dict (None if no wire and coil fit at all).

    Scans wire diameters d and mean coil diameters D; keys: d, D, coils, stress (Pa),
    free_length (m), ok (stress, coils and length within the limits).
    """
    force = k * (x_c + x_stroke)
    best = None
    for i in range(10, 401):
        d = i * 5e-5  # 0.5 to 20 mm
        lo, hi = stem + CLEARANCE + d, bore - CLEARANCE - d
        if hi <= lo:
            continue
        for jj in range(41):
            D = lo + (hi - lo) * jj / 40.0
            index = D / d
            if index < 3.0:
                continue
            coils = G_STEEL * d ** 4 / (8.0 * D ** 3 * k)
            stress = 8.0 * force * D * wahl(index) / (math.pi * d ** 3)
            free = (coils + 2.0) * d + x_c + 1.1 * x_stroke
            ok = stress <= TAU_ADMISSIBLE and coils >= 3.0 and free <= FREE_LENGTH_MAX
            key = (not ok, free if ok else stress)
            if best is None or key < best[0]:
                best = (key, {"d": d, "D": D, "coils": coils, "stress": stress,
                              "free_length": free, "ok": ok, "force": force})
    return None if best is None else best[1]


def check(params):
    """{check: (ok, text)} for a ValveParameters set."""
    bore = math.sqrt(4.0 * params.A_piston / math.pi)
    stem = math.sqrt(4.0 * params.A_stem / math.pi)
    out = {
        "mass": (1.5 <= params.m <= 15.0, f"m = {params.m:.3g} kg (1.5 to 15 kg)"),
        "piston": (0.0822 <= bore <= 0.160, f"D_piston = {bore * 1e3:.1f} mm (82.2 to 160 mm)"),
        "preload": (params.x_c > 0.0, f"x_c = {params.x_c * 1e3:.1f} mm, preload "
                    f"{params.k * params.x_c:.0f} N"),
    }
    spring = spring_design(params.k, params.x_c, params.x_stroke, bore, stem)
    if spring is None:
        out["spring"] = (False, "no coil fits between the stem and the bore")
    else:
        out["spring"] = (spring["ok"], (
            f"wire {spring['d'] * 1e3:.1f} mm on a {spring['D'] * 1e3:.0f} mm coil, "
            f"{spring['coils']:.1f} active coils, {spring['stress'] / 1e6:.0f} MPa at "
            f"{spring['force'] / 1e3:.1f} kN, free length {spring['free_length'] * 1e3:.0f} mm"))
    return out
