"""Test FMUs whose pythonfmu slaves declare their variables themselves (no variable table), as
third-party pythonfmu FMUs do: :func:`build_fmu` runs pythonfmu
(:func:`fmukit.pythonfmu_build.pythonfmu_archive`) and completes its modelDescription.xml
(:func:`postprocess_model_description`: units, output dependencies, initial unknowns, no
generation date, a content GUID).  The project's own FMUs are written from their tables
(:mod:`fmukit.model_description`)."""

from __future__ import annotations

import collections
import uuid
from collections.abc import Mapping
from pathlib import Path
from xml.etree import ElementTree as ET

from fmukit import archive, pythonfmu_build
from fmukit.model_description import UNIT_DEFINITIONS


def postprocess_model_description(xml: bytes, units: Mapping[str, str],
                                  dependencies: Mapping[str, tuple],
                                  initial_dependencies: Mapping[str, tuple | None],
                                  sources: Mapping[str, bytes],
                                  guid_namespace: uuid.UUID) -> bytes:
    """Units, output dependencies, initial unknowns, no generation date, content-derived GUID
    (pythonfmu writes neither).  ``initial_dependencies``: {output: the inputs and parameters its initial
    value depends on, None for all}."""
    root = ET.fromstring(xml)
    root.attrib.pop("generationDateAndTime", None)
    root.set("guid", "")

    variables = root.find("ModelVariables")
    index_of: dict[str, int] = {}
    used_units = set()
    for i, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        index_of[name] = i
        real = sv.find("Real")
        if real is None:
            continue
        unit = units[name]  # every Real must have a unit: KeyError otherwise
        used_units.add(unit)
        attrib = {"unit": unit, **{k: v for k, v in real.attrib.items() if k != "unit"}}
        real.attrib.clear()
        real.attrib.update(attrib)

    unit_defs = ET.Element("UnitDefinitions")
    for unit in sorted(used_units):
        element = ET.SubElement(unit_defs, "Unit", {"name": unit})
        if UNIT_DEFINITIONS[unit] is not None:
            ET.SubElement(element, "BaseUnit", UNIT_DEFINITIONS[unit])
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    # FMI 2 order: ModelExchange, CoSimulation, UnitDefinitions, TypeDefinitions, ...
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, unit_defs)

    name_of = {i: n for n, i in index_of.items()}
    outputs = root.find("ModelStructure/Outputs")
    for unknown in outputs.findall("Unknown"):
        name = name_of[int(unknown.get("index"))]
        deps = [str(index_of[d]) for d in dependencies[name]]
        unknown.set("dependencies", " ".join(deps))
        unknown.set("dependenciesKind", " ".join("dependent" for _ in deps))
    structure = root.find("ModelStructure")
    for old in structure.findall("InitialUnknowns"):
        structure.remove(old)
    initial = ET.SubElement(structure, "InitialUnknowns")  # after Outputs (no Derivatives)
    for unknown in outputs.findall("Unknown"):
        element = ET.SubElement(initial, "Unknown", {"index": unknown.get("index")})
        deps = initial_dependencies[name_of[int(unknown.get("index"))]]
        if deps is not None:
            element.set("dependencies", " ".join(str(index_of[d]) for d in deps))

    archive.set_content_guid(root, sources, guid_namespace)
    return archive.serialize_xml(root)


def build_fmu(*, slave_module: str, slave_source: bytes, sources: Mapping[str, bytes],
              fmu_name: str, out_dir: Path, guid_namespace: uuid.UUID, units: Mapping[str, str],
              dependencies: Mapping[str, tuple[str, ...]],
              initial_dependencies: Mapping[str, tuple[str, ...] | None] | None = None,
              support_package: str | None = None) -> Path:
    """Build ``out_dir/fmu_name``, a pythonfmu FMU whose slave registers its variables itself
    (no table: the project's FMUs are built by :func:`fmukit.pythonfmu_build.build_python_fmu`), from the slave
    source and the bundled ``sources``.

    ``sources`` maps paths relative to ``resources/`` (e.g. ``"x.py"``, ``"pkg/y.py"``) to
    their content; pythonfmu's modelDescription.xml gets ``units`` (of every Real variable),
    the direct ``dependencies`` of the outputs and the ``initial_dependencies`` (None, or an
    output missing: all) (:func:`postprocess_model_description`); ``support_package`` is the
    bundled copy of ``fmukit``, if any (it gets the marker of the export library).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries, all_sources = pythonfmu_build.pythonfmu_archive(
        slave_module, {f"{slave_module}.py": slave_source, **sources}, fmu_name, support_package)
    entries["modelDescription.xml"] = postprocess_model_description(
        entries["modelDescription.xml"], units, dependencies,
        collections.defaultdict(lambda: None, initial_dependencies or {}), all_sources,
        guid_namespace)
    dest = out_dir / fmu_name
    archive.write_deterministic_zip(entries, dest)
    return dest
