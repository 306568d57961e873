"""Tunable parameters of the four FMUs: set between steps, used from then on.

* The variability of every parameter in modelDescription.xml: the servo, the sensor's drift
  and noise and ``fall_angle`` of the plants, the gains and adaptation of the controllers are
  ``tunable``; the rest ``fixed``.
* A tunable value set after initialization takes effect at once in the outputs computed from
  it and in the next fmi2DoStep; the Python and the native twin give the same doubles with
  changes mid-run (the same runs as before up to the change).
* A tunable value out of its range is refused with fmi2Error and the message of the
  initialization's check, the value kept; the instance steps on.
* FMU states carry the tuned values (get/set and serialized into a fresh instance).
"""

from __future__ import annotations

import pytest
from fmpy.fmi1 import FMICallException

from cosim.project import CONTROLLER, NATIVE_CONTROLLER, NATIVE_PLANT, PLANT, project_fmu
from fmu_controller.laws import ControlLaw, advance_intercept, clipped_steer
from fmu_plant.fmu.variables import TUNABLE

pytestmark = [pytest.mark.usefixtures("project_fmu_cache"), pytest.mark.slow]

FMI2_DISCARD, FMI2_ERROR = 2, 3
H = 0.01
PLANT_TUNABLE = {"actuator_frequency", "actuator_damping", "steer_rate_limit", "steer_travel",
                 "gyro_drift", "noise_std", "bias_walk_std", "steer_noise_std", "fall_angle"}
CONTROLLER_TUNABLE = {"c1", "omega0", "eps", "delta1", "delta_star", "steer_limit"}
PLANT_START = {"integrator": "rk4", "theta0": 0.02, "max_substep": 0.0025, "seed": 7}
MODIFIED = {"law": "modified", "c1": -4.0, "c0": -0.1, "omega0": 7.0, "eps": 0.01,
            "delta1": 0.05}
#: what a fault-injection run changes mid-run, at step TUNE_AT
PLANT_CHANGES = {"gyro_drift": -0.02, "noise_std": 0.002, "bias_walk_std": 0.001,
                 "steer_noise_std": 0.001, "steer_rate_limit": 0.5, "steer_travel": 0.3,
                 "actuator_frequency": 30.0, "actuator_damping": 0.7, "fall_angle": 0.9}
CONTROLLER_CHANGES = {"c1": -3.0, "eps": 0.05, "omega0": 6.0, "delta1": 0.04,
                      "delta_star": 0.01, "steer_limit": 0.2}
TUNE_AT = 30


@pytest.fixture
def make(fmu_instance):
    return lambda name: fmu_instance(project_fmu(name))


def _plant_run(inst, changes, n=80):
    """Rows (theta_measured, theta, delta, delta_measured, steer_torque) of a closed loop with
    steer_command = -theta_measured, ``changes`` set before the point TUNE_AT is read."""
    rows = []
    for k in range(n):
        if k == TUNE_AT and changes:
            inst.set(**changes)
        rows.append(inst.get("theta_measured", "theta", "delta", "delta_measured",
                             "steer_torque"))
        inst.set(steer_command=-rows[-1][0])
        inst.step(k * H, H)
    return rows


def _controller_run(inst, changes, n=60):
    """Rows (steer_command, intercept, wheel_speed_command) with theta_measured = 0.004 k."""
    rows = []
    for k in range(n):
        if k == TUNE_AT and changes:
            inst.set(**changes)
        inst.set(theta_measured=0.004 * k)
        rows.append(inst.get("steer_command", "intercept", "wheel_speed_command"))
        inst.step(k * H, H)
    return rows


@pytest.mark.parametrize("name, tunable", [(PLANT, PLANT_TUNABLE), (NATIVE_PLANT, PLANT_TUNABLE),
                                           (CONTROLLER, CONTROLLER_TUNABLE),
                                           (NATIVE_CONTROLLER, CONTROLLER_TUNABLE)])
def test_variability_of_the_parameters(make, name, tunable):
    md = make(name).md
    found = {v.name: v.variability for v in md.modelVariables if v.causality == "parameter"}
    assert {n for n, v in found.items() if v == "tunable"} == tunable
    assert {v for n, v in found.items() if n not in tunable} == {"fixed"}
    if name == PLANT:
        assert set(TUNABLE) == tunable


@pytest.mark.parametrize("kind", ["plants", "controllers"])
def test_twins_are_equal_with_changes_mid_run(make, kind):
    if kind == "plants":
        def run(name, changes):
            inst = make(name).init(PLANT_START, {"wheel_speed_command": 7.0})
            return _plant_run(inst, changes)
        twins, changes = (PLANT, NATIVE_PLANT), PLANT_CHANGES
    else:
        def run(name, changes):
            return _controller_run(make(name).init(MODIFIED), changes)
        twins, changes = (CONTROLLER, NATIVE_CONTROLLER), CONTROLLER_CHANGES
    tuned = {n: run(n, changes) for n in twins}
    plain = {n: run(n, {}) for n in twins}
    (a, b), (c, d) = tuned.values(), plain.values()
    assert a == b and c == d  # bit for bit between the twins
    assert a[:TUNE_AT] == c[:TUNE_AT] and a[TUNE_AT] != c[TUNE_AT]


@pytest.mark.parametrize("name", [PLANT, NATIVE_PLANT])
def test_a_new_drift_is_in_the_next_reading_and_the_new_servo_in_the_next_step(make, name):
    inst = make(name).init(PLANT_START, {"wheel_speed_command": 7.0})
    inst.step(0.0, H)
    theta, = inst.get("theta")
    inst.set(gyro_drift=-0.02)
    assert inst.get("theta_measured", "gyro_drift") == [theta + -0.02, -0.02]
    inst.set(steer_rate_limit=0.1, steer_command=0.5)  # the servo may move 0.1 rad/s
    delta0, = inst.get("delta")
    inst.step(H, H)
    delta1, = inst.get("delta")
    assert 0.0 < delta1 - delta0 <= 0.1 * H * (1 + 1e-12)


@pytest.mark.parametrize("name", [PLANT, NATIVE_PLANT])
def test_a_fall_angle_below_the_lean_is_a_fall_in_the_next_step(make, name):
    inst = make(name).init(PLANT_START, {"wheel_speed_command": 7.0})
    inst.step(0.0, H)
    theta, = inst.get("theta")
    inst.set(fall_angle=abs(theta) / 2)
    with pytest.raises(FMICallException) as info:
        inst.step(H, H)
    assert info.value.status == FMI2_DISCARD
    assert inst.fmu.getBoolean([inst.vr["fallen"]]) == [True]
    assert inst.get("theta") == [theta]


@pytest.mark.parametrize("name", [CONTROLLER, NATIVE_CONTROLLER])
def test_new_gains_are_in_the_next_command_and_the_next_step(make, name):
    inst = make(name).init(MODIFIED, {"theta_measured": 0.01})
    inst.step(0.0, H)
    c0_tilde, = inst.get("intercept")
    inst.set(c1=-2.0, steer_limit=0.5, omega0=5.0)
    assert inst.get("steer_command", "intercept", "wheel_speed_command") == [
        clipped_steer(-2.0, 0.01, c0_tilde, 0.5), c0_tilde, 5.0]
    inst.set(eps=0.2, delta1=1.0)  # the linear branch: c0~ += e0 expm1(eps h / delta1)
    inst.step(H, H)
    law = ControlLaw(**{**MODIFIED, "c1": -2.0, "steer_limit": 0.5, "omega0": 5.0,
                        "eps": 0.2, "delta1": 1.0})
    assert inst.get("intercept") == [advance_intercept(law, c0_tilde, 0.01, H)]


OUT_OF_RANGE = {
    PLANT: ("noise_std", -1.0, "noise_std = -1.0 rad is out of range: must be finite and >= 0"),
    NATIVE_PLANT: ("fall_angle", 2.0,
                   "fall_angle = 2.0 rad is out of range: must be 0 < fall_angle <= pi/2"),
    CONTROLLER: ("omega0", 0.0, "omega0 = 0.0 is out of range; allowed: finite and > 0"),
    NATIVE_CONTROLLER: ("eps", 0.0,
                        "eps = 0.0 is out of range; allowed: finite and > 0 for law 'modified'"),
}


@pytest.mark.parametrize("name", [PLANT, NATIVE_PLANT, CONTROLLER, NATIVE_CONTROLLER])
def test_a_tuned_value_out_of_range_is_refused_and_the_value_kept(make, name):
    start = PLANT_START if name in (PLANT, NATIVE_PLANT) else MODIFIED
    inst = make(name).init(start)
    inst.step(0.0, H)
    variable, bad, message = OUT_OF_RANGE[name]
    kept = inst.get(variable)
    state = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    with pytest.raises(FMICallException) as info:
        inst.set(**{variable: bad})
    assert info.value.status == FMI2_ERROR
    text = inst.messages[-1][1]
    assert text.startswith(f"{name}: invalid parameter: {message}")
    assert text.endswith(f"(value kept: {kept[0]!r})")
    assert inst.get(variable) == kept
    assert inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()) == state
    inst.step(H, H)


@pytest.mark.parametrize("name", [PLANT, NATIVE_PLANT, CONTROLLER, NATIVE_CONTROLLER])
def test_fmu_states_carry_the_tuned_values(make, name):
    plant = name in (PLANT, NATIVE_PLANT)
    start, changes = (PLANT_START, PLANT_CHANGES) if plant else (MODIFIED, CONTROLLER_CHANGES)
    watched = ("theta_measured", "delta") if plant else ("steer_command", "intercept")
    inst = make(name).init(start, {"wheel_speed_command": 7.0} if plant else
                           {"theta_measured": 0.01})
    inst.step(0.0, H)
    untuned = inst.fmu.getFMUstate()
    inst.set(**changes)
    tuned = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    inst.step(H, H)
    after = inst.get(*watched, *changes)
    inst.fmu.setFMUstate(untuned)  # the values before the change are back
    declared = {v.name: float(v.start) for v in inst.md.modelVariables if v.name in changes}
    assert inst.get(*changes) == [start.get(n, declared[n]) for n in changes]
    fresh = make(name).init(start)
    fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(tuned))
    fresh.step(H, H)
    assert fresh.get(*watched, *changes) == after
