"""One worker of ``benchmarks/mutation.py --part rerun``: imports pytest and the mutated
code once, then runs the tests of each mutant it is given in a forked child (as mutmut's
own runner does), so a mutant costs its tests, not a fresh interpreter (about 4 s).

Started in the copy of mutmut's mutants (its cwd); reads one JSON list per line from
stdin, [mutant, seconds, pytest arguments...], and answers each with one JSON line,
{"code": pytest's exit code, "output": what it printed, "wall": whether the child was
stopped after ``seconds`` of wall clock}. That limit is for what pytest-timeout cannot
stop: hypothesis runs an example again after its timeout, so a mutant that makes the
model step without end holds the child for ever. It runs in the project's environment
(pytest, mutmut).
"""

import json
import os
import signal
import sys
import tempfile
import time


def _wait(pid, seconds):
    """The child's exit code, or None if it still runs after ``seconds`` (None: no limit)."""
    deadline = None if seconds is None else time.monotonic() + seconds
    while True:
        done, status = os.waitpid(pid, 0 if deadline is None else os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            return None
        time.sleep(0.05)


def main():
    sys.path.insert(0, os.path.join(os.getcwd(), "src"))
    import pytest  # noqa: F401  (imported once, for every child)
    import valve_model.motion  # noqa: F401  (the mutated code, with mutmut's trampolines)
    from mutmut.mutation.trampoline import set_mutant_under_test
    for line in sys.stdin:
        mutant, seconds, *args = json.loads(line)
        with tempfile.TemporaryFile(mode="w+b") as out:
            pid = os.fork()
            if pid == 0:  # the child: its own mutant, its output to the file
                try:
                    os.setpgid(0, 0)  # with what its tests start: stopped together
                    set_mutant_under_test(mutant)  # the trampolines' global, and the
                    # variable for processes a test starts
                    os.dup2(out.fileno(), 1)
                    os.dup2(out.fileno(), 2)
                    code = pytest.main(list(args))
                    sys.stdout.flush()
                    sys.stderr.flush()
                    os._exit(int(code))
                except BaseException:  # nothing of the child may run on in the parent
                    os._exit(3)
            try:
                os.setpgid(pid, pid)  # as the child does: whichever runs first
            except OSError:  # the child has already done it, or ended
                pass
            code, wall = _wait(pid, seconds), False
            if code is None:
                os.killpg(pid, signal.SIGKILL)
                code, wall = _wait(pid, None), True
            out.seek(0)
            output = out.read().decode("utf-8", "replace")
        sys.stdout.write(json.dumps({"code": code, "output": output, "wall": wall}) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
