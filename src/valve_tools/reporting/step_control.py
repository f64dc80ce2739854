"""The step control's accuracy study as documents: ``docs/step-control.md`` (``markdown``)
and the README's paragraph (``readme_summary``, a ``valve-readme`` fact), both from the
figures ``valve_tools.studies.step_control`` computes and stores."""

import math
from pathlib import Path

from valve_tools.studies.step_control import (CRITERIA, EVENT_WINDOW, chosen_tolerance,
                                              summary)

DOC = Path(__file__).resolve().parents[3] / "docs" / "step-control.md"


def _sci(value):
    if value is None:
        return "-"
    if value == 0.0:
        return "0"
    return "inf" if math.isinf(value) else f"{value:.1e}"


def markdown(result):
    from valve_model import DEFAULT_INTERNAL_STEP, DEFAULT_TOLERANCE, TOLERANCE_RANGE
    from valve_model.integrator import RK4_DISC_LIMIT, RK4_REAL_LIMIT
    from valve_model.motion import MIN_STEP, STABILITY_MARGIN
    chosen = chosen_tolerance(result)
    crit = result["criteria"]
    lines = [
        "# The internal RK4 step control", "",
        "Written by `valve-step-study` (the study: `src/valve_tools/studies/step_control.py`; "
        "this document: `src/valve_tools/reporting/step_control.py`); the figures are in "
        "`docs/step-control.json`, the run times (which depend on the machine) in the "
        "untracked `study-out/step-control-timings.csv`.", "",
        "## What the step control does", "",
        "RK4 (the paper's Eqs. 13-30) is the propagated solution. Each step's local error is "
        "estimated with an embedded third-order companion that shares RK4's stages and adds "
        "K5 = a(t + h, x1, v1), the next step's K1 (FSAL: no extra evaluation while steps "
        "follow each other): err = h (K4 - K5) / 6 "
        "(`valve_model.integrator.rk4_embedded_step`). A step is accepted when",
        "",
        "- its error estimate is within `tolerance` max(|x|, `x_floor`) in x and "
        "`tolerance` max(|v|, `v_floor`) in v (defaults 1 mm and 1 cm/s);",
        "- it is within RK4's stability bound for the motion's Jacobian "
        "[[0, 1], [-k/m, -2 c |v| / m]] at its end state as well as at its start: "
        f"h 2 c |v| / m <= {RK4_REAL_LIMIT:.4f} for real eigenvalues, h sqrt(k/m) <= "
        f"{RK4_DISC_LIMIT:.4f} for complex ones (the nearest point of RK4's stability "
        "boundary in the left half-plane); a step is proposed at "
        f"{STABILITY_MARGIN:g} of the bound at its start, judged at the larger of |v| and "
        "sqrt(|F| / c), the speed the net force drives it towards;",
        "- x moved in the direction of motion.", "",
        "Otherwise it is redone shorter: h (0.9 err^(-1/4)), at least a fifth, or the "
        "stable step at its end. A step that would have to be shorter than "
        f"{MIN_STEP:g} s (times |t| beyond 1 s) fails the advance (`StepSizeError`; the "
        "FMU refuses the `fmi2DoStep` with `fmi2Error`, the state as it was). The next "
        "step is the accepted one times 0.9 err^(-1/4), at most five times it; the first "
        "step after an event or a change of the force is sized for the stiff transient it "
        "starts. `h` "
        f"(default {DEFAULT_INTERNAL_STEP:g} s) is the largest step; events are located "
        "exactly within a step as before. The tolerance is the host's "
        "(`fmi2SetupExperiment`, clamped to "
        f"[{TOLERANCE_RANGE[0]:g}, {TOLERANCE_RANGE[1]:g}]), else the parameter "
        f"`tolerance`, default {DEFAULT_TOLERANCE:g}, which the DefaultExperiment "
        "declares.", "",
        "## The study", "",
        f"Every configuration below runs at each tolerance and once as the reference "
        f"(h = {result['reference']['h']:g} s as the largest step, tolerance "
        f"{result['reference']['tolerance']:g}), on the plain model as the FMU runs it "
        "(the FMU is the plain model bit for bit: `tests/test_properties.py`): inputs "
        "held over each communication step, or the command as a function of time. "
        "Compared at every output point and event: max |dx| / stroke, max |dv| / peak |v|, "
        f"the worst |dv| / peak |v| within {EVENT_WINDOW * 1e3:g} ms (at least two output "
        "points) after an event, event times, the figures of Tables 1, 2 and 4 (the "
        "calibration's definitions, from the exact events), x within the stroke, the "
        "openings against the seatings, and the energy created (with held inputs: the "
        "largest excess of the kinetic and spring energy gained over the work of the "
        "pressures, relative to the sum of |F dx|).", "",
        f"Criteria: |dx| <= {crit['dx']:g} of the stroke, |dv| <= {crit['dv']:g} of the peak "
        f"velocity, event times within {crit['event_abs']:g} s + {crit['event_rel']:g} "
        f"relative and the same events as the reference, figures within "
        f"{crit['figures']:g} relative, x within [0, x_stroke], openings consistent with "
        f"the seatings, energy created at most {crit['energy']:g} of the work.", "",
        "### Worst case over the matrix, per tolerance", "",
        "| tolerance | all pass | max dx/stroke | max dv/peak | max dv/peak after an event "
        "| event time error / allowed | figures (rel.) | energy created | RK4 steps tried "
        "(of them rejected) | reference steps tried |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary(result):
        lines.append(
            f"| {s['tolerance']:g} | {'yes' if s['passes'] else 'no: ' + '; '.join(s['failing'])}"
            f" | {_sci(s['dx'][0])} | {_sci(s['dv'][0])} | {_sci(s['local_dv'][0])} "
            f"| {_sci(s['event_ratio'][0])} | {_sci(s['figure_error'][0])} "
            f"| {_sci(s['energy'][0])} | {s['steps']} ({s['rejected']}) "
            f"| {s['reference_steps']} |")
    lines += ["", f"Chosen: the loosest tolerance at which every configuration meets every "
              f"criterion: **{_sci(chosen) if chosen else 'none'}**; the model's default is "
              f"`DEFAULT_TOLERANCE` = {DEFAULT_TOLERANCE:g}.", ""]
    if chosen is not None:
        rows = result["rows"][repr(chosen)]
        lines += [f"### Every configuration at the chosen tolerance {chosen:g}", "",
                  "| configuration | dx/stroke | dv/peak | dv/peak after an event (where) "
                  "| events, worst time error (s) | figures (rel.) | x range (mm) "
                  "| openings ok | energy created | RK4 steps accepted (rejected) "
                  "| reference steps tried |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for key in result["configs"]:
            r = rows[key]
            events = (f"{r['events']}, {_sci(r['event_error'])}" if r["same_events"]
                      else "differ")
            lines.append(
                f"| {key} | {_sci(r['dx'])} | {_sci(r['dv'])} | {_sci(r['local_dv'])}"
                f" ({r['local_at'] or '-'}) | {events} | {_sci(r['figure_error'])} "
                f"| {r['x_range'][0] * 1e3:.3g} to {r['x_range'][1] * 1e3:.3g} "
                f"| {'yes' if r['openings_ok'] else 'no'} | {_sci(r['energy'])} "
                f"| {r['steps']} ({r['rejected']}) | {r['reference_steps']} |")
        lines.append("")
    return "\n".join(lines)


def readme_summary(result):
    """The README's paragraph on what the study found (``tests/test_step_control.py``
    checks that the README shows it)."""
    from valve_model import DEFAULT_TOLERANCE
    by_tolerance = {s["tolerance"]: s for s in summary(result)}
    s = by_tolerance[DEFAULT_TOLERANCE]
    looser = [t for t in by_tolerance if t > DEFAULT_TOLERANCE]
    text = (f"The accuracy study ([docs/step-control.md](docs/step-control.md), "
            f"`.venv/bin/valve-step-study`) runs {len(result['configs'])} configurations "
            f"(the published cases, fully filled with 2, 3 and 4 mm, no oil, x_air 5 and "
            f"7.5 mm, rho_oil halved, 2 and 3 layers, closings, a slow ramp, a command "
            f"oscillating around the crack pressure; communication steps 1e-5 to 1e-2 s "
            f"with inputs held and as functions of time; h up to its maximum) against the "
            f"paper's h = {result['reference']['h']:g} s at tolerance "
            f"{result['reference']['tolerance']:g}. At the default tolerance "
            f"{DEFAULT_TOLERANCE:g}, the loosest that meets every criterion, over all of "
            f"them: |dx| <= {s['dx'][0]:.1e} of the stroke (criterion {CRITERIA['dx']:g}), "
            f"|dv| <= {s['dv'][0]:.1e} of the peak speed (criterion {CRITERIA['dv']:g}) at "
            f"every output point, event times within {s['event_ratio'][0]:.2f} of the error "
            f"allowed ({CRITERIA['event_abs']:g} s + {CRITERIA['event_rel']:g} relative), "
            f"the figures of Tables 1, 2 and 4 within {s['figure_error'][0]:.1e} (relative; "
            f"criterion {CRITERIA['figures']:g}), x within the stroke, one opening per "
            f"seating, no energy created; {s['steps']} RK4 steps where the reference takes "
            f"{s['reference_steps']}.")
    if looser:
        nxt = by_tolerance[min(looser)]
        text += (f" At {min(looser):g} {len(nxt['failing'])} of them miss a criterion "
                 f"(the worst figure {nxt['figure_error'][0]:.1e}).")
    return text
