"""The nonlinear equations of the benchmark bicycle at the Basu-Mandal et al. (2007) Table 1 state.

Reference: P. Basu-Mandal, A. Chatterjee, J. M. Papadopoulos, Proc. R. Soc. A 463 (2007)
1983-2003, Table 1, converted to this project's signs (shared/reference, see its "note").
"""

import math

import numpy as np
import pytest

from fmu_plant.model.params import benchmark
from fmu_plant.model.whipple import Bicycle


@pytest.fixture
def bike():
    return Bicycle(benchmark())


@pytest.fixture(scope="module")
def state(basu_mandal_reference):
    """theta, delta (rad) and u = (theta_dot, delta_dot, phi_r_dot) (rad/s) of Table 1."""
    s = basu_mandal_reference["state"]
    return s["theta"], s["delta"], np.array([s["theta_dot"], s["delta_dot"], s["phi_r_dot"]])


@pytest.fixture(scope="module")
def accelerations(basu_mandal_reference):
    a = basu_mandal_reference["accelerations"]
    return np.array([a["theta_ddot"], a["delta_ddot"], a["phi_r_ddot"]])


def _relative(computed, published):
    return np.abs(np.asarray(computed) - published) / np.abs(published)


def test_pitch(bike, state, basu_mandal_reference):
    theta, delta, _ = state
    mu = bike.pitch(theta, delta)
    assert abs(mu - basu_mandal_reference["state"]["pitch"]) < 1e-11, mu


def test_accelerations(bike, state, accelerations):
    computed = bike.accelerations(*state)
    err = _relative(computed, accelerations)
    assert np.all(err < 1e-9), f"relative errors {err}: {computed} vs {accelerations}"


def test_dependent_rates(bike, state, basu_mandal_reference):
    rates = bike.rates(*state)
    for key in ("yaw_rate", "pitch_rate", "phi_f_dot"):
        published = basu_mandal_reference["dependent_rates"][key]
        assert _relative(rates[key], published) < 1e-10, (key, rates[key], published)


def test_rear_wheel_centre_velocity(bike, state, basu_mandal_reference):
    """Rear contact rolling along the heading plus the lean and yaw motion of the wheel centre."""
    theta, delta, u = state
    rates = bike.rates(theta, delta, u)
    R_r, psi_dot = bike.params.R_r, rates["yaw_rate"]
    st, ct = math.sin(theta), math.cos(theta)
    v = np.array([
        R_r * (u[2] + rates["pitch_rate"]) + R_r * st * psi_dot,
        -R_r * ct * u[0],
        -R_r * st * u[0],
    ])  # fmt: skip
    published = basu_mandal_reference["dependent_rates"]
    err = _relative(v, published["rear_wheel_centre_velocity"])
    assert np.all(err < 1e-10), f"relative errors {err}: {v} vs {published}"
    assert _relative(rates["speed"], published["rear_contact_velocity"][0]) < 1e-10


def test_lean_sign_flipped_alone_is_rejected(bike, state, accelerations):
    """Negative control: the published accelerations pin the sign of the lean."""
    theta, delta, u = state
    err = _relative(bike.accelerations(-theta, delta, u), accelerations)
    assert np.all(err > 0.01), err
