"""One worker of ``benchmarks/mutation.py --part rerun``: imports pytest and the mutated
code once, then runs the tests of each mutant it is given in a forked child (as mutmut's
own runner does), so a mutant costs its tests, not a fresh interpreter (about 4 s).

Started in the copy of mutmut's mutants (its cwd); reads one JSON list per line from
stdin, [mutant, pytest arguments...], and answers each with one JSON line,
{"code": pytest's exit code, "output": what it printed}. It runs in the project's
environment (pytest, mutmut).
"""

import json
import os
import sys
import tempfile


def main():
    sys.path.insert(0, os.path.join(os.getcwd(), "src"))
    import pytest  # noqa: F401  (imported once, for every child)
    import valve_model.motion  # noqa: F401  (the mutated code, with mutmut's trampolines)
    from mutmut.mutation.trampoline import set_mutant_under_test
    for line in sys.stdin:
        mutant, *args = json.loads(line)
        with tempfile.TemporaryFile(mode="w+b") as out:
            pid = os.fork()
            if pid == 0:  # the child: its own mutant, its output to the file
                try:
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
            _, status = os.waitpid(pid, 0)
            code = os.waitstatus_to_exitcode(status)
            out.seek(0)
            output = out.read().decode("utf-8", "replace")
        sys.stdout.write(json.dumps({"code": code, "output": output}) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
