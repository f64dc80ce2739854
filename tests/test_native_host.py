"""The FMU in a native host: a C FMI 2.0 master (tests/native/fmi2_host.c), compiled here
with the system C compiler, started with a clean environment (no LD_PRELOAD, PYTHONHOME or
PYTHONPATH; PATH=/usr/bin:/bin puts the distribution's python3 first, not the one that
built the FMU), loading the FMU's Linux binary with dlopen as a simulator does.
"""

import math
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

from valve_tools.running import fmu_run
from valve_tools.figures import metrics
from valve_tools.packaging import native
from valve_tools.studies.validate import ORIFICES

CLEAN_ENV = {"PATH": "/usr/bin:/bin"}
DISTRIBUTION_LIBPYTHON = Path("/usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0")
STEP = 1e-4         # s, communication step of the reference runs here
STOP_TIME = 1.0     # s, as valve-table1


@pytest.fixture(scope="session")
def host(tmp_path_factory):
    if native.find_compiler() is None:
        pytest.fail("no C compiler: the native host cannot be built (CI has one)")
    source = Path(__file__).parent / "native" / "fmi2_host.c"
    return native.compile_program(source, tmp_path_factory.mktemp("host") / "fmi2_host")


@pytest.fixture(scope="session")
def fmu_folder(valve_fmu, tmp_path_factory):
    """The FMU extracted: (folder, its Linux binary, GUID, value references by name)."""
    from fmpy import read_model_description
    folder = tmp_path_factory.mktemp("extracted")
    zipfile.ZipFile(valve_fmu).extractall(folder)
    md = read_model_description(str(valve_fmu))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    return folder, folder / "binaries" / "linux64" / "PoppetValve.so", md.guid, vrs


def run_host(host, library, lines, env=None, timeout=300, prefix=()):
    proc = subprocess.run([*prefix, str(host), str(library)], input="\n".join(lines) + "\n",
                          capture_output=True, text=True, env=CLEAN_ENV if env is None else env,
                          timeout=timeout)
    return proc


def instantiate(fmu_folder, uri=None, logging=1, guid=None):
    folder, _, md_guid, _ = fmu_folder
    uri = uri or (folder / "resources").as_uri()
    return f"instantiate valve {guid or md_guid} {uri} {logging}"


def statuses(stdout, command):
    return [line.split()[1] for line in stdout.splitlines() if line.startswith(command + " ")]


def logs(stdout, level=None):
    found = [line[4:] for line in stdout.splitlines() if line.startswith("LOG ")]
    return [entry for entry in found if level is None or entry.startswith(level + " ")]


# --- loading -----------------------------------------------------------------------------
def test_the_binary_links_no_libpython(fmu_folder):
    _, library, _, _ = fmu_folder
    needed = subprocess.run(["readelf", "-d", str(library)], capture_output=True, text=True)
    assert "libpython" not in needed.stdout  # found and loaded at run time instead


def test_it_runs_the_python_it_was_built_with_and_that_python_s_standard_library(
        host, fmu_folder):
    _, library, _, _ = fmu_folder
    proc = run_host(host, library, [instantiate(fmu_folder), "python_info"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "instantiate ok" in proc.stdout
    [info] = [line.split() for line in proc.stdout.splitlines() if line.startswith("python_info")]
    version, prefix, os_file = info[1:]
    assert version == sys.version.split()[0] and native.build_libpython()
    assert prefix == sys.base_prefix
    assert os_file == str(Path(sysconfig.get_paths()["stdlib"]) / "os.py")


@pytest.mark.skipif(not DISTRIBUTION_LIBPYTHON.is_file(),
                    reason=f"no second Python on this machine ({DISTRIBUTION_LIBPYTHON})")
def test_the_environment_variable_chooses_another_python(host, fmu_folder):
    _, library, _, _ = fmu_folder
    env = dict(CLEAN_ENV, POPPET_VALVE_LIBPYTHON=str(DISTRIBUTION_LIBPYTHON))
    proc = run_host(host, library, [instantiate(fmu_folder), "python_info", "setup 0",
                                    "enter", "exit", "step 0 0.01", "free"], env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    [info] = [line.split() for line in proc.stdout.splitlines() if line.startswith("python_info")]
    assert info[2] == "/usr" and info[3] == "/usr/lib/python3.11/os.py"
    assert statuses(proc.stdout, "step") == ["OK"]


def test_without_a_usable_libpython_instantiate_says_what_it_looked_for(host, fmu_folder):
    _, library, _, _ = fmu_folder
    env = dict(CLEAN_ENV, POPPET_VALVE_LIBPYTHON="/nonexistent/libpython3.11.so.1.0")
    proc = run_host(host, library, [instantiate(fmu_folder)], env=env)
    assert proc.returncode == 0 and "instantiate NULL" in proc.stdout
    [message] = logs(proc.stdout, "ERROR")
    assert "found no usable shared libpython 3.9 or newer" in message
    assert "POPPET_VALVE_LIBPYTHON" in message and "/nonexistent/libpython3.11.so.1.0" in message


@pytest.mark.parametrize("form", ["file:///", "file:/", "file://localhost/", "percent"])
def test_every_file_uri_form_is_accepted(host, fmu_folder, tmp_path, form):
    folder, _, _, _ = fmu_folder
    if form == "percent":  # a folder with a space and a non-ASCII letter in its name
        spaced = tmp_path / "with space ä"
        shutil.copytree(folder, spaced)
        folder, uri = spaced, (spaced / "resources").as_uri()
        assert "%20" in uri and "%C3%A4" in uri
    else:
        uri = form + str(folder / "resources").lstrip("/")
    library = folder / "binaries" / "linux64" / "PoppetValve.so"
    proc = run_host(host, library, [instantiate(fmu_folder, uri=uri), "setup 0", "enter",
                                    "exit", "step 0 0.001", "free"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "instantiate ok" in proc.stdout and statuses(proc.stdout, "step") == ["OK"]


@pytest.mark.parametrize("uri, guid, expected", [
    ("file:///nonexistent/resources", None, "no such folder"),
    ("http://example.com/resources", None, "is not a file URI"),
    ("/plain/path/resources", None, "is not a file URI"),
    ("file://otherhost/resources", None, "names another host"),
    ("file:///tmp/%zz", None, "invalid percent-encoding"),
    ("NULL", None, "no resource location"),
    (None, "{not-this-fmu}", "does not match this FMU's"),
    (None, "NULL", "does not match this FMU's"),
])
def test_a_bad_instantiate_returns_null_with_a_message(host, fmu_folder, uri, guid, expected):
    _, library, _, _ = fmu_folder
    proc = run_host(host, library, [instantiate(fmu_folder, uri=uri, guid=guid)])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "instantiate NULL" in proc.stdout and expected in logs(proc.stdout, "ERROR")[-1]


def test_model_exchange_is_refused(host, fmu_folder):
    _, library, _, _ = fmu_folder
    proc = run_host(host, library, [instantiate(fmu_folder) + " 0"])  # fmi2ModelExchange
    assert "instantiate NULL" in proc.stdout and "co-simulation only" in proc.stdout


# --- the reference opening, against fmpy -------------------------------------------------
def _host_run(host, fmu_folder, d_orifice):
    _, library, _, vrs = fmu_folder
    table = fmu_run.input_table(str(fmu_run.REFERENCE_CSV), 5e5, STOP_TIME, STEP)
    grid = fmu_run.communication_grid(STOP_TIME, STEP)
    pc = fmu_run.held_values(table, "p_command", grid)
    pu = fmu_run.held_values(table, "p_upstream", grid)
    out = f"get_real {vrs['x']} {vrs['v']} {vrs['x_max']}"
    lines = [instantiate(fmu_folder, logging=0), "setup 0", f"set_real {vrs['d_orifice']} "
             f"{d_orifice!r}", "enter", "exit", out, f"get_integer {vrs['phase']}"]
    for k, (t0, t1) in enumerate(zip(grid[:-1].tolist(), grid[1:].tolist())):
        lines += [f"set_real {vrs['p_command']} {float(pc[k])!r}",
                  f"set_real {vrs['p_upstream']} {float(pu[k])!r}", f"step {t0!r} {t1 - t0!r}",
                  out, f"get_integer {vrs['phase']}"]
    lines.append("free")
    proc = run_host(host, library, lines)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert set(statuses(proc.stdout, "step")) == {"OK"}
    reals = np.array([[float(v) for v in line.split()[2:]] for line in proc.stdout.splitlines()
                      if line.startswith("get_real OK")])
    phase = np.array([int(line.split()[2]) for line in proc.stdout.splitlines()
                      if line.startswith("get_integer OK")])
    return grid, reals, phase, pc, pu


@pytest.mark.parametrize("case", list(ORIFICES))
def test_the_reference_opening_in_the_c_host_equals_fmpy(host, fmu_folder, valve_fmu, case):
    grid, reals, phase, pc, pu = _host_run(host, fmu_folder, ORIFICES[case])
    by_fmpy = fmu_run.simulate(valve_fmu, str(fmu_run.REFERENCE_CSV), stop_time=STOP_TIME,
                               output_interval=STEP, start_values={"d_orifice": ORIFICES[case]},
                               fresh_process=True)
    np.testing.assert_array_equal(by_fmpy.time, grid)
    np.testing.assert_array_equal(by_fmpy.phase, phase)
    for column, name in enumerate(("x", "v", "x_max")):  # printed with 17 digits: exact
        np.testing.assert_array_equal(getattr(by_fmpy, name), reals[:, column], err_msg=name)
    in_host = metrics.Trajectory(time=grid, x=reals[:, 0], v=reals[:, 1], phase=phase,
                                 p_command=pc, p_upstream=pu, p_ambient=1e5, x_air=15e-3,
                                 x_stroke=30e-3, x_max=reals[:, 2])
    ours, theirs = metrics.measure_opening(in_host), metrics.measure_opening(by_fmpy)
    assert ours.duration == theirs.duration and ours.duration == pytest.approx(
        {"4mm": 0.2216, "2mm": 0.5776}[case], rel=5e-3)


# --- statuses through a printf logger ------------------------------------------------------
def test_the_status_table_through_the_c_host(host, fmu_folder):
    _, library, _, vrs = fmu_folder
    script = [instantiate(fmu_folder), "setup 0",
              f"set_real {vrs['m']} -1",                    # a bad parameter
              "reset", "setup 0", "enter", "exit",
              f"set_real {vrs['p_command']} nan",           # a bad input: discarded
              f"set_real {vrs['p_command']} 3e6", "step 0 0.01", "get_state",
              f"set_real {vrs['p_upstream']} inf", "step 0.01 0.01",   # the step refused
              "step 0.01 0.01",                              # in the error state
              "set_state", "step 0.01 0.01",                 # a valid state leads on
              "step 5 0.01",                                 # not the FMU's time
              "reset", "setup 0", "enter", "exit",
              f"set_real {vrs['p_command']} 3e6", "step 0 0.01",
              f"set_real {vrs['x_air']} 0.01",               # oil added while open: waits
              f"set_string {vrs['m']} 100% sure %s %n",      # '%' in an echoed value
              "null_calls", "free"]
    proc = run_host(host, library, script)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert statuses(proc.stdout, "set_real") == ["ERROR", "DISCARD", "OK", "DISCARD", "OK",
                                                 "WARNING"]
    assert statuses(proc.stdout, "step") == ["OK", "ERROR", "ERROR", "OK", "ERROR", "OK"]
    assert statuses(proc.stdout, "set_state") == ["OK"]
    assert statuses(proc.stdout, "set_string") == ["ERROR"]
    assert "null_calls ERROR ERROR ERROR" in proc.stdout
    errors = logs(proc.stdout, "ERROR")
    assert any("m = -1.0 kg is outside the allowed range" in e for e in errors)
    assert any("not allowed in the state 'error'" in e for e in errors)
    assert any("value '100% sure %s %n' refused" in e for e in errors)  # printed as written
    assert logs(proc.stdout, "OK")[0].startswith("OK logEvents t = 0 s: left the seat")


def test_the_warnings_of_the_traps_are_the_calls_status_in_the_c_host(host, fmu_folder):
    """An input pressure in bar where Pa is due warns (fmi2Warning) from the fmi2SetReal that
    set it, once per input, and the run goes on; an air column longer than the stroke too."""
    _, library, _, vrs = fmu_folder
    script = [instantiate(fmu_folder), "setup 0", "enter", "exit",
              f"set_real {vrs['p_command']} 19.32", f"set_real {vrs['p_command']} 19.32",
              f"set_real {vrs['p_upstream']} 5", "step 0 0.01",
              f"set_real {vrs['p_command']} 3e6", "step 0.01 0.01",
              f"set_real {vrs['x_air']} 0.04", "free"]
    proc = run_host(host, library, script)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert statuses(proc.stdout, "set_real") == ["WARNING", "OK", "WARNING", "OK", "WARNING"]
    assert statuses(proc.stdout, "step") == ["OK", "OK"]
    warnings = logs(proc.stdout, "WARNING")
    assert "p_command = 19.32 Pa (absolute) is below 0.1 bar absolute" in warnings[0]
    assert "p_upstream = 5 Pa (absolute)" in warnings[1]
    assert "runs as the no-oil case" in warnings[2]


# --- the process -----------------------------------------------------------------------------
@pytest.mark.parametrize("free", [True, False])
def test_the_host_exits_cleanly(host, fmu_folder, free):
    _, library, _, _ = fmu_folder
    script = [instantiate(fmu_folder), "setup 0", "enter", "exit", "step 0 0.01"]
    for _ in range(4):  # the exit-time fault in pythonfmu's binary aborted about half the runs
        proc = run_host(host, library, script + (["free"] if free else []))
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr[-2000:]


def _rss_after_cycles(host, fmu_folder, cycles):
    _, library, _, vrs = fmu_folder
    cycle = [instantiate(fmu_folder, logging=0), "setup 0",
             f"set_real {vrs['p_command']} 3e6", "enter", "exit"]
    cycle += [f"step {k * 0.005!r} 0.005" for k in range(10)] + ["free"]
    script = []
    for n in range(cycles):
        script += cycle
        if n in (49, cycles - 1):
            script.append("rss")
    proc = run_host(host, library, script, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert set(statuses(proc.stdout, "step")) == {"OK"}
    kb = [int(line.split()[1]) for line in proc.stdout.splitlines() if line.startswith("rss ")]
    return kb


def test_instantiate_and_free_cycles_do_not_grow_memory(host, fmu_folder):
    """The issue's target is < 2 MB for 1000 cycles (benchmarks/fmu_memory.py prints it):
    here, after 50 cycles of warm-up, 250 more may grow the host by < 2 KB each."""
    warm, end = _rss_after_cycles(host, fmu_folder, 300)
    assert (end - warm) / 250 < 2.0, f"{end - warm} kB over 250 cycles"


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed "
                    "(.ci/run installs it)")
def test_valgrind_finds_no_invalid_access_in_the_fmus_code(host, fmu_folder, tmp_path):
    _, library, _, _ = fmu_folder
    log = tmp_path / "valgrind.log"
    script = [instantiate(fmu_folder, logging=0), "setup 0", "enter", "exit", "step 0 0.01"]
    proc = run_host(host, library, script, timeout=900,
                    prefix=["valgrind", "--error-exitcode=0", f"--log-file={log}",
                            "--num-callers=30"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = log.read_text(errors="replace")
    blocks = re.split(r"==\d+== \n", report)
    invalid = [b for b in blocks if re.search(r"Invalid (read|write|free)", b)]
    ours = [b for b in invalid if re.search(r"valve_front\.c|PoppetValve\.so|"
                                            r"finalizePythonInterpreter|fmi2_host", b)]
    assert ours == [], "\n\n".join(ours)[:4000]


# --- libcosim, a C++ co-simulation engine ---------------------------------------------------
@pytest.fixture(scope="session")
def libcosimc():
    try:
        import libcosimpy
    except ImportError:
        pytest.skip("libcosimpy is not installed (a test extra on Linux x86-64, Python 3.11)")
    return Path(libcosimpy.__file__).parent / "libcosimc" / "libcosimc.so"


COSIM_STEPS, COSIM_STEP = 500, 1e-4


def _fmpy_held_command(valve_fmu):
    traj = fmu_run.simulate(valve_fmu, 30e5, stop_time=COSIM_STEPS * COSIM_STEP,
                            output_interval=COSIM_STEP, fresh_process=True)
    return traj.x[-1], traj.v[-1], traj.x_max[-1]


def test_libcosim_as_a_native_host_with_a_clean_environment(valve_fmu, fmu_folder, libcosimc,
                                                           tmp_path):
    _, _, _, vrs = fmu_folder
    program = native.compile_program(Path(__file__).parent / "native" / "cosim_host.c",
                                     tmp_path / "cosim_host")
    proc = subprocess.run([str(program), str(libcosimc), str(valve_fmu), str(COSIM_STEPS),
                           str(round(COSIM_STEP * 1e9)), str(vrs["p_command"]), "3e6",
                           str(vrs["x"]), str(vrs["v"]), str(vrs["x_max"])],
                          capture_output=True, text=True, env=CLEAN_ENV, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
    x, v, x_max = (float(value) for value in proc.stdout.split()[-3:])
    expected = _fmpy_held_command(valve_fmu)
    assert x > 0.015  # it opened
    assert (x, v, x_max) == pytest.approx(expected, rel=1e-9)


def test_libcosimpy_as_a_python_host(valve_fmu, fmu_folder, libcosimc):
    _, _, _, vrs = fmu_folder
    code = f"""
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
execution = CosimExecution.from_step_size(step_size={round(COSIM_STEP * 1e9)})
index = execution.add_local_slave(local_slave=CosimLocalSlave(fmu_path={str(valve_fmu)!r},
                                                             instance_name="valve"))
observer, manipulator = CosimObserver.create_last_value(), CosimManipulator.create_override()
execution.add_observer(observer=observer)
execution.add_manipulator(manipulator=manipulator)
manipulator.slave_real_values(index, [{vrs['p_command']}], [3e6])
assert execution.step({COSIM_STEPS})
print("VALUES", *observer.last_real_values(index, [{vrs['x']}, {vrs['v']}, {vrs['x_max']}]))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    [line] = [line for line in proc.stdout.splitlines() if line.startswith("VALUES ")]
    values = tuple(float(value) for value in line.split()[1:])
    assert values == pytest.approx(_fmpy_held_command(valve_fmu), rel=1e-9)


# --- any call sequence ------------------------------------------------------------------------
def _random_script(rng, fmu_folder, state_file, length=150):
    """Random FMI calls, weighted so that runs often get far (initialized, stepping, saving
    and restoring states) before something wrong sends them to the error state."""
    _, _, _, vrs = fmu_folder
    values = ["nan", "inf", "-inf", "-1", "0", "1e-3", "0.004", "1e5", "3e6", "1e12"]
    real_vrs = list(range(0, 26))  # every Real, the Integer phase and two that do not exist
    script = [instantiate(fmu_folder)]
    choices = {  # the first ones lead on, the others are mostly refused
        "advance": 40, "command": 10, "reinit": 8, "get_state": 6, "set_state": 6,
        "serialize": 3, "deserialize": 3, "free_state": 2, "outputs": 4,
        "set_real": 3, "get_real": 1, "get_integer": 1, "step": 2, "set_string": 1,
        "null_calls": 1, "debug_logging": 2, "status_terminated": 1, "status_last_time": 1,
        "setup": 1, "enter": 1, "exit": 1, "terminate": 1, "reset": 1, "instantiate": 1,
        "free": 1}
    kinds, weights = list(choices), np.array(list(choices.values()), dtype=float)
    for kind in rng.choice(kinds, size=length, p=weights / weights.sum()):
        if kind == "instantiate":
            script.append(instantiate(fmu_folder, logging=int(rng.integers(2))))
        elif kind == "reinit":
            script += ["reset", "setup 0", "enter", "exit"]
        elif kind == "outputs":
            script.append(f"get_real {vrs['x']} {vrs['v']} {vrs['x_max']}")
        elif kind == "advance":
            script.append(f"advance {rng.choice(['0.001', '0.005', '0.02'])}")
        elif kind == "command":
            script.append(f"set_real {vrs['p_command']} {rng.choice(['1e5', '25e5', '3e6'])}")
        elif kind == "setup":
            script.append(f"setup {rng.choice(['0', '1', 'nan'])}")
        elif kind == "set_real":
            script.append(f"set_real {rng.choice(real_vrs)} {rng.choice(values)}")
        elif kind in ("get_real", "get_integer"):
            script.append(f"{kind} {rng.choice(real_vrs)} {vrs['x']}")
        elif kind == "step":
            script.append(f"step {rng.choice(['0', '0.01', '5'])} "
                          f"{rng.choice(['0.001', '0', '-1', 'nan'])}")
        elif kind in ("serialize", "deserialize"):
            script.append(f"{kind} {state_file}")
        elif kind == "debug_logging":
            script.append(f"debug_logging {rng.integers(2)} "
                          f"{rng.choice(['', 'logEvents', 'logStatusError', 'logNothing'])}")
        elif kind == "set_string":
            script.append(f"set_string {rng.choice(real_vrs)} 100% {rng.integers(99)}%s")
        else:
            script.append(kind)
    return script


def _run_random(host, fmu_folder, tmp_path, seed):
    _, library, _, _ = fmu_folder
    rng = np.random.default_rng(seed)
    proc = run_host(host, library, _random_script(rng, fmu_folder, tmp_path / "state.bin"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    results = [line.split() for line in proc.stdout.splitlines()
               if line and not line.startswith(("LOG ", "instantiate ", "free ", "python_info"))]
    assert all(len(r) >= 2 and r[1] in ("OK", "WARNING", "DISCARD", "ERROR") for r in results), \
        [r for r in results if len(r) < 2 or r[1] not in ("OK", "WARNING", "DISCARD", "ERROR")]
    assert "FATAL" not in proc.stdout
    return proc.stdout


@pytest.mark.parametrize("seed", range(8))
def test_no_call_sequence_crashes_the_host(host, fmu_folder, tmp_path, seed):
    """Random sequences of FMI calls with random arguments (NaN, out of range, wrong value
    references, in any order, after free): the host never crashes and every call returns
    a status; none is fmi2Fatal."""
    _run_random(host, fmu_folder, tmp_path, seed)


def test_random_call_sequences_get_far(host, fmu_folder, tmp_path):
    """The sequences above are not all refused at once: over the seeds, many steps succeed,
    states are restored, and the valve leaves the seat."""
    outputs = "".join(_run_random(host, fmu_folder, tmp_path, seed) for seed in range(8))
    counts = {word: outputs.count(word) for word in ("advance OK", "set_state OK",
                                                     "left the seat")}
    assert counts["advance OK"] > 100 and counts["set_state OK"] > 5, counts
    assert counts["left the seat"] > 0, counts


# --- resting steps completed by the front ----------------------------------------------------
def test_long_rests_between_cycles_give_the_plain_models_trajectory(host, fmu_folder):
    """Ten seconds at rest between two open-and-close cycles, at 10 ms: the front completes
    the resting steps without the slave, and the trajectory is the plain model's."""
    from valve_model import ValveParameters
    from valve_tools.running import plain
    _, library, _, vrs = fmu_folder
    dt, stop = 0.01, 12.0
    def command(t):
        return 30e5 if (0.0 <= t < 0.6) or (10.0 <= t < 10.6) else 1e5
    grid = fmu_run.communication_grid(stop, dt)
    lines = [instantiate(fmu_folder, logging=0), "setup 0", "enter", "exit"]
    for t0, t1 in zip(grid[:-1].tolist(), grid[1:].tolist()):
        lines += [f"set_real {vrs['p_command']} {command(t0)!r}", f"step {t0!r} {t1 - t0!r}",
                  f"get_real {vrs['x']} {vrs['v']}"]
    proc = run_host(host, library, lines)
    assert proc.returncode == 0 and set(statuses(proc.stdout, "step")) == {"OK"}
    got = np.array([[float(v) for v in line.split()[2:]] for line in proc.stdout.splitlines()
                    if line.startswith("get_real OK")])
    reference, _ = plain.run_sampled(ValveParameters.reference(), command, 5e5, stop, dt)
    np.testing.assert_allclose(got[:, 0], reference.x[1:], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[:, 1], reference.v[1:], rtol=1e-12, atol=1e-12)
    assert got[:, 0].max() == 0.03 and got[-1, 0] == 0.0  # opened fully, closed again
