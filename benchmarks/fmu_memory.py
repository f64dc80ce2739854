"""Resident memory of the valve FMU in one process: over instantiate / simulate / free
cycles, and over refused inputs and logged messages in one instance.

    .venv/bin/python benchmarks/fmu_memory.py --fmu valve.fmu [--cycles 1000]
        [--refused 1000000] [--logged 100000] [--openings 500]

Prints the growth of the process's resident set (VmRSS) from the end of the first cycle to
the end of the last, for:

- a native host (tests/native/fmi2_host.c, compiled here) that loads the FMU's binary once
  and runs every cycle in it, as a simulator does;
- fmpy, with one ``FMU2Slave`` per cycle (fmpy loads and unloads the library each time),
  side by side with the same loop over a trivial C FMU built here, which measures fmpy's
  own share: the valve's is the difference.

A cycle: instantiate, setupExperiment, the command pressure 30 bar, initialization, ten
steps of 5 ms (the valve opens: events are logged), terminate, free. The issue's target is
under 2 MB for 1000 cycles.

Then, in one instance of the C host (and the refused inputs also through fmpy), after a
warm-up of a hundredth of each: ``--refused`` inputs refused (fmi2Discard) with their
category switched off, the same number with it on, and ``--logged`` messages logged with
logging on (a warning each: liquid inventory set while the poppet is open), with the time
per call. Issue 13's target: 1e6 refused inputs and 1e5 logged messages grow the process by
less than 1 MB. pythonfmu's binary kept about 273 B of every message. Last, ``--openings``
open-and-close cycles with logging on (each logs its events): the model itself keeps every
event of the valve (ValveModel.events, which its event outputs and its FMU state are made
of), and this prints what that costs per event. Not a test: it prints figures.
"""

import argparse
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from valve_tools.packaging import native  # noqa: E402

NULL_FUNCTIONS = """fmi2GetTypesPlatform fmi2GetVersion fmi2SetDebugLogging fmi2Instantiate
fmi2FreeInstance fmi2SetupExperiment fmi2EnterInitializationMode fmi2ExitInitializationMode
fmi2Terminate fmi2Reset fmi2GetReal fmi2GetInteger fmi2GetBoolean fmi2GetString fmi2SetReal
fmi2SetInteger fmi2SetBoolean fmi2SetString fmi2GetFMUstate fmi2SetFMUstate fmi2FreeFMUstate
fmi2SerializedFMUstateSize fmi2SerializeFMUstate fmi2DeSerializeFMUstate
fmi2GetDirectionalDerivative fmi2SetRealInputDerivatives fmi2GetRealOutputDerivatives
fmi2DoStep fmi2CancelStep fmi2GetStatus fmi2GetRealStatus fmi2GetIntegerStatus
fmi2GetBooleanStatus fmi2GetStringStatus""".split()
NULL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Null" guid="{null}">
<CoSimulation modelIdentifier="Null"/>
<ModelVariables><ScalarVariable name="u" valueReference="17" causality="input"
variability="continuous"><Real start="0"/></ScalarVariable></ModelVariables>
<ModelStructure/></fmiModelDescription>"""

FMPY_CYCLES = r"""
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, identifier, vr, cycles = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
md = read_model_description(path)
folder = extract(path)
def rss():
    return int([l for l in open("/proc/self/status") if l.startswith("VmRSS")][0].split()[1])
marks = []
for n in range(cycles):
    s = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=identifier,
                  instanceName="cycle")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.setReal([vr], [30e5])
    s.enterInitializationMode()
    s.exitInitializationMode()
    for k in range(10):
        s.doStep(k * 0.005, 0.005)
    s.terminate()
    s.freeInstance()
    if n in (0, cycles - 1):
        marks.append(rss())
print(marks[1] - marks[0])
"""


def null_fmu(folder):
    source = folder / "null.c"
    lines = ["#include <stdlib.h>"]
    for name in NULL_FUNCTIONS:
        if name == "fmi2GetTypesPlatform":
            lines.append(f'const char *{name}(void) {{ return "default"; }}')
        elif name == "fmi2GetVersion":
            lines.append(f'const char *{name}(void) {{ return "2.0"; }}')
        elif name == "fmi2Instantiate":
            lines.append(f"void *{name}() {{ return malloc(64); }}")
        elif name == "fmi2FreeInstance":
            lines.append(f"void {name}(void *c) {{ free(c); }}")
        else:
            lines.append(f"int {name}() {{ return 0; }}")
    source.write_text("\n".join(lines) + "\n")
    library = folder / "Null.so"
    subprocess.run([*native.find_compiler(), "-shared", "-fPIC", "-w", "-o", str(library),
                    str(source)], check=True)
    fmu = folder / "Null.fmu"
    with zipfile.ZipFile(fmu, "w") as archive:
        archive.writestr("modelDescription.xml", NULL_DESCRIPTION)
        archive.write(library, "binaries/linux64/Null.so")
        archive.writestr("resources/.keep", "")
    return fmu


def native_cycles(fmu, folder, cycles):
    from fmpy import read_model_description
    md = read_model_description(str(fmu))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    extracted = folder / "extracted"
    zipfile.ZipFile(fmu).extractall(extracted)
    host = native.compile_program(ROOT / "tests" / "native" / "fmi2_host.c", folder / "host")
    uri = (extracted / "resources").as_uri()
    script = []
    for n in range(cycles):
        script += [f"instantiate cycle {md.guid} {uri} 0", "setup 0",
                   f"set_real {vrs['p_command']} 3e6", "enter", "exit"]
        script += [f"step {k * 0.005!r} 0.005" for k in range(10)] + ["terminate", "free"]
        if n in (0, cycles - 1):
            script.append("rss")
    proc = subprocess.run([str(host), str(extracted / "binaries" / "linux64" /
                                          "PoppetValve.so")], input="\n".join(script) + "\n",
                          capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"},
                          check=True)
    if " ERROR" in proc.stdout or " FATAL" in proc.stdout:
        raise RuntimeError("the native host saw errors:\n" + proc.stdout[-2000:])
    first, last = (int(line.split()[1]) for line in proc.stdout.splitlines()
                   if line.startswith("rss "))
    return last - first


FMPY_REFUSED = r"""
import math, sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
path, vr, count = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
md = read_model_description(path)
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="PoppetValve",
              instanceName="refused")
s.instantiate(loggingOn=False)
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
def rss():
    return int([l for l in open("/proc/self/status") if l.startswith("VmRSS")][0].split()[1])
def refuse(n):
    for _ in range(n):
        try:
            s.setReal([vr], [math.nan])
        except FMICallException:  # fmi2Discard
            pass
refuse(count // 100)
before = rss()
refuse(count)
print(rss() - before)
"""


def _host_run(fmu, folder, script):
    """Run ``script`` (after an instantiate) in the C host on an extraction of ``fmu``."""
    from fmpy import read_model_description
    md = read_model_description(str(fmu))
    extracted = folder / "extracted-one"
    if not extracted.exists():
        zipfile.ZipFile(fmu).extractall(extracted)
    host = native.compile_program(ROOT / "tests" / "native" / "fmi2_host.c", folder / "host1")
    lines = [f"instantiate one {md.guid} {(extracted / 'resources').as_uri()} 1",
             "print_log 0"] + script
    proc = subprocess.run([str(host), str(extracted / "binaries" / "linux64" /
                                          "PoppetValve.so")], input="\n".join(lines) + "\n",
                          capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"},
                          check=True)
    if "FATAL=0" not in proc.stdout or " FATAL" in proc.stdout.replace("FATAL=0", ""):
        raise RuntimeError("the native host saw fmi2Fatal:\n" + proc.stdout[-2000:])
    rss = [int(line.split()[1]) for line in proc.stdout.splitlines() if line.startswith("rss ")]
    seconds = [float(line.split()[-1]) for line in proc.stdout.splitlines()
               if line.startswith("repeat ")]
    return rss, seconds, proc.stdout


def message_growth(fmu, folder, refused, logged):
    """kB grown and s per call: refused inputs with their category off, on; logged messages."""
    from fmpy import read_model_description
    vrs = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
    refuse = f"set_real {vrs['p_command']} nan"
    warn = f"set_real {vrs['x_air']} 0.01"  # the poppet is open: a warning each time
    script = ["setup 0", "enter", "exit", f"set_real {vrs['p_command']} 3e6", "advance 0.01",
              "debug_logging 0 logStatusDiscard", f"repeat {refused // 100} {refuse}", "rss",
              f"repeat {refused} {refuse}", "rss",
              "debug_logging 1 logStatusDiscard", f"repeat {refused // 100} {refuse}", "rss",
              f"repeat {refused} {refuse}", "rss",
              f"repeat {logged // 100} {warn}", "rss", f"repeat {logged} {warn}", "rss"]
    rss, seconds, stdout = _host_run(fmu, folder, script)
    if f"WARNING={logged} " not in stdout or f"DISCARD={refused} " not in stdout:
        raise RuntimeError("the calls did not return what was expected:\n" + stdout[-2000:])
    return ((rss[1] - rss[0], seconds[1] / refused), (rss[3] - rss[2], seconds[3] / refused),
            (rss[5] - rss[4], seconds[5] / logged))


def event_history(fmu, folder, openings):
    """(events, kB grown) over ``openings`` open-and-close cycles with logging on."""
    from fmpy import read_model_description
    vrs = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
    cycle = (f"set_real {vrs['p_command']} 3e6 ; advance 0.3 ; set_real {vrs['p_command']} 1e5"
             f" ; advance 0.1")
    script = ["setup 0", "enter", "exit", f"repeat {max(1, openings // 10)} {cycle}",
              "log_count", "rss", f"repeat {openings} {cycle}", "log_count", "rss"]
    rss, _, stdout = _host_run(fmu, folder, script)
    counts = [int(line.split()[1]) for line in stdout.splitlines()
              if line.startswith("log_count ")]
    return counts[1] - counts[0], rss[1] - rss[0]


def fmpy_refused(fmu, vr, count):
    proc = subprocess.run([sys.executable, "-c", FMPY_REFUSED, str(fmu), str(vr), str(count)],
                          capture_output=True, text=True, check=True)
    return int(proc.stdout.split()[-1])


def fmpy_cycles(fmu, identifier, vr, cycles):
    proc = subprocess.run([sys.executable, "-c", FMPY_CYCLES, str(fmu), identifier, str(vr),
                           str(cycles)], capture_output=True, text=True, check=True)
    return int(proc.stdout.split()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--fmu", default=str(ROOT / "valve.fmu"),
                        help="FMU to measure (default: valve.fmu in the repository)")
    parser.add_argument("--cycles", type=int, default=1000,
                        help="instantiate/simulate/free cycles (default %(default)s)")
    parser.add_argument("--refused", type=int, default=1_000_000,
                        help="refused inputs in one instance, with their category off and "
                             "again on (default %(default)s)")
    parser.add_argument("--logged", type=int, default=100_000,
                        help="messages logged in one instance with logging on (default "
                             "%(default)s)")
    parser.add_argument("--openings", type=int, default=500,
                        help="open-and-close cycles whose valve events the model keeps "
                             "(default %(default)s)")
    args = parser.parse_args(argv)
    from fmpy import read_model_description
    vr = {v.name: v.valueReference
          for v in read_model_description(args.fmu).modelVariables}["p_command"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        host_kb = native_cycles(Path(args.fmu), tmp, args.cycles)
        valve_kb = fmpy_cycles(args.fmu, "PoppetValve", vr, args.cycles)
        null_kb = fmpy_cycles(null_fmu(tmp), "Null", 17, args.cycles)
        off, on, logged = message_growth(Path(args.fmu), tmp, args.refused, args.logged)
        through_fmpy = fmpy_refused(args.fmu, vr, args.refused)
        events, events_kb = event_history(Path(args.fmu), tmp, args.openings)
    print(f"resident memory growth over {args.cycles} instantiate/simulate/free cycles "
          f"(first to last cycle)")
    print(f"  native C host, library loaded once     {host_kb / 1024:7.2f} MB  (target < 2 MB)")
    print(f"  fmpy, FMU2Slave per cycle: valve FMU   {valve_kb / 1024:7.2f} MB")
    print(f"  fmpy, FMU2Slave per cycle: trivial FMU {null_kb / 1024:7.2f} MB  (fmpy's own)")
    print(f"  the valve FMU's share under fmpy       {(valve_kb - null_kb) / 1024:7.2f} MB")
    print("resident memory growth in one instance (target: < 1 MB for 1e6 refused inputs and "
          "1e5 logged messages)")
    for what, count, (kb, seconds) in (
            ("refused inputs, category off", args.refused, off),
            ("refused inputs, category on", args.refused, on),
            ("messages logged, logging on", args.logged, logged)):
        print(f"  C host, {count:9,d} {what:30s} {kb / 1024:7.2f} MB  {seconds * 1e6:6.2f} us "
              f"per call  {'met' if kb < 1024 else 'NOT met'}")
    print(f"  fmpy,   {args.refused:9,d} refused inputs, logging off    "
          f"{through_fmpy / 1024:7.2f} MB  {'met' if through_fmpy < 1024 else 'NOT met'}")
    per_event = events_kb * 1024 / max(events, 1)
    print(f"  the model's own event history: {events:,d} events logged over {args.openings} "
          f"openings grew it by {events_kb / 1024:.2f} MB, {per_event:.0f} B per event "
          f"({per_event * 1e5 / 2**20:.1f} MB per 1e5 events; ValveModel.events keeps "
          f"every event)")


if __name__ == "__main__":
    main()
