"""Resident memory over instantiate / simulate / free cycles of the valve FMU in one process.

    .venv/bin/python benchmarks/fmu_memory.py --fmu valve.fmu [--cycles 1000]

Prints the growth of the process's resident set (VmRSS) from the end of the first cycle to
the end of the last, for:

- a native host (tests/native/fmi2_host.c, compiled here) that loads the FMU's binary once
  and runs every cycle in it, as a simulator does;
- fmpy, with one ``FMU2Slave`` per cycle (fmpy loads and unloads the library each time),
  side by side with the same loop over a trivial C FMU built here, which measures fmpy's
  own share: the valve's is the difference.

A cycle: instantiate, setupExperiment, the command pressure 30 bar, initialization, ten
steps of 5 ms (the valve opens: events are logged), terminate, free. The issue's target is
under 2 MB for 1000 cycles. Not a test: it prints figures.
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
    args = parser.parse_args(argv)
    from fmpy import read_model_description
    vr = {v.name: v.valueReference
          for v in read_model_description(args.fmu).modelVariables}["p_command"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        host_kb = native_cycles(Path(args.fmu), tmp, args.cycles)
        valve_kb = fmpy_cycles(args.fmu, "PoppetValve", vr, args.cycles)
        null_kb = fmpy_cycles(null_fmu(tmp), "Null", 17, args.cycles)
    print(f"resident memory growth over {args.cycles} instantiate/simulate/free cycles "
          f"(first to last cycle)")
    print(f"  native C host, library loaded once     {host_kb / 1024:7.2f} MB  (target < 2 MB)")
    print(f"  fmpy, FMU2Slave per cycle: valve FMU   {valve_kb / 1024:7.2f} MB")
    print(f"  fmpy, FMU2Slave per cycle: trivial FMU {null_kb / 1024:7.2f} MB  (fmpy's own)")
    print(f"  the valve FMU's share under fmpy       {(valve_kb - null_kb) / 1024:7.2f} MB")


if __name__ == "__main__":
    main()
