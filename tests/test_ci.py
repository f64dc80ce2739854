"""Nothing is skipped in silence: in CI (CI=true) a skipped test fails the run
(tests/conftest.py), and .ci/run installs what the tests need and runs the calibration's
reproducibility test."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = '''
import pytest

def test_needs_what_is_missing():
    pytest.importorskip("no_such_module_here")

@pytest.mark.xfail(strict=True, reason="known")
def test_a_known_failure():
    assert False

def test_runs():
    assert True
'''


def _pytest(folder, ci):
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-rfs", str(folder)], capture_output=True, text=True, env=env,
                          cwd=folder, timeout=120)


def test_a_skip_fails_in_ci_and_stays_a_skip_elsewhere(tmp_path):
    shutil.copy(ROOT / "tests" / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_sample.py").write_text(SAMPLE)
    outside = _pytest(tmp_path, None)
    assert outside.returncode == 0, outside.stdout
    assert "1 passed, 1 skipped, 1 xfailed" in outside.stdout
    inside = _pytest(tmp_path, "true")
    assert inside.returncode == 1, inside.stdout
    assert "1 failed, 1 passed, 1 xfailed" in inside.stdout  # the xfail stays one
    assert "skipped in CI (CI=true)" in inside.stdout and "no_such_module_here" in inside.stdout


def test_ci_run_exports_ci_and_installs_what_the_tests_need():
    script = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "export CI=true" in script
    assert "libpython3.11" in script  # the two-Python native host tests
    assert "-e '.[test]'" in script
    assert "-m slow" in script and "test_rerunning_the_identification" in script
