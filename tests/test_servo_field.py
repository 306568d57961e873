"""The plant's servo mode from its one definition (fmu_plant.model.codegen.derivation servo_kernels).

The generated ``servo_field`` and ``servo_torque`` against the equations of motion
M u_dot + c(u, u) = P + tau of ``Bicycle.equations`` and the servo law of the plant's
docstring, with and without the rear-wheel lag and in the three regions of the rate limit;
the compiled kernels against the generated Python ones.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import require_built

from fmu_plant.fmu.plant import Inputs, Plant, split_substep, substeps
from fmu_plant.fmu.variables import defaults
from fmu_plant.model.whipple import Bicycle

WN, ZETA, LIMIT = 20.0, 0.7, 0.5  # rad/s, 1, rad/s
# (steer command, state): rate reference inside the band, clipped at +L and at -L
CASES = [
    (0.01, [0.05, 0.0, 0.3, 0.1, 7.0, 1.0, -0.5, 0.2]),
    (0.40, [-0.04, 0.05, -0.2, 0.3, 6.5, 0.0, 0.0, -1.0]),
    (-0.40, [0.1, 0.2, 0.5, -0.6, 7.5, 2.0, 1.0, 3.0]),
]


def _plant(compiled=True, **settings):
    return Plant(defaults() | {"actuator_frequency": WN, "actuator_damping": ZETA,
                               "steer_rate_limit": LIMIT, **settings}, compiled=compiled)


def _servo_law(dc, delta, delta_dot):
    """delta_ddot of the rate-limited servo, as written in the plant's docstring."""
    ref = WN / (2 * ZETA) * (dc - delta)
    return 2 * ZETA * WN * (min(max(ref, -LIMIT), LIMIT) - delta_dot)


@pytest.mark.parametrize("tau_w", [0.0, 0.2])
@pytest.mark.parametrize("dc, z", CASES)
def test_servo_field_solves_the_lean_equation(dc, z, tau_w):
    wc = 8.0
    plant = _plant(compiled=False, wheel_speed_time_constant=tau_w)  # the generated Python kernel
    z_dot = plant.servo_field(z, plant.servo(dc), wc)
    w_dot = (wc - z[4]) / tau_w if tau_w else 0.0
    assert z_dot[3] == pytest.approx(_servo_law(dc, z[1], z[3]), rel=1e-14, abs=1e-14)
    assert z_dot[4] == w_dot
    M, C, P = Bicycle().equations(z[0], z[1])
    u, u_dot = np.array(z[2:5]), np.array(z_dot[2:5])
    assert abs(M[0] @ u_dot + u @ C[0] @ u - P[0]) < 1e-12  # lean: no torque
    rates = Bicycle().rates(z[0], z[1], u)
    v = rates["speed"]
    np.testing.assert_allclose(z_dot[:2], z[2:4], rtol=0, atol=0)
    np.testing.assert_allclose(z_dot[5:], [v * math.cos(z[7]), v * math.sin(z[7]),
                                           rates["yaw_rate"]], rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("tau_w", [0.0, 0.2])
@pytest.mark.parametrize("dc, z", CASES)
def test_servo_torque_is_the_steer_equation_residual(dc, z, tau_w, compiled):
    inputs = Inputs(dc, 8.0)
    plant = _plant(compiled=compiled, wheel_speed_time_constant=tau_w)
    assert (plant.bike.ext is not None) == compiled
    M, C, P = Bicycle().equations(z[0], z[1])
    u = np.array(z[2:5])
    u_dot = np.array(plant.field(inputs)(z)[2:5])
    expected = M[1] @ u_dot + u @ C[1] @ u - P[1]
    assert abs(plant.steer_torque(z, inputs) - expected) < 1e-10 * max(1.0, abs(expected))


@pytest.mark.parametrize("dc, z", CASES)
def test_compiled_servo_field_matches_generated_python(dc, z):
    compiled, python = _plant(), _plant(compiled=False)
    assert compiled.bike.ext is not None
    got = compiled.servo_field(z, compiled.servo(dc), z[4])
    ref = python.servo_field(z, python.servo(dc), z[4])
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)
    assert compiled.bike.last_pitch == pytest.approx(python.bike.last_pitch, abs=1e-14)
    for tau_w in (0.0, 0.2):
        compiled, python = _plant(wheel_speed_time_constant=tau_w), _plant(
            compiled=False, wheel_speed_time_constant=tau_w)
        inputs = Inputs(dc, 8.0)
        assert compiled.steer_torque(z, inputs) == pytest.approx(
            python.steer_torque(z, inputs), rel=1e-13, abs=1e-13)


def _compiled_rk4_plant():
    plant = _plant(integrator="rk4")
    require_built(plant.bike.ext, "the compiled accelerator (fmu_plant.model._whipple_ext)")
    return plant


def _region(plant, dc, delta):
    band = plant.rate_limit / plant.ref_gain
    e = dc - delta
    return 1 if e > band else (-1 if e < -band else 0)


@pytest.mark.parametrize("dc", [0.0, 0.3, -0.3])
def test_steps_are_single_steps_until_the_region_changes(dc):
    plant = _compiled_rk4_plant()
    ext, K = plant.bike.ext, plant.bike.K_array
    servo = plant.servo(dc)
    # steer 0.05 rad short of the command: the rate reference starts clipped (band 0.035 rad)
    z0 = [0.05, dc - math.copysign(0.05, dc), 0.1, 0.0, 7.0, 0.0, 0.0, 0.0]
    dt, n = 1e-3, 200
    mu, k, *z = ext.servo_rk4_steps(z0, dt, n, *servo, 0.0, K)
    # the same with single steps: identical until the first step that changes region
    y, m, j = z0, 0.0, 0
    while j < n:
        m1, *y1 = ext.servo_rk4(y, dt, *servo, m, K)
        if _region(plant, dc, y1[1]) != _region(plant, dc, y[1]):
            break
        y, m, j = y1, m1, j + 1
    assert k == j
    assert z == y and mu == m
    if dc != 0.0:  # the rate limit releases within the 0.2 s: the loop stops early
        assert 0 < k < n


@pytest.mark.parametrize("delta", [0.02, 0.25])  # rate clipped throughout; released in the step
@pytest.mark.parametrize("h", [0.001, 0.01, 0.05])
def test_rk4_advance_equals_the_substep_loop(h, delta):
    compiled = _compiled_rk4_plant()
    python = _compiled_rk4_plant()
    z = [0.05, delta, 0.1, 0.0, 7.0, 0.0, 0.0, 0.0]
    inputs = Inputs(0.3, 7.0)
    got = compiled.advance(0.0, h, z, inputs)
    # the substep-by-substep loop (servo_rk4 and split_substep per substep)
    step = python.rk4_stepper(inputs)
    n = substeps(h, python.max_substep)
    servo = python.servo(inputs.steer_command)
    y = [float(v) for v in z]
    y[4] = inputs.wheel_speed_command
    for _ in range(n):
        y = split_substep(step, y, h / n, servo.delta_c, servo.band)
    assert got == y
    assert compiled.bike.last_pitch == python.bike.last_pitch
