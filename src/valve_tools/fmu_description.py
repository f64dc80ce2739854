"""Complete the ``modelDescription.xml`` that pythonfmu writes for the valve FMU.

pythonfmu 0.7.0 writes names, causality, variability, descriptions and start values
only. This module adds what an FMI 2.0 importer expects and ``fmpy validate`` checks:

- ``UnitDefinitions`` (SI base-unit exponents, display units bar and mm);
- ``unit``/``displayUnit``/``min``/``max`` of every Real, from ``valve_model.parameters``
  (``SPECS`` for the parameters, ``INPUT_SPECS`` for the inputs; the outputs' units are
  in ``OUTPUT_UNITS`` below);
- start values written with ``repr`` (round-trip exact; pythonfmu writes ``%.16g``);
- ``dependencies=""`` on the outputs (computed in doStep only: no direct feed-through);
- a complete ``ModelStructure`` with ``InitialUnknowns`` (outputs and ``c_oil``);
- a ``DefaultExperiment``.

The FMU's binaries never read ``modelDescription.xml``, so completing it after pythonfmu's
build is safe (``valve_tools.build`` does it). Variables are matched by name, so the order in
which the slave registers them does not matter.
"""

import xml.etree.ElementTree as ET

from valve_model import INPUT_SPECS, SPECS, ValveParameters

#: name -> (base-unit exponents, {display unit: factor}); value_display = factor * value_SI
UNITS = {
    "Pa": ({"kg": 1, "m": -1, "s": -2}, {"bar": 1e-5}),
    "m": ({"m": 1}, {"mm": 1e3}),
    "m/s": ({"m": 1, "s": -1}, {}),
    "m2": ({"m": 2}, {}),
    "kg": ({"kg": 1}, {}),
    "N": ({"kg": 1, "m": 1, "s": -2}, {}),
    "N/m": ({"kg": 1, "s": -2}, {}),
    "kg/m3": ({"kg": 1, "m": -3}, {}),
    "m/s2": ({"m": 1, "s": -2}, {}),
    "s": ({"s": 1}, {}),
    "N.s2/m2": ({"kg": 1, "m": -1}, {}),
    "1": ({}, {}),
}

#: Units and bounds of the variables that are not in SPECS/INPUT_SPECS:
#: name -> (unit, display unit, min, max); None: no bound.
OUTPUT_UNITS = {
    "x": ("m", "mm", 0.0, None),
    "x_max": ("m", "mm", 0.0, None),
    "v": ("m/s", "", None, None),
    "opening": ("1", "", 0.0, 1.0),
    "c_oil": ("N.s2/m2", "", 0.0, None),
}
OUTPUT_INTEGER_BOUNDS = {"phase": (0, 3)}

#: The parameters c_oil depends on (paper Eq. 8, A_or = pi/4 d_orifice^2).
C_OIL_DEPENDENCIES = ("rho_oil", "A_piston1", "A_piston", "A_stem", "C_d", "d_orifice")

DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "1.0", "stepSize": "0.0001"}

#: The FMI 2.0 schema's order of the children of fmiModelDescription.
_ORDER = ("ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions",
          "LogCategories", "DefaultExperiment", "VendorAnnotations", "ModelVariables",
          "ModelStructure")


def _number(value):
    return repr(float(value))


def _unit_definitions():
    node = ET.Element("UnitDefinitions")
    for name, (exponents, display_units) in UNITS.items():
        unit = ET.SubElement(node, "Unit", name=name)
        ET.SubElement(unit, "BaseUnit", {key: str(val) for key, val in exponents.items()})
        for display, factor in display_units.items():
            ET.SubElement(unit, "DisplayUnit", name=display, factor=_number(factor))
    return node


def _real_attributes(name, real, defaults):
    """unit, displayUnit, min, max (and the exact start) of the Real called ``name``."""
    spec = SPECS.get(name) or INPUT_SPECS.get(name)
    if spec is not None:
        attrs = {"unit": spec.unit, "displayUnit": spec.display_unit,
                 "min": _number(spec.minimum), "max": _number(spec.maximum)}
        if name in defaults:
            attrs["start"] = _number(defaults[name])
        elif real.get("start") is not None:
            attrs["start"] = _number(real.get("start"))
        return attrs, spec.description
    if name in OUTPUT_UNITS:
        unit, display, lo, hi = OUTPUT_UNITS[name]
        attrs = {"unit": unit, "displayUnit": display,
                 "min": None if lo is None else _number(lo),
                 "max": None if hi is None else _number(hi)}
        return attrs, None
    raise ValueError(f"no unit known for the Real variable {name!r}; add it to OUTPUT_UNITS")


def complete_model_description(xml_text, default_experiment=None):
    """Return the completed ``modelDescription.xml`` (bytes) for the pythonfmu ``xml_text``."""
    root = ET.fromstring(xml_text)
    defaults = ValveParameters.reference().as_dict()
    variables = root.find("ModelVariables")
    if variables is None:
        raise ValueError("modelDescription.xml has no ModelVariables")

    index = {}  # name -> 1-based index in ModelVariables
    causality = {}
    for i, var in enumerate(variables.findall("ScalarVariable"), start=1):
        name = var.get("name")
        index[name], causality[name] = i, var.get("causality", "local")
        real = var.find("Real")
        if real is not None:
            attrs, description = _real_attributes(name, real, defaults)
            for key, value in attrs.items():
                if value:
                    real.set(key, value)
                elif key in real.attrib:
                    del real.attrib[key]
            if description:
                var.set("description", description)
        integer = var.find("Integer")
        if integer is not None and name in OUTPUT_INTEGER_BOUNDS:
            lo, hi = OUTPUT_INTEGER_BOUNDS[name]
            integer.set("min", str(lo))
            integer.set("max", str(hi))

    for tag in ("UnitDefinitions", "DefaultExperiment", "ModelStructure"):
        for old in root.findall(tag):
            root.remove(old)
    root.append(_unit_definitions())
    ET.SubElement(root, "DefaultExperiment", default_experiment or DEFAULT_EXPERIMENT)

    structure = ET.SubElement(root, "ModelStructure")
    outputs = [name for name, kind in causality.items() if kind == "output"]
    if outputs:
        node = ET.SubElement(structure, "Outputs")
        for name in outputs:  # computed in doStep only: no direct dependence on the inputs
            ET.SubElement(node, "Unknown", index=str(index[name]), dependencies="")
    initial = ET.SubElement(structure, "InitialUnknowns")
    c_oil_dependencies = " ".join(str(i) for i in sorted(index[n] for n in C_OIL_DEPENDENCIES))
    for name, kind in causality.items():
        initial_attr = variables[index[name] - 1].get("initial", "calculated")
        if kind == "output" and initial_attr in ("calculated", "approx"):
            # x = v = 0, seated: the initial outputs depend on nothing
            ET.SubElement(initial, "Unknown", index=str(index[name]), dependencies="")
        elif kind == "calculatedParameter":
            if name != "c_oil":
                raise ValueError(f"unexpected calculated parameter {name!r}")
            ET.SubElement(initial, "Unknown", index=str(index[name]),
                          dependencies=c_oil_dependencies)
    if len(initial) == 0:
        structure.remove(initial)

    children = sorted(root, key=lambda child: _ORDER.index(child.tag))
    for child in list(root):
        root.remove(child)
    root.extend(children)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
