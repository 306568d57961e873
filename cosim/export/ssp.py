"""SSP 1.0 export of a co-simulation scenario: ``write_ssp(scenario, dest)``.

The package (a zip, SSP 1.0 section 8) holds ``SystemStructure.ssd`` and each component's FMU
under ``resources/``.  The SSD (SSP 1.0 section 5, schema ``SystemStructureDescription.xsd``)
uses the literal ``ssd:``/``ssc:``/``ssv:`` prefixes and ``version="1.0"`` (some engines
match the prefixes, not the namespaces) and has

* one ``ssd:Component`` per component with a typed ``ssd:Connector`` (``ssc:Real`` etc., with
  the FMU's unit where it has a base-unit definition) for every connected variable;
* one ``ssv:ParameterSet`` per component with start values, named :data:`PARAMETER_SET`,
  holding the scenario's start values typed from the modelDescription
  (``ssv:Real``/``Integer``/``Boolean``/``String``, Reals with their unit, an Enumeration as
  ``ssv:Integer`` of its item's value, as the FMU is set; an Enumeration at the FMU's own start
  value is left out: libcosim and ecos ignore FMI 2.0 Enumerations, and libcosim refuses a
  parameter set that names one, see :func:`exported_start`);
* the ``ssd:Connections``;
* ``ssd:DefaultExperiment`` with start and stop time and the communication step as the Open
  Simulation Platform annotation (``com.opensimulationplatform``: ``osp:FixedStepAlgorithm
  baseStepSize``), which libcosim reads.

What SSP 1.0 cannot express is recorded and warned about (:class:`ExportWarning`, see
:func:`limitations`): a connection's transport delay becomes an ``ssc:Annotation`` of type
:data:`DELAY_ANNOTATION` (``bikefmu:Delay seconds= steps=``) that engines ignore; a component's
``step_multiple`` becomes the OSP annotation ``osp:StepSizeHint`` (libcosim and ecos step the
component at that size, but exchange its values at other times than bikefmu's master: libcosim
holds the outputs as computed at the component's own steps, ecos gives it fresh inputs at every
base step); engines step Jacobi-style whatever the scenario's coupling.

Identical scenarios give identical bytes (sorted zip entries with fixed dates, no timestamps).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from xml.etree import ElementTree as ET

from cosim.engine.model import Component, Scenario
from fmukit.archive import serialize_xml, write_deterministic_zip
from fmukit.errors import BikefmuWarning

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "bikefmu": "urn:bikefmu:ssp-annotations",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)

#: name of every component's parameter set (the ecos CLI needs ``--parameterSet start``)
PARAMETER_SET = "start"
#: ssc:Annotation type of a connection's transport delay
DELAY_ANNOTATION = "org.bikefmu.delay"
OSP_ANNOTATION = "com.opensimulationplatform"
SSD_NAME = "SystemStructure.ssd"
#: the FMI 2 BaseUnit exponents that SSP's ssc:BaseUnit takes over
_BASE_UNIT_FIELDS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")
_BASE_UNIT_DEFAULT = {"factor": 1.0, "offset": 0.0}


class ExportWarning(BikefmuWarning):
    """The exported file cannot make engines do something the scenario configures."""


def _q(tag: str) -> str:
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


def _el(parent: ET.Element | None, tag: str, **attrib) -> ET.Element:
    attrib = {k: str(v) for k, v in attrib.items()}
    return ET.Element(_q(tag), attrib) if parent is None else ET.SubElement(parent, _q(tag), attrib)


def value_text(var_type: str, value) -> str:
    """An FMI start value as XML attribute text (Real: ``repr``, which round-trips exactly)."""
    if var_type == "Real":
        return repr(float(value))
    if var_type == "Boolean":
        return "true" if value else "false"
    return str(value)


def exported_start(comp) -> dict:
    """The start values of ``comp`` an export writes: all but the Enumerations at the FMU's
    own start value (libcosim and ecos ignore FMI 2.0 Enumeration variables: such a value
    gives the same run without them)."""
    return {name: value for name, value in comp.start.items()
            if comp.variables[name].type != "Enumeration" or value != comp.variables[name].start}


def limitations(scenario: Scenario, target: str) -> list[str]:
    """What the exported ``target`` ("SSP" or "OSP") cannot make engines do, one line each."""
    out = []
    for comp in scenario.components.values():
        for name, value in exported_start(comp).items():
            var = comp.variables[name]
            if var.type == "Enumeration":
                out.append(f"components.{comp.name}.start.{name} = {value!r}: an FMI 2.0 "
                           "Enumeration, which libcosim and ecos ignore (they run with its "
                           f"start value {var.start!r}); exported as the Integer "
                           f"{var.fmi_value(value)}")
    for c in scenario.connections:
        if c.delay_steps:
            what = (f"recorded as ssc:Annotation type {DELAY_ANNOTATION!r}, which engines ignore"
                    if target == "SSP" else "not exported")
            out.append(f"connection {c.label}: delay {c.delay!r} s ({c.delay_steps} steps): "
                       f"{target} has no transport delay; {what}")
    for comp in scenario.components.values():
        if comp.step_multiple > 1:
            how = ("SSP 1.0 has no step multiples; recorded as osp:StepSizeHint (read by "
                   "libcosim and ecos)" if target == "SSP" else "exported as the simulator's "
                   "stepSize")
            out.append(f"components.{comp.name}.step_multiple = {comp.step_multiple}: {how}; "
                       "the engines step it at that size but exchange its values at other "
                       "times than bikefmu's master, so multi-rate runs differ")
    for event in scenario.events:
        out.append(f"events[{event.index}] ({event}): {target} has no events during a run; "
                   "not exported (the engines run without it)")
    if scenario.experiment.coupling != "jacobi":
        engines = "libcosim and ecos step" if target == "SSP" else "libcosim steps"
        out.append(f"experiment.coupling = {scenario.experiment.coupling!r}: {engines} "
                   "Jacobi-style; the export runs like coupling 'jacobi'")
    return out


def warn_limitations(scenario: Scenario, target: str) -> None:
    """``warnings.warn`` an :class:`ExportWarning` for each of :func:`limitations`."""
    for message in limitations(scenario, target):
        warnings.warn(message, ExportWarning, stacklevel=3)


def resource_names(scenario: Scenario) -> dict[str, str]:
    """{component: FMU file name in the package}: one file per distinct FMU path."""
    by_path: dict[Path, str] = {}
    taken: set[str] = set()
    out = {}
    for comp in scenario.components.values():
        if comp.fmu not in by_path:
            name = comp.fmu.name if comp.fmu.name not in taken else f"{comp.name}_{comp.fmu.name}"
            by_path[comp.fmu] = name
            taken.add(name)
        out[comp.name] = by_path[comp.fmu]
    return out


def _units(comp: Component) -> tuple[dict[str, str], dict[str, dict[str, str]]]:
    """({variable: unit}, {unit: ssc:BaseUnit attributes}) for units with a base-unit definition."""
    base = {name: {f: value_text("Real", getattr(unit, f)) if f in _BASE_UNIT_DEFAULT
                   else str(getattr(unit, f))
                   for f in _BASE_UNIT_FIELDS
                   if getattr(unit, f) != _BASE_UNIT_DEFAULT.get(f, 0)}
            for name, unit in comp.base_units.items()}
    units = {name: v.unit for name, v in comp.variables.items() if v.unit in base}
    return units, base


def _write_units(parent: ET.Element, tag: str, used: set[str], base: dict) -> None:
    if used:
        units = _el(parent, tag)
        for name in sorted(used):
            _el(_el(units, "ssc:Unit", name=name), "ssc:BaseUnit", **base[name])


def _component(elements: ET.Element, scenario: Scenario, comp: Component, source: str,
               used_units: set[str], base_units: dict) -> None:
    units, base = _units(comp)
    base_units.update(base)
    element = _el(elements, "ssd:Component", name=comp.name,
                  type="application/x-fmu-sharedlibrary", source=f"resources/{source}")
    connected = [c.src_var for c in scenario.connections if c.src == comp.name]
    connected += [c.dst_var for c in scenario.connections if c.dst == comp.name]
    if connected:
        connectors = _el(element, "ssd:Connectors")
        for name in dict.fromkeys(connected):
            var = comp.variables[name]
            connector = _el(connectors, "ssd:Connector", name=name, kind=var.causality)
            typed = _el(connector, f"ssc:{var.type}")
            if name in units:
                typed.set("unit", units[name])
                used_units.add(units[name])
    start = exported_start(comp)
    if start:
        set_units: set[str] = set()
        binding = _el(_el(element, "ssd:ParameterBindings"), "ssd:ParameterBinding")
        pset = _el(_el(binding, "ssd:ParameterValues"), "ssv:ParameterSet", version="1.0",
                   name=PARAMETER_SET)
        parameters = _el(pset, "ssv:Parameters")
        for name, value in start.items():
            var = comp.variables[name]
            kind = "Integer" if var.type == "Enumeration" else var.type  # as the FMU sets it
            typed = _el(_el(parameters, "ssv:Parameter", name=name), f"ssv:{kind}",
                        value=value_text(kind, var.fmi_value(value)))
            if name in units:
                typed.set("unit", units[name])
                set_units.add(units[name])
        _write_units(pset, "ssv:Units", set_units, base)
    if comp.step_multiple > 1:
        annotation = _el(_el(element, "ssd:Annotations"), "ssc:Annotation", type=OSP_ANNOTATION)
        _el(annotation, "osp:StepSizeHint",
            value=value_text("Real", scenario.experiment.step * comp.step_multiple))


def system_structure(scenario: Scenario) -> bytes:
    """The SystemStructure.ssd of ``scenario`` (module docstring)."""
    root = _el(None, "ssd:SystemStructureDescription", version="1.0", name=scenario.name,
               generationTool="bikefmu")
    system = _el(root, "ssd:System", name=scenario.name)
    if scenario.description:
        system.set("description", scenario.description)
    elements = _el(system, "ssd:Elements")
    sources = resource_names(scenario)
    used_units: set[str] = set()
    base_units: dict[str, dict[str, str]] = {}
    for comp in scenario.components.values():
        _component(elements, scenario, comp, sources[comp.name], used_units, base_units)
    if scenario.connections:
        connections = _el(system, "ssd:Connections")
        for c in scenario.connections:
            connection = _el(connections, "ssd:Connection", startElement=c.src,
                             startConnector=c.src_var, endElement=c.dst, endConnector=c.dst_var)
            if c.delay_steps:
                annotation = _el(_el(connection, "ssd:Annotations"), "ssc:Annotation",
                                 type=DELAY_ANNOTATION)
                _el(annotation, "bikefmu:Delay", seconds=value_text("Real", c.delay),
                    steps=c.delay_steps)
    _write_units(root, "ssd:Units", used_units, base_units)
    exp = scenario.experiment
    default = _el(root, "ssd:DefaultExperiment", startTime=value_text("Real", exp.start),
                  stopTime=value_text("Real", exp.stop))
    annotation = _el(_el(default, "ssd:Annotations"), "ssc:Annotation", type=OSP_ANNOTATION)
    _el(_el(annotation, "osp:Algorithm"), "osp:FixedStepAlgorithm",
        baseStepSize=value_text("Real", exp.step))
    return serialize_xml(root)


def write_ssp(scenario: Scenario, dest: str | Path) -> Path:
    """Write the SSP package of ``scenario`` to ``dest`` (warns :class:`ExportWarning`)."""
    dest = Path(dest)
    warn_limitations(scenario, "SSP")
    entries = {SSD_NAME: system_structure(scenario)}
    for comp_name, source in resource_names(scenario).items():
        entries[f"resources/{source}"] = scenario.components[comp_name].fmu.read_bytes()
    write_deterministic_zip(entries, dest)
    return dest
