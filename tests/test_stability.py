"""Tests of fmu_plant.analysis.stability: critical speed, self-stable range, equilibria, drift, Hurwitz."""

import math

import numpy as np
import pytest

from fmu_plant.analysis import stability
from fmu_plant.analysis.systems import LinearLawSystem, ModifiedLawSystem
from fmu_plant.model.params import get_parameters
from fmu_plant.model.whipple import Bicycle


@pytest.fixture(scope="module")
def bike():
    return Bicycle(get_parameters("paper"))


def residual(bike, theta, delta, omega0):
    row = bike.lean_row(theta, delta)
    return row[2] - row[8] * omega0**2


def central_jacobian(rhs, v, h=1e-6):
    v = np.asarray(v, dtype=float)
    cols = []
    for i in range(v.size):
        e = np.zeros_like(v)
        e[i] = h
        cols.append((rhs(0.0, v + e) - rhs(0.0, v - e)) / (2 * h))
    return np.array(cols).T


# -- critical speed and self-stable range ----------------------------------------------------
def test_critical_speed_paper(bike):
    """The study's printed a = 6.7342, b = 129.9576 and omega_c = 6.26 rad/s (c1 = -4).

    a grows linearly with the trail, which the study prints rounded to 0.046 m: over the trails
    that round to it, 0.0455 .. 0.0465 m, a runs from 6.739 to 6.839; at 0.046 m it is 6.789,
    0.81 % above the printed value, which a trail of 0.04545 m gives: a gets 1 %.  b does not
    depend on the trail; the 5e-5 left come from the other printed, rounded parameters (b gets
    1e-4).  omega_c is 0.12 % above the printed value (it gets 0.15 %).
    """
    result = stability.critical_speed(bike, -4.0)
    assert result.a == pytest.approx(6.7342, rel=0.01)
    assert result.b == pytest.approx(129.9576, rel=1e-4)
    assert result.omega_c == pytest.approx(6.26, rel=0.0015)
    assert result.omega_c ** 2 == pytest.approx(result.a + result.b / 4.0, rel=1e-14)


def test_critical_speed_rejects_positive_gain(bike):
    with pytest.raises(ValueError, match="c1 < 0"):
        stability.critical_speed(bike, 1.0)


def test_self_stable_paper(bike):
    """The study's self-stable range, 10.25 .. 20.32 rad/s.

    Over the trails that round to the printed 0.046 m (see test_critical_speed_paper) the
    weave end runs from 10.253 to 10.278 rad/s and the capsize end from 20.30 to 20.61 rad/s:
    each end gets the width of its interval (0.3 % and 1.5 %).
    """
    result = stability.self_stable(bike)
    assert result.omega_min == pytest.approx(10.25, rel=0.003)
    assert result.omega_max == pytest.approx(20.32, rel=0.015)
    R_r = bike.params.R_r
    assert result.v_min == pytest.approx(result.omega_min * R_r, rel=1e-14)
    assert result.v_max == pytest.approx(result.omega_max * R_r, rel=1e-14)


def test_self_stable_benchmark_matches_meijaard():
    # Meijaard et al. (2007): weave speed 4.292 m/s, capsize speed 6.024 m/s
    result = stability.self_stable(Bicycle(get_parameters("benchmark")))
    assert result.v_min == pytest.approx(4.292, abs=1e-3)
    assert result.v_max == pytest.approx(6.024, abs=1e-3)


# -- equilibria of the linear law ------------------------------------------------------------
def test_equilibria_above_critical_speed_only_upright(bike):
    eqs = stability.equilibria(bike, 0.0, -4.0, 7.0)
    regular = [e for e in eqs if abs(e.delta) < 1.4]
    assert len(regular) == 1
    upright = regular[0]
    assert upright.theta == 0.0 and upright.delta == 0.0
    assert upright.stable
    assert all(re < 0 for re, _ in upright.eigenvalues)
    assert upright.curvature == 0.0 and upright.radius is None
    assert eqs[0] is upright  # sorted by |theta|
    # the remaining roots are tight circles near the steer bound, beyond the singular
    # configuration where the lean inertia m11 + c1 m12 changes sign; all unstable
    for e in eqs[1:]:
        m11, m12 = bike.lean_row(e.theta, e.delta)[:2]
        assert m11 - 4.0 * m12 < 0
        assert not e.stable


def test_equilibria_below_critical_speed_pitchfork(bike):
    eqs = [e for e in stability.equilibria(bike, 0.0, -4.0, 6.0) if abs(e.delta) < 1.4]
    assert len(eqs) == 3
    upright, first, second = eqs
    assert upright.theta == 0.0 and not upright.stable
    assert max(re for re, _ in upright.eigenvalues) > 0
    assert first.stable and second.stable
    t = abs(first.theta)
    assert 0.05 < t < 0.2
    assert first.theta + second.theta == pytest.approx(0.0, abs=1e-12)
    assert first.curvature + second.curvature == pytest.approx(0.0, abs=1e-10)
    assert first.radius == pytest.approx(1.0 / abs(first.curvature), rel=1e-14)


def test_pitchfork_is_supercritical(bike):
    omega_c = stability.critical_speed(bike, -4.0).omega_c
    amplitudes = []
    for gap in (0.01, 0.04):
        eqs = stability.equilibria(bike, 0.0, -4.0, omega_c - gap)
        pair = [e for e in eqs if e.theta != 0.0 and abs(e.delta) < 1.4]
        assert len(pair) == 2 and all(e.stable for e in pair)
        amplitudes.append(abs(pair[0].theta))
    # theta ~ sqrt(omega_c - omega0) near the bifurcation
    assert amplitudes[0] < 0.03
    assert amplitudes[1] / amplitudes[0] == pytest.approx(2.0, rel=0.05)
    above = stability.equilibria(bike, 0.0, -4.0, omega_c + 0.01)
    assert [e.theta for e in above if abs(e.delta) < 1.4] == [0.0]


@pytest.mark.parametrize(("c0", "sign"), [(0.1, -1.0), (-0.1, 1.0)])
def test_intercept_turn_direction(bike, c0, sign):
    eqs = stability.equilibria(bike, c0, -4.0, 7.0)
    turn = eqs[0]
    assert turn.stable
    assert np.sign(turn.curvature) == sign  # c0 > 0 turns right (curvature < 0)
    assert np.sign(turn.theta) == -sign  # leaning into the turn
    assert turn.delta == c0 - 4.0 * turn.theta


@pytest.mark.parametrize(("c0", "omega0"), [(0.0, 6.0), (0.1, 7.0), (-0.3, 9.0), (0.05, 4.0)])
def test_equilibria_residuals(bike, c0, omega0):
    eqs = stability.equilibria(bike, c0, -4.0, omega0)
    assert eqs
    for e in eqs:
        assert abs(e.theta) < 1.0 and abs(e.delta) < 1.5
        assert abs(residual(bike, e.theta, e.delta, omega0)) < 1e-10
        v_dot = LinearLawSystem(bike, -4.0, c0, omega0).rhs(0.0, (e.theta, 0.0))
        assert np.all(np.abs(v_dot) < 1e-9)
    thetas = [abs(e.theta) for e in eqs]
    assert thetas == sorted(thetas)


def test_equilibria_none_and_errors(bike):
    assert stability.equilibria(bike, 2.0, 0.0, 7.0) == []
    with pytest.raises(ValueError, match="omega0"):
        stability.equilibria(bike, 0.0, -4.0, 0.0)


# -- equilibria of the modified law ----------------------------------------------------------
def test_equilibria_modified(bike):
    c1, omega0 = -4.0, 7.0
    eqs = stability.equilibria_modified(bike, c1, omega0, 0.1, 0.1, 0.5)
    assert eqs
    for e in eqs:
        assert e.delta == 0.5
        assert e.c0 == 0.5 - c1 * e.theta
        assert abs(residual(bike, e.theta, 0.5, omega0)) < 1e-10
        system = ModifiedLawSystem(bike, c1, omega0, 0.1, 0.1, 0.5)
        assert np.all(np.abs(system.rhs(0.0, (e.theta, 0.0, e.c0))) < 1e-9)
    main = eqs[0]
    assert main.theta < 0 and main.curvature > 0  # steering left, leaning left
    assert main.stable == all(re < 0 for re, _ in main.eigenvalues)
    assert len(main.eigenvalues) == 3


def test_equilibria_modified_upright_is_exact(bike):
    eqs = stability.equilibria_modified(bike, -4.0, 7.0, 0.1, 0.1, 0.0)
    assert eqs[0].theta == 0.0 and eqs[0].c0 == 0.0 and eqs[0].radius is None


@pytest.mark.parametrize(("eps", "delta1"), [(0.0, 0.1), (0.1, 0.0), (-1.0, 0.1)])
def test_equilibria_modified_rejects_bad_rates(bike, eps, delta1):
    with pytest.raises(ValueError):
        stability.equilibria_modified(bike, -4.0, 7.0, eps, delta1, 0.1)


# -- drift -------------------------------------------------------------------------------------
@pytest.mark.parametrize("c0", [0.1, -0.2])
def test_drift_recovers_offset(bike, c0):
    omega0 = 8.0
    steady = stability.equilibria(bike, c0, -4.0, omega0)[0]
    result = stability.drift(bike, steady.delta, steady.theta + 0.03, omega0)
    assert result.theta == pytest.approx(steady.theta, abs=1e-12)
    assert result.drift == pytest.approx(0.03, abs=1e-9)


def test_drift_straight_running(bike):
    assert stability.drift(bike, 0.0, 0.01, 7.0) == stability.Drift(theta=0.0, drift=0.01)


# -- Jacobians and Hurwitz ---------------------------------------------------------------------
@pytest.mark.parametrize("v", [(0.05, 0.1), (-0.12, 0.3), (0.2, -0.4)])
def test_linear_law_jacobian_matches_finite_differences(bike, v):
    system = LinearLawSystem(bike, -4.0, 0.05, 7.0)
    J = system.jacobian(v)
    J_fd = central_jacobian(system.rhs, v)
    assert np.allclose(J, J_fd, rtol=1e-6, atol=1e-6 * np.abs(J).max())


@pytest.mark.parametrize("v", [(0.05, 0.1, 0.02), (-0.08, 0.3, -0.05), (0.01, -0.2, 0.3)])
def test_modified_law_jacobian_matches_finite_differences(bike, v):
    system = ModifiedLawSystem(bike, -4.0, 7.0, 0.2, 0.5, 0.1)
    delta = -4.0 * v[0] + v[2]
    assert abs(delta - 0.1) < 0.5  # inside the saturation's linear branch
    J = system.jacobian(v)
    J_fd = central_jacobian(system.rhs, v)
    assert np.allclose(J, J_fd, rtol=1e-6, atol=1e-6 * np.abs(J).max())


@pytest.mark.parametrize("v", [(0.0, 0.0), (0.2, 0.0), (-0.35, 0.0)])
def test_linear_law_jacobian_at_rest_states(bike, v):
    # theta_dot = 0: the velocity-quadratic partials do not enter
    system = LinearLawSystem(bike, -4.0, 0.05, 7.0)
    J = system.jacobian(v)
    assert np.allclose(J, central_jacobian(system.rhs, v), rtol=1e-6, atol=1e-6 * np.abs(J).max())


def test_hurwitz_coefficients(bike):
    c1, omega0, eps, delta1 = -4.0, 7.0, 0.1, 0.4
    a = np.array(stability.hurwitz_upright(bike, c1, omega0, eps, delta1))
    system = ModifiedLawSystem(bike, c1, omega0, eps, delta1, 0.0)
    J = system.jacobian((0.0, 0.0, 0.0))
    assert a[0] == 1.0
    assert np.allclose(a, np.poly(J), rtol=0, atol=1e-10)
    a_fd = np.poly(central_jacobian(system.rhs, (0.0, 0.0, 0.0)))
    assert np.allclose(a, a_fd, rtol=1e-6, atol=1e-6)


def test_characteristic_coefficients_general_matrix():
    J = np.random.default_rng(3).normal(size=(3, 3))
    assert np.allclose(stability.characteristic_coefficients(J), np.poly(J), atol=1e-12)


def test_alpha1_separates_stable_and_unstable(bike):
    c1, omega0, delta1 = -4.0, 7.0, 0.2
    k = stability.alpha1(bike, c1, omega0)
    assert 0 < k < math.inf
    for factor, stable in ((0.99, True), (1.01, False), (0.01, True)):
        eps = factor * k * delta1
        J = ModifiedLawSystem(bike, c1, omega0, eps, delta1).jacobian((0.0, 0.0, 0.0))
        assert (np.max(np.linalg.eigvals(J).real) < 0) == stable
        a0, a1, a2, a3 = stability.hurwitz_upright(bike, c1, omega0, eps, delta1)
        assert (a1 > 0 and a3 > 0 and a1 * a2 > a0 * a3) == stable
    # at alpha1 a complex pair sits on the imaginary axis
    J = ModifiedLawSystem(bike, c1, omega0, k * delta1, delta1).jacobian((0.0, 0.0, 0.0))
    ev = np.linalg.eigvals(J)
    crossing = ev[np.argmax(ev.real)]
    assert abs(crossing.real) < 1e-9 and abs(crossing.imag) > 0.1


def test_alpha1_needs_stable_upright(bike):
    with pytest.raises(ValueError, match="not stable"):
        stability.alpha1(bike, -4.0, 6.0)


@pytest.mark.parametrize("v", [(0.1, 0.2), (-0.3, 0.5), (0.02, -1.0)])
def test_lateral_symmetry_2d(bike, v):
    system = LinearLawSystem(bike, -4.0, 0.0, 7.0)
    v = np.array(v)
    assert np.allclose(system.rhs(0.0, -v), -system.rhs(0.0, v), rtol=0, atol=1e-12)


@pytest.mark.parametrize("v", [(0.1, 0.2, 0.05), (-0.3, 0.5, 0.4), (0.02, -1.0, -0.1)])
def test_lateral_symmetry_3d(bike, v):
    system = ModifiedLawSystem(bike, -4.0, 7.0, 0.1, 0.2, 0.0)
    v = np.array(v)
    assert np.allclose(system.rhs(0.0, -v), -system.rhs(0.0, v), rtol=0, atol=1e-12)


# -- region map ----------------------------------------------------------------------------
def test_region_map_definitions(bike):
    """I: c1 < 0 above omega_c; II: c1 > 0 backward, below c1*; III: c1 > 0 forward, beyond
    c1* (the study's regions of upright stable running); the rest unstable."""
    c1_star = -np.divide(*bike.lean_row(0.0, 0.0)[:2])
    c1s = np.array([-4.0, 21.0, c1_star + 10.0])
    result = stability.region_map(bike, c1s, [-15.0, -0.5, 0.5, 6.0, 7.0, 15.0])
    assert result.c1_star == pytest.approx(c1_star, rel=1e-14)
    region = result.region
    assert list(region[0]) == ["unstable"] * 4 + ["I", "I"]  # omega_c(-4) = 6.27 rad/s
    assert list(region[1]) == ["unstable", "II"] + ["unstable"] * 4
    assert list(region[2]) == ["unstable"] * 3 + ["III"] * 3  # above the stiffness boundary
    assert result.summary["II"] == stability.RegionSummary(
        points=1, c1_min=21.0, c1_max=21.0, omega0_min=-0.5, omega0_max=-0.5)
    assert set(result.definitions) == {"I", "II", "III"}


def test_region_ii_backward_running(bike):
    """c1 = 21, omega0 = -0.5 rad/s is stable with eigenvalues about -0.32 and -64.8 (the
    2-D system's Jacobian); Region II lies between the zero-speed stiffness root and c1*, at
    backward speeds down to the stiffness boundary at c1* (about -0.98 rad/s)."""
    J = LinearLawSystem(bike, 21.0, 0.0, -0.5).jacobian((0.0, 0.0))
    eig = np.sort(np.linalg.eigvals(J).real)
    assert eig == pytest.approx([-64.85, -0.3176], rel=1e-3)
    extent = stability.region_ii(bike)
    c1_star = stability.singular_gain(bike)
    assert extent.c1_max == pytest.approx(c1_star, rel=1e-14)
    assert extent.c1_min == pytest.approx(19.1437, rel=1e-5)
    assert extent.omega0_min == pytest.approx(-float(stability.stiffness_speed(bike, c1_star)),
                                                 rel=1e-6)
    assert extent.omega0_min == pytest.approx(-0.9775, rel=1e-3)
    # the boundaries against a fine grid (one grid step) and against the eigenvalues
    c1s = np.linspace(18.5, 23.0, 181)
    omegas = np.linspace(-1.5, 0.5, 161)
    grid = stability.region_map(bike, c1s, omegas).summary["II"]
    assert abs(grid.c1_min - extent.c1_min) < c1s[1] - c1s[0]
    assert abs(grid.c1_max - extent.c1_max) < c1s[1] - c1s[0]
    assert abs(grid.omega0_min - extent.omega0_min) < omegas[1] - omegas[0]
    for c1, w in ((19.3, -0.2), (22.1, -0.9), (20.0, -0.3)):
        J = LinearLawSystem(bike, c1, 0.0, w).jacobian((0.0, 0.0))
        assert np.max(np.linalg.eigvals(J).real) < 0, (c1, w)
    for c1, w in ((19.0, -0.2), (22.5, -0.5), (21.0, -1.2), (21.0, 0.5)):
        J = LinearLawSystem(bike, c1, 0.0, w).jacobian((0.0, 0.0))
        assert np.max(np.linalg.eigvals(J).real) > 0, (c1, w)


def test_region_map_agrees_with_eigenvalues(bike):
    c1s = np.linspace(-25.0, 45.0, 15)
    omegas = np.linspace(-20.0, 20.0, 17)
    result = stability.region_map(bike, c1s, omegas)
    c1_star = result.c1_star
    for i, c1 in enumerate(c1s):
        if abs(c1 - c1_star) < 0.5:
            continue
        for j, w in enumerate(omegas):
            J = LinearLawSystem(bike, c1, 0.0, w).jacobian((0.0, 0.0))
            assert bool(result.stable[i, j]) == bool(np.max(np.linalg.eigvals(J).real) < 0)
            if c1 < 0:
                omega_c = stability.critical_speed(bike, c1).omega_c
                assert (result.region[i, j] == "I") == (w > omega_c)
