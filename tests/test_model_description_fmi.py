"""modelDescription.xml as an FMI 2.0 expert reads it, and the documentation/ of every FMU.

The XML of each project FMU is parsed directly (not through FMPy) and validated against the
FMI 2.0 XSD that FMPy ships: bounds (min <= start <= max, the table's numbers exactly),
Enumerations (TypeDefinitions, declaredType, values), quantities and display units (deg:
factor 180/pi), the root's metadata; a value outside [min, max] is refused by every FMU (Python
and native) with the range in the message.
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Error
from fmpy.validation import validate_fmu

from cosim import project
from fmu_controller.laws import ControlLaw, parameter_checks
from fmukit import release
from fmukit.model_description import model_description
from fmukit.table import Enumeration, Item, Variable, is_finite, is_finite_positive

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = Path(fmpy.__file__).resolve().parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"
#: 180/pi as the shortest text that reads back as the double nearest to it
DEG = "57.29577951308232"
#: the Enumerations of each FMU: {variable: (declared type, [(item, value)], start value)}
ENUMERATIONS = {
    "BicyclePlant": {"mode": ("Mode", [("servo", 1), ("torque", 2)], 1),
                     "integrator": ("Integrator", [("rk4", 1), ("dop853", 2)], 1)},
    "SteeringController": {"law": ("Law", [("linear", 1), ("modified", 2)], 2)},
}
ENUMERATIONS["BicyclePlantNative"] = ENUMERATIONS["BicyclePlant"]
ENUMERATIONS["SteeringControllerNative"] = ENUMERATIONS["SteeringController"]


@pytest.fixture(scope="module", params=project.NAMES)
def built(request, project_fmu_cache):
    """(spec, the parsed modelDescription.xml, FMU path) of one project FMU."""
    path = project.project_fmu(request.param)
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    return project.fmu_spec(request.param), root, path


def _variables(root):
    """{name: (ScalarVariable element, its type element)}."""
    return {sv.get("name"): (sv, sv[0]) for sv in root.find("ModelVariables")}


def test_validates_against_the_fmi2_schema(built):
    etree = pytest.importorskip("lxml.etree")
    schema = etree.XMLSchema(etree.parse(str(SCHEMA)))
    with zipfile.ZipFile(built[2]) as zf:
        document = etree.fromstring(zf.read("modelDescription.xml"))
    assert schema.validate(document), schema.error_log
    assert validate_fmu(str(built[2])) == []


def test_bounds_are_the_tables_and_hold_the_start_values(built):
    spec, root, _ = built
    variables = _variables(root)
    bounded = 0
    for v in spec.table:
        _, typed = variables[v.name]
        for attribute, bound in (("min", v.minimum), ("max", v.maximum)):
            text = typed.get(attribute)
            assert (text is None) == (bound is None), (v.name, attribute)
            if text is not None:
                assert float(text) == bound, (v.name, attribute, text)  # round trip, exactly
        low, high = typed.get("min"), typed.get("max")
        if typed.get("start") is not None and v.type in ("Real", "Integer"):
            start = float(typed.get("start"))
            assert low is None or float(low) <= start, v.name
            assert high is None or start <= float(high), v.name
        bounded += low is not None or high is not None
    plant = spec.model_identifier.startswith("BicyclePlant")
    assert bounded == (33 if plant else 4)
    if plant:  # fall_angle in (0, pi/2], lambda and theta0 within +-pi/2, the seed
        assert (variables["fall_angle"][1].get("min"), variables["fall_angle"][1].get("max")) \
            == ("0.0", "1.5707963267948966")
        assert variables["lambda"][1].get("min") == "-1.5707963267948966"
        assert (variables["seed"][1].get("min"), variables["seed"][1].get("max")) == (
            "0", "2147483647")
    else:
        assert variables["omega0"][1].get("min") == "0.0" and \
            variables["c1"][1].get("min") is None


def test_enumerations(built):
    spec, root, _ = built
    expected = ENUMERATIONS[spec.model_identifier]
    types = {t.get("name"): t for t in root.find("TypeDefinitions")}
    assert set(types) == {declared for declared, _, _ in expected.values()}
    variables = _variables(root)
    for name, (declared, items, start) in expected.items():
        sv, typed = variables[name]
        assert (typed.tag, typed.get("declaredType"), typed.get("start")) == (
            "Enumeration", declared, str(start))
        assert (sv.get("causality"), sv.get("variability")) == ("parameter", "fixed")
        (enumeration,) = list(types[declared])
        assert enumeration.tag == "Enumeration"
        assert [(i.get("name"), int(i.get("value"))) for i in enumeration] == items
        assert all(len(i.get("description")) > 20 for i in enumeration)  # what each one does
    assert not [n for n, (_, t) in variables.items() if t.tag == "String"]


def test_quantities_and_display_units(built):
    spec, root, _ = built
    units = {u.get("name"): u for u in root.find("UnitDefinitions")}
    for unit, display, quantity in (("rad", "deg", "Angle"), ("rad/s", "deg/s",
                                                              "AngularVelocity")):
        (shown,) = units[unit].findall("DisplayUnit")
        assert shown.attrib == {"name": display, "factor": DEG}  # no offset
        assert float(shown.get("factor")) == 180.0 / math.pi
        for v in spec.table:
            if v.type == "Real" and v.unit == unit:
                typed = _variables(root)[v.name][1]
                assert (typed.get("quantity"), typed.get("displayUnit")) == (quantity,
                                                                             display), v.name
    for unit in {"1", "rad/rad"} & set(units):  # a gain or a ratio: shown as it is
        assert not units[unit].findall("DisplayUnit"), unit
    lengths = [t for _, t in _variables(root).values() if t.get("unit") == "m"]
    assert all(t.get("quantity") == "Length" and t.get("displayUnit") is None for t in lengths)


def test_root_metadata(built):
    _, root, _ = built
    assert root.get("variableNamingConvention") == "flat"
    assert not [sv.get("name") for sv in root.find("ModelVariables")
                if not sv.get("name").isidentifier()]  # flat: no '.' or '[]' hierarchy
    assert root.get("version") == release.VERSION == "0.1.0"
    assert root.get("author") == "bikefmu contributors"
    assert root.get("copyright") == "Copyright (c) 2026, the bikefmu contributors"
    assert root.get("copyright") in (ROOT / "LICENSE").read_text()
    assert root.get("license").startswith("BSD-2-Clause")
    assert "BSD 2-Clause License" in (ROOT / "LICENSE").read_text()
    assert root.get("generationTool").startswith(f"bikefmu {release.VERSION} ")
    assert root.get("generationDateAndTime") == release.generation_date() == release.DATE


def test_the_generation_date_is_the_source_date(monkeypatch):
    """SOURCE_DATE_EPOCH sets generationDateAndTime; a rebuild is byte-identical."""
    spec = project.fmu_spec(project.NATIVE_CONTROLLER)
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    assert release.generation_date() == "2023-11-14T22:13:20Z"
    first = model_description(spec, {})
    assert b'generationDateAndTime="2023-11-14T22:13:20Z"' in first
    assert model_description(spec, {}) == first
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")
    assert release.generation_date() == "1970-01-01T00:00:00Z"
    assert project.source_hash(project.NATIVE_CONTROLLER) != _hash_without_epoch(monkeypatch)
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(ValueError, match="SOURCE_DATE_EPOCH = 'yesterday' is not allowed"):
        release.generation_date()


def _hash_without_epoch(monkeypatch) -> str:
    monkeypatch.delenv("SOURCE_DATE_EPOCH")
    digest = project.source_hash(project.NATIVE_CONTROLLER)
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")
    return digest


def test_documentation_and_licenses(built):
    spec, _, path = built
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        index = zf.read("documentation/index.html").decode("utf-8")
        carried = {n.rsplit("/", 1)[1]: zf.read(n) for n in names
                   if n.startswith("documentation/licenses/")}
    assert carried["LICENSE.txt"] == (ROOT / "LICENSE").read_bytes()
    export_license = (ROOT / "fmukit" / "pythonfmu_export" / "LICENSE").read_bytes()
    assert (carried.get("pythonfmu-export-LICENSE.txt") == export_license) == (
        spec.kind == "python")
    assert set(carried) == ({"LICENSE.txt", "pythonfmu-export-LICENSE.txt"}
                            if spec.kind == "python" else {"LICENSE.txt"})
    for v in spec.table:
        assert f"<td>{v.name}</td>" in index, v.name
    for enumeration in {v.enumeration for v in spec.table if v.enumeration is not None}:
        for item in enumeration.items:
            assert f"<td>{item.name}</td>" in index
    if spec.model_identifier.startswith("BicyclePlant"):
        assert "Whipple" in index and "Meijaard" in index and "rspa.2007.0091" in index
        assert "<td>[0.0, 1.5707963267948966]</td>" in index  # fall_angle's range
    else:
        assert "fmu_controller/laws.py" in index and "docs/theory.md" in index
    assert "rad (shown in deg)" in index and 'href="licenses/LICENSE.txt"' in index


# --- a value outside [min, max] is refused, with the range in the message ------------------

def _outside(v: Variable) -> list:
    """Values just outside the bounds of ``v`` that an FMI Integer or Real can carry."""
    values = []
    if v.minimum is not None:
        values.append(v.minimum - 1 if v.type == "Integer" else math.nextafter(v.minimum,
                                                                               -math.inf))
    if v.maximum is not None and not (v.type == "Integer" and v.maximum >= 2**31 - 1):
        values.append(v.maximum + 1 if v.type == "Integer" else math.nextafter(v.maximum,
                                                                               math.inf))
    return values


def _range_text(v: Variable, controller: bool) -> str:
    """The range the message must state: the controller's for its default law
    (``laws.parameter_checks``), the plant's allowed text, else (physical parameters) the rule
    of BicycleParameters."""
    if controller:
        return "allowed: " + parameter_checks(ControlLaw().law)[v.name][0]
    if v.allowed:
        return f"must be {v.allowed}"
    return "|lambda| < pi/2" if v.name == "lambda" else "must be > 0"


def _refusal(fmu_instance, path, name, value) -> str:
    inst = fmu_instance(path)
    with pytest.raises(FMICallException) as info:
        inst.init({name: value})
    assert info.value.status == fmi2Error  # the instance stays usable
    return " ".join(m for _, m in inst.messages)


@pytest.mark.parametrize("name", project.NAMES)
def test_a_value_outside_the_bounds_is_refused_with_the_range(name, fmu_instance,
                                                                project_fmu_cache):
    spec, path = project.fmu_spec(name), project.project_fmu(name)
    checked = 0
    for v in spec.table:
        for value in _outside(v):
            text = _refusal(fmu_instance, path, v.name, value)
            expected = _range_text(v, name.startswith("SteeringController"))
            assert f"{v.name} = " in text and expected in text, (v.name, value, text)
            checked += 1
    assert checked == (36 if name.startswith("BicyclePlant") else 4)


@pytest.mark.parametrize("name", project.NAMES)
def test_an_enumeration_value_of_no_item_is_refused_naming_the_items(name, fmu_instance,
                                                                     project_fmu_cache):
    path = project.project_fmu(name)
    for variable, (_, items, _) in ENUMERATIONS[name].items():
        for value in (0, len(items) + 1):
            text = _refusal(fmu_instance, path, variable, value)
            assert f"{variable} = {value} is " in text and \
                all(f"'{item}'" in text for item, _ in items), text


# --- the table's guarantees --------------------------------------------------------------

def test_a_check_that_accepts_values_beyond_a_bound_is_refused():
    with pytest.raises(ValueError, match=r"x: check accepts -5e-324, beyond the bound 0.0"):
        Variable("x", "parameter", "a rate", unit="1", start=1.0, check=is_finite,
                 minimum=0.0)
    Variable("x", "parameter", "a rate", unit="1", start=1.0, check=is_finite_positive,
             minimum=0.0)  # a bound the check itself refuses is allowed
    with pytest.raises(ValueError, match=r"start 2.0 is outside \[None, 1.0\]"):
        Variable("x", "parameter", "a rate", unit="1", start=2.0, maximum=1.0)


def test_enumeration_items_are_numbered_from_one():
    enumeration = Enumeration("E", "an enumeration", (Item("a", "first"), Item("b", "second")))
    assert [enumeration.value("a"), enumeration.value("b")] == [1, 2]
    assert [enumeration.name_of(v) for v in (0, 1, 2, 3)] == [None, "a", "b", None]
    assert enumeration.allowed == "one of 'a' (1), 'b' (2)"
    with pytest.raises(KeyError):
        enumeration.value("c")
    with pytest.raises(ValueError, match="start 'c' is not an item of E"):
        Variable("e", "parameter", "an enumeration", type="Enumeration", start="c",
                 enumeration=enumeration)
