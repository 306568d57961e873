"""Tests of the real BicyclePlant FMU, built once per module and run with FMPy.

FMPy's ``simulate_fmu`` sets the inputs at each step start and records the outputs after the
step (see tests/test_controller_fmu.py); the plant's outputs do not depend directly on its
inputs, so a row at t_{n+1} is the state after integrating step n.
"""

from __future__ import annotations

import math
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime
from fmpy.validation import validate_fmu
from fmu_instance import fmi_start_values
from scipy.integrate import solve_ivp

from fmu_controller.build import build_controller_fmu
from fmu_plant.analysis.systems import FullSystem, LinearLawSystem
from fmu_plant.fmu.build import build_plant_fmu
from fmu_plant.fmu.plant import Inputs, Plant, substeps
from fmu_plant.fmu.variables import defaults
from fmu_plant.model.whipple import Bicycle


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("plant_fmu")
    build_plant_fmu(d)
    build_controller_fmu(d)
    return d


@pytest.fixture(scope="module")
def fmu_path(fmu_dir):
    return fmu_dir / "BicyclePlant.fmu"


def test_validate_and_interface(fmu_path):
    assert validate_fmu(str(fmu_path)) == []
    md = read_model_description(str(fmu_path))
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    names = {v.name for v in md.modelVariables}
    assert {"lambda", "w", "I_h_xz", "g", "mode", "seed", "fall_angle"} <= names
    for v in md.modelVariables:
        assert v.description, v.name
        if v.causality == "output":  # computed from the parameters and inputs
            assert v.initial == "calculated" and v.start is None, v.name
    assert [u.variable for u in md.initialUnknowns] == [u.variable for u in md.outputs]
    with zipfile.ZipFile(fmu_path) as zf:
        assert zf.read("resources/requirements.txt").decode().split() == ["numpy", "scipy"]
        assert "resources/bikefmu_plant_model/model/whipple.py" in zf.namelist()


def test_reproducible_build(fmu_path, tmp_path):
    again = build_plant_fmu(tmp_path)
    with zipfile.ZipFile(fmu_path) as a, zipfile.ZipFile(again) as b:
        assert a.read("modelDescription.xml") == b.read("modelDescription.xml")


def _stepwise(rhs, z0, dt, n):
    """Integrate as the FMU does: one solve_ivp per communication step."""
    out, z = [list(z0)], list(z0)
    for k in range(n):
        sol = solve_ivp(rhs, (k * dt, (k + 1) * dt), z, method="DOP853", rtol=1e-9, atol=1e-11)
        z = sol.y[:, -1].tolist()
        out.append(z)
    return np.array(out)


def test_torque_mode_with_torques_matches_the_full_system(fmu_path, fmu_instance):
    """Non-zero, different steer and drive torques (a swap of the two inputs, or a sign
    error, moves the state by far more than the tolerance): the FMU against FullSystem with
    the same held torques, integrated by solve_ivp per step."""
    dt, n = 0.01, 100
    z0 = [0.02, 0.01, 0.0, 0.0, 15.0]
    inst = fmu_instance(fmu_path).init({"mode": "torque", "theta0": 0.02, "delta0": 0.01,
                                        "phi_r_dot0": 15.0, "integrator": "dop853"})
    system = FullSystem(Bicycle())
    names = ("theta", "delta", "theta_dot", "delta_dot", "phi_r_dot")
    z, worst, swapped = list(z0), 0.0, list(z0)
    for k in range(n):
        steer, drive = 0.3 * math.sin(2.0 * k * dt), 1.5
        inst.set(steer_torque_input=steer, drive_torque=drive)
        inst.step(k * dt, dt)
        span = (k * dt, (k + 1) * dt)
        z = solve_ivp(system.rhs, span, z, method="DOP853", rtol=1e-12, atol=1e-13,
                      args=(steer, drive)).y[:, -1].tolist()
        worst = max(worst, float(np.max(np.abs(np.array(inst.get(*names)) - z))))
        assert inst.get("steer_torque") == [steer]
        if k < 10:  # the steer torque of 1.5 N m of swapped inputs throws the bicycle over
            swapped = solve_ivp(system.rhs, span, swapped, method="DOP853", rtol=1e-12,
                                atol=1e-13, args=(drive, steer)).y[:, -1].tolist()
        if k == 9:  # after 0.1 s swapped inputs are far away
            assert np.max(np.abs(np.array(swapped) - z)) > 1e-2
    print(f"torque mode with torques, max error vs FullSystem: {worst:.2e}")
    assert worst < 1e-10  # the FMU's DOP853 tolerance
    assert abs(z[4] - z0[4]) > 0.1  # the drive torque spun the wheel up


def test_torque_mode_matches_full_system(fmu_path):
    dt, stop = 0.01, 2.0
    start = {"mode": "torque", "theta0": 0.02, "delta0": 0.01, "phi_r_dot0": 15.0,
             "integrator": "dop853"}
    res = simulate_fmu(str(fmu_path), stop_time=stop, output_interval=dt,
                       start_values=fmi_start_values(fmu_path, start),
                       output=["theta", "delta", "theta_dot", "delta_dot", "phi_r_dot"])
    system = FullSystem(Bicycle())
    ref = _stepwise(system.rhs, [0.02, 0.01, 0.0, 0.0, 15.0], dt, len(res) - 1)
    got = np.column_stack([res[k] for k in ("theta", "delta", "theta_dot", "delta_dot",
                                            "phi_r_dot")])
    err = np.max(np.abs(got - ref))
    print(f"torque mode max error vs FullSystem: {err:.2e}")
    assert err < 1e-9


def _servo_rhs(bike, wn, zeta, limit, steer_cmd_of_theta=None, delta_cmd=0.0, omega=15.0):
    def rhs(t, v):
        theta, thd, delta, dd = v
        dc = steer_cmd_of_theta(theta) if steer_cmd_of_theta else delta_cmd
        ref = np.clip(wn / (2 * zeta) * (dc - delta), -limit, limit)
        ddd = 2 * zeta * wn * (ref - dd)
        m11, m12, P1, c11, c12, c13, c22, c23, c33 = bike.lean_row(theta, delta)
        q = (c11 * thd**2 + c22 * dd**2 + c33 * omega**2
             + 2 * (c12 * thd * dd + c13 * thd * omega + c23 * dd * omega))
        return [thd, (P1 - q - m12 * ddd) / m11, dd, ddd]
    return rhs


def test_servo_mode_matches_in_process_servo(fmu_path):
    dt, stop = 0.01, 1.0
    t = np.arange(0.0, stop + dt / 2, dt)
    cmd = 0.2 * np.sin(3.0 * t)
    signal = np.array(list(zip(t, cmd)), dtype=[("time", float), ("steer_command", float)])
    start = {"theta0": 0.01, "actuator_frequency": 20.0, "actuator_damping": 0.7,
             "steer_rate_limit": 0.5, "integrator": "dop853", "wheel_speed_command": 15.0}
    res = simulate_fmu(str(fmu_path), stop_time=stop, output_interval=dt,
                       start_values=fmi_start_values(fmu_path, start), input=signal,
                       output=["theta", "theta_dot", "delta", "delta_dot"])
    bike = Bicycle()
    z = [0.01, 0.0, 0.0, 0.0]
    ref = [z]
    steps = np.rint(res["time"] / dt).astype(int)  # the bicycle falls: FMPy stops there
    for k in range(steps[-1]):  # input at the step start, held over the step
        rhs = _servo_rhs(bike, 20.0, 0.7, 0.5, delta_cmd=cmd[k])
        z = solve_ivp(rhs, (t[k], t[k] + dt), z, method="DOP853", rtol=1e-12,
                      atol=1e-14).y[:, -1].tolist()
        ref.append(z)
    got = np.column_stack([res[k] for k in ("theta", "theta_dot", "delta", "delta_dot")])
    assert len(got) > 50
    err = np.max(np.abs(got - np.array(ref)[steps]))
    print(f"servo mode max error vs in-process servo: {err:.2e}")
    # the reference is integrated 100 times more tightly: err is the FMU's integration error
    assert err < 1e-9
    assert np.max(np.abs(res["delta_dot"])) <= 0.5 + 1e-9  # the rate limit holds


def test_ideal_servo_limit_approaches_linear_law(fmu_path, fmu_instance):
    c1, c0, omega, dt, stop = -3.0, 0.01, 15.0, 0.005, 1.0
    n = round(stop / dt)
    ref_sys = LinearLawSystem(Bicycle(), c1, c0, omega)
    ref = solve_ivp(ref_sys.rhs, (0, stop), [0.05, 0.0], method="DOP853", rtol=1e-11,
                    atol=1e-12, dense_output=True)
    errors = []
    for wn in (50.0, 200.0, 800.0):
        inst = fmu_instance(fmu_path).init({"theta0": 0.05, "delta0": c1 * 0.05 + c0,
                                    "actuator_frequency": wn, "steer_rate_limit": math.inf},
                                   {"wheel_speed_command": omega})
        err = 0.0
        for k in range(n):
            theta, = inst.get("theta")
            inst.set(steer_command=c1 * theta + c0)
            inst.step(k * dt, dt)
            err = max(err, abs(inst.get("theta")[0] - ref.sol((k + 1) * dt)[0]))
        errors.append(err)
    print(f"ideal-servo limit errors (wn = 50, 200, 800): {errors}")
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 2e-3


def test_state_save_restore_and_serialize(fmu_path, fmu_instance):
    params = {"theta0": 0.02, "noise_std": 0.001, "bias_walk_std": 0.001, "seed": 7}
    a = fmu_instance(fmu_path).init(params)
    names = ("theta", "delta", "x", "psi", "theta_measured", "delta_measured", "steer_torque")
    h = 0.01
    for k in range(10):
        a.set(steer_command=-2.0 * a.get("theta")[0])
        a.step(k * h, h)
    saved = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(saved)

    def run(inst):
        out = []
        for k in range(10, 30):
            inst.set(steer_command=-2.0 * inst.get("theta")[0])
            inst.step(k * h, h)
            out.append(inst.get(*names))
        return out

    first = run(a)
    a.fmu.setFMUstate(saved)
    assert run(a) == first
    b = fmu_instance(fmu_path, name="b").init()
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    assert run(b) == first
    a.fmu.freeFMUstate(saved)


@pytest.mark.parametrize("name,value,text", [("m_s", -1.0, "m_s"),
                                             ("actuator_frequency", 0.0, "actuator_frequency"),
                                             ("mode", 3, "mode"),  # no item's value
                                             ("integrator", 0, "integrator"),
                                             ("max_substep", 0.0, "max_substep")])
def test_bad_parameter_fails_initialization(fmu_path, fmu_instance, name, value, text):
    inst = fmu_instance(fmu_path)
    with pytest.raises(FMICallException):
        inst.init({name: value})
    assert any(text in m and repr(value) in m and "out of range" in m for _, m in inst.messages)


def test_nan_input_refused_state_unchanged(fmu_path, fmu_instance):
    inst = fmu_instance(fmu_path).init({"theta0": 0.01})
    before = inst.get("theta", "delta", "x")
    inst.set(steer_command=math.nan)
    with pytest.raises(FMICallException):
        inst.step(0.0, 0.01)
    assert inst.get("theta", "delta", "x") == before
    assert any("steer_command" in m and "nan" in m for _, m in inst.messages)
    inst.set(steer_command=0.0)
    inst.step(0.0, 0.01)  # still usable
    with pytest.raises(FMICallException):
        inst.step(0.01, 0.0)


def test_uncontrolled_slow_bicycle_falls(fmu_path, fmu_instance):
    inst = fmu_instance(fmu_path).init({"theta0": 0.05}, {"wheel_speed_command": 5.0})
    h, k = 0.02, 0
    with pytest.raises(FMICallException):
        while k < 500:
            inst.step(k * h, h)
            k += 1
    assert inst.fmu.getBoolean([inst.vr["fallen"]]) == [True]
    assert 0.5 < abs(inst.get("theta")[0]) <= 1.0  # the state of the refused step's start
    assert inst.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(k * h, abs=1e-12)
    assert any("fell" in m for _, m in inst.messages)
    with pytest.raises(FMICallException):
        inst.step(k * h, h)


def _closed_loop(fmu_dir, fmu_instance, delta_star, stop, h):
    plant = fmu_instance(fmu_dir / "BicyclePlant.fmu", name="plant").init(
        {"theta0": 0.02, "gyro_drift": 0.02})
    ctl = fmu_instance(fmu_dir / "SteeringController.fmu", name="ctl").init(
        {"law": "modified", "c1": -4.0, "omega0": 7.0, "eps": 0.01, "delta1": 0.05,
         "delta_star": delta_star, "c0": -0.1, "steer_limit": 1.0})
    n = round(stop / h)
    t0 = time.perf_counter()
    for k in range(n):
        ctl.set(theta_measured=plant.get("theta_measured")[0],
                delta_measured=plant.get("delta_measured")[0])
        steer, wheel = ctl.get("steer_command", "wheel_speed_command")
        plant.set(steer_command=steer, wheel_speed_command=wheel)
        plant.step(k * h, h)
        ctl.step(k * h, h)
    per_step = (time.perf_counter() - t0) / n
    return plant, ctl, per_step


@pytest.mark.slow
def test_closed_loop_intercept_converges_to_drift_compensation(fmu_dir, fmu_instance):
    plant, ctl, per_step = _closed_loop(fmu_dir, fmu_instance, 0.0, 200.0, 0.05)
    theta, delta = plant.get("theta", "delta")
    intercept, = ctl.get("intercept")
    print(f"closed loop delta*=0: theta {theta:.3e}, delta {delta:.3e}, intercept "
          f"{intercept:.6f} (target {4.0 * 0.02}), {per_step * 1e3:.2f} ms/step")
    assert abs(intercept - 4.0 * 0.02) < 1e-3
    assert abs(delta) < 1e-3 and abs(theta) < 1e-3


@pytest.mark.slow
def test_closed_loop_steer_settles_to_delta_star(fmu_dir, fmu_instance):
    plant, _ctl, _ = _closed_loop(fmu_dir, fmu_instance, 0.5, 200.0, 0.05)
    delta, = plant.get("delta")
    print(f"closed loop delta*=0.5: delta {delta:.6f}")
    assert abs(delta - 0.5) < 1e-3


@pytest.mark.parametrize("compiled", [True, False])
def test_torque_field_solves_the_equations_of_motion(compiled):
    """The generated torque_field (velocity terms derived at the state's speeds, Cramer's rule)
    against M u_dot + c(u, u) = P + tau from the coefficients of Bicycle.equations; the
    compiled kernel equals the generated Python code bit for bit."""
    plant = _plant(mode="torque") if compiled else Plant(defaults() | {"mode": "torque"},
                                                        compiled=False)
    assert (plant.bike.ext is not None) == compiled
    reference = Plant(defaults() | {"mode": "torque"}, compiled=False)
    for z in ([0.0, 0.0, 0.0, 0.0, 7.0, 0.0, 0.0, 0.0], [0.1, 0.2, 0.3, -0.4, 7.0, 1.0, 2.0, 0.5],
              [-0.7, 1.2, -1.5, 2.0, 3.0, 0.0, 0.0, -2.0]):
        tau = (0.0, 0.7, -0.3)
        z_dot = plant.torque_field(z, tau[1], tau[2])
        assert list(z_dot) == list(reference.torque_field(z, tau[1], tau[2]))
        M, C, P = Bicycle().equations(z[0], z[1])
        u, u_dot = np.array(z[2:5]), np.array(z_dot[2:5])
        residual = M @ u_dot + np.einsum("abg,b,g->a", C, u, u) - P - np.array(tau)
        assert np.max(np.abs(residual)) < 1e-11 * max(1.0, np.max(np.abs(P)))
        rates = Bicycle().rates(z[0], z[1], u)
        assert list(z_dot[:2]) == z[2:4]
        np.testing.assert_allclose(z_dot[5:], [rates["speed"] * math.cos(z[7]),
                                               rates["speed"] * math.sin(z[7]),
                                               rates["yaw_rate"]], rtol=1e-13, atol=1e-14)


def _plant(**settings):
    return Plant(defaults() | settings)


def _closed_loop_in_process(plant, h, stop, z0, gain=-4.0, omega=7.0):
    z, out = list(z0), []
    for k in range(round(stop / h)):
        z = plant.advance(k * h, h, z, Inputs(gain * z[0], omega))
        out.append(z)
    return np.array(out)


@pytest.mark.parametrize("h", [0.001, 0.01])
@pytest.mark.slow
def test_rk4_closed_loop_matches_dop853(h):
    """RK4 (1 ms substeps) against DOP853 (rtol 1e-10): closed loop, wn = 50 rad/s, 5 s."""
    z0 = [0.05, 0.0, 0.0, 0.0, 7.0, 0.0, 0.0, 0.0]
    ref = _closed_loop_in_process(_plant(integrator="dop853"), h, 5.0, z0)
    got = _closed_loop_in_process(_plant(integrator="rk4", max_substep=1e-3), h, 5.0, z0)
    err = np.max(np.abs(got - ref), axis=0)
    print(f"h = {h}: rk4 - dop853 max errors {np.array2string(err, precision=1)}")
    assert err[0] < 1e-10  # lean (the claim of docs/reference/fmus.md)
    assert np.all(err < 1e-6)


def test_rk4_torque_mode_matches_dop853():
    z0 = [0.02, 0.01, 0.0, 0.0, 15.0, 0.0, 0.0, 0.0]
    out = {}
    for integrator in ("dop853", "rk4"):
        plant, z = _plant(mode="torque", integrator=integrator), z0
        for k in range(200):
            z = plant.advance(k * 0.01, 0.01, z,
                              Inputs(steer_torque_input=0.1 * math.sin(k * 0.01)))
        out[integrator] = np.array(z)
    err = np.max(np.abs(out["rk4"] - out["dop853"]))
    print(f"torque mode rk4 - dop853 after 2 s: {err:.2e}")
    assert err < 1e-8


def test_rk4_substep_count():
    assert substeps(1e-3, 1e-3) == 1
    assert substeps(1e-4, 1e-3) == 1
    assert substeps(7e-3, 1e-3) == 7
    assert substeps(1e-2, 1e-3) == 10
    assert substeps(1.5e-3, 1e-3) == 2
    assert substeps(0.05, 1e-3) == 50


def test_rk4_keeps_fourth_order_through_rate_limit_switches():
    """The saturating servo of test_servo_mode_matches_in_process_servo: halving the substep
    divides the RK4 error by about 16 (the rate-limit kinks are stepped over exactly)."""
    dt = 0.01
    t = np.arange(0.0, 0.5 + dt / 2, dt)
    cmd = 0.2 * np.sin(3.0 * t)
    bike = Bicycle()
    z, ref = [0.01, 0.0, 0.0, 0.0], []
    for k in range(len(t) - 1):
        rhs = _servo_rhs(bike, 20.0, 0.7, 0.5, delta_cmd=cmd[k])
        z = solve_ivp(rhs, (t[k], t[k] + dt), z, method="DOP853", rtol=1e-13,
                      atol=1e-14).y[:, -1].tolist()
        ref.append(z)
    ref = np.array(ref)
    errors = []
    for max_substep in (1e-3, 5e-4):
        plant = _plant(integrator="rk4", max_substep=max_substep, actuator_frequency=20.0,
                       actuator_damping=0.7, steer_rate_limit=0.5)
        z, got = [0.01, 0.0, 0.0, 0.0, 15.0, 0.0, 0.0, 0.0], []
        for k in range(len(t) - 1):
            z = plant.advance(t[k], dt, z, Inputs(cmd[k], 15.0))
            got.append([z[0], z[2], z[1], z[3]])
        errors.append(np.max(np.abs(np.array(got) - ref)))
    print(f"saturating servo, rk4 errors (1 ms, 0.5 ms substeps): {errors}")
    assert np.max(np.abs(ref[:, 3])) > 0.49  # the rate limit is reached (approached)
    assert errors[0] < 1e-8 and errors[0] / errors[1] > 10.0


def test_rk4_fmu_matches_in_process_and_restores_exactly(fmu_path, fmu_instance):
    params = {"integrator": "rk4", "max_substep": 5e-4, "theta0": 0.05, "noise_std": 0.001,
              "seed": 3}
    a = fmu_instance(fmu_path).init(params, {"wheel_speed_command": 7.0})
    plant = _plant(integrator="rk4", max_substep=5e-4)
    z = [0.05, 0.0, 0.0, 0.0, 7.0, 0.0, 0.0, 0.0]
    h = 0.002
    names = ("theta", "delta", "theta_dot", "delta_dot", "phi_r_dot", "x", "y", "psi")
    for k in range(20):
        u = -4.0 * a.get("theta")[0]
        a.set(steer_command=u)
        a.step(k * h, h)
        z = plant.advance(k * h, h, z, Inputs(u, 7.0))
    assert list(a.get(*names)) == z
    saved = a.fmu.getFMUstate()

    def run(inst, read_torque):
        out = []
        for k in range(20, 40):
            inst.set(steer_command=-4.0 * inst.get("theta")[0])
            inst.step(k * h, h)
            out.append(inst.get(*names, "theta_measured"))
            if read_torque:
                out[-1] += inst.get("steer_torque")
        return out

    first = run(a, True)
    a.fmu.setFMUstate(saved)
    again = run(a, False)  # reading steer_torque or not does not change the trajectory
    assert again == [row[:-1] for row in first]
    a.fmu.freeFMUstate(saved)


def test_steer_torque_read_lazily_matches_eager_value(fmu_path, fmu_instance):
    inst = fmu_instance(fmu_path).init({"theta0": 0.03, "actuator_frequency": 20.0},
                               {"wheel_speed_command": 7.0, "steer_command": 0.1})
    plant = _plant(actuator_frequency=20.0)
    for k in range(5):
        inst.step(k * 0.01, 0.01)
    z = list(inst.get("theta", "delta", "theta_dot", "delta_dot", "phi_r_dot", "x", "y", "psi"))
    torque, = inst.get("steer_torque")
    held = Inputs(steer_command=0.1, wheel_speed_command=7.0)
    assert abs(torque - plant.steer_torque(z, held)) < 1e-12
    M, C, P = Bicycle().equations(z[0], z[1])
    u = np.array(z[2:5])
    accel = plant.field(held)(z)[2:5]
    assert abs(torque - (M[1] @ accel + u @ C[1] @ u - P[1])) < 1e-10


def test_compiled_servo_rk4_matches_python_rk4():
    compiled = _plant(integrator="rk4")
    python = Plant(defaults() | {"integrator": "rk4"}, compiled=False)  # generated Python code
    assert compiled.bike.ext is not None
    z0 = [0.05, 0.0, 0.0, 0.0, 7.0, 0.0, 0.0, 0.0]
    for h in (0.001, 0.01):  # rate limit engaged and released within the run
        got = _closed_loop_in_process(compiled, h, 0.5, z0)
        ref = _closed_loop_in_process(python, h, 0.5, z0)
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)
        assert compiled.bike.last_pitch == pytest.approx(python.bike.last_pitch, abs=1e-14)


def test_bundled_model_raises_its_own_pitch_error(fmu_path, tmp_path):
    """Inside the FMU the compiled kernels raise bikefmu_plant_model.model.whipple.PitchError (an
    ArithmeticError, so doStep discards) even where fmu_plant cannot be imported."""
    import subprocess
    import sys
    resources = Path(extract(str(fmu_path), unzipdir=str(tmp_path / "x"))) / "resources"
    code = ("import sys; sys.modules['fmu_plant'] = None\n"
            "from bikefmu_plant_model.model import whipple as w\n"
            "b = w.Bicycle()\n"
            "assert b.ext is not None\n"
            "try:\n"
            "    b.lean_row(1.55, 0.2)\n"
            "except w.PitchError as exc:\n"
            "    print('PitchError', exc)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=resources, capture_output=True,
                         text=True, check=True)
    assert out.stdout.startswith("PitchError no pitch found")
