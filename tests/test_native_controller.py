"""Tests of SteeringControllerNative.fmu: the controller law compiled from generated C.

The native FMU is checked against the one Python definition (fmu_controller/laws.py) for exact
equality: the generated C evaluates the same operations in the same order, and the build
forbids fused multiply-adds, so every output is the same double.
"""

from __future__ import annotations

import ast
import math
import re
import warnings
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from conftest import require_tool
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard, fmi2Error
from fmpy.validation import validate_fmu
from fmu_instance import fmi_start_values
from hosts import gcc_shared_object

from fmu_controller.build import build_controller_fmu
from fmu_controller.build_native import SPEC, build_native_controller_fmu
from fmu_controller.laws import ControlLaw, advance_intercept, steer_command
from fmu_controller.variables import LAW
from fmukit.c_translate import TranslationError, Translator
from fmukit.export_library import ExportLibraryWarning
from fmukit.platforms import NativeBuildError, compile_platforms

ROOT = Path(__file__).resolve().parents[1]


MODIFIED = {"law": "modified", "c1": -2.0, "c0": 0.05, "omega0": 12.0, "eps": 0.3,
            "delta1": 0.05, "delta_star": 0.02, "steer_limit": 0.12}
LINEAR = dict(MODIFIED, law="linear")


def load_generator():
    from fmu_controller.codegen import native_law
    return native_law


@pytest.fixture(scope="module")
def native_fmu(tmp_path_factory) -> Path:
    return build_native_controller_fmu(tmp_path_factory.mktemp("native_fmu"))


@pytest.fixture(scope="module")
def python_fmu(tmp_path_factory) -> Path:
    return build_controller_fmu(tmp_path_factory.mktemp("python_fmu"))


@pytest.fixture(scope="module")
def md(native_fmu):
    return read_model_description(str(native_fmu))


@pytest.fixture(scope="module")
def vr(md):
    return {v.name: v.valueReference for v in md.modelVariables}


@pytest.fixture(scope="module")
def unzipdir(native_fmu):
    return extract(str(native_fmu))


@pytest.fixture
def make(fmu_instance, native_fmu, unzipdir):
    """factory() -> a FmuInstance (tests/fmu_instance.py) of the native FMU, freed at teardown."""
    return lambda: fmu_instance(native_fmu, unzipdir=unzipdir)


def run(inst, t, thetas, h):
    """Set theta, doStep, read (steer_command, intercept) for each theta; (rows, t_end)."""
    rows = []
    for theta in thetas:
        inst.set(theta_measured=float(theta))
        inst.step(t, h)
        t += h
        rows.append(inst.get("steer_command", "intercept"))
    return rows, t


def errors(inst) -> str:
    return " ".join(text for _, text in inst.messages)


def law_run(params, c0, thetas, h):
    """The reference of run() from fmu_controller.laws."""
    law = ControlLaw(**params)
    rows = []
    for theta in thetas:
        c0 = advance_intercept(law, c0, float(theta), h)
        rows.append([steer_command(law, float(theta), c0), c0])
    return rows


def source_files(md) -> list[str]:
    """The <SourceFiles> list of the CoSimulation element, as FMPy reads it."""
    (config,) = md.buildConfigurations
    return [f for file_set in config.sourceFileSets for f in file_set.sourceFiles]


def thetas(n, seed=0):
    """A lean signal (rad) that drives the modified law through both of its branches."""
    return 0.06 * np.sin(0.05 * np.arange(n)) + 0.01 * np.random.default_rng(seed).normal(size=n)


# --- the FMU archive and its model description ---------------------------------------------

def test_validate_fmu(native_fmu):
    assert validate_fmu(str(native_fmu)) == []


def _xml_root(fmu):
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def test_model_description_equals_the_python_controllers(native_fmu, python_fmu, md):
    native, python = _xml_root(native_fmu), _xml_root(python_fmu)
    for part in ("ModelVariables", "ModelStructure", "UnitDefinitions", "DefaultExperiment",
                 "LogCategories"):
        assert ET.tostring(native.find(part)) == ET.tostring(python.find(part)), part
    assert native.get("description") == python.get("description")
    py_md = read_model_description(str(python_fmu))
    assert len(md.modelVariables) == len(py_md.modelVariables) == 13
    for a, b in zip(md.modelVariables, py_md.modelVariables):
        for attr in ("name", "valueReference", "type", "causality", "variability", "initial",
                     "start", "unit", "description"):
            assert getattr(a, attr) == getattr(b, attr), (a.name, attr)
    cs = md.coSimulation
    assert cs.modelIdentifier == "SteeringControllerNative"
    assert not cs.needsExecutionTool
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert source_files(md) == list(SPEC.compiled)
    assert native.get("guid") != python.get("guid")


def test_archive_holds_sources_and_a_python_free_binary(native_fmu):
    with zipfile.ZipFile(native_fmu) as zf:
        names = set(zf.namelist())
        binaries = {n: zf.read(n) for n in names if n.startswith("binaries/")}
        sources = {name: zf.read(f"sources/{name}") for name in
                   ("fmi2_common.c", "fmi2_common.h", "fmi2_instance.h", "fmi2_variables.c",
                    "fmu_symbol.h", "fmi2_steering_controller.c", "controller_law.c",
                    "controller_law.h")}
    assert set(binaries) == {
        "binaries/linux64/SteeringControllerNative.so",
        "binaries/aarch64-linux/SteeringControllerNative.so",
        "binaries/win64/SteeringControllerNative.dll",
        "binaries/darwin64/SteeringControllerNative.dylib",
        "binaries/aarch64-darwin/SteeringControllerNative.dylib"}
    assert names == {"modelDescription.xml", *binaries, *(f"sources/{name}" for name in sources),
                     "documentation/index.html", "documentation/licenses/LICENSE.txt"}
    for name, content in sources.items():
        layer = name in ("fmi2_common.c", "fmi2_common.h", "fmi2_instance.h", "fmi2_variables.c",
                         "fmu_symbol.h")
        folder = ROOT / ("fmukit" if layer else "fmu_controller") / "native"
        assert content == (folder / name).read_bytes(), name
    for binary in binaries.values():
        assert b"libpython" not in binary and b"Py_Initialize" not in binary


def test_reproducible_build(native_fmu, tmp_path):
    assert build_native_controller_fmu(tmp_path).read_bytes() == native_fmu.read_bytes()


def test_missing_zig_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("BIKEFMU_ZIG", str(tmp_path / "zig"))  # no such file
    monkeypatch.setenv("PATH", str(tmp_path))  # an empty folder: no gcc (nor g++) on PATH
    with warnings.catch_warnings():
        # no Python FMU is built on the way (it would warn that g++ is missing)
        warnings.simplefilter("error", ExportLibraryWarning)
        with pytest.raises(NativeBuildError, match=r"^linux64 \(x86_64-linux-gnu\.2\.17\): "
                           r"zig not found at .*zig \(pip install ziglang"):
            build_native_controller_fmu(tmp_path / "out")
    assert not (tmp_path / "out" / "SteeringControllerNative.fmu").exists()


def test_compile_error_is_one_line_naming_the_target_and_file():
    with pytest.raises(NativeBuildError) as info:
        compile_platforms({"broken.c": b"int f(void) { return }\n"}, ("broken.c",), "X", ())
    message = str(info.value)
    assert "\n" not in message
    assert re.match(r"linux64 \(x86_64-linux-gnu\.2\.17\) building X\.so from broken\.c: zig cc "
                    r"failed \(exit 1\): .*error", message), message


@pytest.mark.slow
def test_build_cli_native(tmp_path, capsys):
    from cosim.cli import main
    assert main(["build", "--out", str(tmp_path), "--native"]) == 0
    printed = capsys.readouterr().out.split()
    assert str(tmp_path / "SteeringControllerNative.fmu") in printed
    assert validate_fmu(str(tmp_path / "SteeringControllerNative.fmu")) == []


# --- the generated C ---------------------------------------------------------------------

def test_generated_code_is_fresh():
    for path, text in load_generator().generate().items():
        assert path.read_text(encoding="utf-8") == text, (
            f"{path.relative_to(ROOT)} is stale: regenerate with "
            "python -m fmu_controller.codegen.native_law")


@pytest.mark.parametrize("source, what", [
    ("def f(x: float) -> float:\n    while x > 0.0:\n        x = x - 1.0\n    return x",
     "While"),
    ("def f(x: float) -> float:\n    return x + 1", "'1'"),
    ("def f(x: float) -> float:\n    y = x\n    y = 2.0 * x\n    return y",
     "second assignment"),
    ("def f(x: float) -> float:\n    return math.sin(x)", "math.sin"),
    ("def f(x: int) -> float:\n    return x", "annotation"),
    ("def f(x: float) -> float:\n    return x ** 2.0", "x ** 2.0"),
])
def test_translator_refuses_code_outside_the_subset(source, what):
    gen = load_generator()
    with pytest.raises(TranslationError, match=re.escape(what)):
        Translator(ast.parse(source).body[0], gen.PREFIX, gen.CORE).translate()


def test_translator_keeps_the_evaluation_order():
    gen = load_generator()
    fn = ast.parse("def f(a: float, b: float) -> float:\n    return a - b - a * b / 3.0"
                   ).body[0]
    assert "return (a - b) - ((a * b) / 3.0);" in Translator(fn, gen.PREFIX, gen.CORE).translate()


# --- the FMU against the law, bit for bit ---------------------------------------------------

@pytest.mark.parametrize("params", [MODIFIED, LINEAR, dict(MODIFIED, steer_limit=math.inf),
                                    dict(MODIFIED, eps=2.0, delta1=0.01, c0=0.0)])
def test_steps_equal_the_python_law(make, params):
    inst = make().init(params, {"theta_measured": 0.0})
    h = 0.01
    theta = thetas(400)
    got, _ = run(inst, 0.0, theta, h)
    expected = law_run(params, params["c0"], theta, h)
    assert got == expected  # exact
    assert inst.get("wheel_speed_command") == [params["omega0"]]
    if params is MODIFIED:
        law = ControlLaw(**params)
        c0 = np.array([params["c0"]] + [row[1] for row in expected[:-1]])
        u = (law.c1 * theta + c0 - law.delta_star) / law.delta1
        assert np.any(np.abs(u) < 1) and np.any(np.abs(u) > 1)  # both branches, and crossings


def test_variable_steps_equal_the_python_law(make):
    inst = make().init(MODIFIED)
    rng = np.random.default_rng(3)
    law = ControlLaw(**MODIFIED)
    t, c0 = 0.0, law.c0
    for theta, h in zip(thetas(300, seed=1), rng.uniform(1e-4, 0.2, 300)):
        inst.set(theta_measured=float(theta))
        inst.fmu.doStep(t, float(h))
        t += float(h)
        c0 = advance_intercept(law, c0, float(theta), float(h))
        assert inst.get("steer_command", "intercept") == [steer_command(law, float(theta), c0),
                                                          c0]


def test_feedthrough_and_outputs_before_initialization(make):
    inst = make()
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set(c0=0.07, c1=-3.0, theta_measured=0.01)
    assert inst.get("intercept") == [0.07]
    assert inst.get("steer_command") == [steer_command(ControlLaw(c0=0.07, c1=-3.0), 0.01, 0.07)]
    inst.set(omega0=-1.0)  # invalid parameters: no command
    assert math.isnan(inst.get("steer_command")[0])
    inst.set(omega0=4.0)
    inst.fmu.exitInitializationMode()
    for theta in (0.02, -0.5, 3.0):  # direct feedthrough, no doStep
        inst.set(theta_measured=theta)
        assert inst.get("steer_command") == [steer_command(ControlLaw(c0=0.07, c1=-3.0),
                                                           theta, 0.07)]
    assert inst.get("wheel_speed_command") == [4.0]


def test_law_enumeration_parameter(make, vr):
    """law is an Enumeration: read and set as its item's value (linear 1, modified 2)."""
    inst = make()
    assert inst.fmu.getInteger([vr["law"]]) == [2]  # the start value: modified
    inst.init(LINEAR)
    assert inst.fmu.getInteger([vr["law"]]) == [1]
    with pytest.raises(FMICallException) as info:
        inst.fmu.setInteger([vr["law"]], [2])
    assert info.value.status == fmi2Error
    assert inst.fmu.getInteger([vr["law"]]) == [1]
    assert "law is fixed: setting it to 2 after initialization is refused (value kept: 1)" in \
        errors(inst)
    with pytest.raises(FMICallException):  # no longer a String
        inst.fmu.getString([vr["law"]])


# --- FMU state ------------------------------------------------------------------------------

def test_get_set_fmu_state_round_trip(make):
    inst = make().init(MODIFIED)
    h = 0.01
    _, t1 = run(inst, 0.0, thetas(50), h)
    state = inst.fmu.getFMUstate()
    later = thetas(120, seed=5)
    first, t2 = run(inst, t1, later, h)
    inst.fmu.setFMUstate(state)
    second, t2b = run(inst, t1, later, h)
    inst.fmu.freeFMUstate(state)
    assert second == first and t2b == t2  # bit-identical
    assert np.ptp([row[1] for row in first]) > 0.01  # the intercept moved in between


def test_serialized_state_into_a_fresh_instance(make):
    a = make().init(MODIFIED)
    h = 0.01
    _, t1 = run(a, 0.0, thetas(40), h)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    a.fmu.freeFMUstate(state)
    later = thetas(60, seed=2)
    expected, _ = run(a, t1, later, h)

    b = make()  # instantiated only, default parameters
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    assert b.fmu.getInteger([b.vr["law"]]) == [2]  # modified
    got, _ = run(b, t1, later, h)
    assert got == expected
    with pytest.raises(FMICallException) as info:
        b.fmu.deSerializeFMUstate(bytes(len(blob)))  # not a state of this FMU
    assert info.value.status == fmi2Error


# --- refusals ------------------------------------------------------------------------------

@pytest.mark.parametrize("params, field, shown", [
    ({"eps": -0.5}, "eps", "-0.5"),
    ({"law": "modified", "eps": 0.0}, "eps", "0.0"),
    ({"omega0": 0.0}, "omega0", "0.0"),
    ({"delta1": -1.0}, "delta1", "-1.0"),
    ({"steer_limit": 0.0}, "steer_limit", "0.0"),
    ({"c1": math.nan}, "c1", "nan"),
    ({"law": 3}, "law", "3"),  # no item of the Enumeration Law has the value 3
])
def test_bad_parameter_fails_initialization(make, params, field, shown):
    inst = make()
    with pytest.raises(FMICallException) as info:
        inst.init(params)
    assert info.value.status == fmi2Error
    with pytest.raises(ValueError) as python:  # the same verdict and text as the Python law
        ControlLaw(**params)
    assert f"{field} = {shown}" in errors(inst)
    assert str(python.value).split(" (use")[0] in errors(inst)
    # the instance stays in initialization mode: a valid value lets it proceed
    inst.set(**{k: MODIFIED[k] for k in params})
    inst.fmu.exitInitializationMode()
    inst.fmu.doStep(0.0, 0.01)


@pytest.mark.parametrize("h", [0.0, -0.01, math.nan, math.inf])
def test_non_positive_step_is_discarded(make, h):
    inst = make().init(MODIFIED, {"theta_measured": 0.01})
    before = inst.get("intercept")
    with pytest.raises(FMICallException) as info:
        inst.fmu.doStep(0.0, h)
    assert info.value.status == fmi2Discard
    assert "step size" in errors(inst)
    assert inst.get("intercept") == before
    inst.fmu.doStep(0.0, 0.01)
    assert inst.get("intercept") == [advance_intercept(ControlLaw(**MODIFIED), before[0],
                                                       0.01, 0.01)]


@pytest.mark.parametrize("name, bad", [("theta_measured", math.nan),
                                       ("theta_measured", -math.inf),
                                       ("delta_measured", math.inf)])
def test_non_finite_input_is_discarded(make, name, bad):
    inst = make().init(MODIFIED)
    _, t = run(inst, 0.0, [0.01], 0.05)
    state_before = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    inst.set(**{name: bad})
    with pytest.raises(FMICallException) as info:
        inst.fmu.doStep(t, 0.05)
    assert info.value.status == fmi2Discard
    assert f"input {name}" in errors(inst) and "not finite" in errors(inst)
    inst.set(theta_measured=0.01, delta_measured=0.0)
    assert inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()) == state_before


def test_step_before_initialization_is_refused(make):
    inst = make()
    with pytest.raises(FMICallException) as info:
        inst.fmu.doStep(0.0, 0.01)
    assert info.value.status == fmi2Error  # out of the life cycle
    assert "fmi2DoStep not allowed when the instance is instantiated" in errors(inst)


def test_fixed_parameters_and_outputs_cannot_be_set(make):
    inst = make().init(MODIFIED)
    for name, value in (("c0", 5.0), ("intercept", 1.0)):
        with pytest.raises(FMICallException) as info:
            inst.set(**{name: value})
        assert info.value.status == fmi2Error
    assert inst.get("c0", "intercept") == [MODIFIED["c0"], MODIFIED["c0"]]
    assert "c0 is fixed" in errors(inst) and "intercept cannot be set" in errors(inst)


def test_messages_only_while_logging_is_on(make):
    """As the Python controller FMU (pythonfmu filters every message when logging is off)."""
    inst = make().init(MODIFIED)
    inst.fmu.setDebugLogging(False, [])
    with pytest.raises(FMICallException):
        inst.fmu.doStep(0.0, -1.0)
    assert inst.messages == []
    inst.fmu.setDebugLogging(True, [])
    with pytest.raises(FMICallException):
        inst.fmu.doStep(0.0, -1.0)
    assert [status for status, _ in inst.messages] == [fmi2Discard]
    assert "step size h = -1" in errors(inst)


def test_simulate_fmu_bad_parameter_fails(native_fmu):
    with pytest.raises(FMICallException):
        simulate_fmu(str(native_fmu), start_values={"law": LAW.value("modified"), "eps": 0.0},
                     stop_time=0.1)


# --- compiled from its sources ---------------------------------------------------------------

def _rebuilt(native_fmu, md, tmp_path, how):
    """The FMU unpacked with its binary deleted and compiled again from ``sources/``."""
    unzip = Path(extract(str(native_fmu), unzipdir=str(tmp_path / how)))
    library = unzip / "binaries" / "linux64" / "SteeringControllerNative.so"
    library.unlink()
    if how == "gcc":
        gcc_shared_object(unzip / "sources", library, source_files(md))
    else:
        from fmpy.build import build_platform_binary
        build_platform_binary(unzip)
    assert library.is_file()
    return unzip


@pytest.mark.parametrize("how", ["gcc", "fmpy"])
def test_compiles_from_its_source_files(native_fmu, md, tmp_path, how):
    """A user's build: the <SourceFiles> list compiled with plain gcc, and with FMPy (cmake)."""
    if how == "fmpy":
        require_tool("cmake", "pip install cmake: FMPy's build needs it")
    unzip = _rebuilt(native_fmu, md, tmp_path, how)
    result = simulate_fmu(str(unzip), start_values=fmi_start_values(unzip, MODIFIED), stop_time=2.0,
                          output_interval=0.01, output=["intercept"])
    shipped = simulate_fmu(str(native_fmu), start_values=fmi_start_values(native_fmu, MODIFIED),
                           stop_time=2.0,
                           output_interval=0.01, output=["intercept"])
    np.testing.assert_array_equal(result["intercept"], shipped["intercept"])
    assert np.ptp(shipped["intercept"]) > 0.01
