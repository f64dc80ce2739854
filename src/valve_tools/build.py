"""Build the valve FMU: pythonfmu, then the completed modelDescription.xml.

``build_fmu(path)`` bundles ``fmu_src/poppet_valve.py`` (the slave) and the
``fmu_src/valve_model`` package (as ``resources/valve_model/``, with
``reference_calibration.json``, without ``__pycache__``), then completes the model
description (``valve_tools.fmu_description``) and checks it with ``fmpy validate``.

pythonfmu builds in a separate Python process: its builder imports the slave and its
helper modules by name and leaves the source folder on ``sys.path``, which would make a
later FMU loaded in the same process run those cached copies instead of the bundled ones.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from .fmu_description import rewrite_fmu

FMU_SRC = Path(__file__).resolve().parents[2] / "fmu_src"
SLAVE_SCRIPT = "poppet_valve.py"
MODEL_PACKAGE = "valve_model"
MODEL_IDENTIFIER = "PoppetValve"

_BUILD_SCRIPT = r"""
import json, sys
from pythonfmu.builder import FmuBuilder
args = json.loads(sys.argv[1])
FmuBuilder.build_FMU(args["script"], dest=args["dest"], project_files=args["project_files"],
                     canGetAndSetFMUstate=True, canSerializeFMUstate=True)
"""


class BuildError(RuntimeError):
    """The FMU could not be built or does not validate."""


def _stage(stage_dir, fmu_src):
    """Copy the slave and the model package, without caches, into ``stage_dir``."""
    script = fmu_src / SLAVE_SCRIPT
    package = fmu_src / MODEL_PACKAGE
    for path in (script, package / "__init__.py", package / "reference_calibration.json"):
        if not path.is_file():
            raise BuildError(f"{path} not found (expected the project's fmu_src folder)")
    shutil.copy2(script, stage_dir / SLAVE_SCRIPT)
    shutil.copytree(package, stage_dir / MODEL_PACKAGE,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo", ".*"))
    return stage_dir / SLAVE_SCRIPT, stage_dir / MODEL_PACKAGE


def _check_contents(fmu_path):
    with zipfile.ZipFile(fmu_path) as zf:
        names = set(zf.namelist())
    required = {"modelDescription.xml", f"resources/{SLAVE_SCRIPT}",
                f"resources/{MODEL_PACKAGE}/__init__.py",
                f"resources/{MODEL_PACKAGE}/reference_calibration.json",
                "resources/slavemodule.txt"}
    missing = required - names
    if missing:
        raise BuildError(f"{fmu_path} lacks {sorted(missing)}")
    stray = sorted(n for n in names if "__pycache__" in n or n.endswith((".pyc", ".pyo")))
    if stray:
        raise BuildError(f"{fmu_path} contains caches: {stray}")


def build_fmu(output_path="valve.fmu", validate=True, fmu_src=FMU_SRC) -> Path:
    """Build the FMU at ``output_path`` and return its path.

    With ``validate`` the result must pass ``fmpy.validation.validate_fmu``.
    """
    output_path = Path(output_path).resolve()
    if output_path.suffix != ".fmu":
        raise BuildError(f"{output_path}: the FMU file name must end in .fmu")
    output_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="valve_fmu_build_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        script, package = _stage(stage, Path(fmu_src))
        built = tmp / f"{MODEL_IDENTIFIER}.fmu"
        args = {"script": str(script), "dest": str(built), "project_files": [str(package)]}
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
        proc = subprocess.run([sys.executable, "-c", _BUILD_SCRIPT, json.dumps(args)],
                              cwd=stage, env=env, capture_output=True, text=True)
        if proc.returncode != 0 or not built.is_file():
            raise BuildError(f"pythonfmu build failed (exit {proc.returncode}):\n"
                             f"{proc.stdout}{proc.stderr}")
        rewrite_fmu(built)
        _check_contents(built)
        if validate:
            from fmpy.validation import validate_fmu
            problems = validate_fmu(str(built))
            if problems:
                raise BuildError("fmpy validate reports:\n" + "\n".join(problems))
        shutil.move(str(built), str(output_path))
    return output_path


def main(argv=None):
    parser = argparse.ArgumentParser(prog="valve-build", description=__doc__.splitlines()[0])
    parser.add_argument("--output", "-o", default="valve.fmu", type=Path,
                        help="path of the FMU to write (default: ./valve.fmu)")
    parser.add_argument("--no-validate", action="store_true",
                        help="skip the fmpy validation of the result")
    args = parser.parse_args(argv)
    try:
        path = build_fmu(args.output, validate=not args.no_validate)
    except BuildError as exc:
        print(f"valve-build: {exc}", file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
