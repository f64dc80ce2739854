"""The layout of a built valve FMU (what ``valve_tools.packaging.build`` writes), for the tooling.

::

    modelDescription.xml
    binaries/linux64/PoppetValve.so            the native front (fmu_src/native/valve_front.c)
    binaries/linux64/pythonfmu-export.so       pythonfmu's binary, loaded by the front
    binaries/win64/PoppetValve.dll             pythonfmu's binary (no front on Windows)
    resources/slavemodule.txt                  "valve_fmu_<digest>_slave": what pythonfmu loads
    resources/valve_fmu_<digest>_slave.py      imports the slave class from the package
    resources/valve_fmu_<digest>/poppet_valve.py   the adapter (fmu_src/poppet_valve.py)
    resources/valve_fmu_<digest>/valve_model/      the model (fmu_src/valve_model)
    resources/pythonfmu/                       pythonfmu's Python package
    documentation/index.html

``<digest>`` is a hash of the adapter and model sources: Python caches modules by name,
so FMUs built from different sources get different module names and each runs its own
code in a shared process, while FMUs built from the same sources share one copy.

Standard library only: the fresh harness process imports this before any FMU.
"""

import json
import zipfile
from pathlib import Path

PACKAGE_PREFIX = "valve_fmu_"
SLAVE_SUFFIX = "_slave"
CALIBRATION = ("valve_model", "reference_calibration.json")
#: A serialized FMU state (fmi2SerializeFMUstate): this header, written by the native front
#: (valve_front.c: HEADER_TEXT, the FMI state it was taken in as 4 bytes, the GUID in 64),
#: then pythonfmu's bytes (the slave's state as JSON).
STATE_HEADER_TEXT = b"poppet-valve FMU state 1\n"
STATE_HEADER_SIZE = len(STATE_HEADER_TEXT) + 4 + 64


def slave_module(package):
    """Name of the module pythonfmu imports for the FMU whose package is ``package``."""
    return package + SLAVE_SUFFIX


def package_of(fmu, prefix=PACKAGE_PREFIX):
    """The bundle package of an FMU file or of an extracted FMU folder (of the valve, or of
    another FMU of this project with the given ``prefix``, e.g. the tank's "tank_fmu_")."""
    path = Path(fmu)
    if path.is_dir():
        text = (path / "resources" / "slavemodule.txt").read_text(encoding="utf-8")
    else:
        with zipfile.ZipFile(path) as archive:
            text = archive.read("resources/slavemodule.txt").decode("utf-8")
    name = text.strip()
    if not (name.startswith(prefix) and name.endswith(SLAVE_SUFFIX)):
        raise ValueError(f"{fmu}: slavemodule.txt names {name!r}, not a bundle {prefix}*")
    return name[: -len(SLAVE_SUFFIX)]


def member(package, *parts):
    """Path of a file of the bundle package inside the FMU archive."""
    return "/".join(("resources", package) + parts)


def module_names(package):
    """The FMU's modules as this process would import them: logical name -> module name."""
    return {"valve_model": f"{package}.valve_model", "poppet_valve": f"{package}.poppet_valve"}


def split_state(data):
    """(FMI state code, GUID, the slave's state as a dict) of a serialized FMU state."""
    data = bytes(data)
    if not data.startswith(STATE_HEADER_TEXT):
        raise ValueError("not a serialized state of the valve FMU's front")
    head = data[len(STATE_HEADER_TEXT):STATE_HEADER_SIZE]
    guid = head[4:].split(b"\0", 1)[0].decode("ascii")
    return head[0], guid, json.loads(data[STATE_HEADER_SIZE:])
