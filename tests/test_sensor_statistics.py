"""The lean and steer sensors' noise, statistically: white noise and the bias random walk.

Fixed seeds make every run the same; each tolerance is 5 standard errors of the statistic
under the model (so a correct sensor fails with probability below 1e-6 for a fresh seed), far
below what a wrong scaling (e.g. the walk by h instead of sqrt(h)) moves it by.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_plant.fmu.plant import Sensor
from fmu_plant.fmu.variables import defaults

pytestmark = pytest.mark.slow

Z = 5.0  # standard errors


def _sensor(seed: int, **settings) -> Sensor:
    """The sensor with no drift (the start value has the main job's 0.03 rad) unless set."""
    return Sensor(defaults() | {"seed": seed, "gyro_drift": 0.0, **settings})


def _lag1(x: np.ndarray) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-1], x[1:]) / np.dot(x, x))


def test_white_noise_mean_variance_and_independence():
    std, steer_std, n = 0.01, 0.004, 20000
    sensor = _sensor(11, noise_std=std, steer_noise_std=steer_std)
    lean, steer = np.empty(n), np.empty(n)
    for k in range(n):
        sensor.draw(0.01)
        lean[k], steer[k] = sensor.theta_measured(0.0), sensor.delta_measured(0.0)
    for x, s in ((lean, std), (steer, steer_std)):
        assert abs(x.mean()) < Z * s / math.sqrt(n)
        assert abs(x.var() / s**2 - 1.0) < Z * math.sqrt(2.0 / n)
        assert abs(_lag1(x)) < Z / math.sqrt(n)  # a new sample every step
    assert abs(np.corrcoef(lean, steer)[0, 1]) < Z / math.sqrt(n)  # independent channels


def test_bias_walk_variance_grows_with_time():
    """Var b(t) = bias_walk_std^2 t over independent sensors (seeds); b(0) = 0."""
    walk, h, steps, sensors = 0.02, 0.01, 100, 2000
    paths = np.empty((sensors, steps))
    for i in range(sensors):
        sensor = _sensor(1000 + i, bias_walk_std=walk)
        assert sensor.bias == 0.0
        for k in range(steps):
            sensor.draw(h)
            paths[i, k] = sensor.theta_measured(0.0)
    for k in (24, 49, 99):  # t = 0.25, 0.5, 1.0 s
        t = (k + 1) * h
        var = paths[:, k].var()
        assert abs(var / (walk**2 * t) - 1.0) < Z * math.sqrt(2.0 / sensors), t
    increments = np.diff(paths, axis=1)
    assert abs(increments.var() / (walk**2 * h) - 1.0) < Z * math.sqrt(2.0 / increments.size)
    r = np.mean([_lag1(row) for row in increments])  # independent increments
    assert abs(r) < Z / math.sqrt(increments.size)


def test_step_size_enters_the_walk_as_its_square_root():
    """The same normal samples with h and 4 h: the walk's increments double."""
    a, b = _sensor(5, bias_walk_std=0.1), _sensor(5, bias_walk_std=0.1)
    a.draw(0.01)
    b.draw(0.04)
    assert b.bias == pytest.approx(2.0 * a.bias, rel=1e-15)


def test_nothing_is_drawn_without_noise():
    sensor = _sensor(3, gyro_drift=0.03)
    state = sensor.state()
    sensor.draw(0.01)
    assert sensor.state() == state and sensor.theta_measured(0.1) == 0.1 + 0.03


def test_bias_walk_through_the_fmu(fmu_instance, project_fmu_cache):
    """The plant FMU at upright (it stays there exactly: theta = 0) with a pure bias walk:
    the increments of theta_measured have the variance bias_walk_std^2 h and no correlation."""
    from cosim import project_fmu

    walk, h, n = 0.01, 0.002, 5000
    inst = fmu_instance(project_fmu("BicyclePlant")).init(
        {"bias_walk_std": walk, "seed": 77, "gyro_drift": 0.02, "integrator": "rk4",
         "max_substep": h, "theta0": 0.0}, {"wheel_speed_command": 15.0})
    measured = np.empty(n)
    for k in range(n):
        inst.step(k * h, h)
        theta, measured[k] = inst.get("theta", "theta_measured")
        assert theta == 0.0
    increments = np.diff(measured)
    m = increments.size
    assert abs(increments.var() / (walk**2 * h) - 1.0) < Z * math.sqrt(2.0 / m)
    assert abs(increments.mean()) < Z * walk * math.sqrt(h / m)
    assert abs(_lag1(increments)) < Z / math.sqrt(m)
