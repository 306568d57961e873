"""modelDescription.xml of every project FMU, as FMPy reads it, against its variable table.

The XML is written from the build spec in one place (fmukit.model_description) for the Python
and the native FMUs; these are the properties hosts rely on (value references are positions:
the native C tables depend on them).
"""

from __future__ import annotations

import dataclasses
import zipfile

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim import project
from fmukit.spec import Capabilities, FmuSpec

#: the number of variables of each FMU (the controller's 13, the plant's 64)
SIZES = {project.CONTROLLER: 13, project.NATIVE_CONTROLLER: 13, project.PLANT: 64,
         project.NATIVE_PLANT: 64}
#: the exponents of the SI base units of the units the FMUs use (FMI 2 BaseUnit)
BASE_UNITS = {"1": {}, "rad/rad": {}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "s": {"s": 1},
              "m": {"m": 1}, "kg": {"kg": 1}, "kg.m2": {"kg": 1, "m": 2},
              "m/s2": {"m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2},
              "rad/sqrt(s)": None}
_EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


@pytest.fixture(scope="module", params=project.NAMES)
def built(request, project_fmu_cache):
    """(spec, model description, path) of one project FMU."""
    path = project.project_fmu(request.param)
    return project.fmu_spec(request.param), read_model_description(str(path)), path


def test_is_valid(built):
    assert validate_fmu(str(built[2])) == []


def test_variables_are_the_table(built):
    spec, md, _ = built
    assert len(md.modelVariables) == len(spec.table) == SIZES[spec.model_identifier]
    for position, (sv, v) in enumerate(zip(md.modelVariables, spec.table, strict=True)):
        assert (sv.name, sv.valueReference, sv.type, sv.causality) == (
            v.name, position, v.type, v.causality)
        assert sv.variability == (("tunable" if v.tunable else "fixed")
                                  if v.causality == "parameter" else
                                  "continuous" if v.type == "Real" else "discrete"), v.name
        assert sv.description == v.fmi_description
        assert sv.unit == (v.unit or None), v.name
        if v.causality == "output":
            assert (sv.initial, sv.start) == ("calculated", None), v.name
        elif v.type == "Real":
            assert float(sv.start) == v.start, v.name
        elif v.type == "Boolean":
            assert sv.start == ("true" if v.start else "false"), v.name
        elif v.type == "Enumeration":
            assert sv.start == str(v.enumeration.value(v.start)), v.name
        else:
            assert sv.start == str(v.start), v.name


def test_units(built):
    spec, md, _ = built
    used = {v.unit for v in spec.table if v.type == "Real"}
    assert [u.name for u in md.unitDefinitions] == sorted(used)
    for unit in md.unitDefinitions:
        if BASE_UNITS[unit.name] is None:
            assert unit.baseUnit is None, unit.name
            continue
        exponents = {e: getattr(unit.baseUnit, e) for e in _EXPONENTS if getattr(unit.baseUnit, e)}
        assert exponents == BASE_UNITS[unit.name], unit.name


def test_model_structure(built):
    spec, md, _ = built
    outputs = [v for v in spec.table if v.causality == "output"]
    assert [u.variable.name for u in md.outputs] == [v.name for v in outputs]
    assert [u.variable.name for u in md.initialUnknowns] == [v.name for v in outputs]
    index = {v.name: i for i, v in enumerate(spec.table, start=1)}

    def ascending(names):  # FMI 2.0 (2.2.8): the dependency indices are ordered
        return sorted(names, key=index.__getitem__)

    for direct, initial, v in zip(md.outputs, md.initialUnknowns, outputs, strict=True):
        assert [d.name for d in direct.dependencies] == ascending(v.depends_on), v.name
        assert direct.dependenciesKind == ["dependent"] * len(v.depends_on), v.name
        expected = None if v.initial_depends_on is None else ascending(v.initial_depends_on)
        names = None if initial.dependencies is None else [d.name for d in initial.dependencies]
        assert names == expected, v.name


def test_dependency_lists_are_in_ascending_index_order(built):
    """Every dependencies attribute of the XML lists strictly ascending indices (the table
    lists phi_r_dot's initial dependencies out of order: 2 17 58 49 before sorting)."""
    from xml.etree import ElementTree as ET

    with zipfile.ZipFile(built[2]) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    lists = [[int(i) for i in u.get("dependencies").split()]
             for u in root.iter("Unknown") if u.get("dependencies")]
    assert lists and all(x == sorted(set(x)) for x in lists)
    if built[0].model_identifier.startswith("BicyclePlant"):
        assert [2, 17, 49, 58] in lists


def test_experiment_and_capabilities(built):
    spec, md, path = built
    native = spec.kind == "native"
    assert (md.modelName, md.fmiVersion, md.author) == (
        spec.model_identifier, "2.0", "bikefmu contributors")
    assert md.description == spec.description and len(md.description) > 100
    experiment = md.defaultExperiment
    assert (experiment.startTime, experiment.stopTime, experiment.stepSize) == (
        "0.0", "10.0", "0.01")
    cs = md.coSimulation
    assert cs.modelIdentifier == spec.model_identifier
    assert cs.needsExecutionTool is not native
    assert cs.canHandleVariableCommunicationStepSize and cs.canGetAndSetFMUstate
    assert cs.canSerializeFMUstate and cs.canNotUseMemoryManagementFunctions
    assert not cs.canInterpolateInputs and not cs.canBeInstantiatedOnlyOncePerProcess
    sources = [f for c in md.buildConfigurations for s in c.sourceFileSets for f in s.sourceFiles]
    assert sources == (list(spec.compiled) if native else [])
    with zipfile.ZipFile(path) as zf:  # the date of the release: rebuilds are byte-identical
        assert b'generationDateAndTime="2026-12-22T00:00:00Z"' in zf.read("modelDescription.xml")


def test_the_guid_follows_the_content():
    """The GUID is derived from the FMU's files and the XML: another file content, another
    GUID; the same content, the same GUID."""
    from fmukit.model_description import model_description

    spec: FmuSpec = project.fmu_spec(project.NATIVE_CONTROLLER)
    files = {"sources/a.c": b"int a;\n"}
    first = model_description(spec, files)
    assert model_description(spec, dict(files)) == first
    assert model_description(spec, {"sources/a.c": b"int b;\n"}) != first
    other = Capabilities(needs_execution_tool=True,
                         can_handle_variable_communication_step_size=True,
                         can_get_and_set_fmu_state=False, can_serialize_fmu_state=False)
    assert model_description(dataclasses.replace(spec, capabilities=other), files) != first
