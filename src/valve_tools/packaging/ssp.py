"""The feed system as an SSP (System Structure and Parameterization 1.0): the tank FMU and
the valve FMU connected in ``SystemStructure.ssd``, packed with both FMUs as a ``.ssp``.

::

    feed_system.ssp
        SystemStructure.ssd
        resources/tank.fmu       valve_tools.packaging.tank_build
        resources/valve.fmu      valve_tools.packaging.build

Connections (``CONNECTIONS``): the tank's pressure ``p`` drives the valve's ``p_upstream``,
and the valve's effective flow area ``A_eff`` sets the tank's outflow (its input ``A_eff``).
The valve's ``p_command`` is left unconnected: the valve then applies its reference
command-pressure history (its ``p_command_applied`` output shows it). The tank's parameters
are its defaults (2 m3 of nitrogen at 5 bar and 293.15 K, venting to 1 bar) unless
``parameters`` binds others (an inline ``ssd:ParameterValues`` set).

``fmpy.ssp.ssd.read_ssd`` validates the description against the SSP 1.0 schema.
"""

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SYSTEM = "FeedSystem"
#: (component, its FMU in the archive)
COMPONENTS = (("tank", "resources/tank.fmu"), ("valve", "resources/valve.fmu"))
#: (from component, output, to component, input, unit)
CONNECTIONS = (("tank", "p", "valve", "p_upstream", "Pa"),
               ("valve", "A_eff", "tank", "A_eff", "m2"))
#: SSP units of the connectors: SI base-unit exponents.
UNITS = {"Pa": {"kg": "1", "m": "-1", "s": "-2"}, "m2": {"m": "2"}, "m3": {"m": "3"}}
#: The system's default experiment: the valve's opening and the tank's first second.
STOP_TIME = 1.0

ET.register_namespace("ssd", SSD)
ET.register_namespace("ssc", SSC)
ET.register_namespace("ssv", SSV)


def _q(namespace, tag):
    return f"{{{namespace}}}{tag}"


def system_structure(parameters=None, stop_time=STOP_TIME):
    """``SystemStructure.ssd`` (UTF-8 bytes). ``parameters``: {component: {name: value}} of
    Real parameters bound inline."""
    root = ET.Element(_q(SSD, "SystemStructureDescription"), version="1.0", name=SYSTEM)
    system = ET.SubElement(root, _q(SSD, "System"), name=SYSTEM,
                           description="A 5 bar nitrogen tank emptying through the poppet "
                                       "valve")
    elements = ET.SubElement(system, _q(SSD, "Elements"))
    for name, source in COMPONENTS:
        component = ET.SubElement(elements, _q(SSD, "Component"), name=name, source=source,
                                  type="application/x-fmu-sharedlibrary")
        connectors = ET.SubElement(component, _q(SSD, "Connectors"))
        for start, output, end, input_, unit in CONNECTIONS:
            for element, connector, kind in ((start, output, "output"), (end, input_, "input")):
                if element == name:
                    node = ET.SubElement(connectors, _q(SSD, "Connector"), name=connector,
                                         kind=kind)
                    ET.SubElement(node, _q(SSC, "Real"), unit=unit)
        values = (parameters or {}).get(name)
        if values:
            bindings = ET.SubElement(component, _q(SSD, "ParameterBindings"))
            binding = ET.SubElement(bindings, _q(SSD, "ParameterBinding"))
            inline = ET.SubElement(binding, _q(SSD, "ParameterValues"))
            parameter_set = ET.SubElement(inline, _q(SSV, "ParameterSet"), version="1.0",
                                          name=f"{name}_parameters")
            listing = ET.SubElement(parameter_set, _q(SSV, "Parameters"))
            for key, value in values.items():
                parameter = ET.SubElement(listing, _q(SSV, "Parameter"), name=key)
                ET.SubElement(parameter, _q(SSV, "Real"), value=repr(float(value)))
    connections = ET.SubElement(system, _q(SSD, "Connections"))
    for start, output, end, input_, _unit in CONNECTIONS:
        ET.SubElement(connections, _q(SSD, "Connection"), startElement=start,
                      startConnector=output, endElement=end, endConnector=input_)
    units = ET.SubElement(root, _q(SSD, "Units"))
    for name, exponents in UNITS.items():
        unit = ET.SubElement(units, _q(SSC, "Unit"), name=name)
        ET.SubElement(unit, _q(SSC, "BaseUnit"), exponents)
    ET.SubElement(root, _q(SSD, "DefaultExperiment"), startTime="0.0",
                  stopTime=repr(float(stop_time)))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def write_ssp(path, valve_fmu, tank_fmu, parameters=None, stop_time=STOP_TIME):
    """Pack the feed system as the SSP archive ``path`` (returned)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sources = dict(zip((source for _, source in COMPONENTS), (tank_fmu, valve_fmu)))
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("SystemStructure.ssd", system_structure(parameters, stop_time))
        for member, fmu in sources.items():
            archive.write(fmu, member)
    return path
