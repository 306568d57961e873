"""``modelDescription.xml`` of every FMU of the project, written from its build spec (standard
library only).

:func:`model_description` writes, from an :class:`~fmukit.spec.FmuSpec`:

* the root: ``modelName`` (the model identifier), the description, :data:`AUTHOR`, the
  package version (:data:`fmukit.release.VERSION`), :data:`COPYRIGHT`, :data:`LICENSE`, the
  generation tool and :func:`fmukit.release.generation_date`, ``variableNamingConvention``
  ``flat`` (the names are plain identifiers, ``theta0``, ``I_r_xx``: no ``.`` or ``[]``
  hierarchy), and a GUID derived from the content (:func:`fmukit.archive.set_content_guid`:
  the FMU's files and the XML);
* ``CoSimulation``: the model identifier, the spec's capabilities and, for a native FMU, its
  ``SourceFiles`` (the compiled files);
* ``UnitDefinitions``: every unit of a Real variable (:data:`UNIT_DEFINITIONS`), sorted, with
  its display units (:data:`DISPLAY_UNITS`: deg for rad, deg/s for rad/s);
* ``TypeDefinitions``: a ``SimpleType`` with an ``Enumeration`` per enumeration of the table
  (items of values 1, 2, ... with their descriptions);
* ``LogCategories`` (:data:`LOG_CATEGORIES`) and ``DefaultExperiment``
  (:data:`DEFAULT_EXPERIMENT`);
* ``ModelVariables``: one per table entry, the value reference its position; Reals carry their
  ``quantity`` (:data:`QUANTITIES`), unit and display unit, Reals and Integers their
  ``min``/``max`` (the table's bounds, shortest round-trip text), Enumerations their
  ``declaredType``; parameters and inputs carry their start value (Reals with 16 significant
  digits, Enumerations as the item's value), outputs are ``initial = calculated``;
* ``ModelStructure``: the outputs with their direct dependencies, and as ``InitialUnknowns``
  with the dependencies of their initial values (all when the table says None), every list in
  ascending index order (FMI 2.0, section 2.2.8).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any
from xml.etree import ElementTree as ET

from . import archive, release
from .spec import FmuSpec
from .table import Enumeration, Variable

#: the author of every FMU of the project
AUTHOR = "bikefmu contributors"
#: the copyright and license of every FMU (the project's LICENSE, carried in the FMUs'
#: documentation/licenses/)
COPYRIGHT = "Copyright (c) 2026, the bikefmu contributors"
LICENSE = "BSD-2-Clause (documentation/licenses/LICENSE.txt)"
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
#: unit name -> {display unit: factor} (FMI 2: value in the display unit = factor * value in
#: the unit; no offsets)
DISPLAY_UNITS = {"rad": {"deg": 180.0 / math.pi}, "rad/s": {"deg/s": 180.0 / math.pi}}
#: unit name -> the quantity of the variables of that unit (none for the dimensionless ones)
QUANTITIES = {"rad": "Angle", "rad/s": "AngularVelocity", "rad/s2": "AngularAcceleration",
              "s": "Time", "m": "Length", "kg": "Mass", "kg.m2": "MomentOfInertia",
              "m/s2": "Acceleration", "N.m": "Torque"}


def start_text(type_: str, value: Any) -> str:
    """The XML text of a start value of the FMI type ``type_`` (an Enumeration's: its value)."""
    if type_ == "Real":
        return f"{value:.16g}"
    if type_ == "Boolean":
        return "true" if value else "false"
    return str(value)


def bound_text(value: float) -> str:
    """The XML text of a bound: the shortest text that reads back as the same number."""
    return repr(value)


def _typed(v: Variable) -> dict[str, str]:
    """The attributes of the type element of ``v`` (module doc)."""
    typed = {}
    if v.type == "Real":
        typed = {"quantity": QUANTITIES.get(v.unit), "unit": v.unit,
                 "displayUnit": next(iter(DISPLAY_UNITS.get(v.unit, {})), None)}
    if v.type == "Enumeration":
        typed["declaredType"] = v.enumeration.name
    typed["min"] = None if v.minimum is None else bound_text(v.minimum)
    typed["max"] = None if v.maximum is None else bound_text(v.maximum)
    if v.causality != "output":
        value = v.enumeration.value(v.start) if v.type == "Enumeration" else v.start
        typed["start"] = start_text(v.type, value)
    return {name: text for name, text in typed.items() if text is not None}


def _variables(root: ET.Element, spec: FmuSpec) -> None:
    variables = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(spec.table):
        attrib = {"name": v.name, "valueReference": str(vr), "description": v.fmi_description,
                  "causality": v.causality, "variability": v.variability}
        if v.causality == "output":
            attrib["initial"] = "calculated"
        element = ET.SubElement(variables, "ScalarVariable", attrib)
        ET.SubElement(element, v.type, _typed(v))


def enumerations(spec: FmuSpec) -> tuple[Enumeration, ...]:
    """The enumerations of the spec's table, in the order of their first variable."""
    return tuple(dict.fromkeys(v.enumeration for v in spec.table if v.enumeration is not None))


def _units(root: ET.Element, spec: FmuSpec) -> None:
    units = ET.SubElement(root, "UnitDefinitions")
    for unit in sorted({v.unit for v in spec.table if v.type == "Real"}):
        element = ET.SubElement(units, "Unit", {"name": unit})
        if UNIT_DEFINITIONS[unit] is not None:
            ET.SubElement(element, "BaseUnit", UNIT_DEFINITIONS[unit])
        for name, factor in DISPLAY_UNITS.get(unit, {}).items():
            ET.SubElement(element, "DisplayUnit", {"name": name, "factor": repr(factor)})


def _types(root: ET.Element, spec: FmuSpec) -> None:
    found = enumerations(spec)
    if not found:
        return
    types = ET.SubElement(root, "TypeDefinitions")
    for enumeration in found:
        simple = ET.SubElement(types, "SimpleType", {"name": enumeration.name,
                                                     "description": enumeration.description})
        element = ET.SubElement(simple, "Enumeration")
        for value, item in enumerate(enumeration.items, start=1):
            ET.SubElement(element, "Item", {"name": item.name, "value": str(value),
                                            "description": item.description})


def _structure(root: ET.Element, spec: FmuSpec) -> None:
    index = {v.name: str(i) for i, v in enumerate(spec.table, start=1)}
    outputs = [v for v in spec.table if v.causality == "output"]
    structure = ET.SubElement(root, "ModelStructure")
    if not outputs:
        return
    direct = ET.SubElement(structure, "Outputs")
    for v in outputs:
        ET.SubElement(direct, "Unknown", {
            "index": index[v.name], "dependencies": _indices(index, v.depends_on),
            "dependenciesKind": " ".join("dependent" for _ in v.depends_on)})
    initial = ET.SubElement(structure, "InitialUnknowns")
    for v in outputs:
        element = ET.SubElement(initial, "Unknown", {"index": index[v.name]})
        if v.initial_depends_on is not None:
            element.set("dependencies", _indices(index, v.initial_depends_on))


def _indices(index: Mapping[str, str], names: tuple[str, ...]) -> str:
    """The indices of the variables ``names`` in ascending order, as the XML list."""
    return " ".join(str(i) for i in sorted(int(index[name]) for name in names))


def model_description(spec: FmuSpec, files: Mapping[str, bytes]) -> bytes:
    """The ``modelDescription.xml`` of ``spec`` (module doc); ``files`` ({path in the archive's
    resources/ or sources/: content}) are the FMU's files its GUID is derived from.

    Raises KeyError if a Real variable has a unit not in :data:`UNIT_DEFINITIONS`.
    """
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": spec.model_identifier, "guid": "",
        "generationTool": spec.generation_tool, "variableNamingConvention": "flat",
        "description": spec.description, "author": AUTHOR, "version": release.VERSION,
        "copyright": COPYRIGHT, "license": LICENSE,
        "generationDateAndTime": release.generation_date()})
    cosim = ET.SubElement(root, "CoSimulation", {"modelIdentifier": spec.model_identifier,
                                                 **spec.capabilities.attributes()})
    if spec.compiled:
        source_files = ET.SubElement(cosim, "SourceFiles")
        for name in spec.compiled:
            ET.SubElement(source_files, "File", {"name": name})
    _units(root, spec)
    _types(root, spec)
    categories = ET.SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES.items():
        ET.SubElement(categories, "Category", {"name": name, "description": text})
    ET.SubElement(root, "DefaultExperiment",
                  {name: str(value) for name, value in DEFAULT_EXPERIMENT.items()})
    _variables(root, spec)
    _structure(root, spec)
    archive.set_content_guid(root, files, spec.guid_namespace)
    return archive.serialize_xml(root)
