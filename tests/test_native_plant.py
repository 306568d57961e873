"""Tests of BicyclePlantNative.fmu: the plant compiled from C, against the Python plant FMU.

The native FMU steps fmu_plant/fmu/native/plant_model.c, which the Python plant's accelerator
runs too, and draws its noise from the C copy of fmu_plant/fmu/noise.py; both are built with
-ffp-contract=off, so the two FMUs give the same doubles: every comparison below is exact.
"""

from __future__ import annotations

import math
import platform
import re
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from conftest import require_tool
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_instance import fmi_start_values
from hosts import gcc_shared_object

from cosim import load_scenario, shipped_scenarios, simulate
from cosim.project import NATIVE_PLANT, project_fmu, source_files
from fmu_plant.fmu import variables
from fmu_plant.fmu.build import build_plant_fmu
from fmu_plant.fmu.build_native import build_native_plant_fmu, native_plant_spec
from fmu_plant.fmu.native_table import plant_variables
from fmu_plant.fmu.plant import Plant
from fmu_plant.model.params import FIELD_INFO, get_parameters, paper
from fmukit.c_translate import TranslationError, translate
from fmukit.source_fmu import NATIVE as FMI_LAYER
from fmukit.source_fmu import fmi2_headers

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
FMI2_DISCARD = 2
FMI2_ERROR = 3
STATE = ("theta", "delta", "theta_dot", "delta_dot", "phi_r_dot", "x", "y", "psi")
OUTPUTS = STATE + ("theta_measured", "delta_measured", "steer_torque")
RK4 = {"integrator": "rk4"}
NOISY = {"noise_std": 0.002, "bias_walk_std": 0.001, "steer_noise_std": 0.001, "seed": 4711}

#: the compiled files (the <SourceFiles> list) and the files of the repository in sources/
SOURCE_FILES = native_plant_spec().compiled
FIXED_SOURCES = native_plant_spec().c_files


@pytest.fixture(scope="module")
def native_fmu(tmp_path_factory) -> Path:
    return build_native_plant_fmu(tmp_path_factory.mktemp("native_plant"))


@pytest.fixture(scope="module")
def python_fmu(tmp_path_factory) -> Path:
    return build_plant_fmu(tmp_path_factory.mktemp("python_plant"))


@pytest.fixture(scope="module")
def unzipdirs(native_fmu, python_fmu):
    return {"native": extract(str(native_fmu)), "python": extract(str(python_fmu))}


@pytest.fixture
def make(fmu_instance, native_fmu, python_fmu, unzipdirs):
    """make(kind, name=...) -> a FmuInstance of the native or the Python plant FMU."""
    paths = {"native": native_fmu, "python": python_fmu}
    return lambda kind, name="plant": fmu_instance(paths[kind], name=name,
                                                   unzipdir=unzipdirs[kind])


def errors(inst) -> list[str]:
    """The logged messages without the FMU's name prefix ("BicyclePlant[Native]: ")."""
    return [text.split(": ", 1)[1] if text.startswith("BicyclePlant") else text
            for _, text in inst.messages]


def closed_loop(inst, steps, h, t=0.0, gain=-4.0, omega=7.0):
    """Steer command gain * theta_measured, wheel speed omega: the outputs after each step."""
    rows = []
    for k in range(steps):
        inst.set(steer_command=gain * inst.get("theta_measured")[0], wheel_speed_command=omega)
        inst.step(t + k * h, h)
        rows.append(inst.get(*OUTPUTS))
    return rows


# --- the archive and its model description -------------------------------------------------

def test_validate_fmu(native_fmu):
    assert validate_fmu(str(native_fmu)) == []


def _xml_root(fmu):
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def test_model_description_equals_the_python_plants(native_fmu, python_fmu):
    native, python = _xml_root(native_fmu), _xml_root(python_fmu)
    for part in ("ModelVariables", "ModelStructure", "UnitDefinitions", "DefaultExperiment",
                 "LogCategories"):
        assert ET.tostring(native.find(part)) == ET.tostring(python.find(part)), part
    assert native.get("description") == python.get("description")
    md = read_model_description(str(native_fmu))
    assert len(md.modelVariables) == 64
    cs = md.coSimulation
    assert cs.modelIdentifier == "BicyclePlantNative" and not cs.needsExecutionTool
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert cs.canHandleVariableCommunicationStepSize
    (config,) = md.buildConfigurations
    assert [f for s in config.sourceFileSets for f in s.sourceFiles] == list(SOURCE_FILES)
    assert native.get("guid") != python.get("guid")


def test_archive_holds_the_sources_and_a_python_free_binary(native_fmu, python_fmu):
    with zipfile.ZipFile(native_fmu) as zf:
        names = set(zf.namelist())
        binaries = {n: zf.read(n) for n in names if n.startswith("binaries/")}
        sources = {n[len("sources/"):]: zf.read(n) for n in names if n.startswith("sources/")}
    with zipfile.ZipFile(python_fmu) as zf:
        generated = plant_variables(zf.read("modelDescription.xml"), paper())
    assert set(binaries) == {
        "binaries/linux64/BicyclePlantNative.so", "binaries/aarch64-linux/BicyclePlantNative.so",
        "binaries/win64/BicyclePlantNative.dll", "binaries/darwin64/BicyclePlantNative.dylib",
        "binaries/aarch64-darwin/BicyclePlantNative.dylib"}
    assert names == {"modelDescription.xml", *binaries, *(f"sources/{n}" for n in sources),
                     "documentation/index.html", "documentation/licenses/LICENSE.txt"}
    assert set(sources) == set(FIXED_SOURCES) | set(generated)
    for name, path in FIXED_SOURCES.items():
        assert sources[name] == path.read_bytes(), name
    for name, text in generated.items():
        assert sources[name] == text.encode(), name
    for binary in binaries.values():
        assert b"libpython" not in binary and b"Py_Initialize" not in binary


def test_reproducible_build(native_fmu, tmp_path):
    assert build_native_plant_fmu(tmp_path).read_bytes() == native_fmu.read_bytes()


def test_build_with_a_parameter_set(tmp_path, make, fmu_instance):
    fmu = build_native_plant_fmu(tmp_path, get_parameters("benchmark"))
    inst = fmu_instance(fmu)
    expected = get_parameters("benchmark").to_dict()
    assert inst.get(*expected) == list(expected.values())
    assert inst.get("w") != make("native").get("w")


def test_build_cli_native(tmp_path, capsys):
    from cosim.cli import main
    assert main(["build", "--out", str(tmp_path), "--native"]) == 0
    printed = capsys.readouterr().out.split()
    assert str(tmp_path / "BicyclePlantNative.fmu") in printed
    assert validate_fmu(str(tmp_path / "BicyclePlantNative.fmu")) == []


def test_project_fmu_and_scenario_type(project_fmu_cache):
    assert project_fmu(NATIVE_PLANT).name == "BicyclePlantNative.fmu"
    assert ROOT / "fmu_plant" / "fmu" / "native" / "plant_model.c" in source_files(NATIVE_PLANT)
    scenario = load_scenario(ROOT / "scenarios" / "modified_straight_native.toml")
    assert scenario.components["plant"].model_identifier == "BicyclePlantNative"
    assert scenario.components["controller"].model_identifier == "SteeringControllerNative"


#: the Real settings (the parameters that are not physical), each with a translated predicate
SETTINGS = [v.name for v in variables.TABLE if v.causality == "parameter" and v.type == "Real"
            and v.name not in {info.key for info in FIELD_INFO}]


def _outside_the_subset(v: float) -> bool:
    return math.sin(v) > 0.0


def test_table_refuses_checks_it_cannot_translate():
    with pytest.raises(TranslationError, match=re.escape("math.sin")):
        translate(_outside_the_subset, prefix="check_", callees=(), static=True)


def test_table_translates_the_checks():
    c = translate(variables.is_fall_angle, prefix="check_", callees=(), static=True)
    assert "static int check_is_fall_angle(double v)" in c
    assert "return (v > 0.0) && (v <= 1.5707963267948966);" in c


# --- the same behaviour as the Python plant ------------------------------------------------

def _all_values(inst):
    out = {}
    for v in inst.md.modelVariables:
        if v.type == "Real":
            out[v.name] = inst.fmu.getReal([v.valueReference])[0]
        elif v.type in ("Integer", "Enumeration"):
            out[v.name] = inst.fmu.getInteger([v.valueReference])[0]
        elif v.type == "Boolean":
            out[v.name] = inst.fmu.getBoolean([v.valueReference])[0]
        else:
            out[v.name] = inst.fmu.getString([v.valueReference])[0]
    return out


def test_values_equal_the_python_plants_before_and_after_initialization(make):
    native, python = make("native"), make("python")
    assert _all_values(native) == _all_values(python)
    start = {**RK4, **NOISY, "theta0": 0.03, "gyro_drift": 0.01, "mode": "servo"}
    native.init(start, {"wheel_speed_command": 6.0})
    python.init(start, {"wheel_speed_command": 6.0})
    assert _all_values(native) == _all_values(python)


#: (scenario, overrides): every shipped scenario with a Python plant as shipped, and
#: modified_straight with noise and bias walk, at h = 1 ms, with a wheel lag and 10 substeps,
#: and linear_drift_jump whose event also turns the noise on and changes the servo
CLOSED_LOOPS = [(name, {}) for name in sorted(shipped_scenarios())
                if name != "modified_straight_native"] + [
    ("modified_straight", {f"components.plant.start.{k}": v for k, v in NOISY.items()}),
    ("modified_straight", {"experiment.step": 0.001, "experiment.stop": 5.0}),
    ("modified_straight", {"components.plant.start.wheel_speed_time_constant": 0.05,
                           "components.plant.start.max_substep": 0.001,
                           "experiment.stop": 20.0}),
    ("linear_drift_jump", {"events.0.set": {"plant.gyro_drift": 0.03, "plant.noise_std": 0.002,
                                            "plant.bias_walk_std": 0.001,
                                            "plant.steer_rate_limit": 0.5,
                                            "plant.actuator_frequency": 30.0},
                           "components.plant.start.seed": 4711})]


@pytest.mark.parametrize("name, overrides", CLOSED_LOOPS,
                         ids=[f"{n}{'-' + '-'.join(o) if o else ''}" for n, o in CLOSED_LOOPS])
def test_closed_loop_equals_the_python_plant(project_fmu_cache, name, overrides):
    """Every shipped scenario with the native plant in place of the Python plant: every
    recorded column bit-identical."""
    path = ROOT / "scenarios" / f"{name}.toml"
    assert load_scenario(path).components["plant"].start["integrator"] == "rk4"
    results = {}
    for ptype in ("plant", "native_plant"):
        scenario = load_scenario(path, {**overrides, "components.plant.type": ptype})
        result = simulate(scenario)
        assert result.status == "ok", result.status
        results[ptype] = result.data
    python, native = results["plant"], results["native_plant"]
    assert python.dtype.names == native.dtype.names and len(python) > 500
    for column in python.dtype.names:
        assert np.array_equal(native[column], python[column]), column
    assert np.ptp(python["plant.theta"]) > 1e-3 and np.ptp(python["plant.steer_torque"]) > 1e-3
    if "components.plant.start.noise_std" in overrides:
        sensor = python["plant.theta_measured"] - python["plant.theta"] - 0.03
        assert 1e-3 < np.std(np.diff(sensor)) < 1e-2  # the noise is really on


def test_shipped_native_scenario_equals_modified_straight(project_fmu_cache):
    python = simulate(load_scenario(ROOT / "scenarios" / "modified_straight.toml")).data
    native = simulate(load_scenario(ROOT / "scenarios" / "modified_straight_native.toml")).data
    for column in python.dtype.names:
        assert np.array_equal(native[column], python[column]), column


def test_torque_mode_equals_the_python_plant(make):
    start = {**RK4, "mode": "torque", "theta0": 0.02, "delta0": 0.01, "phi_r_dot0": 15.0,
             "max_substep": 0.004}
    rows = {}
    for kind in ("native", "python"):
        inst = make(kind).init(start)
        out, applied, h = [], [], 0.01
        for k in range(300):
            theta, theta_dot = inst.get("theta", "theta_dot")
            applied.append(-2.0 * theta - 0.3 * theta_dot + 0.05 * math.sin(k * h))
            inst.set(steer_torque_input=applied[-1], drive_torque=0.4 * math.cos(0.5 * k * h))
            inst.step(k * h, h)
            out.append(inst.get(*OUTPUTS))
        rows[kind] = np.array(out)
    assert np.array_equal(rows["native"], rows["python"])
    torque = rows["python"][:, OUTPUTS.index("steer_torque")]
    assert np.array_equal(torque, applied) and np.ptp(torque) > 0.03  # the input, echoed
    assert np.ptp(rows["python"][:, OUTPUTS.index("phi_r_dot")]) > 0.1  # the drive acts


def test_saturating_servo_with_a_wheel_lag_equals_the_python_plant(make):
    """The rate limit engages and releases within steps (split substeps, crossings), steps of
    varying length, to the fall of the bicycle."""
    start = {**RK4, **NOISY, "actuator_frequency": 20.0, "actuator_damping": 0.7,
             "steer_rate_limit": 0.5, "wheel_speed_time_constant": 0.2, "theta0": 0.01,
             "max_substep": 0.001}
    rows = {}
    for kind in ("native", "python"):
        inst = make(kind).init(start)
        out, t = [], 0.0
        for k in range(300):
            h = (0.0137, 0.002, 0.05)[k % 3]  # variable steps, several substeps
            inst.set(steer_command=0.2 * math.sin(3.0 * t), wheel_speed_command=8.0)
            try:
                inst.step(t, h)
            except FMICallException:
                break
            t += h
            out.append(inst.get(*OUTPUTS))
        rows[kind] = (np.array(out), inst.fmu.getBoolean([inst.vr["fallen"]]))
    assert np.array_equal(rows["native"][0], rows["python"][0])
    assert rows["native"][1] == rows["python"][1] == [True]
    assert np.max(np.abs(rows["python"][0][:, OUTPUTS.index("delta_dot")])) > 0.45


# --- FMU state -----------------------------------------------------------------------------

def test_state_save_restore_continues_bit_identically(make):
    start = {**RK4, **NOISY, "theta0": 0.03}
    a = make("native", "a").init(start)
    closed_loop(a, 30, 0.01)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    first = closed_loop(a, 50, 0.01, t=0.3)
    a.fmu.setFMUstate(state)
    again = closed_loop(a, 50, 0.01, t=0.3)
    a.fmu.freeFMUstate(state)
    assert again == first
    b = make("native", "b")  # instantiated only: the state carries parameters and generator
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    assert b.fmu.getInteger([b.vr["integrator"]]) == [1]  # rk4
    assert closed_loop(b, 50, 0.01, t=0.3) == first
    python = make("python", "p").init(start)  # and the Python plant does the same
    closed_loop(python, 30, 0.01)
    assert closed_loop(python, 50, 0.01, t=0.3) == first


def test_corrupted_or_foreign_state_is_refused(make):
    a = make("native").init(RK4)
    closed_loop(a, 5, 0.01)
    blob = bytearray(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    for what, bad in [("checksum mismatch", blob[:-9] + bytes([blob[-9] ^ 1]) + blob[-8:]),
                      ("checksum mismatch", blob[:40] + bytes([blob[40] ^ 0x80]) + blob[41:]),
                      ("a state of version 3", blob[:8] + bytes([3]) + blob[9:]),
                      ("not a state of this FMU", blob[:-1]),
                      ("not a state of this FMU", bytes(len(blob)))]:
        a.messages.clear()
        with pytest.raises(FMICallException) as info:
            a.fmu.deSerializeFMUstate(bytes(bad))
        assert info.value.status == FMI2_ERROR
        assert any(what in m for m in errors(a)), (what, errors(a))


def test_two_instances_are_independent(make):
    solo = {}
    settings = {"a": {**RK4, **NOISY, "theta0": 0.02},
                "b": {**RK4, "theta0": -0.04, "actuator_frequency": 30.0, "seed": 9}}
    for name, start in settings.items():
        solo[name] = closed_loop(make("native", name).init(start), 40, 0.01)
    a, b = (make("native", n).init(settings[n]) for n in "ab")
    together = {"a": [], "b": []}
    for k in range(40):  # interleaved steps
        for name, inst in (("a", a), ("b", b)):
            together[name] += closed_loop(inst, 1, 0.01, t=k * 0.01)
    assert together == solo


# --- refusals and messages, as the Python plant --------------------------------------------

def _python_message(start: dict) -> str | None:
    """The Python plant's verdict on parameters (its _check_settings, then Plant)."""
    p = {**variables.defaults(), "integrator": "rk4", **start}
    try:
        variables.validate(p)
        Plant(p)
    except (ValueError, TypeError) as exc:
        return str(exc)
    return None


PROBES = (-math.inf, -1.0, -0.0, 0.0, 1e-300, 0.5, 1.0, math.pi / 2, 1.6, math.inf, math.nan)
PHYSICAL = [("m_s", -1.0), ("w", 0.0), ("lambda", 1.6), ("z_h", -0.1), ("z_s", 0.0),
            ("I_s_xz", 0.5), ("I_s_yy", 2.0), ("I_h_yy", 0.001), ("I_h_xz", 0.019),
            ("I_r_yy", 0.07), ("I_f_yy", 0.06), ("g", math.nan), ("c", math.inf),
            ("c", -0.1)]


def _native_message(make, start):
    inst = make("native")
    try:
        inst.init(start)
    except FMICallException as exc:
        assert exc.status == FMI2_ERROR
        (message,) = errors(inst)
        assert message.startswith("invalid parameter: ")
        return message[len("invalid parameter: "):]
    return None


@pytest.mark.parametrize("name", SETTINGS)
def test_range_checks_equal_the_python_plants(make, name):
    for value in PROBES:
        start = {**RK4, name: value}
        assert _native_message(make, start) == _python_message(start), (name, value)


# an Enumeration value that is no item's: mode and integrator have the values 1 and 2
@pytest.mark.parametrize("name, value", PHYSICAL + [("mode", 3), ("integrator", 0),
                                                    ("seed", -1), ("seed", 2**31 - 1)])
def test_physical_and_other_checks_equal_the_python_plants(make, name, value):
    start = {**RK4, name: value}
    expected = _python_message(start)
    assert _native_message(make, start) == expected
    if (name, value) not in (("c", -0.1), ("seed", 2**31 - 1)):
        assert expected and "out of range" in expected


def test_dop853_is_refused_naming_rk4(make):
    inst = make("native")
    inst.set(integrator="dop853")
    with pytest.raises(FMICallException):
        inst.init()
    (message,) = errors(inst)
    assert "integrator = 'dop853' is not available" in message and "'rk4'" in message
    inst.set(integrator="rk4")  # the instance stays in initialization mode
    inst.fmu.exitInitializationMode()
    inst.step(0.0, 0.01)


def _step_refusal(inst, t, h, status=FMI2_DISCARD):
    inst.messages.clear()
    with pytest.raises(FMICallException) as info:
        inst.step(t, h)
    assert info.value.status == status
    return errors(inst)


@pytest.mark.parametrize("kind", ["native", "python"])
def test_step_refusals_leave_the_state_unchanged(make, kind):
    inst = make(kind)
    _step_refusal(inst, 0.0, 0.01, FMI2_ERROR)  # before initialization: out of the life cycle
    inst.init({**RK4, "theta0": 0.01})
    closed_loop(inst, 3, 0.01)
    before = inst.get(*OUTPUTS)
    for h in (0.0, -0.01, math.nan, math.inf):
        _step_refusal(inst, 0.03, h)
    inst.set(steer_command=math.nan)
    _step_refusal(inst, 0.03, 0.01)
    assert inst.get(*OUTPUTS) == before
    inst.set(steer_command=0.0)
    inst.step(0.03, 0.01)  # still usable
    assert inst.get("theta") != before[:1]


def test_refusal_messages_equal_the_python_plants(make):
    found = {}
    for kind in ("native", "python"):
        inst = make(kind)
        messages = _step_refusal(inst, 0.0, 0.01, FMI2_ERROR)
        inst.init({**RK4, "theta0": 0.01})
        for h in (0.0, -0.01, math.nan, math.inf):
            messages += _step_refusal(inst, 0.0, h)
        for name, bad in (("steer_command", math.nan), ("drive_torque", -math.inf)):
            inst.set(**{name: bad})
            messages += _step_refusal(inst, 0.0, 0.01)
            inst.set(**{name: 0.0})
        found[kind] = messages
    assert found["native"] == found["python"]
    assert len(found["native"]) == 7


def test_fall_and_integration_failure_as_the_python_plant(make):
    outcomes = {}
    for kind in ("native", "python"):
        fall = make(kind, "fall").init({**RK4, "theta0": 0.05}, {"wheel_speed_command": 5.0})
        k, h = 0, 0.02
        with pytest.raises(FMICallException) as info:
            while k < 500:
                fall.step(k * h, h)
                k += 1
        assert info.value.status == FMI2_DISCARD
        assert fall.fmu.getBoolean([fall.vr["fallen"]]) == [True]
        fell = errors(fall)
        after = _step_refusal(fall, k * h, h)  # the time stays at the refused step's start
        # no pitch at the initial state: the step is refused, the state kept
        stuck = make(kind, "stuck").init({**RK4, "theta0": 1.55, "delta0": 0.2,
                                          "fall_angle": math.pi / 2})
        before = stuck.get(*STATE)
        failed = _step_refusal(stuck, 0.0, 0.01)
        assert stuck.get(*STATE) == before
        outcomes[kind] = (k, fall.get(*STATE), fell, after, failed)
    assert outcomes["native"] == outcomes["python"]
    k, _, fell, after, failed = outcomes["native"]
    assert 0 < k < 500 and "the bicycle fell" in fell[-1] and "has fallen" in after[0]
    assert "integration failed (no pitch found at theta = 1.55" in failed[0]


def test_simulate_fmu_stops_at_a_fall(native_fmu, make):
    """After the fall, fmi2GetBooleanStatus(fmi2Terminated) is true: FMPy ends the run there."""
    from fmpy.fmi2 import fmi2Terminated

    start = {**RK4, "theta0": 0.05, "wheel_speed_command": 5.0}
    result = simulate_fmu(str(native_fmu), start_values=fmi_start_values(native_fmu, start),
                          stop_time=10.0,
                          output_interval=0.02, output=["theta", "fallen"])
    assert result["fallen"][-1] and not result["fallen"][0]
    # FMPy records the last successful time again: the state of the refused step's start
    assert result["time"][-1] == result["time"][-2] < 10.0
    assert result["theta"][-1] == result["theta"][-2] and 0.5 < abs(result["theta"][-1]) <= 1.0
    inst = make("native").init(start)
    assert inst.fmu.getBooleanStatus(fmi2Terminated) is False


def test_fixed_parameters_and_outputs_cannot_be_set(make):
    found = {}
    for kind in ("native", "python"):
        inst = make(kind).init({**RK4, "theta0": 0.01})
        inst.messages.clear()
        for name, value in (("max_substep", 5.0), ("theta", 1.0), ("seed", 3),
                            ("integrator", "dop853")):
            with pytest.raises(FMICallException) as info:
                inst.set(**{name: value})
            assert info.value.status == FMI2_ERROR
        found[kind] = (errors(inst), inst.get("max_substep", "theta"),
                       inst.fmu.getInteger([inst.vr["seed"]]),
                       inst.fmu.getInteger([inst.vr["integrator"]]))
    assert found["native"] == found["python"]
    assert "max_substep is fixed" in found["native"][0][0]


def test_messages_only_while_logging_is_on(make):
    inst = make("native").init(RK4)
    inst.fmu.setDebugLogging(False, [])
    with pytest.raises(FMICallException):
        inst.step(0.0, -1.0)
    assert inst.messages == []
    inst.fmu.setDebugLogging(True, [])
    with pytest.raises(FMICallException):
        inst.step(0.0, -1.0)
    assert [status for status, _ in inst.messages] == [FMI2_DISCARD]


def test_life_cycle_phases(make):
    inst = make("native").init({**RK4, "theta0": 0.05})  # not the start value (0.02)
    first = closed_loop(inst, 5, 0.01)
    with pytest.raises(FMICallException) as info:
        inst.fmu.setupExperiment(startTime=1.0)  # not after initialization
    assert info.value.status == FMI2_ERROR
    inst.fmu.terminate()
    with pytest.raises(FMICallException):
        inst.step(0.05, 0.01)
    assert "not allowed when the instance is terminated" in errors(inst)[-1]
    inst.fmu.reset()  # back to the defaults: initialize again
    assert inst.get("theta", "actuator_frequency") == [0.02, 50.0]
    inst.init({**RK4, "theta0": 0.05})
    assert closed_loop(inst, 5, 0.01) == first


# --- compiled from its sources ---------------------------------------------------------------

def _kernel_clones(library: Path) -> set[str]:
    """The names of the AVX2 clones of the generated kernels in a shared library (nm), as gcc
    names them (``servo_field.avx2``; clang's ``servo_field.avx2.0`` without its number)."""
    nm = require_tool("nm", "apt-get install binutils")
    symbols = subprocess.run([nm, str(library)], capture_output=True, text=True, check=True)
    names = {re.sub(r"\.\d+$", "", line.split()[-1]) for line in symbols.stdout.splitlines()}
    return {name for name in names if name.endswith(".avx2")}


@pytest.mark.compiler
def test_compiles_from_its_source_files(native_fmu, tmp_path):
    """A user's build: the <SourceFiles> list compiled with plain gcc, with FMPy (cmake), and
    with one version of the kernels (-DWHIPPLE_KERNEL=, no AVX2 clones): the same bits as the
    shipped linux64 binary (zig's)."""
    from fmpy.build import build_platform_binary

    start = {**RK4, **NOISY, "theta0": 0.05, "steer_command": 0.05, "wheel_speed_command": 15.0}
    run = {"start_values": fmi_start_values(native_fmu, start), "stop_time": 2.0,
           "output_interval": 0.01,
           "output": ["theta", "delta", "theta_measured", "steer_torque"]}
    shipped = simulate_fmu(str(native_fmu), **run)
    unzipped = Path(extract(str(native_fmu), unzipdir=str(tmp_path / "shipped")))
    if platform.machine() == "x86_64":  # the clones the loader picks from (plant_model.c)
        clones = _kernel_clones(unzipped / "binaries" / "linux64" / "BicyclePlantNative.so")
        assert {"servo_field.avx2", "torque_field.avx2", "servo_torque.avx2"} <= clones
    for how in ("gcc", "fmpy", "one version"):
        unzip = Path(extract(str(native_fmu), unzipdir=str(tmp_path / how)))
        library = unzip / "binaries" / "linux64" / "BicyclePlantNative.so"
        library.unlink()
        if how == "gcc":
            gcc_shared_object(unzip / "sources", library, SOURCE_FILES)
        elif how == "one version":
            gcc_shared_object(unzip / "sources", library, SOURCE_FILES, "-DWHIPPLE_KERNEL=")
            assert not _kernel_clones(library)
        else:
            require_tool("cmake", "pip install cmake: FMPy's build needs it")
            build_platform_binary(unzip)
        assert library.is_file()
        result = simulate_fmu(str(unzip), **run)
        for name in run["output"]:
            assert np.array_equal(result[name], shipped[name]), (how, name)
    assert np.ptp(shipped["theta"]) > 1e-3


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
@pytest.mark.compiler
def test_sources_compile_without_warnings(native_fmu, tmp_path, compiler):
    """Both native FMUs' sources with -Wall -Wextra -pedantic (C99)."""
    cc = require_tool(compiler, f"apt-get install {compiler}")
    from fmu_controller.build_native import SPEC as CONTROLLER
    plant = Path(extract(str(native_fmu), unzipdir=str(tmp_path / "plant"))) / "sources"
    controller = CONTROLLER.c_files
    builds = {"plant": (plant, SOURCE_FILES),
              "controller": (tmp_path, [str(controller[f]) for f in CONTROLLER.compiled])}
    for name, (folder, files) in builds.items():
        proc = subprocess.run(
            [cc, "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-pedantic",
             "-shared", "-fPIC", "-I", str(fmi2_headers()), "-I", str(FMI_LAYER), "-o",
             str(tmp_path / f"{name}.so"), *files, "-lm"], cwd=folder, capture_output=True,
            text=True, check=False)
        assert proc.returncode == 0 and proc.stderr == "", (name, proc.stderr[-3000:])
