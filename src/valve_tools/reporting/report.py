"""The validation report: the FMU against the paper's Tables 1, 2 and 4 and Figs. 6-9.

``valve-report --fmu valve.fmu --output report/`` runs ``valve.fmu`` through fmpy, each
run in a fresh process (``fmu_run.simulate(..., fresh_process=True)``) so that the FMU
uses the model bundled in its ``resources/``, for every published case
(``reference.CASES``) under the reference command-pressure history, measures each opening
(``metrics.measure_opening``), runs a step-size study of the internal RK4 step ``h``
(the paper's Fig. 7) and writes a self-contained folder:

- ``report.md`` and ``report.html`` (the same content; the HTML embeds its images, links
  nothing outside itself),
- the PNG figures (Figs. 6, 7, 8, 9 and Table 4's cases),
- ``report.json``: every number in the report, with the settings that produced it.

``--quick`` is a coarse variant for the tests: communication step 1e-4 s instead of 1e-5 s
for the published cases, and a shorter step study (h down to 9.8e-7 s instead of 1.2e-7 s).
"""

import argparse
import base64
import hashlib
import html
import json
import math
import re
import subprocess
import sys
import time
import zipfile
from dataclasses import asdict, dataclass, fields
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from valve_tools.running import bundle
from valve_tools.studies import validate
from valve_tools.running.fmu_run import simulate
from valve_tools.figures.metrics import OIL_PHASE, FULLY_OPEN, measure_opening
from valve_tools.figures.reference import ALL_FIGURES, CASES, TABLE_1, TABLE_2, TABLE_3, TABLE_4

REPO = Path(__file__).resolve().parents[3]
TABLE_1_KEYS = tuple(fig.key for fig in TABLE_1)
TABLE_2_KEYS = tuple(fig.key for fig in TABLE_2)
TABLE_4_KEYS = tuple(fig.key for fig in TABLE_4)
_CASE_SHORT = {"no_oil": "no oil", "full_oil": "chamber 2 fully filled"}
CASE_TITLES = {
    "4mm": "4 mm orifice, x_air = 15 mm",
    "2mm": "2 mm orifice, x_air = 15 mm",
    "no_oil": "no oil in chamber 2 (x_air = 30 mm), 4 mm orifice",
    "full_oil": "chamber 2 fully filled with oil (x_air = 0), 4 mm orifice",
}
PAPER_STEP = 5e-6  # s, the paper's RK4 step


@dataclass(frozen=True)
class Settings:
    """How finely the report runs the FMU."""

    mode: str
    reference_step: float  # communication step of the published cases, s
    stop_time: float  # of the published cases, s
    study_comm_step: float  # communication step of the step study, s (the largest h)
    study_max_n: int  # the finest h is study_comm_step / study_max_n
    comm_steps: tuple  # communication steps of the input-hold check (4 mm, default h)

    @property
    def study_divisions(self):
        """n with h = study_comm_step / n: about 2^(k/2), integers so that h divides the step."""
        out, k = [], 0
        while True:
            n = int(round(2.0 ** (k / 2.0)))
            if n > self.study_max_n:
                return out
            if not out or n != out[-1]:
                out.append(n)
            k += 1

    @property
    def study_steps(self):
        return [self.study_comm_step / n for n in self.study_divisions]


FULL = Settings("full", validate.REFERENCE_INTERVAL, validate.REFERENCE_STOP_TIME, 1e-3, 8192,
                (1e-3, 1e-4, 1e-5))
QUICK = Settings("quick", 1e-4, validate.REFERENCE_STOP_TIME, 1e-3, 1024, (1e-3, 1e-4))


def _log(message):
    print(message, file=sys.stderr, flush=True)


# --- runs -----------------------------------------------------------------------------
def run_cases(fmu, command_csv, settings, log=_log):
    """Figures keyed like ``reference.ALL_FIGURES``, the runs and their ``OpeningFigures``.

    Tables 1 and 2 come from ``validate.run_reference_cases``; the cases it does not run
    (Table 4's) are run here the same way (fresh process, same CSV and steps).
    """
    started = time.perf_counter()
    figures, runs = validate.run_reference_cases(fmu, command_csv,
                                                 output_interval=settings.reference_step,
                                                 stop_time=settings.stop_time)
    log(f"  reference cases {sorted(runs)}: {time.perf_counter() - started:.1f} s")
    for case, changes in CASES.items():
        if case not in runs:
            started = time.perf_counter()
            runs[case] = simulate(fmu, str(command_csv), stop_time=settings.stop_time,
                                  output_interval=settings.reference_step,
                                  start_values=dict(changes), fresh_process=True)
            log(f"  case {case}: {time.perf_counter() - started:.1f} s")
    per_case = {case: measure_opening(runs[case]) for case in CASES}
    figures = dict(figures)
    figures.setdefault("duration_no_oil", per_case["no_oil"].duration)
    figures.setdefault("duration_full_oil", per_case["full_oil"].duration)
    return figures, runs, per_case


def oil_phase_speed(traj):
    """Largest sampled velocity in the oil phase (m/s), or None."""
    v = traj.v[traj.phase == OIL_PHASE]
    return float(np.max(v)) if v.size else None


def model_parameters(params):
    """``valve_model.ValveParameters`` of a run's parameter values (``extra["parameters"]``,
    which also holds the inputs' start values: those are left out).

    The model's own derived quantities come from it (``c_oil``: Eq. 8 with the orifice
    area), rather than being derived a second time here. Every FMU run of the report is made
    in a fresh process, so importing ``valve_model`` here does not change which copy the FMU
    runs.
    """
    from valve_model import ValveParameters
    return ValveParameters(**{f.name: params[f.name] for f in fields(ValveParameters)})


def _stiffness_limit():
    from valve_model.motion import STIFFNESS_LIMIT
    return STIFFNESS_LIMIT


def cap_onset_estimate(traj):
    """An *estimate*, for display, of the internal step h (s) above which the model's
    oil-phase step cap acts in this run; None without an oil phase.

    The cap is the model's rule (``valve_model.motion``): an oil-phase step h is shortened
    where 2 c s h / m > STIFFNESS_LIMIT, s = max(|v|, sqrt(|F| / c)), F the net force. The
    estimate is the h at which that ratio reaches the limit for s = the largest *sampled*
    oil-phase speed, with m and
    c = c_oil from ``ValveParameters``. It ignores the force term, which can exceed |v|
    briefly after the velocity reset (the cap can act there a little below the estimate).
    The report uses it to mark the step-study runs that are capped, to keep them out of the
    observed order, and in Fig. 7.
    """
    v_max = oil_phase_speed(traj)
    if not v_max:
        return None
    params = model_parameters(traj.extra["parameters"])
    return _stiffness_limit() * params.m / (2.0 * params.c_oil * v_max)


def stroke_extrapolation_error(traj):
    """Bound on the error of the sampled full-stroke instant (s), or None.

    ``metrics`` locates the full stroke by extrapolating linearly from the last sample
    before it; the neglected term is a dt^2 / (2 v), with a from the last two samples.
    """
    full = np.flatnonzero(traj.phase == FULLY_OPEN)
    if not full.size or full[0] < 3:
        return None
    j = int(full[0])
    v0, v1 = traj.v[j - 1], traj.v[j - 2]
    if v0 <= 0.0:
        return None
    dt = (traj.x_stroke - traj.x[j - 1]) / v0
    acc = (v0 - v1) / (traj.time[j - 1] - traj.time[j - 2])
    return float(abs(0.5 * acc * dt * dt / v0))


def first_held(traj):
    """Instant (s) of the first sample in phase "fully open" (held at the collar), or None.

    ``metrics`` takes the full stroke at the first arrival at x_stroke (from ``x_max``);
    with no oil the poppet is not held there at once, and this is when it first is.
    """
    j = np.flatnonzero(traj.phase == FULLY_OPEN)
    return float(traj.time[j[0]]) if j.size else None


def held_later(traj, fig):
    """``first_held`` if it comes more than one sample after the measured full stroke."""
    held = first_held(traj)
    if held is None or fig.t_full is None or len(traj.time) < 2:
        return None
    return held if held > fig.t_full + (traj.time[1] - traj.time[0]) else None


def crack_quantization(traj):
    """Pressure step (Pa) between the held samples around the crack instant, or None."""
    moving = np.flatnonzero(traj.x > 0.0)
    if not moving.size or moving[0] < 2:
        return None
    j = int(moving[0])
    return float(abs(traj.p_command[j - 1] - traj.p_command[j - 2]))


def three_point_order(h, d):
    """Order p of D(h) = D* + C h^p from three runs h[0] > h[1] > h[2] with D values d.

    Solves (D0 - D1) / (D1 - D2) = (h0^p - h1^p) / (h1^p - h2^p) (for a constant ratio r
    this is p = log(ratio) / log r); None if the differences do not shrink monotonically.
    """
    d01, d12 = d[0] - d[1], d[1] - d[2]
    if d01 == 0.0 or d12 == 0.0 or (d01 > 0) != (d12 > 0):
        return None
    ratio = d01 / d12
    a, b = h[0] / h[1], h[2] / h[1]

    def g(p):
        return (a ** p - 1.0) / (1.0 - b ** p) - ratio

    lo, hi = 1e-3, 30.0
    if g(lo) > 0.0 or g(hi) < 0.0:
        return None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if g(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def rounding_level(t_event, t_open, h):
    """Estimate of the accumulated rounding of an event instant (s): eps * t * N steps."""
    if t_event is None or t_open is None:
        return None
    return float(np.finfo(float).eps * abs(t_event) * (t_event - t_open) / h)


def observed_orders(h, values, floors, h_limit=None):
    """Three-point orders of successive runs, and which of them are asymptotic.

    ``values[i]`` measured at ``h[i]`` (h decreasing), ``floors[i]`` the rounding level
    of run i. Triple (i-1, i, i+1) is *asymptotic* if its coarsest step is at most
    ``h_limit`` (if given) and both of its successive differences exceed the rounding
    level of the finer run. Returns (orders indexed by the middle run, indices used,
    median of the asymptotic orders or None).
    """
    orders, used = [None] * len(h), []
    for i in range(1, len(h) - 1):
        orders[i] = three_point_order(h[i - 1:i + 2], values[i - 1:i + 2])
        big = all(abs(values[j] - values[j + 1]) > floors[j + 1] for j in (i - 1, i))
        fine = h_limit is None or h[i - 1] <= h_limit * (1.0 + 1e-12)
        if orders[i] is not None and big and fine:
            used.append(i)
    median = float(np.median([orders[i] for i in used])) if used else None
    return orders, used, median


def step_study(fmu, command_csv, settings, ref_traj, log=_log):
    """Opening duration (4 mm) against the internal step h, through the FMU (Fig. 7)."""
    comm = settings.study_comm_step
    ref = measure_opening(ref_traj)
    t_last = ref.t_full if ref.t_full is not None else settings.stop_time
    stop = math.ceil((t_last + 0.02) / comm - 1e-9) * comm
    base = dict(CASES["4mm"])
    rows = []
    started = time.perf_counter()
    for n, h in zip(settings.study_divisions, settings.study_steps):
        traj = simulate(fmu, str(command_csv), stop_time=stop, output_interval=comm,
                        start_values={**base, "h": h}, fresh_process=True)
        fig = measure_opening(traj)
        if fig.duration is None or fig.t_switch is None:
            raise RuntimeError(f"the step study's 4 mm opening at h = {h:g} s did not reach "
                               f"full stroke by {stop:g} s")
        rows.append({"n": n, "h": h, "duration": fig.duration, "t_open": fig.t_open,
                     "t_switch": fig.t_switch, "t_full": fig.t_full,
                     "fmu_seconds": traj.extra["wall_time"],
                     "rounding": rounding_level(fig.t_full, fig.t_open, h),
                     "switch_rounding": rounding_level(fig.t_switch, fig.t_open, h),
                     "stroke_extrapolation": stroke_extrapolation_error(traj)})
    default_traj = simulate(fmu, str(command_csv), stop_time=stop, output_interval=comm,
                            start_values=base, fresh_process=True)
    default = measure_opening(default_traj)
    h_default = default_traj.extra["parameters"]["h"]
    check_2mm = {"h": [h_default, h_default / 4.0], "durations": []}
    for h in check_2mm["h"]:
        traj = simulate(fmu, str(command_csv), stop_time=settings.stop_time,
                        output_interval=comm, start_values={**CASES["2mm"], "h": h},
                        fresh_process=True)
        check_2mm["durations"].append(measure_opening(traj).duration)
    d2 = check_2mm["durations"]
    check_2mm["difference"] = None if None in d2 else d2[0] - d2[1]
    log(f"  step study, {len(rows) + 3} runs: {time.perf_counter() - started:.1f} s")
    hs = [r["h"] for r in rows]
    dur = [r["duration"] for r in rows]
    tsw = [r["t_switch"] for r in rows]
    h_cap = cap_onset_estimate(ref_traj)
    orders, used, order = observed_orders(hs, dur, [r["rounding"] for r in rows], h_cap)
    orders_sw, used_sw, order_sw = observed_orders(hs, tsw,
                                                   [r["switch_rounding"] for r in rows])
    for i, row in enumerate(rows):
        last = i + 1 == len(rows)
        row["difference"] = None if last else dur[i] - dur[i + 1]
        row["order"] = orders[i]
        row["switch_difference"] = None if last else tsw[i] - tsw[i + 1]
        row["switch_order"] = orders_sw[i]
        row["cap_active"] = bool(h_cap is not None and row["h"] > h_cap)
        row["below_rounding"] = bool(not last and abs(row["difference"])
                                     <= rows[i + 1]["rounding"])
        row["used_for_order"] = i in used
        row["switch_used"] = i in used_sw
    used_orders = [orders[i] for i in used]
    return {
        "comm_step": comm, "stop_time": stop, "case": "4mm", "h": hs, "duration": dur,
        "t_switch": tsw, "rows": rows, "h_cap_estimate": h_cap,
        "v_max_oil": oil_phase_speed(ref_traj),
        "c_oil": model_parameters(ref_traj.extra["parameters"]).c_oil,
        "mass": ref_traj.extra["parameters"]["m"],
        "order": order, "order_range": ([min(used_orders), max(used_orders)]
                                        if used_orders else None),
        "order_used_h": [hs[i] for i in used],
        "order_switch": order_sw, "order_switch_used_h": [hs[i] for i in used_sw],
        "order_anchor": (hs[used[0]], abs(dur[used[0]] - dur[-1])) if used else None,
        "h_default": h_default, "duration_default": default.duration,
        "default_minus_finest": (None if default.duration is None
                                 else default.duration - dur[-1]),
        "check_2mm": check_2mm,
        "default_traj": default_traj, "default_figures": default,
    }


def comm_step_study(fmu, command_csv, settings, runs, study, log=_log):
    """4 mm opening at the default h for several communication steps (input hold)."""
    out = []
    started = time.perf_counter()
    for comm in settings.comm_steps:
        if math.isclose(comm, settings.reference_step):
            traj = runs["4mm"]
        elif math.isclose(comm, study["comm_step"]):
            traj = study["default_traj"]
        else:
            traj = simulate(fmu, str(command_csv), stop_time=settings.stop_time,
                            output_interval=comm, start_values=dict(CASES["4mm"]),
                            fresh_process=True)
        fig = measure_opening(traj)
        out.append({"comm_step": comm, "t_open": fig.t_open, "crack_pressure": fig.crack_pressure,
                    "duration": fig.duration, "rate_end_phase1": fig.rate_end_phase1,
                    "rate_phase2": fig.rate_phase2})
    log(f"  communication-step check: {time.perf_counter() - started:.1f} s")
    return out


# --- Table 3 -------------------------------------------------------------------------
#: The readings of Table 3 the calibration adopts (first) and the alternatives reported.
TABLE3_READINGS = {"k": ("x_c", "preload"), "p_upstream": ("absolute", "gauge")}


def table3_cases(params):
    """[(row key, reading, start values, upstream Pa abs)] of every Table 3 row.

    ``params``: the FMU's reference parameters (SI). Readings: k with x_c held or the
    preload k x_c held; p_upstream reduced as absolute or as gauge pressure.
    """
    from valve_model import STANDARD_UPSTREAM_PRESSURE as P_UP
    out = []
    for row in TABLE_3:
        scale = 1.0 + row.fraction
        if row.quantity == "k":
            k = scale * params["k"]
            out.append((row.key, "x_c", {"k": k}, P_UP))
            out.append((row.key, "preload", {"k": k, "x_c": params["k"] * params["x_c"] / k},
                        P_UP))
        elif row.quantity == "p_upstream":
            out.append((row.key, "absolute", {}, scale * P_UP))
            amb = params["p_ambient"]
            out.append((row.key, "gauge", {}, amb + scale * (P_UP - amb)))
        else:
            out.append((row.key, None, {row.quantity: scale * params[row.quantity]}, P_UP))
    return out


def table3_study(fmu, curve, settings, params, log=_log):
    """Every Table 3 row through the FMU (fresh processes): duration and effect per reading.

    The command pressure is the bundled history sampled at the communication points (the
    CSV cannot carry a varied upstream pressure), the baseline run the same way.
    """
    started = time.perf_counter()

    def duration(start_values, p_up):
        traj = simulate(fmu, curve, p_up, stop_time=settings.stop_time,
                        output_interval=settings.reference_step,
                        start_values=dict(start_values), fresh_process=True)
        return measure_opening(traj).duration

    from valve_model import STANDARD_UPSTREAM_PRESSURE
    base = duration({}, STANDARD_UPSTREAM_PRESSURE)
    rows = []
    for key, reading, start_values, p_up in table3_cases(params):
        d = duration(start_values, p_up)
        rows.append({"key": key, "reading": reading, "start_values": start_values,
                     "p_upstream": p_up, "duration": d,
                     "effect": None if d is None or base is None else d / base - 1.0})
    log(f"  Table 3: {len(rows) + 1} runs, {time.perf_counter() - started:.1f} s")
    return {"baseline_duration": base, "rows": rows,
            "communication_step": settings.reference_step}


def _table3(doc, ctx):
    from valve_tools.figures.reference import TABLE_3_ROWS
    study, bundled = ctx["table3"], ctx["bundled"]
    predictions = bundled.get("predictions", {})
    doc.heading(2, "Table 3: the paper's parameter study")
    doc.para("Each quantity reduced from the standard reference (4 mm, x_air = 15 mm, "
             "k = 77,000 N/m, rho_oil = 1960 kg/m3, 5 bar absolute upstream), one at a time, "
             "under the same command-pressure history; the effect is the relative change of "
             "the opening duration, measured through this FMU (baseline "
             f"{_num(study['baseline_duration'], '.5f')} s, communication step "
             f"{study['communication_step']:g} s). Readings adopted by the calibration: the "
             "spring row with the pre-compression x_c held (same hardware), the upstream row "
             "as absolute pressure (the paper states 5 bar absolute); the other reading is "
             "given beside. Withheld rows (our copy of the paper keeps them as an independent "
             "check) show the calibration's prediction with its 95 % ranges (figures' "
             "rounding / model misfit; `docs/calibration-results.md`).")
    by = {}
    for r in study["rows"]:
        by[(r["key"], r["reading"])] = r["effect"]
    rows = []
    for row in TABLE_3:
        readings = TABLE3_READINGS.get(row.quantity, (None,))
        ours = by.get((row.key, readings[0]))
        other = "-" if len(readings) == 1 else (
            f"{readings[1]}: {_num(None if by.get((row.key, readings[1])) is None else 100 * by[(row.key, readings[1])], '+.2f')} %")
        if row.withheld:
            pkey = row.key if len(readings) == 1 else f"{row.key}:{readings[0]}"
            pred = predictions.get(pkey)
            paper = "withheld"
            if pred:
                lo, hi = pred["range_rounding"]
                lo2, hi2 = pred["range_misfit"]
                prediction = (f"{100 * pred['value']:+.2f} % ({100 * lo:+.2f} to {100 * hi:+.2f}; "
                              f"{100 * lo2:+.2f} to {100 * hi2:+.2f})")
            else:
                prediction = "-"
            diff = "-"
        else:
            paper = f"{100 * row.effect:+.2f} %"
            prediction = "-"
            diff = "-" if ours is None else f"{100 * (ours - row.effect):+.2f} pp"
        rows.append((TABLE_3_ROWS[row.key].label, paper,
                     "-" if ours is None else f"{100 * ours:+.2f} %", diff, prediction, other))
    doc.table(("row", "paper", "this FMU", "diff. to paper", "prediction (ranges)",
               "other reading"), rows,
              "Table 3: effect of each reduction on the opening duration (4 mm)")


# --- provenance and assumptions -------------------------------------------------------
def fmu_provenance(fmu):
    from fmpy import read_model_description
    import fmpy
    md = read_model_description(str(fmu))
    data = Path(fmu).read_bytes()
    member = bundle.member(bundle.package_of(fmu), *bundle.CALIBRATION)
    with zipfile.ZipFile(fmu) as archive:
        names = set(archive.namelist())
        bundled = json.loads(archive.read(member)) if member in names else None
    return {"path": str(Path(fmu).resolve()), "sha256": hashlib.sha256(data).hexdigest(),
            "bytes": len(data), "guid": md.guid, "model_name": md.modelName,
            "generation_tool": md.generationTool, "fmpy": fmpy.__version__,
            "bundled_calibration": bundled}


def git_commit():
    try:
        out = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def command_curve(calibration):
    """The calibration's reference command-pressure history (``command.reference_history``)."""
    from valve_model.command import reference_history
    return reference_history(calibration)


def read_csv(path):
    table = np.genfromtxt(path, delimiter=",", names=True, dtype=float, encoding="utf-8")
    return np.atleast_1d(table["time"]), np.atleast_1d(table["p_command"])


def csv_deviation(times, pressures, curve):
    """Largest |CSV - curve| (Pa): at the CSV's own samples, and between them.

    fmpy interpolates the CSV linearly, so between samples the FMU is given the chord, not
    the curve. The second figure is that interpolation error, measured at the midpoint of
    every sample interval (None for a single sample).
    """
    at_samples = float(np.max(np.abs(pressures - np.array([curve(float(t)) for t in times]))))
    if len(times) < 2:
        return at_samples, None
    mid_t = 0.5 * (times[1:] + times[:-1])
    mid_p = 0.5 * (pressures[1:] + pressures[:-1])
    between = float(np.max(np.abs(mid_p - np.array([curve(float(t)) for t in mid_t]))))
    return at_samples, between


def metric_definitions():
    """The bullet list of definitions in ``metrics``' docstring, one string per figure."""
    from valve_tools.figures import metrics
    text = metrics.__doc__.split("The definitions:", 1)[-1]
    items, current = [], None
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("- "):
            if current:
                items.append(current)
            current = stripped[2:]
        elif stripped and current is not None:
            current += " " + stripped
        elif not stripped and current:
            items.append(current)
            current = None
    if current:
        items.append(current)
    return [re.sub(r"``([^`]+)``", r"`\1`", item) for item in items]


def _repo_calibration():
    path = REPO / "fmu_src" / "valve_model" / "reference_calibration.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


# --- documents: one content, two renderings -------------------------------------------
class Document:
    """Blocks of a report, rendered as Markdown and as self-contained HTML.

    Text uses a tiny inline subset: `code` and **bold**.
    """

    def __init__(self, title):
        self.title = title
        self.blocks = []

    def heading(self, level, text):
        self.blocks.append(("h", level, text))

    def para(self, text):
        self.blocks.append(("p", text))

    def bullets(self, items):
        self.blocks.append(("ul", list(items)))

    def table(self, header, rows, caption=None):
        self.blocks.append(("table", tuple(header), [tuple(map(str, r)) for r in rows],
                            caption))

    def image(self, filename, caption):
        self.blocks.append(("img", filename, caption))

    def code(self, text):
        self.blocks.append(("pre", text))

    # Markdown
    def markdown(self):
        out = [f"# {self.title}", ""]
        for block in self.blocks:
            kind = block[0]
            if kind == "h":
                out += [f"{'#' * block[1]} {block[2]}", ""]
            elif kind == "p":
                out += [block[1], ""]
            elif kind == "ul":
                out += [f"- {item}" for item in block[1]] + [""]
            elif kind == "table":
                _, header, rows, caption = block
                if caption:
                    out += [caption, ""]
                out.append("| " + " | ".join(header) + " |")
                right = _numeric_columns(header, rows)
                out.append("|" + "|".join("---:" if r else "---" for r in right) + "|")
                out += ["| " + " | ".join(row) + " |" for row in rows]
                out.append("")
            elif kind == "img":
                out += [f"![{block[2]}]({block[1]})", "", f"*{block[2]}*", ""]
            elif kind == "pre":
                out += ["```", block[1], "```", ""]
        return "\n".join(out)

    # HTML
    @staticmethod
    def _inline(text):
        text = html.escape(text, quote=False)
        text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
        return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", text)

    def html(self, folder):
        parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
                 f"<title>{html.escape(self.title)}</title>", f"<style>{_CSS}</style>",
                 "</head>", "<body>", f"<h1>{self._inline(self.title)}</h1>"]
        for block in self.blocks:
            kind = block[0]
            if kind == "h":
                parts.append(f"<h{block[1]}>{self._inline(block[2])}</h{block[1]}>")
            elif kind == "p":
                parts.append(f"<p>{self._inline(block[1])}</p>")
            elif kind == "ul":
                parts.append("<ul>" + "".join(f"<li>{self._inline(i)}</li>" for i in block[1])
                             + "</ul>")
            elif kind == "table":
                _, header, rows, caption = block
                cells = "".join(f"<th>{self._inline(h)}</th>" for h in header)
                right = _numeric_columns(header, rows)
                body = "".join("<tr>" + "".join(
                    f'<td class="{"r" if right[i] else "l"}">{self._inline(c)}</td>'
                    for i, c in enumerate(row)) + "</tr>" for row in rows)
                cap = f"<caption>{self._inline(caption)}</caption>" if caption else ""
                parts.append(f"<table>{cap}<thead><tr>{cells}</tr></thead>"
                             f"<tbody>{body}</tbody></table>")
            elif kind == "img":
                data = base64.b64encode((Path(folder) / block[1]).read_bytes()).decode("ascii")
                parts.append(f'<figure><img alt="{html.escape(block[2])}" '
                             f'src="data:image/png;base64,{data}">'
                             f"<figcaption>{self._inline(block[2])}</figcaption></figure>")
            elif kind == "pre":
                parts.append(f"<pre>{html.escape(block[1])}</pre>")
        parts += ["</body>", "</html>", ""]
        return "\n".join(parts)


_NUMBER = re.compile(r"^\(?[-+]?(\d[\d.,]*(e[-+]?\d+)?|\.\d+)( ?%)?\)?$|^-$")


def _numeric_columns(header, rows):
    """True for the columns whose cells are all numbers (right-aligned)."""
    return [bool(rows) and all(_NUMBER.match(row[i].split(" (")[0].strip()) for row in rows)
            for i in range(len(header))]


_CSS = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;"
        "line-height:1.45;color:#222}table{border-collapse:collapse;margin:1em 0}"
        "th,td{border:1px solid #bbb;padding:.25em .6em}th{background:#eef2f7}"
        "td.r{text-align:right;font-variant-numeric:tabular-nums}caption{text-align:left;"
        "font-weight:bold;padding:.3em 0}figure{margin:1.5em 0}img{max-width:100%}"
        "figcaption{font-style:italic;font-size:.9em}code,pre{background:#f4f4f4}"
        "pre{padding:.6em;overflow-x:auto}")


# --- formatting helpers ---------------------------------------------------------------
def _order_cell(order, used):
    if order is None:
        return "-"
    return f"{order:.2f}" if used else f"({order:.2f})"


def _num(value, fmt, missing="-"):
    return missing if value is None else format(value, fmt)


def _sci(value, digits=2):
    return "-" if value is None else f"{value:.{digits}e}"


def table_rows(figures, keys):
    """``validate.comparison_rows`` plus the relative difference to the experiment."""
    rows = []
    for key, row in zip(keys, validate.comparison_rows(figures, keys)):
        ref, ours = ALL_FIGURES[key], figures.get(key)
        if ref.experiment is None or ours is None:
            rel_exp = "-"
        else:
            rel_exp = f"{100.0 * (ours - ref.experiment) / ref.experiment:+.2f} %"
        rows.append(tuple(row) + (rel_exp,))
    return rows


TABLE_HEADER = ("figure", "paper exp.", "paper sim.", "this FMU", "diff. to paper sim.",
                "rel. to paper sim.", "rel. to paper exp.")


# --- the report -----------------------------------------------------------------------
def build_report(fmu, output, command_csv=None, quick=False, log=_log):
    """Run everything and write the report folder; returns the data written to report.json."""
    from valve_model import CRACK_PRESSURE_GAUGE, SPECS

    from valve_tools.reporting import plots

    settings = QUICK if quick else FULL
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    total_started = time.perf_counter()
    prov = fmu_provenance(fmu)
    bundled = prov["bundled_calibration"]
    if bundled is None:
        raise ValueError(f"{fmu}: the FMU holds no {'/'.join(bundle.CALIBRATION)}")
    curve = command_curve(bundled)

    # the command-pressure CSV: the repository's example, else the bundled curve written here
    csv_note = None
    if command_csv is None:
        command_csv = validate.DEFAULT_CSV
        if not Path(command_csv).is_file():
            from valve_tools.calibration.calibrate import write_command_csv
            command_csv = output / "reference_command_pressure.csv"
            write_command_csv(curve, command_csv, times=getattr(curve, "times", None))
            csv_note = (f"`{validate.DEFAULT_CSV.relative_to(REPO)}` does not exist in the "
                        "repository; the report sampled the FMU's bundled command-pressure "
                        "curve every 1 ms into `reference_command_pressure.csv` in this folder "
                        "(as `valve-calibrate` writes the example)")
    command_csv = Path(command_csv)
    csv_t, csv_p = read_csv(command_csv)
    csv_mismatch, csv_between = csv_deviation(csv_t, csv_p, curve)

    log(f"valve-report ({settings.mode}): {fmu} -> {output}")
    figures, runs, per_case = run_cases(fmu, command_csv, settings, log)
    study = step_study(fmu, command_csv, settings, runs["4mm"], log)
    comm_study = comm_step_study(fmu, command_csv, settings, runs, study, log)
    table3 = table3_study(fmu, curve, settings, runs["4mm"].extra["parameters"], log)

    # figures (PNG)
    started = time.perf_counter()
    pngs = {}
    both = [(CASE_TITLES[c], runs[c], per_case[c]) for c in ("4mm", "2mm")]
    pngs["fig8"] = plots.displacement_figure(both, output / "fig8_displacement.png").name
    paper_rates = [(ALL_FIGURES[f"rate_end_phase1_{c}"].simulation,
                    ALL_FIGURES[f"rate_phase2_{c}"].simulation) for c in ("4mm", "2mm")]
    pngs["fig9"] = plots.velocity_figure(both, output / "fig9_velocity.png", paper_rates).name
    ref = runs["4mm"]
    t_end6 = max([f.t_full for f in per_case.values() if f.t_full is not None] + [0.2]) + 0.05
    openings = [(f"{c[0]} mm orifice", per_case[c].t_open, per_case[c].t_full,
                 per_case[c].crack_pressure)
                for c in ("4mm", "2mm")]
    pngs["fig6"] = plots.command_pressure_figure(
        csv_t, csv_p, ref.time, ref.p_command, ref.p_ambient, CRACK_PRESSURE_GAUGE, openings,
        output / "fig6_command_pressure.png", min(t_end6, float(ref.time[-1])),
        supply=getattr(curve, "p_supply", None)).name
    pngs["fig7"] = plots.step_study_figure(study, output / "fig7_step_study.png").name
    fills = [(label, runs[case], per_case[case], held_later(runs[case], per_case[case]))
             for label, case in (("no oil (x_air = 30 mm)", "no_oil"),
                                 ("x_air = 15 mm (standard reference)", "4mm"),
                                 ("fully filled (x_air = 0)", "full_oil"))]
    pngs["table4"] = plots.fillings_figure(fills, output / "table4_fillings.png").name
    log(f"  plots: {time.perf_counter() - started:.1f} s")

    elapsed = time.perf_counter() - total_started
    context = {
        "settings": settings, "prov": prov, "bundled": bundled, "curve": curve,
        "command_csv": command_csv, "csv_note": csv_note, "csv_mismatch": csv_mismatch,
        "csv_between": csv_between,
        "figures": figures, "runs": runs, "per_case": per_case, "study": study,
        "comm_study": comm_study, "table3": table3, "pngs": pngs, "elapsed": elapsed,
        "specs": SPECS,
        "repo_calibration": _repo_calibration(), "commit": git_commit(),
    }
    doc = compose(context)
    (output / "report.md").write_text(doc.markdown(), encoding="utf-8")
    (output / "report.html").write_text(doc.html(output), encoding="utf-8")
    data = report_data(context)
    (output / "report.json").write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    log(f"  written {output / 'report.md'}, report.html, report.json and "
        f"{len(pngs)} PNGs in {time.perf_counter() - total_started:.1f} s")
    return data


def report_data(ctx):
    """Everything the report states, as JSON-ready data."""
    study = {k: v for k, v in ctx["study"].items() if k not in ("default_traj",
                                                               "default_figures")}
    return {
        "generated": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "settings": asdict(ctx["settings"]),
        "command_csv": str(ctx["command_csv"]),
        "command_csv_deviation": {"at_samples": ctx["csv_mismatch"],
                                  "at_midpoints": ctx["csv_between"]},
        "fmu": {k: v for k, v in ctx["prov"].items() if k != "bundled_calibration"},
        "module_origins": ctx["runs"]["4mm"].extra.get("modules"),
        "calibration": ctx["bundled"],
        "figures": ctx["figures"],
        "cases": {case: {"start_values": CASES[case], **fig.as_dict()}
                  for case, fig in ctx["per_case"].items()},
        "step_study": study,
        "communication_steps": ctx["comm_study"],
        "table3": ctx["table3"],
        "pngs": ctx["pngs"],
        "seconds": round(ctx["elapsed"], 1),
    }


def compose(ctx):
    """The report's content (``Document``) from the measured data."""
    s, runs = ctx["settings"], ctx["runs"]
    study, prov, bundled = ctx["study"], ctx["prov"], ctx["bundled"]
    params4 = runs["4mm"].extra["parameters"]
    params2 = runs["2mm"].extra["parameters"]
    doc = Document("Validation report: the poppet-valve FMU against the paper")
    origins = runs["4mm"].extra.get("modules", {}) or {}
    vm_origin = origins.get("valve_model") or "unknown"
    bundled_ok = Path(vm_origin).parts[-4:-3] == ("resources",) and not runs[
        "4mm"].extra.get("preloaded")
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    doc.para(f"Generated {now} by `valve-report` ({s.mode} mode, {ctx['elapsed']:.0f} s)"
             + (f" at commit `{ctx['commit']}`" if ctx["commit"] else "") + ". "
             "Paper: *Control of opening duration in a pneumatically operated valve with "
             "two-fluid combination and quadratic damping*. Every number below was measured "
             "on the FMU's sampled output through fmpy, each run in a fresh Python process.")
    doc.bullets([
        f"FMU: `{prov['path']}` ({prov['bytes']} bytes, sha256 `{prov['sha256'][:16]}...`, "
        f"GUID `{prov['guid']}`, {prov['generation_tool']}); fmpy {prov['fmpy']}.",
        f"Model code used by the FMU: `{vm_origin}` — "
        + ("the copy bundled in the FMU's `resources/` (nothing preloaded in the host)."
           if bundled_ok else "**not** the bundled copy: check the FMU build."),
        f"Command pressure: `{ctx['command_csv']}` (columns time, p_command; Pa absolute), "
        f"interpolated linearly by fmpy and held by the FMU over each communication step"
        + (f"; {ctx['csv_note']}." if ctx["csv_note"] else ".")
        + f" Largest deviation from the curve bundled in the FMU: "
          f"{ctx['csv_mismatch'] * 1e-5:.2g} bar at the CSV's own samples"
        + (f", {ctx['csv_between'] * 1e-5:.2g} bar between them (the linear interpolation, "
           f"measured at the midpoint of every sample interval)."
           if ctx["csv_between"] is not None else "."),
        f"Published cases (Tables 1, 2, 4): communication step {s.reference_step:g} s, "
        f"stop time {s.stop_time:g} s, internal RK4 step h = {params4['h']:g} s "
        f"(the FMU's default). Step study: communication step {study['comm_step']:g} s.",
    ])
    repo_cal = ctx["repo_calibration"]
    if repo_cal is not None and repo_cal != bundled:
        doc.para("**Warning:** the calibration bundled in this FMU differs from the "
                 "repository's `fmu_src/valve_model/reference_calibration.json`: the FMU was "
                 "built from another calibration. This report describes the FMU; rebuild it "
                 "to report on the repository's calibration.")
    if ctx["csv_mismatch"] > 1e-3 * 1e5:
        doc.para("**Warning:** the command-pressure CSV does not follow the curve bundled in "
                 "the FMU's calibration; the calibration and the example CSV are out of step.")
    if "solver" not in bundled:
        doc.para("**Note:** the bundled calibration carries no solver record (no "
                 "`solver`/`unknowns` entries): its values may be placeholders rather than the "
                 "result of `valve-calibrate`, and the differences below reflect that.")

    _summary(doc, ctx)
    _tables(doc, ctx)
    _table3(doc, ctx)
    _plots(doc, ctx)
    _step_section(doc, ctx)
    _assumptions(doc, ctx, params4, params2)
    _differences(doc, ctx, params4, params2)
    doc.heading(2, "Reproducing this report")
    quick_flag = " --quick" if s.mode == "quick" else ""
    doc.code("python build_fmu.py --output valve.fmu\n"
             f"valve-report --fmu valve.fmu --output report/{quick_flag}"
             "\n# or: python -m valve_tools.reporting.report --fmu valve.fmu --output report/")
    doc.para("`report.json` in this folder holds every number of the report with the "
             "settings that produced it.")
    return doc


def _rel(ours, paper):
    return None if ours is None else 100.0 * (ours - paper) / paper


def _summary(doc, ctx):
    figures = ctx["figures"]
    doc.heading(2, "Summary")
    worst = sorted(((abs(_rel(figures[k], ALL_FIGURES[k].simulation)), k) for k in ALL_FIGURES
                    if figures.get(k) is not None), reverse=True)
    items = []
    for key in ("duration_4mm", "duration_2mm"):
        ref = ALL_FIGURES[key]
        items.append(f"{ref.table}, {ref.label}: {_num(figures.get(key), '.4f')} s against the "
                     f"paper's {ref.simulation:g} s (simulation; "
                     f"{_num(_rel(figures.get(key), ref.simulation), '+.2f')} %).")
    crack = figures.get("crack_pressure_4mm")
    items.append(f"Crack pressure: {_num(None if crack is None else crack * 1e-5, '.3f')} bar "
                 f"gauge against 18.32 bar (held by construction, resolved to one "
                 f"communication step).")
    if worst:
        top = ", ".join(f"{ALL_FIGURES[k].table} {ALL_FIGURES[k].label} ({d:.0f} %)"
                        for d, k in worst[:3])
        items.append(f"Largest relative differences to the paper's simulation: {top}. The "
                     f"causes are in *Known differences from the paper*.")
    study = ctx["study"]
    used = study["order_used_h"]
    items.append("Step-size study (4 mm, through the FMU): observed order of convergence of the "
                 f"opening duration {_num(study['order'], '.2f', 'not determined')}"
                 + (f" for h from {_sci(max(used))} to {_sci(min(used))} s" if used else "")
                 + f" (RK4: 4; switch instant {_num(study['order_switch'], '.2f', '-')}); the "
                 f"oil-phase step cap acts above h = {_sci(study['h_cap_estimate'])} s "
                 f"(estimated).")
    doc.bullets(items)


def _tables(doc, ctx):
    figures = ctx["figures"]
    doc.heading(2, "Tables")
    doc.para("Columns: the paper's experiment (where published), the paper's simulation, this "
             "FMU, the difference to the paper's simulation (absolute, then relative) and the "
             "relative difference to the experiment. The paper's simulation is the target: "
             "the model is the paper's, and its unknowns were identified against the paper's "
             "simulated figures (see *Assumptions*). Table 1 publishes one simulated crack "
             "pressure (18.32 bar) for both orifices.")
    doc.table(TABLE_HEADER, table_rows(figures, TABLE_1_KEYS),
              "Table 1: command pressure (gauge) at which the valve starts to open, and "
              "duration of valve opening")
    doc.table(TABLE_HEADER, table_rows(figures, TABLE_2_KEYS),
              "Table 2: opening rate at the end of the 1st phase and during the 2nd phase "
              "(the velocity 5 ms after the switch, as the calibration reads it; the mean "
              "rate of phase 2 is in the table of event instants)")
    doc.table(TABLE_HEADER, table_rows(figures, TABLE_4_KEYS),
              "Table 4: minimum and maximum opening duration with the 4 mm orifice")
    for case in ("no_oil", "full_oil"):
        fig = ctx["per_case"][case]
        held = held_later(ctx["runs"][case], fig)
        if held is not None:
            doc.para(f"With {_CASE_SHORT[case]} the poppet reaches the collar at "
                     f"{fig.t_full:.4f} s ({fig.duration:.4f} s after the crack), before the "
                     f"command pressure can hold it there, leaves it and is held only from "
                     f"{held:.4f} s ({held - fig.t_open:.4f} s after the crack, the first "
                     f"sample in phase \"fully open\"); the duration, like the paper's (whose "
                     f"computation ends at x = x_stroke), is taken to the first arrival.")
    rows = []
    for case, fig in ctx["per_case"].items():
        rows.append((CASE_TITLES[case], _num(fig.t_open, ".5f"), _num(fig.t_switch, ".5f"),
                     _num(fig.t_full, ".5f"), _num(fig.duration, ".5f"),
                     _num(fig.rate_end_phase1, ".4f"), _num(fig.rate_phase2, ".5f")))
    doc.table(("case", "crack instant (s)", "switch instant (s)", "full stroke (s)",
               "duration (s)", "rate end of phase 1 (m/s)", "mean rate phase 2 (m/s)"), rows,
              "Event instants of every case (time from the start of the command-pressure "
              "rise; for no oil the phase-1 rate is the arrival speed at the measured full "
              "stroke)")


def _plots(doc, ctx):
    pngs, study = ctx["pngs"], ctx["study"]
    doc.heading(2, "Figures")
    doc.para("Time is counted from the start of the command-pressure rise (the paper's time "
             "origin is not stated). Shaded: phase 1 (air-controlled), phase 2 "
             "(oil-controlled), fully open. Dashed vertical lines: crack, switch (oil reaches "
             "the orifice, velocity reset to 0 as in the paper) and full-stroke instants. No "
             "experimental curves are drawn: the paper's data are not available, so its "
             "Fig. 8c (simulation minus experiment) has no counterpart here.")
    doc.image(pngs["fig6"], "Paper Fig. 6: the reconstructed command-pressure history "
              "(bar gauge), crack pressure and the opening windows of both orifices")
    doc.image(pngs["fig8"], "Paper Fig. 8: displacement against time, (a) 4 mm and (b) 2 mm "
              "orifice")
    doc.image(pngs["fig9"], "Paper Fig. 9: velocity (opening rate) against time, (a) 4 mm and "
              "(b) 2 mm orifice, with Table 2's figures (ours and the paper's simulation)")
    doc.image(pngs["table4"], "Table 4's cases: no oil, the standard 15 mm air column, fully "
              "filled (4 mm orifice)")
    doc.image(pngs["fig7"], f"Paper Fig. 7: opening duration (4 mm) against the internal "
              f"step h, communication step {study['comm_step']:g} s")


def _step_section(doc, ctx):
    study, s = ctx["study"], ctx["settings"]
    doc.heading(2, "Step-size study (paper Fig. 7)")
    comm = study["comm_step"]
    doc.para(f"The 4 mm case was run through the FMU with the start value `h` = {comm:g} s / n "
             f"for n = 1 to {study['rows'][-1]['n']} (about a factor 2^(1/2) apart, integers so "
             f"that every communication step is exactly n RK4 steps), i.e. h from "
             f"{_sci(study['h'][0])} s down to {_sci(study['h'][-1])} s, at a communication "
             f"step of {comm:g} s. The study needs h at most the communication step: inside "
             f"one `doStep` the model never takes a step longer than the time left to its end, "
             f"so at the {s.reference_step:g} s step of the tables every h >= "
             f"{s.reference_step:g} s would give the same run. D(h) is the measured opening "
             f"duration and the difference D(h) - D(next h). The order at h comes from two "
             f"successive differences, those of the runs before, at and after h, by solving "
             f"(D1 - D2) / (D2 - D3) = (h1^p - h2^p) / (h2^p - h3^p) for p (for a constant "
             f"ratio r this is p = log((D1 - D2) / (D2 - D3)) / log r).")
    rows = []
    for r in study["rows"]:
        note = []
        if r["cap_active"]:
            note.append("oil-phase step capped")
        if r["below_rounding"]:
            note.append("difference at rounding level")
        if r["used_for_order"]:
            note.append("**asymptotic: used**")
        rows.append((str(r["n"]), _sci(r["h"], 3), f"{r['duration']:.12f}",
                     _sci(r["difference"]), _order_cell(r["order"], r["used_for_order"]),
                     _sci(r["rounding"], 1), _sci(r["switch_difference"]),
                     _order_cell(r["switch_order"], r["switch_used"]), "; ".join(note)))
    doc.table(("n", "h (s)", "duration D(h) (s)", "D(h) - D(next) (s)", "order",
               "rounding level (s)", "t_sw(h) - t_sw(next) (s)", "order (switch)", "note"),
              rows, "Opening duration (4 mm) and switch instant against the internal RK4 step "
                    "(orders in parentheses are not asymptotic: step cap or rounding)")
    order, order_sw = study["order"], study["order_switch"]
    used = study["order_used_h"]
    spread = study["order_range"]
    doc.para(f"**Observed order of convergence of the opening duration: "
             f"{_num(order, '.2f', 'not determined')}**"
             + (f" (median of the {len(used)} asymptotic three-point orders, "
                f"{spread[0]:.2f} to {spread[1]:.2f}, at h = "
                + ", ".join(_sci(h) for h in used) + " s)" if used else
                " (no triple of runs is both free of the step cap and above the rounding "
                "level)")
             + "; RK4 is of order 4. The switch instant, which depends on the air phase "
               "only (no damping, no cap), converges with order "
             + f"{_num(order_sw, '.2f', 'not determined')}"
             + (f" (median over h = {_sci(max(study['order_switch_used_h']))} to "
                f"{_sci(min(study['order_switch_used_h']))} s)."
                if study["order_switch_used_h"] else "."))
    d_def = study["default_minus_finest"]
    rel = None if d_def is None else abs(d_def) / study["duration"][-1]
    doc.para(f"At the default h = {study['h_default']:g} s (the paper used {PAPER_STEP:g} s) "
             f"the duration is {_num(study['duration_default'], '.12f')} s, "
             f"{_sci(d_def)} s ({_sci(rel, 1)} relative) from the finest step"
             + (": negligible against every difference to the paper in the tables, as the "
                "paper found for its step (no improvement below 5e-6 s)."
                if rel is not None and rel < 1e-6 else "."))
    cap = study["h_cap_estimate"]
    doc.para("What limits the observed order:")
    doc.bullets([
        f"**The oil-phase step cap (from above).** The model's rule "
        f"(`fmu_src/valve_model/motion.py`): an oil-phase step h is shortened where "
        f"2 c s h / m > {_stiffness_limit():g}, s = max(|v|, sqrt(|F| / c)) with F the net "
        f"force, so that |h da/dv| stays inside RK4's stability interval (which ends at "
        f"2.785; the force term caps the first step after the velocity reset, from v = 0, "
        f"too). An estimate of where it starts to act: that ratio reaches the limit for "
        f"c = c_oil = {study['c_oil']:.4g} N s2/m2 (the model's "
        f"`ValveParameters.c_oil`), m = {study['mass']:.4g} kg and s = the largest sampled "
        f"phase-2 speed {_num(study['v_max_oil'], '.4f')} m/s at h_cap ~ {_sci(cap)} s; "
        f"the table marks the runs above it \"oil-phase step capped\" (the force term can "
        f"exceed |v| briefly after the reset, so the cap can act there a little below the "
        f"estimate). Above h_cap the part of phase 2 where it acts is integrated with the "
        f"capped step whatever h is and the rest with h; that boundary moves with h, so "
        f"D(h) is not a smooth function of h there (for the largest h nearly all of phase 2 "
        f"is capped and D(h) hardly changes), and those orders are not used. The same time "
        f"scale m / (2 c_oil v) is what makes phase 2 stiff, so the asymptotic range begins "
        f"only below h_cap. (The paper's RK4 has no cap and would be unstable there.)",
        "**Rounding (from below).** Each RK4 step rounds the state and the time; an "
        "estimate of the accumulated rounding of an event instant t reached after N steps "
        "is eps t N (eps = 2.2e-16), the *rounding level* column. Differences at or below "
        "it are noise, and an order is used only if both of its differences exceed the "
        "rounding level of the finer run. Just below h_cap the duration's error is already "
        "within a few decades of that level, so the asymptotic window of the duration is "
        "narrow; the switch instant (a short air phase with no stiffness) shows order 4 "
        "over a wide range.",
        f"**Measurement from sampled output.** The duration is t_full - t_open measured on "
        f"the {comm:g} s output grid. With inputs held over each communication step the "
        f"poppet leaves the seat exactly at a communication point, so t_open is exact and "
        f"the same for every h. t_full is extrapolated from the last sample before full "
        f"stroke; the neglected term a dt^2 / (2 v) is about "
        f"{_sci(study['rows'][-1]['stroke_extrapolation'])} s here, but it is a smooth "
        f"function of the sampled state, common to all h to within their differences, so it "
        f"cancels in the differences. The communication step therefore limits the "
        f"*absolute* duration (next table), not the observed order.",
        "**What h does not see.** The study converges to the held-input problem at this "
        "communication step, not to the continuous-input one. The communication step is a "
        "separate effect, bounded by about one communication step in the event instants "
        "(the command pressure becomes a staircase and the crack instant falls on the "
        "grid):",
    ])
    rows = [(f"{c['comm_step']:g}", _num(c["t_open"], ".5f"),
             _num(None if c["crack_pressure"] is None else c["crack_pressure"] * 1e-5, ".4f"),
             _num(c["duration"], ".6f"), _num(c["rate_end_phase1"], ".4f"),
             _num(c["rate_phase2"], ".5f")) for c in ctx["comm_study"]]
    doc.table(("communication step (s)", "crack instant (s)", "crack pressure (bar g)",
               "duration (s)", "rate end of phase 1 (m/s)", "mean rate phase 2 (m/s)"), rows,
              f"4 mm opening at the default h for several communication steps (the tables use "
              f"{s.reference_step:g} s)")


def _assumptions(doc, ctx, params4, params2):
    bundled, specs = ctx["bundled"], ctx["specs"]
    doc.heading(2, "Assumptions")
    doc.heading(3, "Model")
    doc.bullets([
        "Equation of motion: the paper's Eq. (11), m x'' + c x'|x'| + k x = F(t), with F(t) "
        "of Eq. (12) and the O-ring friction f as Coulomb friction; c = 0 in phase 1 (air, "
        "Eq. 1) and c = c_oil of Eq. (8) in phase 2 (Eq. 10). Classic RK4 (Eqs. 13-30), each "
        "step shortened to end exactly on an event.",
        "At x = x_air the velocity is reset to 0 (the paper's initial condition of phase 2); "
        "at x_stroke the collar stops the poppet.",
        "Upstream pressure 5 bar absolute, constant (as in the paper's test); downstream and "
        "chamber 3 at 1 bar ambient; valve vertical.",
        "In the FMU the inputs are held over each communication step (FMI co-simulation); the "
        "paper's F(t) is continuous. The effect is quantified in the step-size section.",
    ])
    doc.heading(3, "Parameters")
    rows = []
    for name, spec in specs.items():
        v4, v2 = params4.get(name), params2.get(name)
        value = _num(v4, ".6g") + ("" if v2 == v4 else f" (2 mm: {_num(v2, '.6g')})")
        rows.append((f"`{name}`", value, spec.unit, spec.description, spec.source))
    c4, c2 = model_parameters(params4).c_oil, model_parameters(params2).c_oil
    rows.append(("`c_oil`", f"{c4:.6g} (2 mm: {c2:.6g})", "N s2/m2",
                 "Quadratic damping coefficient, Eq. (8)", "derived (`ValveParameters.c_oil`)"))
    doc.table(("parameter", "value (4 mm case)", "unit", "meaning", "source"), rows,
              "Parameters the FMU ran with (its defaults; the cases change d_orifice and "
              "x_air only)")
    doc.heading(3, "Identified and chosen quantities")
    cp = bundled["command_pressure"]
    items = [
        "**From the paper**: k = 77,000 N/m, f = 38 N, C_d = 0.9, rho_oil = 1960 kg/m3, "
        "x_air = 15 mm, x_stroke = 30 mm, d_orifice = 4 and 2 mm, upstream 5 bar absolute, "
        "ambient 1 bar, and A_poppet from the 175 mm seat (Fig. 1c).",
        "**Identified** (not published; `valve-calibrate`, see `docs/calibration.md` and "
        "`docs/calibration-results.md` in the repository; values from the calibration file "
        "bundled in the FMU): "
        + ", ".join(f"{k} = {v:.6g}" for k, v in bundled.get("identified", {}).items()) + ".",
    ]
    if "unknowns" in bundled:
        items.append("Free unknowns of the fit: " + ", ".join(
            f"{k} = {v:.6g}" for k, v in bundled["unknowns"].items())
            + (f" (bounds {bundled['bounds']})" if "bounds" in bundled else "")
            + (f"; on a plausibility bound: {', '.join(bundled['on_bound'])}"
               if bundled.get("on_bound") else "") + ".")
    if "chosen" in bundled:
        items.append("**Chosen** (not identifiable from the published figures): "
                     + ", ".join(f"{k} = {v:g}" for k, v in bundled["chosen"].items()) + ".")
    items += [
        "**Derived**: x_c from the crack condition F(t) = 0 of Eq. (12) at 18.32 bar gauge "
        "(Table 1, simulation), A_piston1 = A_piston - A_stem.",
        f"**Chosen**: the internal step h = {bundled.get('internal_step', params4['h']):g} s "
        f"(the paper used {PAPER_STEP:g} s; see the step-size study).",
    ]
    weights = bundled.get("weights")
    if isinstance(weights, dict) and "rule" in weights:
        items.append(f"Weights of the calibration: {weights['rule']}; residual units "
                     + ", ".join(f"{k} {v:.3g}" for k, v in weights.get("scales", {}).items())
                     + ".")
    elif weights:
        items.append("Weights of the calibration on the relative errors: " + ", ".join(
            f"{k} {v:g}" for k, v in weights.items()) + ".")
    if "solver" in bundled:
        sol = bundled["solver"]
        items.append(f"Solver: {sol.get('method')}, {sol.get('evaluations')} evaluations, "
                     f"final cost {sol.get('cost')}: {sol.get('message')}")
    doc.bullets(items)
    doc.heading(3, "Command pressure (the paper's Fig. 6 is not published)")
    model = cp.get("model")
    if model == "first_order_rise":
        shape = (f"a first-order rise from the initial pressure towards a supply pressure, "
                 f"p_c(t) = p_supply - (p_supply - p_initial) exp(-(t - t_start) / tau), with "
                 f"p_supply = {cp['p_supply'] * 1e-5:.4g} bar absolute, tau = {cp['tau']:.4g} s")
    elif model == "two_stage_rise":
        shape = (f"a two-stage rise (a fast fill towards p_mid = {cp['p_mid'] * 1e-5:.4g} bar "
                 f"with tau_fast = {cp['tau_fast']:.4g} s plus a slow rise towards p_supply = "
                 f"{cp['p_supply'] * 1e-5:.4g} bar with tau_slow = {cp['tau_slow']:.4g} s)")
    else:
        shape = (f"the command chamber filled from a supply at {cp['p_supply'] * 1e-5:.4g} bar "
                 f"absolute through a restriction (C A = {cp['conductance'] * 1e6:.4g} mm2, "
                 f"choked and subsonic flow) into a dead volume of {cp['volume'] * 1e6:.4g} cm3 "
                 f"that grows with the piston (A_piston x), computed with the 4 mm reference "
                 f"test's motion and frozen as a table of {len(cp['table']['time'])} points")
    doc.para(f"Reconstructed as {shape} (`{model}` in the calibration file; identified "
             f"together with the valve's unknowns and chosen by BIC among a first-order rise, "
             f"a two-stage rise and the coupled chamber, see `docs/calibration.md`). The same "
             f"history drives every case, as in the paper (\"the variation of command "
             f"pressure with time ... remains same as that shown in Fig. 6\").")
    doc.heading(3, "Definitions of the measured figures (`valve_tools/figures/metrics.py`)")
    doc.bullets(metric_definitions())


def _phase2_speed_range(traj, fig):
    if fig.t_switch is None or fig.t_full is None:
        return None
    span = fig.t_full - fig.t_switch
    keep = ((traj.phase == OIL_PHASE) & (traj.time >= fig.t_switch + 0.1 * span)
            & (traj.time <= fig.t_full - 0.02 * span))
    if not keep.any():
        return None
    return float(traj.v[keep].min()), float(traj.v[keep].max())


def _differences(doc, ctx, params4, params2):
    figures, per_case, runs, study = (ctx["figures"], ctx["per_case"], ctx["runs"],
                                      ctx["study"])
    s = ctx["settings"]
    doc.heading(2, "Known differences from the paper, with their causes")
    rate1 = figures.get("rate_end_phase1_4mm")
    no_oil = figures.get("duration_no_oil")
    stroke2 = (params2["x_stroke"] - params2["x_air"]) * 1e3
    quant = crack_quantization(runs["4mm"])
    weights = ctx["bundled"].get("weights")
    v2 = _phase2_speed_range(runs["4mm"], per_case["4mm"])
    v2b = _phase2_speed_range(runs["2mm"], per_case["2mm"])
    h_def = params4["h"]
    cap4, cap2 = study["h_cap_estimate"], cap_onset_estimate(runs["2mm"])
    model2 = model_parameters(params2)
    check2 = study.get("check_2mm") or {}
    items = [
        "**Table 2's 1.31 m/s and Table 4's 0.024 s.** Both share the air-phase motion up "
        "to 15 mm. Under Eq. (11) with c = 0 that motion is linear in the command history's "
        "increments, so the smallest rate at 15 mm for a 0.024 s no-oil opening is a linear "
        "programme (`valve_tools.calibration.lp_bound`, `docs/calibration.md`): with the command "
        "pressure's slope limited to a few hundred bar/s it stays well above 1.31 m/s (a "
        "linear rise gives about 2 m/s); only short, steep segments after the passage at "
        "15 mm let both hold. The calibration weighs each figure by its printed digits"
        + f"; here the rate is {_num(rate1, '.3f')} m/s ({_num(_rel(rate1, 1.31), '+.1f')} %) "
          f"and the no-oil duration {_num(no_oil, '.4f')} s "
          f"({_num(_rel(no_oil, 0.024), '+.1f')} %).",
        f"**Table 2's phase-2 rates are not mean rates.** As a mean over the {stroke2:g} mm "
        f"of phase 2, 0.02 m/s would take {stroke2 * 1e-3 / 0.02:.2f} s, longer than the "
        f"whole published 2 mm opening; the ratio 0.08 / 0.02 = 4 is sqrt(16), the ratio of "
        f"quasi-steady rates under the same force. The calibration compares the velocity "
        f"5 ms after the switch (`valve_tools.figures.metrics.RATE_DELAY`), and so does Table 2 "
        f"here (ours: 2 mm {_num(figures.get('rate_phase2_2mm'), '.4f')} m/s; its mean rate "
        f"{_num(figures.get('rate_phase2_mean_2mm'), '.4f')} m/s). Our 2 mm velocity in the "
        f"body of phase 2 ranges over "
        + (f"{v2b[0]:.4f}-{v2b[1]:.4f} m/s" if v2b else "-") + ".",
        "**Part of Table 3 is withheld by design** (the spring row and the 30 % rows: an "
        "independent check of the calibrated model): it is not used by the calibration; the "
        "Table 3 section gives our predictions for it.",
        "**Fig. 6 is not published.** The command pressure is a reconstruction (a family "
        "chosen by BIC and identified, see *Assumptions*): the shapes of Figs. 6, 8 and 9 "
        "between the events and the time origin follow from that assumption, not from the "
        "paper.",
        f"**The crack pressure is held by construction** (x_c from Eq. 12 at 18.32 bar); the "
        f"measured value is the first held sample above the threshold, so it exceeds 18.32 bar "
        f"by up to one step of the held input, here "
        f"{_num(None if quant is None else quant * 1e-5, '.4f')} bar per "
        f"{s.reference_step:g} s. The paper's experiment (17.63 and 17.72 bar) is not a target.",
        "**Experiment.** The model reproduces the paper's simulation model, so it inherits "
        "the differences the paper explains for its own simulation: the Teflon seat's elastic "
        "recovery over the first 1.5 mm, the jerk and flow unsteadiness at the transition "
        "(steady Bernoulli flow in Eq. 2), and measurement uncertainty (LVDT sampled every "
        "5 ms, experimental rates from differentiated displacement).",
        "**Phase-2 rate.** The paper says the rate remains \"fairly constant\" in phase 2; "
        "the calibration turns that into a target (the arrival speed at the collar over the "
        "rate 5 ms after the switch, 4 mm). The 4 mm velocity in the body of phase 2 here: "
        + (f"{v2[0]:.4f}-{v2[1]:.4f} m/s" if v2 else "-")
        + ". The table's phase-2 figure is the mean slope (x_stroke - x_air) / (t_full - "
        "t_switch) of `metrics`.",
        "**The transition.** The velocity is reset to 0 at x_air, as the paper assumes; the "
        "experiment shows a short dip instead (Fig. 9). The rate at the end of phase 1 is the "
        "arrival speed just before the reset.",
        "**Inputs held over communication steps** (FMI co-simulation) instead of the paper's "
        "continuous F(t): an effect of the order of one communication step, quantified in the "
        "step-size section; the tables use the finest step.",
        f"**Oil-phase step cap.** Not in the paper: the model shortens an oil-phase step h "
        f"where 2 c s h / m > {_stiffness_limit():g}, s = max(|v|, sqrt(|F| / c)) "
        f"(`fmu_src/valve_model/motion.py`), to keep RK4 stable. By the estimate described "
        f"in the step-size section, at the default "
        f"h = {h_def:g} s it is "
        + ("inactive" if cap4 is None or h_def <= cap4 else "active")
        + f" for 4 mm (h_cap ~ {_sci(cap4)} s) and "
        + (f"inactive for 2 mm (h_cap ~ {_sci(cap2)} s)" if cap2 is None or h_def <= cap2 else
           f"active for 2 mm (h_cap ~ {_sci(cap2)} s): where s exceeds about "
           f"{model2.m / (2.0 * model2.c_oil * h_def):.4f} m/s (that ratio at 1 for "
           f"c = c_oil) the 2 mm oil phase runs with the shortened step instead of h")
        + (f". The 2 mm duration at the default h and at h / 4 differ by "
           f"{_sci(check2.get('difference'))} s (communication step "
           f"{study['comm_step']:g} s), so the cap does not limit the tables' accuracy."
           if check2.get("difference") is not None else "."),
    ]
    doc.bullets(items)


# --- command line ---------------------------------------------------------------------
def main(argv=None):
    parser = argparse.ArgumentParser(
        description="Write the validation report (Markdown, HTML, PNG plots) of the valve "
                    "FMU against the paper's Tables 1, 2, 4 and Figs. 6-9.")
    parser.add_argument("--fmu", default="valve.fmu", help="FMU to run (default ./valve.fmu)")
    parser.add_argument("--output", default="report", help="report folder (default ./report)")
    parser.add_argument("--input", default=None,
                        help="command-pressure CSV (columns time,p_command; Pa absolute); "
                             f"default {validate.DEFAULT_CSV}")
    parser.add_argument("--quick", action="store_true",
                        help="coarse, faster variant (communication step 1e-4 s, shorter step "
                             "study), used by the tests")
    args = parser.parse_args(argv)
    if not Path(args.fmu).is_file():
        parser.error(f"{args.fmu} does not exist: build it first with `python build_fmu.py`")
    if args.input is not None and not Path(args.input).is_file():
        parser.error(f"{args.input} does not exist")
    build_report(args.fmu, args.output, args.input, quick=args.quick)
    print(Path(args.output) / "report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
