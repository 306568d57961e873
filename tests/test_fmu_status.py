"""FMI status semantics of every FMU (the two Python slaves and the two native FMUs), against
hostile calls.

* Status codes: fmi2Error for a call that is refused and leaves the instance usable (a fixed
  parameter or an output set, an unknown value reference, invalid parameters at
  fmi2ExitInitializationMode), the same in every FMU; the instance works on afterwards.
* Call order: the FMI 2.0 life cycle is checked (fmi2Error with a message): doStep before
  initialization, from another time than the instance's (backwards, a jump) and after
  fmi2Terminate; fmi2ExitInitializationMode without fmi2EnterInitializationMode; a second
  fmi2EnterInitializationMode or fmi2SetupExperiment after it.
* The fall: the step in which the bicycle would fall is refused (fmi2Discard): the outputs,
  the state and fmi2LastSuccessfulTime stay those of the step's start, bit for bit the same
  in both plants; fmusim records no second row with another lean at that time.
* Initialization: outputs are ``initial = calculated`` (no start value) and listed in
  ModelStructure/InitialUnknowns with their dependencies; in initialization mode they are the
  values of the state the FMU starts from.
* The native FMUs' serialized states carry a version, a size and a checksum.
"""

from __future__ import annotations

import itertools
import math
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime
from fmpy.validation import validate_fmu
from hosts import read_csv, run_fmusim

from cosim.project import CONTROLLER, NATIVE_CONTROLLER, NATIVE_PLANT, PLANT, project_fmu
from fmu_controller.variables import TABLE as CONTROLLER_TABLE
from fmu_plant.fmu.variables import TABLE as PLANT_TABLE
from fmu_plant.fmu.variables import defaults
from fmukit.table import initial_dependencies

pytestmark = [pytest.mark.usefixtures("project_fmu_cache"), pytest.mark.slow]

FMI2_DISCARD, FMI2_ERROR = 2, 3
PLANTS, CONTROLLERS = (PLANT, NATIVE_PLANT), (CONTROLLER, NATIVE_CONTROLLER)
ALL = PLANTS + CONTROLLERS
#: the parameters each FMU is initialized with (the native plant compiles rk4 only)
PARAMETERS = {PLANT: {"integrator": "rk4", "theta0": 0.02},
              NATIVE_PLANT: {"integrator": "rk4", "theta0": 0.02},
              CONTROLLER: {"law": "modified"}, NATIVE_CONTROLLER: {"law": "modified"}}
#: per FMU: a fixed parameter, an output, a Real output to watch, an invalid parameter value
FIXED = {PLANT: "max_substep", NATIVE_PLANT: "max_substep",
         CONTROLLER: "c0", NATIVE_CONTROLLER: "c0"}
OUTPUT = {PLANT: "theta", NATIVE_PLANT: "theta", CONTROLLER: "intercept",
          NATIVE_CONTROLLER: "intercept"}
INVALID = {PLANT: ("actuator_frequency", -1.0), NATIVE_PLANT: ("actuator_frequency", -1.0),
           CONTROLLER: ("omega0", -1.0), NATIVE_CONTROLLER: ("omega0", -1.0)}
H = 0.01


@pytest.fixture
def make(fmu_instance):
    """make(name) -> a FmuInstance of the project FMU ``name`` (tests/fmu_instance.py)."""
    return lambda name, instance="instance": fmu_instance(project_fmu(name), name=instance)


def _refused(call, status=FMI2_ERROR):
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == status
    return info.value


def _texts(inst) -> list[str]:
    return [text for _, text in inst.messages]


def _outputs(inst) -> list[float]:
    names = [v.name for v in inst.md.modelVariables
             if v.causality == "output" and v.type == "Real"]
    return inst.get(*names)


def _init(make, name, instance="instance"):
    inst = make(name, instance).init(PARAMETERS[name])
    inst.step(0.0, H)
    return inst


# --- status codes --------------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL)
def test_refused_writes_are_errors_and_keep_the_values(make, name):
    inst = _init(make, name)
    fixed, output = FIXED[name], OUTPUT[name]
    before = inst.get(fixed, output)
    _refused(lambda: inst.set(**{fixed: 7.0}))
    _refused(lambda: inst.set(**{output: 1.0}))
    assert inst.get(fixed, output) == before
    texts = " ".join(_texts(inst))
    assert f"Parameter {fixed} is fixed" in texts and f"Output {output} cannot be set" in texts
    inst.step(H, H)  # still usable


@pytest.mark.parametrize("name", ALL)
def test_unknown_value_references_are_errors(make, name):
    inst = _init(make, name)
    fmu, unknown = inst.fmu, max(inst.vr.values()) + 100
    _refused(lambda: fmu.getReal([unknown]))
    _refused(lambda: fmu.setReal([unknown], [1.0]))
    _refused(lambda: fmu.getInteger([inst.vr[OUTPUT[name]]]))  # a Real, not an Integer
    _refused(lambda: fmu.getBoolean([unknown]))
    assert f"fmi2GetReal: no Real variable has value reference {unknown}" in " ".join(
        _texts(inst))
    inst.step(H, H)
    assert all(math.isfinite(v) for v in _outputs(inst))


@pytest.mark.parametrize("name", ALL)
def test_invalid_parameters_are_an_error_and_initialization_can_go_on(make, name):
    inst = make(name)
    parameter, bad = INVALID[name]
    error = _refused(lambda: inst.init({**PARAMETERS[name], parameter: bad}))
    assert "ExitInitializationMode" in str(error)
    assert any(f"{parameter} = {bad!r}" in t for t in _texts(inst))
    inst.set(**{parameter: 5.0})  # still in initialization mode
    inst.fmu.exitInitializationMode()
    inst.step(0.0, H)
    assert all(math.isfinite(v) for v in _outputs(inst))


# --- call order ------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL)
def test_calls_out_of_the_life_cycle_are_refused(make, name):
    inst = make(name)
    fmu = inst.fmu
    fmu.setupExperiment(startTime=0.0)
    _refused(lambda: fmu.exitInitializationMode())  # initialization mode not entered
    _refused(lambda: inst.step(0.0, H))  # not initialized
    fmu.enterInitializationMode()
    _refused(lambda: fmu.enterInitializationMode())
    inst.set(**PARAMETERS[name])
    fmu.exitInitializationMode()
    _refused(lambda: fmu.exitInitializationMode())
    _refused(lambda: fmu.setupExperiment(startTime=1.0))
    inst.step(0.0, H)
    fmu.terminate()
    _refused(lambda: inst.step(H, H))
    texts = _texts(inst)
    for phase in ("instantiated", "initialization mode", "step mode", "terminated"):
        assert any(f"not allowed when the instance is {phase}" in t for t in texts), phase


@pytest.mark.parametrize("name", ALL)
def test_steps_from_another_time_are_refused(make, name):
    """0.0 -> 0.01, then from 0.0 again (backwards) and from 5.0 (a jump): fmi2Error, the
    state unchanged; then on from 0.01."""
    inst = _init(make, name)
    state = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    for t in (0.0, 5.0, 0.01 + 1e-6):
        _refused(lambda t=t: inst.step(t, H))
        assert inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()) == state, t
    assert any("is not the time of the instance, 0.01" in t for t in _texts(inst))
    inst.step(0.01, H)
    for _ in range(8):  # the sum of the steps ...
        inst.step(inst.fmu.getRealStatus(fmi2LastSuccessfulTime), H)
    inst.step(10 * H, H)  # ... is the master's k h to rounding: accepted


def test_refusals_are_the_same_in_both_controllers(make):
    """The same status for the same invalid parameter (pythonfmu's library: fmi2Fatal from
    the Python controller, fmi2Error from the native one) and the same life-cycle message."""
    found = {}
    for name in CONTROLLERS:
        inst = make(name)
        _refused(lambda inst=inst: inst.init({"omega0": -1.0}))
        inst.messages.clear()
        _refused(lambda inst=inst: inst.step(0.0, H))
        found[name] = [t.split(": ", 1)[1] for t in _texts(inst)]
    assert found[CONTROLLER] == found[NATIVE_CONTROLLER] == [
        "fmi2DoStep not allowed when the instance is initialization mode"]


# --- the fall ------------------------------------------------------------------------------

FALLING = {"integrator": "rk4", "theta0": 0.05, "seed": 3, "noise_std": 0.001}


def _fall(make, name):
    inst = make(name).init(FALLING, {"wheel_speed_command": 5.0})
    k = 0
    while True:
        before = _outputs(inst)
        try:
            inst.step(k * 0.02, 0.02)
        except FMICallException as exc:
            assert exc.status == FMI2_DISCARD
            break
        k += 1
        assert k < 500
    return inst, k, before


def test_a_fall_leaves_the_state_of_the_reported_time_in_both_plants(make):
    found = {}
    for name in PLANTS:
        inst, k, outputs = _fall(make, name)
        assert inst.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(k * 0.02,
                                                                              abs=1e-12)
        assert _outputs(inst) == outputs  # every output that of the refused step's start
        assert inst.fmu.getBoolean([inst.vr["fallen"]]) == [True]
        assert abs(outputs[0]) < 1.0 < abs(float(
            next(t for t in _texts(inst) if "fell" in t).split("|theta| = ")[1].split()[0]))
        found[name] = (k, outputs, [t.split(": ", 1)[1] for t in _texts(inst)])
    assert found[PLANT] == found[NATIVE_PLANT]  # bit for bit, the same messages


@pytest.mark.parametrize("name", PLANTS)
@pytest.mark.native_host
def test_fmusim_records_no_second_lean_at_the_fall(fmusim, tmp_path, name):
    out = tmp_path / "fall.csv"
    proc = run_fmusim(fmusim, project_fmu(name), out, stop=10.0, interval=0.02,
                      start={**FALLING, "wheel_speed_command": 5.0}, python=name == PLANT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    header, *rows = read_csv(out)
    state = [header.index(n) for n in ("theta", "delta", "theta_dot", "x", "theta_measured")]
    times = [float(r[0]) for r in rows]
    assert times[-1] == times[-2] < 10.0  # the reported time, recorded once more
    assert [rows[-1][i] for i in state] == [rows[-2][i] for i in state]
    assert rows[-1][header.index("fallen")] == "1" and rows[-2][header.index("fallen")] == "0"
    assert all(b > a for a, b in itertools.pairwise(times[:-1]))


# --- initialization ------------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL)
def test_outputs_are_calculated_initial_unknowns(name):
    fmu = project_fmu(name)
    assert validate_fmu(str(fmu)) == []
    md = fmpy.read_model_description(str(fmu))
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert all(v.initial == "calculated" and v.start is None for v in outputs)
    variables = PLANT_TABLE if name in PLANTS else CONTROLLER_TABLE
    table = initial_dependencies(variables)
    position = {v.name: i for i, v in enumerate(variables)}
    unknowns = {u.variable.name: u.dependencies for u in md.initialUnknowns}
    assert list(unknowns) == [v.name for v in outputs]
    for output, deps in table.items():  # listed in ascending index order (FMI 2.0)
        got = unknowns[output]
        assert (got is None if deps is None else
                [d.name for d in got] == sorted(deps, key=position.__getitem__)), output
    with zipfile.ZipFile(fmu) as zf:
        xml = zf.read("modelDescription.xml").decode()
    assert xml.index("<Outputs>") < xml.index("<InitialUnknowns>")


@pytest.mark.parametrize("start", [
    {"theta0": 0.05, "gyro_drift": 0.03, "delta0": 0.1},
    {"theta0": -0.02, "noise_std": 0.002, "steer_noise_std": 0.001, "bias_walk_std": 0.001,
     "seed": 11},
    {"theta0": 0.01, "wheel_speed_time_constant": 0.2, "phi_r_dot0": 12.0},
    {"theta0": 0.01, "mode": "torque", "phi_r_dot0": 13.0},
])
def test_plant_outputs_in_initialization_mode_are_the_starting_state(make, start):
    found = {}
    for name in PLANTS:
        inst = make(name)
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.set(integrator="rk4", **start, wheel_speed_command=7.0, steer_command=0.1,
                 steer_torque_input=0.2)
        during = _outputs(inst)
        inst.fmu.exitInitializationMode()
        assert _outputs(inst) == during, name
        found[name] = during
    assert found[PLANT] == found[NATIVE_PLANT]
    values = dict(zip([v.name for v in PLANT_TABLE if v.causality == "output"], found[PLANT]))
    assert values["theta"] == start["theta0"]
    if "noise_std" not in start:
        assert values["theta_measured"] == start["theta0"] + start.get("gyro_drift", defaults()["gyro_drift"])
    ideal = start.get("mode", "servo") == "servo" and "wheel_speed_time_constant" not in start
    assert values["phi_r_dot"] == (7.0 if ideal else start["phi_r_dot0"])
    assert math.isfinite(values["steer_torque"]) and values["steer_torque"] != 0.0


def test_plant_outputs_with_invalid_parameters_in_initialization_mode(make):
    found = {}
    for name in PLANTS:
        inst = make(name)
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.set(theta0=0.04, m_s=-1.0)
        found[name] = dict(zip(("theta", "theta_measured", "steer_torque"),
                               inst.get("theta", "theta_measured", "steer_torque")))
    for values in found.values():
        assert values["theta"] == 0.04
        assert math.isnan(values["theta_measured"]) and math.isnan(values["steer_torque"])


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_outputs_in_initialization_mode_are_those_after_it(make, name):
    inst = make(name)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set(law="modified", c1=-4.0, c0=-0.1, omega0=7.0, theta_measured=0.05)
    during = _outputs(inst)
    inst.fmu.exitInitializationMode()
    assert _outputs(inst) == during == [-4.0 * 0.05 - 0.1, 7.0, -0.1]


# --- serialized states of the native FMUs ----------------------------------------------------

@pytest.mark.parametrize("name", [NATIVE_PLANT, NATIVE_CONTROLLER])
def test_native_state_with_one_flipped_byte_is_refused(make, name):
    inst = _init(make, name)
    blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    fresh = make(name, "fresh")
    rng = np.random.default_rng(5)
    for position in [8, 12, 16, *rng.integers(24, len(blob), 20)]:  # version, size, sum, data
        for bit in (0, 7):
            flipped = bytearray(blob)
            flipped[position] ^= 1 << bit
            _refused(lambda b=bytes(flipped): fresh.fmu.deSerializeFMUstate(b))
    state = fresh.fmu.deSerializeFMUstate(blob)
    fresh.fmu.setFMUstate(state)
    fresh.fmu.freeFMUstate(state)
    assert _outputs(fresh) == _outputs(inst)
    texts = " ".join(_texts(fresh))
    assert "checksum mismatch" in texts and "a state of version" in texts
