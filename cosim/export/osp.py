"""Open Simulation Platform export of a scenario: ``write_osp(scenario, dest_dir)``.

Writes ``OspSystemStructure.xml`` (libcosim's own format, namespace
``http://opensimulationplatform.com/MSMI/OSPSystemStructure``, version 0.1; libcosim validates
it against its schema when loading) and the components' FMUs beside it:

* ``StartTime``, ``BaseStepSize`` (the communication step) and ``Algorithm`` ``fixedStep``;
* one ``Simulator`` per component (``source`` = the FMU file, ``stepSize`` = step x
  ``step_multiple`` when that is above 1) with the scenario's start values as typed
  ``InitialValues`` (applied by libcosim, unlike SSP parameter sets, without a name);
* one ``VariableConnection`` per connection.

OSP has no transport delay, libcosim steps Jacobi-style and exchanges the values of a slower
simulator at other times than bikefmu's master: see :func:`cosim.export.ssp.limitations`.
The stop time is not part of the format (``EndTime`` is only read by some libcosim
versions), so pass it to the engine.
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

from cosim.engine.model import Scenario
from cosim.export.ssp import exported_start, resource_names, value_text, warn_limitations
from fmukit.archive import serialize_xml

NAMESPACE = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
FILE_NAME = "OspSystemStructure.xml"
ET.register_namespace("", NAMESPACE)


def _el(parent: ET.Element, tag: str, text: str | None = None, **attrib) -> ET.Element:
    element = ET.SubElement(parent, f"{{{NAMESPACE}}}{tag}", {k: str(v) for k, v in
                                                               attrib.items()})
    element.text = text
    return element


def system_structure(scenario: Scenario) -> bytes:
    """The OspSystemStructure.xml of ``scenario`` (module docstring)."""
    exp = scenario.experiment
    root = ET.Element(f"{{{NAMESPACE}}}OspSystemStructure", {"version": "0.1"})
    _el(root, "StartTime", value_text("Real", exp.start))
    _el(root, "BaseStepSize", value_text("Real", exp.step))
    _el(root, "Algorithm", "fixedStep")
    simulators = _el(root, "Simulators")
    sources = resource_names(scenario)
    for comp in scenario.components.values():
        simulator = _el(simulators, "Simulator", name=comp.name, source=sources[comp.name])
        if comp.step_multiple > 1:
            simulator.set("stepSize", value_text("Real", exp.step * comp.step_multiple))
        start = exported_start(comp)
        if start:
            initial = _el(simulator, "InitialValues")
            for name, value in start.items():
                var = comp.variables[name]
                kind = "Integer" if var.type == "Enumeration" else var.type  # as the FMU sets it
                _el(_el(initial, "InitialValue", variable=name), kind,
                    value=value_text(kind, var.fmi_value(value)))
    if scenario.connections:
        connections = _el(root, "Connections")
        for c in scenario.connections:
            connection = _el(connections, "VariableConnection")
            _el(connection, "Variable", simulator=c.src, name=c.src_var)
            _el(connection, "Variable", simulator=c.dst, name=c.dst_var)
    return serialize_xml(root)


def write_osp(scenario: Scenario, dest_dir: str | Path) -> Path:
    """Write ``OspSystemStructure.xml`` and the FMUs into ``dest_dir``; the XML's path."""
    dest_dir = Path(dest_dir)
    warn_limitations(scenario, "OSP")
    dest_dir.mkdir(parents=True, exist_ok=True)
    for comp_name, source in resource_names(scenario).items():
        (dest_dir / source).write_bytes(scenario.components[comp_name].fmu.read_bytes())
    xml = dest_dir / FILE_NAME
    xml.write_bytes(system_structure(scenario))
    return xml
