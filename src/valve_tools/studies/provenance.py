"""What a validation ran: the FMU's identity and bundled calibration, the command-pressure
CSV against the bundled curve, the model's origin in a run, the repository's commit.

Plain data for the report (``reporting.report``) and its ``report.json``.
"""

import hashlib
import json
import subprocess
import zipfile
from pathlib import Path

import numpy as np

from valve_tools.running import bundle

REPO = Path(__file__).resolve().parents[3]
REPO_CALIBRATION = REPO / "fmu_src" / "valve_model" / "reference_calibration.json"


def fmu_provenance(fmu):
    """The FMU's path, SHA-256, size (bytes), GUID, model name, generation tool, the fmpy
    version and the calibration bundled in it (``bundle.CALIBRATION``; None if absent)."""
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
    """The repository's short commit hash, or None outside a git checkout."""
    try:
        out = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def command_curve(calibration):
    """The calibration's reference command-pressure history (``command.reference_history``):
    a callable of time (s) giving Pa absolute."""
    from valve_model.command import reference_history
    return reference_history(calibration)


def read_csv(path):
    """(time in s, p_command in Pa absolute) arrays of a command-pressure CSV."""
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


def repo_calibration():
    """The repository's ``reference_calibration.json`` as a dict, or None if unreadable."""
    try:
        return json.loads(REPO_CALIBRATION.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def model_origin(traj):
    """(path of the ``valve_model`` a run imported, whether it is the FMU's bundled copy).

    Bundled: loaded from the FMU's extracted ``resources/`` with nothing preloaded in the
    host process.
    """
    origins = traj.extra.get("modules", {}) or {}
    origin = origins.get("valve_model") or "unknown"
    bundled = Path(origin).parts[-4:-3] == ("resources",) and not traj.extra.get("preloaded")
    return origin, bundled
