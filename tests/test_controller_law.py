"""Tests of the steering control laws in fmu_controller.laws (pure Python, no FMU)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmu_controller import laws

MODIFIED = laws.ControlLaw(law="modified", c1=-2.0, c0=0.05, omega0=15.0, eps=0.3,
                           delta1=0.1, delta_star=0.02, steer_limit=1.5)


# --- ControlLaw validation -------------------------------------------------------------------

def test_defaults_are_valid():
    law = laws.ControlLaw()
    assert law.law in laws.LAWS
    assert law.steer_limit == 1.5
    assert set(law.as_dict()) == {"law", "c1", "c0", "omega0", "eps", "delta1", "delta_star",
                                  "steer_limit"}


def test_frozen():
    with pytest.raises(AttributeError):
        laws.ControlLaw().c1 = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"law": "pid"}, "law"),
        ({"law": 1}, "law"),
        ({"c1": math.nan}, "c1"),
        ({"c1": math.inf}, "c1"),
        ({"c1": "1"}, "c1"),
        ({"c1": True}, "c1"),
        ({"c0": -math.inf}, "c0"),
        ({"omega0": 0.0}, "omega0"),
        ({"omega0": -1.0}, "omega0"),
        ({"omega0": math.inf}, "omega0"),
        ({"eps": -0.1}, "eps"),
        ({"eps": math.nan}, "eps"),
        ({"law": "modified", "eps": 0.0}, "eps"),
        ({"delta1": 0.0}, "delta1"),
        ({"delta1": -0.1}, "delta1"),
        ({"delta_star": math.nan}, "delta_star"),
        ({"steer_limit": 0.0}, "steer_limit"),
        ({"steer_limit": -1.0}, "steer_limit"),
        ({"steer_limit": math.nan}, "steer_limit"),
    ],
)
def test_validation_names_field_value_and_range(kwargs, field):
    with pytest.raises(ValueError) as info:
        laws.ControlLaw(**kwargs)
    msg = str(info.value)
    assert msg.startswith(f"{field} = ")
    assert "allowed" in msg
    value = kwargs[field]
    shown = repr(value) if field == "law" or isinstance(value, (str, bool)) else repr(float(value))
    assert shown in msg


def test_modified_eps_zero_message_suggests_linear():
    with pytest.raises(ValueError, match="use law 'linear'"):
        laws.ControlLaw(law="modified", eps=0.0)


def test_linear_accepts_eps_zero_and_inf_limit():
    law = laws.ControlLaw(law="linear", eps=0.0, steer_limit=math.inf)
    assert law.eps == 0.0
    assert laws.steer_command(law, 100.0, 0.0) == law.c1 * 100.0


def test_integers_are_coerced_to_float():
    law = laws.ControlLaw(c1=-2, omega0=10)
    assert isinstance(law.c1, float) and isinstance(law.omega0, float)


# --- plain functions -------------------------------------------------------------------------

def test_sat():
    assert laws.sat(0.3) == 0.3
    assert laws.sat(2.0) == 1.0
    assert laws.sat(-7.0) == -1.0
    assert math.isnan(laws.sat(math.nan))
    np.testing.assert_array_equal(laws.sat(np.array([-2.0, 0.5, 3.0])), [-1.0, 0.5, 1.0])
    assert isinstance(laws.sat(0.1), float)


def test_steer_command_clip_and_sign():
    law = laws.ControlLaw(c1=-2.0, c0=0.1, steer_limit=0.5)
    # leaning right (theta > 0) with c1 < 0 steers right (delta < 0): toward the fall
    assert laws.steer_command(law, 0.1, law.c0) == pytest.approx(-0.1)
    assert laws.steer_command(law, 1.0, law.c0) == -0.5
    assert laws.steer_command(law, -1.0, law.c0) == 0.5
    assert laws.linear_steer(law, 1.0, law.c0) == pytest.approx(-1.9)
    np.testing.assert_allclose(laws.steer_command(law, np.array([0.0, 1.0]), 0.1), [0.1, -0.5])


def test_intercept_rate():
    lin = laws.ControlLaw(law="linear", eps=0.5)
    assert laws.intercept_rate(lin, 10.0) == 0.0
    law = MODIFIED
    assert laws.intercept_rate(law, law.delta_star) == 0.0
    assert laws.intercept_rate(law, law.delta_star + 0.5 * law.delta1) == pytest.approx(
        0.5 * law.eps)
    assert laws.intercept_rate(law, law.delta_star + 5 * law.delta1) == law.eps
    assert laws.intercept_rate(law, law.delta_star - 5 * law.delta1) == -law.eps
    np.testing.assert_allclose(laws.intercept_rate(law, np.array([-1.0, 1.0])),
                               [-law.eps, law.eps])


# --- exact held-input step -------------------------------------------------------------------

def _reference(law, c0, theta, h):
    def rhs(_t, y):
        return [laws.intercept_rate(law, laws.linear_steer(law, theta, y[0]))]

    sol = solve_ivp(rhs, (0.0, h), [c0], method="DOP853", rtol=1e-12, atol=1e-14)
    assert sol.success
    return sol.y[0, -1]


def _u0(law, c0, theta):
    return (law.c1 * theta + c0 - law.delta_star) / law.delta1


def _branch(law, c0, theta, h):
    u0 = abs(_u0(law, c0, theta))
    if u0 >= 1:
        return "saturated"
    return "linear" if u0 * math.exp(law.eps / law.delta1 * h) <= 1 else "crossing"


@pytest.mark.parametrize(
    "branch, c0, theta, h",
    [
        ("linear", 0.05, 0.0, 0.1),
        ("linear", 0.05, 0.0, 0.2),
        ("linear", 0.0, 0.01, 0.2),      # negative u
        ("saturated", 0.5, 0.0, 2.0),
        ("saturated", -0.5, 0.1, 2.0),   # negative u
        ("crossing", 0.12, 0.0, 1.0),    # starts just inside |u| < 1
        ("crossing", 0.05, 0.0, 0.5),
        ("crossing", 0.06, 0.0, 3.0),
        ("crossing", 0.0, 0.03, 2.0),    # negative u
    ],
)
def test_advance_intercept_matches_solve_ivp(branch, c0, theta, h):
    law = MODIFIED
    assert _branch(law, c0, theta, h) == branch
    exact = laws.advance_intercept(law, c0, theta, h)
    ref = _reference(law, c0, theta, h)
    assert exact == pytest.approx(ref, rel=1e-10, abs=1e-12)
    assert abs(exact - c0) <= law.eps * h * (1 + 1e-12)


def test_advance_intercept_branches_are_exercised():
    law = MODIFIED
    k = law.eps / law.delta1
    # stays linear
    c0, h = 0.03, 0.1
    u0 = _u0(law, c0, 0.0)
    assert abs(u0) * math.exp(k * h) < 1
    assert laws.advance_intercept(law, c0, 0.0, h) == pytest.approx(
        c0 + law.delta1 * u0 * math.expm1(k * h), rel=1e-15)
    # crossing: exact ramp after t*
    c0, h = 0.06, 3.0
    u0 = _u0(law, c0, 0.0)
    t_star = math.log(1 / u0) / k
    assert 0 < t_star < h
    expected = c0 + law.delta1 * (1 - u0) + law.eps * (h - t_star)
    assert laws.advance_intercept(law, c0, 0.0, h) == pytest.approx(expected, rel=1e-14)
    # saturated
    c0 = 1.0
    assert laws.advance_intercept(law, c0, 0.0, 2.0) == pytest.approx(c0 + 2.0 * law.eps,
                                                                        rel=1e-15)


def test_advance_intercept_is_a_flow():
    """Two half steps equal one full step (semigroup property), across the kink too."""
    law = MODIFIED
    for c0, theta, h in [(0.05, 0.0, 0.5), (0.06, 0.0, 3.0), (-0.3, 0.01, 1.0), (0.0, 0.03, 2.0)]:
        one = laws.advance_intercept(law, c0, theta, h)
        half = laws.advance_intercept(law, laws.advance_intercept(law, c0, theta, h / 2),
                                      theta, h / 2)
        assert one == pytest.approx(half, rel=1e-13, abs=1e-15)


def test_advance_intercept_equilibrium_and_linear_law():
    law = MODIFIED
    theta = 0.01
    c0_eq = law.delta_star - law.c1 * theta
    assert laws.advance_intercept(law, c0_eq, theta, 10.0) == c0_eq
    lin = laws.ControlLaw(law="linear", eps=0.7)
    assert laws.advance_intercept(lin, 0.3, 0.2, 5.0) == 0.3
    assert laws.advance_intercept(law, 0.3, 0.2, 0.0) == 0.3


@pytest.mark.parametrize("h", [-0.1, math.nan, math.inf])
def test_advance_intercept_rejects_bad_step(h):
    with pytest.raises(ValueError, match="h = "):
        laws.advance_intercept(MODIFIED, 0.0, 0.0, h)


@pytest.mark.parametrize("theta, c0", [(math.nan, 0.0), (math.inf, 0.0), (0.0, math.nan)])
def test_advance_intercept_rejects_non_finite(theta, c0):
    with pytest.raises(ValueError, match="not finite"):
        laws.advance_intercept(MODIFIED, c0, theta, 0.1)


# --- exact values: messages, types, precision, edge branches ---------------------------------

@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"c1": "1"}, "c1 = '1' is not a real number; allowed: a finite real number"),
        ({"c1": math.nan}, "c1 = nan is out of range; allowed: a finite real number"),
        ({"c0": math.inf}, "c0 = inf is out of range; allowed: a finite real number"),
        ({"omega0": 0.0}, "omega0 = 0.0 is out of range; allowed: finite and > 0"),
        ({"law": "linear", "eps": -0.1}, "eps = -0.1 is out of range; allowed: finite and >= 0"),
        ({"law": "modified", "eps": -0.1},
         "eps = -0.1 is out of range; allowed: finite and > 0 for law 'modified'"),
        ({"law": "modified", "eps": 0.0},
         ("eps = 0.0 is out of range; allowed: finite and > 0 for law 'modified' (use law "
          "'linear' for a constant intercept)")),
        ({"delta1": 0.0}, "delta1 = 0.0 is out of range; allowed: finite and > 0"),
        ({"delta_star": math.inf},
         "delta_star = inf is out of range; allowed: a finite real number"),
        ({"steer_limit": 0.0}, "steer_limit = 0.0 is out of range; allowed: > 0 (inf allowed)"),
        ({"law": "pid"}, "law = 'pid' is not allowed; allowed: one of ['linear', 'modified']"),
    ],
)
def test_validation_message_in_full(kwargs, message):
    with pytest.raises(ValueError) as info:
        laws.ControlLaw(**kwargs)
    assert str(info.value) == message


def test_scalar_results_are_python_floats():
    law = MODIFIED
    for value in (laws.sat(np.float32(0.5)), laws.linear_steer(law, 0.1, 0.0),
                  laws.steer_command(law, np.float64(0.1), 0.0), laws.intercept_rate(law, 0.1),
                  laws.intercept_rate(laws.ControlLaw(law="linear"), 0.1)):
        assert type(value) is float
    assert laws.sat(np.float32(0.5)) == 0.5


def test_array_results_are_double_arrays_of_the_input_shape():
    law = MODIFIED
    ints = np.array([2, -3, 0])
    assert laws.sat(ints).dtype == np.float64
    np.testing.assert_array_equal(laws.sat(ints), [1.0, -1.0, 0.0])
    zeros = laws.intercept_rate(laws.ControlLaw(law="linear"), np.array([0.1, 0.2]))
    assert zeros.shape == (2,) and zeros.dtype == np.float64 and not zeros.any()
    assert laws.steer_command(law, ints, 0.0).dtype == np.float64


def test_single_precision_inputs_are_computed_in_double():
    """float32 inputs give the double-precision results of their (exact) double values."""
    law = laws.ControlLaw(law="modified", c1=-1.3, c0=0.0, eps=0.3, delta1=0.7, delta_star=0.011)
    theta, c0 = np.float32(0.1), np.float32(0.05)
    t, c = float(theta), float(c0)
    assert laws.linear_steer(law, theta, c0) == law.c1 * t + c
    assert laws.linear_steer(law, np.array([theta]), np.array([c0]))[0] == law.c1 * t + c
    assert laws.steer_command(law, np.array([theta]), np.array([c0]))[0] == law.c1 * t + c
    d = np.float32(0.3)
    assert laws.intercept_rate(law, d) == law.eps * ((float(d) - law.delta_star) / law.delta1)
    assert laws.intercept_rate(law, np.array([d]))[0] == law.eps * ((float(d) - law.delta_star)
                                                               / law.delta1)


def test_sat_just_beyond_the_unit_band():
    assert laws.sat(-1.5) == -1.0 and laws.sat(1.5) == 1.0
    assert laws.sat(-1.0) == -1.0 and laws.sat(1.0) == 1.0 and laws.sat(-0.999) == -0.999


def test_advance_intercept_hand_values():
    """The three branches by hand, with eps = 1 rad/s and with delta1 > 1 rad."""
    law = laws.ControlLaw(law="modified", c1=-1.0, eps=1.0, delta1=0.5, delta_star=0.0)
    # saturated: e0 = 0.6 >= delta1, c0~ ramps by eps*h
    assert laws.advance_intercept(law, 0.6, 0.0, 0.25) == 0.6 + 0.25
    # linear: e0 = 0.1, k = 2, e0 * exp(2 * 0.1) < 0.5
    assert laws.advance_intercept(law, 0.1, 0.0, 0.1) == 0.1 + 0.1 * math.expm1(0.2)
    # crossing: e0 = -0.25, |e| reaches 0.5 at t* = ln(2) / 2, then the ramp
    t_star = math.log(2.0) / 2.0
    assert laws.advance_intercept(law, -0.25, 0.0, 1.0) == pytest.approx(
        -0.25 - (0.25 + (1.0 - t_star)), rel=1e-15)
    wide = laws.ControlLaw(law="modified", c1=-1.0, c0=0.0, eps=0.4, delta1=2.0, delta_star=0.0)
    # e0 = c1 * theta = 1.0 exactly, inside |e| < delta1: the linear branch, k = 0.2
    assert laws.advance_intercept(wide, 0.0, -1.0, 0.5) == math.expm1(0.1)


def test_a_zero_step_leaves_the_intercept_bit_for_bit():
    for theta in (-0.3, 0.0, -0.01):  # e0 = 0.58 (saturated), -0.02 (linear), 0 (equilibrium)
        out = laws.advance_intercept(MODIFIED, -0.0, theta, 0.0)
        assert out == 0.0 and math.copysign(1.0, out) == -1.0
