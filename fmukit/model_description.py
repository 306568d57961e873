"""``modelDescription.xml`` of every FMU of the project, written from its build spec (standard
library only).

:func:`model_description` writes, from an :class:`~fmukit.spec.FmuSpec`:

* the root: ``modelName`` (the model identifier), the description, :data:`AUTHOR`, the
  generation tool, and a GUID derived from the content (:func:`fmukit.archive.set_content_guid`:
  the FMU's files and the XML);
* ``CoSimulation``: the model identifier, the spec's capabilities and, for a native FMU, its
  ``SourceFiles`` (the compiled files);
* ``UnitDefinitions``: every unit of a Real variable (:data:`UNIT_DEFINITIONS`), sorted;
* ``LogCategories`` (:data:`LOG_CATEGORIES`) and ``DefaultExperiment``
  (:data:`DEFAULT_EXPERIMENT`);
* ``ModelVariables``: one per table entry, the value reference its position; parameters and
  inputs carry their start value (Reals with 16 significant digits), outputs are
  ``initial = calculated``;
* ``ModelStructure``: the outputs with their direct dependencies, and as ``InitialUnknowns``
  with the dependencies of their initial values (all when the table says None).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any
from xml.etree import ElementTree as ET

from . import archive
from .spec import FmuSpec

#: the author of every FMU of the project
AUTHOR = "bikefmu contributors"
#: (startTime, stopTime, stepSize) of every FMU's default experiment, s
DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 10.0, "stepSize": 0.01}
#: the log categories of every FMU (those of pythonfmu's export library)
LOG_CATEGORIES = {
    "logStatusWarning": "Log messages with fmi2Warning status.",
    "logStatusDiscard": "Log messages with fmi2Discard status.",
    "logStatusError": "Log messages with fmi2Error status.",
    "logStatusFatal": "Log messages with fmi2Fatal status.",
    "logAll": "Log all messages.",
}
#: unit name -> exponents of the SI base units (FMI 2 BaseUnit attributes)
UNIT_DEFINITIONS: dict[str, dict[str, str] | None] = {
    "1": {},
    "rad": {"rad": "1"},
    "rad/rad": {},
    "rad/s": {"s": "-1", "rad": "1"},
    "rad/s2": {"s": "-2", "rad": "1"},
    "rad/sqrt(s)": None,  # not expressible with the integer exponents of FMI 2: no BaseUnit
    "s": {"s": "1"},
    "m": {"m": "1"},
    "kg": {"kg": "1"},
    "kg.m2": {"kg": "1", "m": "2"},
    "m/s2": {"m": "1", "s": "-2"},
    "N.m": {"kg": "1", "m": "2", "s": "-2"},
}


def start_text(type_: str, value: Any) -> str:
    """The XML text of a start value of the FMI type ``type_``."""
    if type_ == "Real":
        return f"{value:.16g}"
    if type_ == "Boolean":
        return "true" if value else "false"
    return str(value)


def _variables(root: ET.Element, spec: FmuSpec) -> None:
    variables = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(spec.table):
        attrib = {"name": v.name, "valueReference": str(vr), "description": v.fmi_description,
                  "causality": v.causality, "variability": v.variability}
        if v.causality == "output":
            attrib["initial"] = "calculated"
        element = ET.SubElement(variables, "ScalarVariable", attrib)
        typed = {"unit": v.unit} if v.type == "Real" else {}
        if v.causality != "output":
            typed["start"] = start_text(v.type, v.start)
        ET.SubElement(element, v.type, typed)


def _structure(root: ET.Element, spec: FmuSpec) -> None:
    index = {v.name: str(i) for i, v in enumerate(spec.table, start=1)}
    outputs = [v for v in spec.table if v.causality == "output"]
    structure = ET.SubElement(root, "ModelStructure")
    if not outputs:
        return
    direct = ET.SubElement(structure, "Outputs")
    for v in outputs:
        ET.SubElement(direct, "Unknown", {
            "index": index[v.name], "dependencies": " ".join(index[d] for d in v.depends_on),
            "dependenciesKind": " ".join("dependent" for _ in v.depends_on)})
    initial = ET.SubElement(structure, "InitialUnknowns")
    for v in outputs:
        element = ET.SubElement(initial, "Unknown", {"index": index[v.name]})
        if v.initial_depends_on is not None:
            element.set("dependencies", " ".join(index[d] for d in v.initial_depends_on))


def model_description(spec: FmuSpec, files: Mapping[str, bytes]) -> bytes:
    """The ``modelDescription.xml`` of ``spec`` (module doc); ``files`` ({path in the archive's
    resources/ or sources/: content}) are the FMU's files its GUID is derived from.

    Raises KeyError if a Real variable has a unit not in :data:`UNIT_DEFINITIONS`.
    """
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": spec.model_identifier, "guid": "",
        "generationTool": spec.generation_tool, "variableNamingConvention": "structured",
        "description": spec.description, "author": AUTHOR})
    cosim = ET.SubElement(root, "CoSimulation", {"modelIdentifier": spec.model_identifier,
                                                 **spec.capabilities.attributes()})
    if spec.compiled:
        source_files = ET.SubElement(cosim, "SourceFiles")
        for name in spec.compiled:
            ET.SubElement(source_files, "File", {"name": name})
    units = ET.SubElement(root, "UnitDefinitions")
    for unit in sorted({v.unit for v in spec.table if v.type == "Real"}):
        element = ET.SubElement(units, "Unit", {"name": unit})
        if UNIT_DEFINITIONS[unit] is not None:
            ET.SubElement(element, "BaseUnit", UNIT_DEFINITIONS[unit])
    categories = ET.SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES.items():
        ET.SubElement(categories, "Category", {"name": name, "description": text})
    ET.SubElement(root, "DefaultExperiment",
                  {name: str(value) for name, value in DEFAULT_EXPERIMENT.items()})
    _variables(root, spec)
    _structure(root, spec)
    archive.set_content_guid(root, files, spec.guid_namespace)
    return archive.serialize_xml(root)
