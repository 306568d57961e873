"""The compiled accelerator's servo-mode RK4 loop against the substep-by-substep definition.

``servo_rk4_steps`` must be ``servo_rk4`` applied step by step (bit for bit) up to the first
substep that changes the rate-limit region, and the plant's RK4 advance through it must equal
the substep-by-substep loop of the Python code (``servo_rk4`` and ``_split_substep``).
"""

from __future__ import annotations

import math

import pytest

from fmu_plant import bikefmu_bicycle_plant as slave

WN, ZETA, LIMIT = 20.0, 0.7, 0.5  # rad/s, 1, rad/s


def _plant(**settings):
    p = {**slave.PHYSICAL_DEFAULTS, "mode": "servo", "seed": 0,
         **{k: v[0] for k, v in slave._OTHER_PARAMETERS.items()},
         "actuator_frequency": WN, "actuator_damping": ZETA, "steer_rate_limit": LIMIT,
         "integrator": "rk4", **settings}
    plant = slave.Plant(p)
    if plant.bike.ext is None:
        pytest.skip("the compiled accelerator is not built")
    return plant


def _region(plant, dc, delta):
    band = plant.rate_limit / plant._ref_gain
    e = dc - delta
    return 1 if e > band else (-1 if e < -band else 0)


@pytest.mark.parametrize("dc", [0.0, 0.3, -0.3])
def test_steps_are_single_steps_until_the_region_changes(dc):
    plant = _plant()
    ext, K = plant.bike.ext, plant.bike.K_array
    servo = (dc, plant._ref_gain, plant._rate_gain, plant.rate_limit)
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
    compiled = _plant()
    python = _plant()
    z = [0.05, delta, 0.1, 0.0, 7.0, 0.0, 0.0, 0.0]
    inputs = (0.3, 7.0, 0.0, 0.0)
    got = compiled.advance(0.0, h, z, inputs)
    # the substep-by-substep loop (servo_rk4 and _split_substep per substep)
    step = python._rk4_stepper(inputs)
    n = slave.substeps(h, python.max_substep)
    band = python.rate_limit / python._ref_gain
    y = [float(v) for v in z]
    y[4] = inputs[1]
    for _ in range(n):
        y = python._split_substep(step, y, h / n, inputs[0], band)
    assert got == y
    assert compiled.bike.last_pitch == python.bike.last_pitch
