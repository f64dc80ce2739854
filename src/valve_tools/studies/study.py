"""Parameter studies of the valve FMU, one case per FMU run, distributed with Dask.

``valve-study`` (``main``) and ``run_study`` vary FMU parameters (start values) and the
constant upstream pressure ``p_upstream`` (an input) from the standard reference, run each
case through the FMU under the reference command-pressure history, measure the opening
with ``valve_tools.figures.metrics.measure_opening`` and tabulate the opening duration, the crack
pressure, the rate at the end of phase 1 and the phase-2 rate, each also relative to the
baseline (the standard reference itself, always run first). Outputs: CSV, Markdown and a
tornado plot (PNG) of the one-at-a-time cases (``write_outputs``; a study with none, such
as a grid of several quantities, gets no plot, and the Markdown says so).

Cases
-----
``one_at_a_time(fmu, variations)`` varies one quantity per case, ``grid(fmu, variations)``
runs the cartesian product of the levels; both put the baseline first. A ``Variation``
gives fractions of the reference value (``-0.1`` is -10 %) and/or values, SI or
``(value, unit)`` in a display unit of the FMU (``(2, "mm")``, ``(4.5, "bar")``).
Plain dicts ``{name: value}`` are cases too. What is held fixed when a quantity changes:

- every other parameter stays at the reference (the FMU's start value);
- **spring stiffness k**, ``convention="hold_x_c"`` (default): the pre-compression x_c is
  held (same spring seat and hardware, a softer or stiffer spring), so the preload
  k x_c and with it the crack pressure change with k. ``"hold_preload"``: the preload
  k x_c is held (x_c = k_ref x_c,ref / k), so the crack pressure stays and only the
  spring rate over the stroke changes;
- **upstream pressure**, ``convention="absolute"`` (default): the fraction applies to the
  absolute pressure (paper: 5 bar absolute; -10 % is 4.5 bar abs). ``"gauge"``: it
  applies to the gauge pressure against the ambient p_ambient (4 bar gauge; -10 % is
  3.6 bar gauge = 4.6 bar abs). Given values of p_upstream are always absolute, as the
  FMU's input. The ambient pressure (downstream, chamber 3) stays at p_ambient;
- the command-pressure history is the same in every case (paper: "the variation of
  command pressure with time ... remains same"), so the crack *instant* moves with the
  crack pressure, and the duration is counted from the crack instant (``metrics``).

Communication step
------------------
Inputs are held over each step and the poppet leaves the seat at a communication point,
so the crack instant is resolved to one step; the motion itself is integrated inside the
FMU at its internal step h whatever the communication step. The default for studies,
``STUDY_INTERVAL`` = 1e-4 s, is about 8 times cheaper than validate.py's 1e-5 s (the 19
cases of examples/paper_table3_study.py --alternatives on 2 workers: 2.0 s against
15.7 s). Measured on those cases at both steps (calibration of f35949a): the durations
differ by at most 4.5e-5 s (0.023 %; the duration starts at the crack instant, resolved
to one step, so one step bounds it) and the effects relative to the baseline by at most
0.022 percentage points; the crack pressure by up to 0.011 bar (the command pressure's
rise over one step; 0.04 percentage points of its change); the rates by less than
0.01 %.
Pass ``output_interval=1e-5`` (``--step 1e-5``) to match validate.py exactly.

A run ends at the first sample at full stroke (``stop_at_full_stroke``): the measured
figures use nothing after it, so they are the same numbers as from a run to
``stop_time`` (checked in tests/test_study.py), at a fraction of the cost. A case that has
not reached full stroke by ``stop_time`` has status "incomplete" (figures that did not
occur are None).

Distribution
------------
``scheduler=None``: a ``LocalCluster`` with ``n_workers`` (default: the CPU count) worker
processes of one thread each (the FMU runs Python code under the GIL, so threads would
only take turns) and quieter event loops (``WORKER_CONFIG``), closed when the study ends. A string: the address of a running
scheduler (``tcp://host:8786``); a ``distributed.Client``: used as is. ``"serial"``: in
this process, without Dask. Cases are submitted through a bounded window with
``as_completed`` (``max_in_flight``), so a study of tens of thousands of cases never
holds more than a few hundred tasks on the cluster, and results are gathered as they
come. The FMU's bytes and the input table go to every worker once (``scatter``), so
remote workers need the packages (numpy, fmpy, distributed, this package), not the files.

Each worker process loads the FMU once per FMU content (a cache keyed by its SHA-256):
a copy in the worker's local directory, extracted and instantiated once
(``fmu_run.FmuInstance``), and ``fmi2Reset`` between cases; ``simulate_fmu`` gets the
instance, its model description and the extracted folder. The FMU's model runs under a
module name of its own build (``valve_tools.running.bundle``), so a process may have imported
``valve_model`` from the source tree or another FMU build; the loader still checks that the
model came from the FMU's extraction and otherwise stops the study (``ProvenanceError``).
Scripts that start a local cluster need the ``if __name__ == "__main__":`` guard (the
workers re-import the main module).

A case that fails (the FMU refuses a parameter: it logs an error and discards the step,
see ``fmu_run.FmuRunError``; or a worker dies) gets status "error" with its parameters and
the message; the rest of the study completes. Progress is a line on stderr.
"""

import argparse
import atexit
import csv
import hashlib
import itertools
import math
import os
import re
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from valve_tools.running.fmu_run import (OUTPUTS, REFERENCE_CSV, FmuInstance, FmuRunError, input_table,
                      module_origins, trajectory)

DEFAULT_CSV = REFERENCE_CSV
STUDY_INTERVAL = 1e-4  # s, communication step of studies (see the module docstring)
STOP_TIME = 1.0        # s, as validate.py

#: The measured figures tabulated: key of OpeningFigures, label, display unit, SI -> display.
FIGURES = (
    ("duration", "opening duration", "s", 1.0, 4),
    ("crack_pressure", "crack pressure (gauge)", "bar", 1e-5, 3),
    ("rate_end_phase1", "rate at end of phase 1", "m/s", 1.0, 3),
    ("rate_phase2", "phase-2 rate", "m/s", 1.0, 4),
)
EVENT_TIMES = ("t_open", "t_switch", "t_full")

#: What is held fixed when k or p_upstream is varied (the first of each is the default).
CONVENTIONS = {
    "k": {
        "hold_x_c": "spring stiffness k varied with the pre-compression x_c held (same "
                    "hardware): the preload k x_c, and with it the crack pressure, changes "
                    "with k",
        "hold_preload": "spring stiffness k varied with the preload k x_c held (x_c set to "
                        "k_ref x_c,ref / k): the crack pressure stays, the spring rate over "
                        "the stroke changes",
    },
    "p_upstream": {
        "absolute": "upstream pressure varied as absolute pressure: fractions of the "
                    "reference absolute pressure (5 bar abs: -10 % = 4.5 bar abs); ambient "
                    "held",
        "gauge": "upstream pressure varied as gauge pressure against p_ambient: fractions "
                 "of the reference gauge pressure (4 bar gauge: -10 % = 3.6 bar gauge = "
                 "4.6 bar abs); ambient held",
    },
}
SHORT_CONVENTION = {"hold_x_c": "x_c held", "hold_preload": "preload held",
                    "absolute": "absolute", "gauge": "gauge"}


class ProvenanceError(RuntimeError):
    """The FMU in a worker would run a ``valve_model`` that is not its bundled copy."""


# --- the reference and the cases --------------------------------------------------------
class Reference:
    """The FMU's standard reference, read from its modelDescription.xml.

    ``parameters``: Real parameters -> SI start value; ``p_upstream``: the input's start
    (Pa absolute); ``units``: name -> unit; ``display``: unit -> {display unit: factor}.
    """

    def __init__(self, fmu_path):
        from fmpy import read_model_description
        md = read_model_description(str(fmu_path))
        self.parameters, self.units = {}, {}
        for var in md.modelVariables:
            self.units[var.name] = var.unit
            if var.type == "Real" and var.causality == "parameter":
                self.parameters[var.name] = float(var.start)
            if var.name == "p_upstream":
                self.p_upstream = float(var.start)
        self.display = {unit.name: {d.name: (d.factor, d.offset or 0.0)
                                    for d in unit.displayUnits} for unit in md.unitDefinitions}

    @property
    def names(self):
        return tuple(self.parameters) + ("p_upstream",)

    def check_name(self, name):
        if name not in self.names:
            raise ValueError(f"{name!r} is not a parameter of the FMU nor p_upstream; "
                             f"known: {', '.join(self.names)}")
        return name

    def value(self, name):
        return self.p_upstream if self.check_name(name) == "p_upstream" else self.parameters[name]

    def to_si(self, name, value):
        """SI value of ``value`` (a number, or (value, unit) in the unit or a display unit)."""
        self.check_name(name)
        if isinstance(value, tuple):
            number, unit = value
            base = self.units[name]
            if unit not in (None, "", base):
                known = self.display.get(base, {})
                if unit not in known:
                    raise ValueError(f"{name}: unit {unit!r} is neither its unit {base!r} nor "
                                     f"one of its display units {sorted(known)}")
                factor, offset = known[unit]
                number = (float(number) - offset) / factor
            value = number
        return float(value)

    def describe(self, name, si_value):
        """``si_value`` in the quantity's display unit, e.g. '13.5 mm', '4.5 bar'."""
        unit = self.units.get(name) or ""
        shown = {"m": ("mm", 1e3), "Pa": ("bar", 1e-5)}.get(unit)
        if shown and shown[0] in self.display.get(unit, {}):
            return f"{si_value * shown[1]:.6g} {shown[0]}"
        return f"{si_value:.6g} {unit}".rstrip()


def _convention(name, convention=None):
    """The convention in effect for ``name``: the given one (checked) or the default."""
    options = CONVENTIONS.get(name)
    if convention is None:
        return next(iter(options)) if options else None
    if options is None or convention not in options:
        allowed = (f"one of {sorted(options)}" if options
                   else "none (only k and p_upstream have conventions)")
        raise ValueError(f"convention {convention!r} for {name}: allowed {allowed}")
    return convention


@dataclass(frozen=True)
class Variation:
    """Levels of one quantity (a FMU parameter or ``p_upstream``).

    ``fractions``: relative changes of the reference value (-0.1 is -10 %); ``values``: SI
    numbers or (value, unit). ``convention``: what is held, for k ("hold_x_c" default,
    "hold_preload") and p_upstream ("absolute" default, "gauge"); see ``CONVENTIONS``.
    """

    name: str
    fractions: tuple = ()
    values: tuple = ()
    convention: Optional[str] = None

    def __post_init__(self):
        object.__setattr__(self, "fractions", tuple(float(f) for f in self.fractions))
        object.__setattr__(self, "values", tuple(self.values))
        object.__setattr__(self, "convention", _convention(self.name, self.convention))
        if not self.fractions and not self.values:
            raise ValueError(f"variation of {self.name}: give fractions or values")

    def levels(self):
        """[(fraction or None, value or None), ...]: fractions first, then values."""
        return [(f, None) for f in self.fractions] + [(None, v) for v in self.values]


@dataclass(frozen=True)
class Level:
    """One varied quantity of a case: its SI value and, if given so, its fraction."""

    name: str
    value: float
    fraction: Optional[float]
    convention: Optional[str]
    text: str  # "-10 %" or "= 2 mm"

    @property
    def group(self):
        """Row of the tornado plot: the quantity with the convention in effect."""
        if self.convention:
            return f"{self.name} ({SHORT_CONVENTION[self.convention]})"
        return self.name


@dataclass(frozen=True)
class Case:
    """One run: the FMU start values (SI) and the held upstream pressure (None: reference)."""

    label: str
    start_values: dict = field(default_factory=dict)
    p_upstream: Optional[float] = None
    levels: tuple = ()  # the varied quantities (Level); empty for the baseline

    @property
    def is_baseline(self):
        return not self.start_values and self.p_upstream is None

    def settings_text(self, reference):
        """What the case sets, e.g. 'k = 69300 N/m, x_c = 66.83 mm'."""
        items = [f"{n} = {reference.describe(n, v)}" for n, v in self.start_values.items()]
        if self.p_upstream is not None:
            items.append(f"p_upstream = {reference.describe('p_upstream', self.p_upstream)} abs")
        return ", ".join(items) or "standard reference"


BASELINE = Case("baseline (standard reference)")


def _percent(fraction):
    return f"{fraction * 100:+.6g} %"


def make_case(reference, levels, label=None):
    """A Case from [(Variation or name, fraction or None, value or None), ...].

    Applies the conventions (``CONVENTIONS``); raises ValueError for an unknown name or
    unit, a quantity given twice, or x_c given while k holds the preload.
    """
    entries = []
    for what, fraction, value in levels:
        if isinstance(what, Variation):
            entries.append((what.name, what.convention, fraction, value))
        else:
            entries.append((reference.check_name(what), _convention(what), fraction, value))
    names = [e[0] for e in entries]
    if len(set(names)) != len(names):
        raise ValueError(f"a case varies {sorted(names)}: each quantity at most once")
    values, done = {}, []
    # p_upstream last: its gauge convention needs the case's p_ambient
    for name, convention, fraction, value in sorted(entries, key=lambda e: e[0] == "p_upstream"):
        if fraction is None:
            si, text = reference.to_si(name, value), None
            if isinstance(value, tuple):
                text = f"= {value[0]:g} {value[1]}"
        elif name == "p_upstream" and convention == "gauge":
            ambient = values.get("p_ambient", reference.parameters["p_ambient"])
            gauge = reference.p_upstream - reference.parameters["p_ambient"]
            si, text = ambient + (1.0 + fraction) * gauge, _percent(fraction)
        else:
            si, text = (1.0 + fraction) * reference.value(name), _percent(fraction)
        if text is None:
            text = f"= {reference.describe(name, si)}"
        values[name] = si
        done.append(Level(name, si, fraction, convention, text))
    k_level = next((lv for lv in done if lv.name == "k"), None)
    if k_level is not None and k_level.convention == "hold_preload":
        if "x_c" in values:
            raise ValueError("x_c is varied while k holds the preload k x_c: use "
                             "convention='hold_x_c' for k, or do not vary x_c")
        k = values["k"]
        preload = reference.parameters["k"] * reference.parameters["x_c"]
        values["x_c"] = preload / k if k != 0.0 else math.inf  # inf: the FMU refuses it
    done.sort(key=lambda lv: names.index(lv.name))  # as given
    if label is None:
        label = ", ".join(f"{lv.name} {lv.text}" + (f" ({SHORT_CONVENTION[lv.convention]})"
                                                  if lv.convention else "") for lv in done)
    p_upstream = values.pop("p_upstream", None)
    return Case(label=label, start_values=values, p_upstream=p_upstream, levels=tuple(done))


def _reference(fmu_or_reference):
    if isinstance(fmu_or_reference, Reference):
        return fmu_or_reference
    return Reference(fmu_or_reference)


def one_at_a_time(fmu, variations):
    """Baseline, then each level of each variation with everything else at the reference."""
    reference = _reference(fmu)
    cases = [BASELINE]
    for var in variations:
        cases += [make_case(reference, [(var, f, v)]) for f, v in var.levels()]
    return cases


def grid(fmu, variations):
    """Baseline, then the cartesian product of the variations' levels."""
    reference = _reference(fmu)
    axes = [[(var, f, v) for f, v in var.levels()] for var in variations]
    return [BASELINE] + [make_case(reference, list(combo)) for combo in itertools.product(*axes)]


def as_case(reference, case):
    """A Case from a Case or from a dict {name: value} (SI or (value, unit))."""
    if isinstance(case, Case):
        return case
    return make_case(reference, [(name, None, value) for name, value in dict(case).items()])


# --- one case, in a worker (or in this process) ------------------------------------------
@dataclass(frozen=True)
class _Job:
    """Everything a worker needs for the study's cases (scattered to every worker once)."""

    digest: str
    fmu_path: str                 # used when fmu_bytes is None (serial runs)
    fmu_bytes: Optional[bytes]
    table: np.ndarray             # input table: time, p_command, p_upstream (reference)
    stop_time: float
    output_interval: float
    stop_at_full_stroke: bool
    defaults: dict                # parameter name -> SI start value


class _LoadedFmu:
    """One FMU instance of this process, reused for every case (reset between cases)."""

    def __init__(self, path, digest):
        self.digest = digest
        self.lock = threading.Lock()  # a worker with several threads runs one case at a time
        self.instance = FmuInstance(path, instance_name=f"study-{os.getpid()}")
        self.instance.__enter__()
        atexit.register(self.instance.__exit__, None, None, None)
        self.unzipdir = self.instance.unzipdir
        self.model_origin = module_origins(self.instance.package).get("valve_model")
        if not (self.model_origin and Path(self.model_origin).parts[-4:-2] == (
                "resources", self.instance.package)):
            self.instance.__exit__(None, None, None)
            raise ProvenanceError(f"the FMU's model was loaded from {self.model_origin}, not "
                                  f"from an extraction of the FMU")
        self.x_max_vr = self.instance.variables["x_max"].valueReference
        self.used = False
        self.worker = f"{os.uname().nodename}:{os.getpid()}"

    def run(self, case, job):
        from fmpy import simulate_fmu
        from fmpy.fmi1 import FMICallException

        from valve_tools.figures.metrics import measure_opening  # after the FMU (it imports valve_model)

        inst = self.instance
        started = time.perf_counter()
        if self.used and inst.reset() != "OK":  # a broken instance: a new one, same folder
            inst.slave.freeInstance()
            inst.__enter__()
        self.used = True
        inst.messages.clear()
        table = job.table.copy()
        if case.p_upstream is not None:
            table["p_upstream"] = case.p_upstream
        slave, x_max_vr = inst.slave, [self.x_max_vr]
        params = {**job.defaults, **case.start_values}
        x_stroke = params["x_stroke"]

        def until_full_stroke(_time, _recorder):  # False ends fmpy's loop
            return slave.getReal(x_max_vr)[0] < x_stroke

        step_finished = until_full_stroke if job.stop_at_full_stroke else None
        try:
            result = simulate_fmu(self.unzipdir, model_description=inst.description,
                                  fmu_instance=slave, stop_time=job.stop_time,
                                  output_interval=job.output_interval, input=table,
                                  output=list(OUTPUTS), start_values=dict(case.start_values),
                                  step_finished=step_finished)
        except FMICallException as exc:
            raise FmuRunError(f"{exc}", inst.messages) from None
        times = np.asarray(result["time"], dtype=float)
        errors = [m for m in inst.messages if m[0] in ("ERROR", "FATAL", "DISCARD")]
        if errors:
            raise FmuRunError("the FMU reported errors", inst.messages)
        ended = times.size and (math.isclose(times[-1], job.stop_time, rel_tol=1e-9,
                                             abs_tol=1e-15)
                                or (job.stop_at_full_stroke and result["x_max"][-1] >= x_stroke))
        if not ended:
            reached = float(times[-1]) if times.size else float("nan")
            raise FmuRunError(f"the FMU stopped at t = {reached!r} s before stop_time = "
                              f"{job.stop_time!r} s", inst.messages)
        traj = trajectory(result, table, params, "valve-study")
        figures = measure_opening(traj).as_dict()
        return figures, len(times) - 1, time.perf_counter() - started


_LOADED = {}  # FMU SHA-256 -> _LoadedFmu, per process
_LOADING = threading.Lock()


def _loaded_fmu(job):
    with _LOADING:
        loaded = _LOADED.get(job.digest)
        if loaded is None:
            path = job.fmu_path
            if job.fmu_bytes is not None:
                path = _local_copy(job)
            loaded = _LOADED[job.digest] = _LoadedFmu(path, job.digest)
        return loaded


def _local_copy(job):
    """The FMU's bytes as a file in the worker's local directory (cleaned up by Dask)."""
    try:
        from distributed import get_worker
        folder = Path(get_worker().local_directory)
    except (ImportError, ValueError):
        import tempfile
        folder = Path(tempfile.gettempdir())
    path = folder / f"valve-study-{job.digest[:16]}.fmu"
    if not path.is_file():
        partial = path.with_suffix(f".{os.getpid()}.part")
        partial.write_bytes(job.fmu_bytes)
        os.replace(partial, path)
    return str(path)


def run_case(job, index, case):
    """Run one case in this process; a dict (never raises, except ProvenanceError)."""
    loaded = _loaded_fmu(job)
    record = {"index": index, "worker": loaded.worker, "model_origin": loaded.model_origin}
    with loaded.lock:
        started = time.perf_counter()
        try:
            figures, steps, wall = loaded.run(case, job)
        except FmuRunError as exc:
            record.update(status="error", error=str(exc), messages=exc.messages,
                          wall_time=time.perf_counter() - started)
            return record
        except Exception as exc:  # anything else: reported with the case, the study goes on
            record.update(status="error", error=f"{type(exc).__name__}: {exc}", messages=[],
                          wall_time=time.perf_counter() - started)
            return record
    status = "ok" if figures["duration"] is not None else "incomplete"
    record.update(status=status, figures=figures, steps=steps, wall_time=wall, error=None,
                  messages=[])
    return record


# --- results ---------------------------------------------------------------------------
@dataclass
class CaseResult:
    """The outcome of one case: figures (SI, None where an event did not occur), status
    ("ok", "incomplete": no full stroke by stop_time, "error": see ``error``), relative
    changes against the baseline (fractions, None when either side is missing)."""

    index: int
    case: Case
    status: str
    figures: dict = field(default_factory=dict)
    relative: dict = field(default_factory=dict)
    error: Optional[str] = None
    messages: list = field(default_factory=list)
    wall_time: Optional[float] = None
    worker: Optional[str] = None
    model_origin: Optional[str] = None


@dataclass
class StudyResult:
    """All cases in submission order (baseline first) and how they were run."""

    results: list
    reference: Reference
    settings: dict

    @property
    def baseline(self):
        return next((r for r in self.results if r.case.is_baseline), None)

    @property
    def failures(self):
        return [r for r in self.results if r.status == "error"]


def _relative(figures, base):
    out = {}
    for key, *_ in FIGURES:
        value, ref = figures.get(key), (base or {}).get(key)
        out[key] = None if value is None or ref in (None, 0.0) else (value - ref) / ref
    return out


# --- running ---------------------------------------------------------------------------
class _Progress:
    """A progress line on stderr: rewritten in place on a terminal, else every ~10 %."""

    def __init__(self, total, enabled=True, stream=None):
        self.total, self.enabled = total, enabled
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.started = self.last = time.perf_counter()
        self.done = self.failed = 0
        self.next_report = max(1, total // 10)

    def update(self, failed):
        self.done += 1
        self.failed += bool(failed)
        now = time.perf_counter()
        due = (now - self.last > 0.5) if self.tty else (self.done >= self.next_report
                                                        or now - self.last > 30)
        if self.enabled and (due or self.done == self.total):
            self.last = now
            if not self.tty:
                self.next_report = self.done + max(1, self.total // 10)
            rate = self.done / max(now - self.started, 1e-9)
            left = (self.total - self.done) / rate if rate > 0 else float("nan")
            text = (f"valve-study: {self.done}/{self.total} cases, {self.failed} failed, "
                    f"{rate:.2f} cases/s, about {left:.0f} s left")
            end = "\n" if not self.tty or self.done == self.total else ""
            self.stream.write(("\r" if self.tty else "") + text + end)
            self.stream.flush()


#: Dask settings of the local cluster's processes. The defaults wake each worker's event
#: loop every 20 ms (tick) and its monitors every 100-500 ms, and each wake takes the GIL
#: from the running case: measured here, a worker ran the cases about 20 % slower than a
#: plain process with the defaults, and as fast with these. Set them on remote workers too.
WORKER_CONFIG = {
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def local_cluster(n_workers=None):
    """A LocalCluster for studies: ``n_workers`` (default: CPU count) processes x 1 thread."""
    import dask
    from distributed import LocalCluster
    with dask.config.set(WORKER_CONFIG):
        return LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1,
                            processes=True, dashboard_address=None)


def _start_client(scheduler, n_workers):
    """(client, cluster, close: bool, description)."""
    from distributed import Client
    if scheduler is None:
        cluster = local_cluster(n_workers)
        n = len(cluster.workers)
        return Client(cluster), cluster, True, f"LocalCluster, {n} worker processes x 1 thread"
    if isinstance(scheduler, str):
        client = Client(scheduler)
        return client, None, True, f"scheduler {scheduler}"
    return scheduler, None, False, f"client {getattr(scheduler, 'scheduler', scheduler)}"


def run_study(fmu_path, cases, *, command_csv=DEFAULT_CSV, output_interval=STUDY_INTERVAL,
              stop_time=STOP_TIME, stop_at_full_stroke=True, scheduler=None, n_workers=None,
              max_in_flight=None, progress=True):
    """Run ``cases`` through the FMU and measure each opening; a ``StudyResult``.

    ``cases``: Case objects (``one_at_a_time``, ``grid``, ``make_case``) or dicts
    {name: value}; the baseline is run first (added if missing). ``command_csv``: the
    command-pressure history (columns time,p_command[,p_upstream], Pa absolute; a constant
    p_upstream column is replaced in cases that vary it). ``output_interval``: the
    communication step (default 1e-4 s, see the module docstring). ``scheduler``: None (a
    LocalCluster of ``n_workers`` processes, one thread each, closed afterwards), an
    address, a ``distributed.Client``, or "serial" (this process). ``max_in_flight``: tasks
    on the cluster at a time (default 4 per worker thread, at least 8).

    Raises ProvenanceError if a worker would not run the FMU's bundled model, and
    ValueError for an unusable command CSV. Failing cases do not raise: see ``failures``.
    """
    fmu_path = Path(fmu_path).resolve()
    reference = Reference(fmu_path)
    cases = [as_case(reference, c) for c in cases]
    if not any(c.is_baseline for c in cases):
        cases.insert(0, BASELINE)
    command_csv = Path(command_csv)
    if not command_csv.is_file():
        raise ValueError(f"{command_csv} does not exist (the reference command-pressure CSV "
                         f"is written by valve-calibrate); pass command_csv / --input")
    with open(command_csv, encoding="utf-8") as stream:
        columns = [c.strip() for c in stream.readline().split(",")]
    table = input_table(str(command_csv), None if "p_upstream" in columns else
                        reference.p_upstream, stop_time, output_interval)
    if ("p_upstream" in columns and any(c.p_upstream is not None for c in cases)
            and np.ptp(table["p_upstream"]) > 0.0):
        # a constant column (the reference CSV's 5 bar) is simply replaced by the case's value
        raise ValueError(f"{command_csv} has a time-varying p_upstream column, and cases "
                         f"vary p_upstream")
    data = fmu_path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    serial = isinstance(scheduler, str) and scheduler == "serial"
    job = _Job(digest=digest, fmu_path=str(fmu_path), fmu_bytes=None if serial else data,
               table=table, stop_time=float(stop_time), output_interval=float(output_interval),
               stop_at_full_stroke=bool(stop_at_full_stroke), defaults=dict(reference.parameters))
    bar = _Progress(len(cases), enabled=progress)
    records = [None] * len(cases)
    started = time.perf_counter()
    if serial:
        description = f"serial, in process {os.getpid()}"
        for index, case in enumerate(cases):
            records[index] = run_case(job, index, case)
            bar.update(records[index]["status"] == "error")
    else:
        client, cluster, close, description = _start_client(scheduler, n_workers)
        try:
            started = time.perf_counter()  # the study, not the cluster's start
            records = _run_distributed(client, job, cases, bar, max_in_flight)
        finally:
            if close:
                client.close()
                if cluster is not None:
                    cluster.close()
    wall = time.perf_counter() - started
    base_record = records[next(i for i, c in enumerate(cases) if c.is_baseline)]
    results = []
    for case, rec in zip(cases, records):
        figures = rec.get("figures") or {}
        results.append(CaseResult(
            index=rec["index"], case=case, status=rec["status"], figures=figures,
            relative=_relative(figures, base_record.get("figures")) if figures else {},
            error=rec.get("error"), messages=rec.get("messages", []),
            wall_time=rec.get("wall_time"), worker=rec.get("worker"),
            model_origin=rec.get("model_origin")))
    settings = {"fmu": str(fmu_path), "fmu_sha256": digest, "command_csv": str(command_csv),
                "output_interval": float(output_interval), "stop_time": float(stop_time),
                "stop_at_full_stroke": bool(stop_at_full_stroke), "scheduler": description,
                "wall_time": wall, "cases": len(cases),
                "workers": sorted({r.worker for r in results if r.worker})}
    return StudyResult(results=results, reference=reference, settings=settings)


def _run_distributed(client, job, cases, bar, max_in_flight):
    from distributed import as_completed
    threads = sum(client.nthreads().values()) or 1
    window = max_in_flight or max(8, 4 * threads)
    [job_future] = client.scatter([job], broadcast=True, hash=False)
    records = [None] * len(cases)
    pending = {}  # future -> case index: at most ``window`` at a time
    todo = iter(enumerate(cases))
    completed = as_completed()

    def submit():
        item = next(todo, None)
        if item is not None:
            future = client.submit(run_case, job_future, *item, pure=False)
            pending[future] = item[0]
            completed.add(future)

    try:
        for _ in range(window):
            submit()
        for future in completed:
            index = pending.pop(future)
            try:
                record = future.result()
            except ProvenanceError:
                raise
            except Exception as exc:  # e.g. the worker died (KilledWorker)
                record = {"index": index, "status": "error", "messages": [],
                          "error": f"{type(exc).__name__}: {exc}"}
            records[index] = record
            bar.update(record["status"] == "error")
            submit()
    finally:
        for future in list(pending):  # only after an error: cancel what is still queued
            future.cancel()
    return records


# --- output ----------------------------------------------------------------------------
def _fmt(value, scale=1.0, digits=4):
    return "-" if value is None else f"{value * scale:.{digits}f}"


def _fmt_rel(value):
    return "-" if value is None else f"{value * 100:+.2f} %"


def conventions_in(result):
    """{quantity: convention} for k and p_upstream as varied in the study."""
    found = {}
    for r in result.results:
        for lv in r.case.levels:
            if lv.convention:
                found.setdefault(lv.name, set()).add(lv.convention)
    return found


def format_markdown(result, title="Parameter study", plot_note=None):
    """The study as Markdown: settings, conventions, baseline, the table, the failures.

    ``plot_note``: a line about the tornado plot (``write_outputs`` passes
    ``tornado_note``), listed with the settings.
    """
    s, ref = result.settings, result.reference
    base = result.baseline
    lines = [f"# {title}", "",
             f"- FMU: `{s['fmu']}` (sha256 {s['fmu_sha256'][:12]})",
             f"- command pressure: `{s['command_csv']}` (the same history in every case); "
             f"communication step {s['output_interval']:g} s, stop time {s['stop_time']:g} s"
             + (", each run ends at full stroke" if s["stop_at_full_stroke"] else ""),
             "- baseline: the FMU's standard reference (k = "
             f"{ref.describe('k', ref.parameters['k'])}, x_c = "
             f"{ref.describe('x_c', ref.parameters['x_c'])}, x_air = "
             f"{ref.describe('x_air', ref.parameters['x_air'])}, rho_oil = "
             f"{ref.describe('rho_oil', ref.parameters['rho_oil'])}, d_orifice = "
             f"{ref.describe('d_orifice', ref.parameters['d_orifice'])}, p_upstream = "
             f"{ref.describe('p_upstream', ref.p_upstream)} abs); one quantity or a grid "
             "varied, everything else held at the reference"]
    for name, conventions in conventions_in(result).items():
        for convention in (c for c in CONVENTIONS[name] if c in conventions):
            lines.append(f"- {CONVENTIONS[name][convention]}")
    lines += ["- figures (valve_tools.figures.metrics): duration from leaving the seat to full stroke; "
              "crack pressure = command pressure (gauge) at the crack instant; rate at the "
              "end of phase 1 = velocity on arrival at x_air; phase-2 rate = mean rate "
              "x_air -> x_stroke. Changes are relative to the baseline.",
              f"- run: {s['scheduler']}, {s['cases']} cases in {s['wall_time']:.1f} s "
              f"({s['cases'] / max(s['wall_time'], 1e-9):.2f} cases/s); model loaded from "
              f"the FMU's resources in every worker"]
    if plot_note:
        lines.append(f"- {plot_note}")
    lines.append("")
    if base is not None and base.status == "ok":
        lines += ["Baseline: " + ", ".join(
            f"{label} {_fmt(base.figures.get(key), scale, digits)} {unit}"
            for key, label, unit, scale, digits in FIGURES), ""]
    head = ["case", "set"]
    for key, label, unit, _, _ in FIGURES:
        head += [f"{label} ({unit})", "change"]
    head.append("status")
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in result.results:
        row = [r.case.label, r.case.settings_text(ref)]
        for key, _, _, scale, digits in FIGURES:
            row += [_fmt(r.figures.get(key), scale, digits), _fmt_rel(r.relative.get(key))]
        row.append(r.status)
        lines.append("| " + " | ".join(row) + " |")
    if result.failures:
        lines += ["", "## Failed cases", "", "| case | set | error |", "|---|---|---|"]
        for r in result.failures:
            error = (r.error or "").replace("\n", "; ").replace("|", "/")
            lines.append(f"| {r.case.label} | {r.case.settings_text(ref)} | {error} |")
    return "\n".join(lines) + "\n"


def write_csv(result, path):
    """One row per case: settings (SI), figures (SI), relative changes, status, error."""
    names = []
    for r in result.results:
        for name in list(r.case.start_values) + (["p_upstream"] if r.case.p_upstream else []):
            if name not in names:
                names.append(name)
    units = result.reference.units
    header = (["case", "label", "status"] + [f"{n} ({units.get(n) or '1'})" for n in names]
              + [f"{key} (SI)" for key, *_ in FIGURES] + [f"{key} change" for key, *_ in FIGURES]
              + [f"{t} (s)" for t in EVENT_TIMES] + ["wall_time (s)", "worker", "error"])
    with open(path, "w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        for r in result.results:
            values = dict(r.case.start_values)
            if r.case.p_upstream is not None:
                values["p_upstream"] = r.case.p_upstream
            row = [r.index, r.case.label, r.status]
            row += [repr(values.get(n, result.reference.value(n))) for n in names]
            row += ["" if r.figures.get(k) is None else repr(r.figures[k]) for k, *_ in FIGURES]
            row += ["" if r.relative.get(k) is None else repr(r.relative[k]) for k, *_ in FIGURES]
            row += ["" if r.figures.get(t) is None else repr(r.figures[t]) for t in EVENT_TIMES]
            row += ["" if r.wall_time is None else f"{r.wall_time:.3f}", r.worker or "",
                    (r.error or "").replace("\n", "; ")]
            writer.writerow(row)
    return path


def _tornado_groups(result):
    """{row of the tornado plot: its one-at-a-time cases}, in the order of the study."""
    groups = {}
    for r in result.results:
        if len(r.case.levels) == 1:
            groups.setdefault(r.case.levels[0].group, []).append(r)
    return groups


#: Why a study without one-at-a-time cases (a grid of two or more quantities) has no plot.
NO_TORNADO = ("no tornado plot: tornado plots are for one-at-a-time variations (--vary, "
              "one_at_a_time), and this study has none (each case of a grid varies several "
              "quantities at once)")


def tornado_note(result, plot=True, name="study", figure="duration"):
    """The line ``write_outputs`` puts in the Markdown about ``<name>-tornado.png``."""
    if not plot:
        return "no tornado plot: not requested (--no-plot)"
    if not _tornado_groups(result):
        return NO_TORNADO
    label = next(f[1] for f in FIGURES if f[0] == figure)
    return (f"tornado plot: `{name}-tornado.png`, change of the {label} from the baseline in "
            f"the one-at-a-time cases")


def plot_tornado(result, path, figure="duration"):
    """Tornado plot of the one-at-a-time cases: change of ``figure`` against the baseline.

    One row per varied quantity (with its convention), the largest effect on top, one bar
    per level. Returns the path, or None (and writes nothing) if the study has no
    one-at-a-time case: a grid's cases vary several quantities at once.
    """
    from matplotlib.figure import Figure

    meta = {key: (label, unit, scale, digits) for key, label, unit, scale, digits in FIGURES}
    label, unit, scale, digits = meta[figure]
    groups = _tornado_groups(result)
    if not groups:
        return None

    def size(rows):
        return max([abs(r.relative.get(figure) or 0.0) for r in rows] + [0.0])

    order = sorted(groups, key=lambda g: size(groups[g]))  # bottom to top
    fig = Figure(figsize=(8.0, 1.5 + 0.3 * sum(len(rows) for rows in groups.values())
                          + 0.3 * len(order)))
    ax = fig.subplots()
    colors = ["#1f4e79", "#2e75b6", "#9dc3e6", "#c55a11", "#f4b183", "#548235", "#a9d18e"]
    extent = max(size(rows) for rows in groups.values()) * 100 or 1.0
    ticks = []
    for y, group in enumerate(order):
        rows = groups[group]
        height = 0.8 / len(rows)
        for i, r in enumerate(rows):
            yy = y + 0.4 - height * (i + 0.5)
            rel = r.relative.get(figure)
            level = r.case.levels[0].text.lstrip("= ")
            if rel is None:
                ax.text(0, yy, f" {level}: {r.status}", va="center", fontsize=8, color="red")
                continue
            ax.barh(yy, rel * 100, height=height * 0.9, color=colors[i % len(colors)])
            ax.text(rel * 100 + (0.01 if rel >= 0 else -0.01) * extent, yy,
                    f"{level}: {rel * 100:+.1f} %", va="center", fontsize=8,
                    ha="left" if rel >= 0 else "right")
        ticks.append(group)
    ax.set_yticks(range(len(order)), ticks)
    ax.set_ylim(-0.5, len(order) - 0.5)
    ax.axvline(0.0, color="black", linewidth=0.8)
    ax.set_xlim(-1.45 * extent, 1.45 * extent)
    ax.set_xlabel(f"change of the {label} from the baseline (%)")
    base = result.baseline
    base_text = (f"{base.figures[figure] * scale:.{digits}f} {unit}"
                 if base is not None and base.figures.get(figure) is not None else "n/a")
    ax.set_title(f"Effect on the {label} (baseline {base_text})", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def write_outputs(result, out_dir, name="study", plot=True, figure="duration", title=None):
    """Write <name>.csv, <name>.md and <name>-tornado.png into ``out_dir``; their paths.

    Without a plot (``plot=False``, or no one-at-a-time case: ``tornado_note`` says which,
    in the Markdown too) a ``<name>-tornado.png`` left by an earlier run is removed, so the
    folder never pairs this study's table with another study's plot.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"csv": write_csv(result, out_dir / f"{name}.csv")}
    md = paths["markdown"] = out_dir / f"{name}.md"
    png = out_dir / f"{name}-tornado.png"
    if plot and plot_tornado(result, png, figure) is not None:
        paths["plot"] = png
    else:
        png.unlink(missing_ok=True)
    note = tornado_note(result, plot, name, figure)
    md.write_text(format_markdown(result, title or f"Parameter study: {name}", note),
                  encoding="utf-8")
    return paths


# --- command line ----------------------------------------------------------------------
_LEVEL = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(%|[A-Za-z][\w/.]*)?\s*$")


def parse_level(text):
    """'-10%' -> (-0.1, None); '2mm' -> (None, (2.0, 'mm')); '0.002' -> (None, 0.002)."""
    match = _LEVEL.match(text)
    if not match:
        raise ValueError(f"{text!r} is not a level (e.g. -10%, 0.002, 2mm, 4.5bar)")
    number, unit = float(match.group(1)), match.group(2)
    if unit == "%":
        return number / 100.0, None
    return None, (number, unit) if unit else number


def parse_variation(text, conventions=None):
    """'k=-10%,-30%' -> Variation('k', fractions=(-0.1, -0.3)); values likewise."""
    name, sep, levels = text.partition("=")
    if not sep or not name.strip() or not levels.strip():
        raise ValueError(f"{text!r}: expected NAME=LEVEL[,LEVEL...], e.g. k=-10%,-30%")
    fractions, values = [], []
    for item in levels.split(","):
        fraction, value = parse_level(item)
        (fractions.append(fraction) if fraction is not None else values.append(value))
    name = name.strip()
    return Variation(name, tuple(fractions), tuple(values),
                     (conventions or {}).get(name))


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="valve-study", description=__doc__.split("\n\n")[0],
        # argparse %-formats help strings and the usage, not the description or the epilog
        epilog="Levels: -10% (fraction of the reference), 0.002 (SI), 2mm or 4.5bar (display "
               "unit). Example: valve-study --vary x_air=-10%,-30%,-50% --vary "
               "k=-10%,-30%,-50% --spring-hold preload")
    parser.add_argument("--fmu", default="valve.fmu", help="FMU to run (default ./valve.fmu)")
    parser.add_argument("--input", default=str(DEFAULT_CSV),
                        help="command-pressure CSV (time,p_command; Pa absolute)")
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=LEVELS",
                        help="one at a time: each level of NAME with the rest at the reference")
    parser.add_argument("--grid", action="append", default=[], metavar="NAME=LEVELS",
                        help="cartesian product of all --grid quantities' levels")
    parser.add_argument("--spring-hold", choices=("x_c", "preload"), default="x_c",
                        help="varying k holds the pre-compression x_c (default: preload and "
                             "crack pressure change) or the preload k x_c (x_c adjusted)")
    parser.add_argument("--upstream-basis", choices=("absolute", "gauge"), default="absolute",
                        help="fractions of p_upstream apply to the absolute pressure (default, "
                             "5 bar abs) or to the gauge pressure (4 bar gauge)")
    parser.add_argument("--step", type=float, default=STUDY_INTERVAL,
                        help="communication step, s (default %(default)g; 1e-5 as valve-table1)")
    parser.add_argument("--stop-time", type=float, default=STOP_TIME,
                        help="stop time, s (default %(default)g; runs end at full stroke)")
    parser.add_argument("--scheduler", default=None,
                        help="address of a running Dask scheduler (tcp://host:8786), or "
                             "'serial' to run in this process; default: a local cluster")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes of the local cluster (default: CPU count)")
    parser.add_argument("--out", default="study-out", help="output folder (default %(default)s)")
    parser.add_argument("--name", default="study", help="file name stem (default %(default)s)")
    parser.add_argument("--figure", default="duration", choices=[f[0] for f in FIGURES],
                        help="figure of the tornado plot (default %(default)s)")
    parser.add_argument("--no-plot", action="store_true",
                        help="no tornado plot (an earlier NAME-tornado.png is removed)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    args = parser.parse_args(argv)
    if not args.vary and not args.grid:
        parser.error("nothing to vary: give --vary NAME=LEVELS and/or --grid NAME=LEVELS")
    if not Path(args.fmu).is_file():
        parser.error(f"{args.fmu} does not exist: build it first with `python build_fmu.py`")
    conventions = {"k": f"hold_{args.spring_hold}", "p_upstream": args.upstream_basis}
    try:
        reference = Reference(args.fmu)
        cases = one_at_a_time(reference, [parse_variation(v, conventions) for v in args.vary])
        if args.grid:
            cases += grid(reference, [parse_variation(v, conventions) for v in args.grid])[1:]
        result = run_study(args.fmu, cases, command_csv=args.input, output_interval=args.step,
                           stop_time=args.stop_time, scheduler=args.scheduler,
                           n_workers=args.workers, progress=not args.quiet)
    except (ValueError, ProvenanceError) as exc:
        parser.error(str(exc))
    stale = Path(args.out) / f"{args.name}-tornado.png"
    stale = stale if stale.is_file() else None
    paths = write_outputs(result, args.out, name=args.name, plot=not args.no_plot,
                          figure=args.figure)
    sys.stdout.write(paths["markdown"].read_text(encoding="utf-8"))
    written = "\nwritten: " + ", ".join(str(p) for p in paths.values())
    if "plot" not in paths:
        written += "; " + tornado_note(result, not args.no_plot, args.name, args.figure)
        if stale is not None:
            written += f"; removed {stale}, left by an earlier run"
    print(written)
    return 1 if result.failures else 0


if __name__ == "__main__":  # python -m valve_tools.studies.study: run the importable module's main,
    from valve_tools.studies.study import main as _main  # so tasks pickle by reference, not __main__
    sys.exit(_main())
