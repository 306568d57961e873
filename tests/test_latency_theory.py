"""Tests of fmu_plant.analysis.sampled_loop (sampled-data theory of the co-simulated loop) and
fmu_plant.analysis.monolithic."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from fmu_controller.laws import ControlLaw, advance_intercept
from fmu_plant.analysis import sampled_loop as L
from fmu_plant.analysis.monolithic import simulate_monolithic
from fmu_plant.analysis.servo import SteerServo
from fmu_plant.analysis.stability import critical_speed, equilibria
from fmu_plant.analysis.systems import LinearLawSystem
from fmu_plant.model.params import get_parameters
from fmu_plant.model.whipple import Bicycle

C1 = -4.0


def lin(omega0, c0=0.0):
    """The linear law delta = C1 theta + c0 at rear-wheel speed omega0."""
    return ControlLaw("linear", c1=C1, c0=c0, omega0=omega0)


@pytest.fixture(scope="module")
def bike():
    return Bicycle(get_parameters("paper"))


def servo_field(bike, omega0, wn, zeta):
    """Nonlinear servo-mode field of x = (theta, theta_dot, delta, delta_dot), input delta_c
    (no rate limit, ideal wheel)."""
    def f(x, delta_c):
        theta, thd, delta, dd = x
        dd_dot = wn * wn * (delta_c - delta) - 2.0 * zeta * wn * dd
        m11, m12, P1, c11, c12, c13, c22, c23, c33 = bike.lean_row(float(theta), float(delta))
        s = (thd, dd, omega0)
        q = (c11 * s[0] ** 2 + c22 * s[1] ** 2 + c33 * s[2] ** 2
             + 2.0 * (c12 * s[0] * s[1] + c13 * s[0] * s[2] + c23 * s[1] * s[2]))
        return np.array([thd, (P1 - q - m12 * dd_dot) / m11, dd, dd_dot])
    return f


def pair_distance(a, b):
    """max over a of the distance to the nearest element of b (and vice versa)."""
    a, b = np.asarray(a), np.asarray(b)
    d = np.abs(a[:, None] - b[None, :])
    return max(d.min(axis=1).max(), d.min(axis=0).max())


# -- continuous linearisation -----------------------------------------------------------------

@pytest.mark.parametrize("c0", [0.0, 0.05])
def test_linearisation_matches_finite_differences(bike, c0):
    omega0, wn, zeta = 7.0, 50.0, 0.8
    eq = equilibria(bike, c0, C1, omega0)[0]
    theta0, delta0 = eq.theta, eq.delta
    if c0:
        assert abs(theta0) > 1e-3  # a turning equilibrium, not upright
    A, B, C = L.servo_plant_linearisation(bike, theta0, delta0, omega0, SteerServo(wn, zeta))
    f = servo_field(bike, omega0, wn, zeta)
    x0 = np.array([theta0, 0.0, delta0, 0.0])
    step = 1e-6
    A_fd = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = step
        A_fd[:, j] = (f(x0 + e, delta0) - f(x0 - e, delta0)) / (2 * step)
    B_fd = (f(x0, delta0 + step) - f(x0, delta0 - step)) / (2 * step)
    scale = np.abs(A).max()
    assert np.allclose(A, A_fd, rtol=1e-6, atol=1e-6 * scale)
    assert np.allclose(B[:, 0], B_fd, rtol=1e-6, atol=1e-6 * scale)
    assert np.array_equal(C, [[1.0, 0.0, 0.0, 0.0]])
    assert np.allclose(f(x0, delta0), 0.0, atol=1e-9)  # it is an equilibrium


def test_linearisation_refuses_a_non_equilibrium(bike):
    with pytest.raises(ValueError, match="not a relative equilibrium"):
        L.servo_plant_linearisation(bike, 0.1, 0.0, 7.0, SteerServo(50.0, 1.0))


def test_ideal_servo_limit_of_the_continuous_loop(bike):
    """wn -> inf: the slow closed-loop eigenvalues tend to those of LinearLawSystem."""
    omega0 = 7.0
    slow = np.linalg.eigvals(LinearLawSystem(bike, C1, 0.0, omega0).jacobian((0.0, 0.0)))
    errors = []
    for wn in (100.0, 1000.0):
        A, B, C = L.loop_model(bike, lin(omega0), SteerServo(wn=wn))
        ev = np.linalg.eigvals(L.continuous_closed_loop(A, B, C, lin(omega0)))
        errors.append(pair_distance(slow, ev[np.argsort(np.abs(ev))[:2]]))
    assert errors[1] < 0.2 * errors[0] and errors[1] < 0.1  # O(1/wn)


# -- sampled loop -----------------------------------------------------------------------------

@pytest.mark.slow
def test_zoh_is_exact(bike):
    # distinct servo poles (zeta = 1: defective)
    A, B, _ = L.loop_model(bike, lin(7.0), SteerServo(zeta=0.8))
    h = 0.01
    Ad, Bd = L.zoh(A, B, h)
    assert pair_distance(np.linalg.eigvals(Ad), np.exp(np.linalg.eigvals(A) * h)) < 1e-12
    s = np.linspace(0.0, h, 2001)  # Bd = int_0^h expm(A s) ds B (Simpson)
    vals = np.array([expm(A * si) @ B[:, 0] for si in s])
    w = np.ones(s.size)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    assert np.allclose(Bd[:, 0], (w[:, None] * vals).sum(axis=0) * (s[1] - s[0]) / 3, rtol=1e-10,
                       atol=1e-12)


@pytest.mark.parametrize("law", ["linear", "modified"])
def test_small_step_maps_to_continuous_eigenvalues(bike, law):
    omega0, eps, delta1 = 8.0, 0.1, 0.1
    ctrl = ControlLaw(law=law, c1=C1, c0=0.0, omega0=omega0, eps=eps, delta1=delta1)
    A, B, C = L.loop_model(bike, ctrl)
    lam = np.linalg.eigvals(L.continuous_closed_loop(A, B, C, ctrl))
    h = 1e-5
    mu = np.linalg.eigvals(L.closed_loop_matrix(A, B, C, ctrl, h, 0))
    assert pair_distance(mu, np.exp(lam * h)) < 1e-6
    # the mismatch is O(h^2): ten times smaller step, about a hundred times smaller error
    e1 = pair_distance(mu, np.exp(lam * h))
    mu2 = np.linalg.eigvals(L.closed_loop_matrix(A, B, C, ctrl, h / 10, 0))
    assert pair_distance(mu2, np.exp(lam * h / 10)) < 0.05 * e1


@pytest.mark.parametrize("law,d", [("linear", 0), ("linear", 3), ("modified", 0),
                                   ("modified", 2)])
def test_transition_matrix_reproduces_the_master_recurrence(bike, law, d):
    """T^k z0 equals the loop stepped as a master does: plant ZOH step with the input held,
    controller fed y_{k-d}, intercept advanced by laws.advance_intercept (linear branch)."""
    omega0, h, eps, delta1 = 7.0, 0.01, 0.1, 0.1
    ctrl = ControlLaw(law=law, c1=C1, c0=0.0, omega0=omega0, eps=eps, delta1=delta1)
    A, B, C = L.loop_model(bike, ctrl)
    Ad, Bd = L.zoh(A, B, h)
    x = np.array([1e-4, 0.0, 0.0, 0.0])
    c0 = 0.0
    history = [0.0] * d + [float(C[0] @ x)]  # y_{k-d} .. y_k, zero before t = 0
    T = L.closed_loop_matrix(A, B, C, ctrl, h, d)
    z = np.concatenate([x, np.zeros(d), [c0] if law == "modified" else []])
    for _ in range(60):
        y_in = history[-1 - d]
        u = C1 * y_in + c0
        c0 = advance_intercept(ctrl, c0, y_in, h)
        x = Ad @ x + Bd[:, 0] * u
        history.append(float(C[0] @ x))
        z = T @ z
        assert np.allclose(z[:4], x, rtol=1e-9, atol=1e-15)
        if law == "modified":
            assert z[-1] == pytest.approx(c0, rel=1e-9, abs=1e-16)


def test_stable_at_small_steps_and_destabilised_by_delay(bike):
    law, servo = lin(7.0), SteerServo(wn=200.0, zeta=1.0)
    A, B, C = L.loop_model(bike, law, servo)
    for h in (1e-3, 1e-2):
        assert L.closed_loop_spectral_radius(A, B, C, law, h, 0) < 1.0
    assert L.closed_loop_spectral_radius(A, B, C, law, 1e-2, 30) > 1.0  # 0.3 s
    rho = L.stability_map(bike, law, servo, [1e-3, 1e-2], [0.0, 0.05, 0.3])
    assert rho.shape == (2, 3)
    assert np.all(rho[:, :2] < 1.0) and np.all(rho[:, 2] > 1.0)
    jacobi = L.stability_map(bike, law, servo, [1e-2], [0.0],
                             extra_delay_steps=L.JACOBI_EXTRA_DELAY)
    assert jacobi[0, 0] == L.closed_loop_spectral_radius(A, B, C, law, 1e-2, 1)


def test_below_the_critical_speed_unstable_for_every_step(bike):
    omega0 = 6.0
    assert omega0 < critical_speed(bike, C1).omega_c
    law = lin(omega0)
    A, B, C = L.loop_model(bike, law)
    assert np.linalg.eigvals(L.continuous_closed_loop(A, B, C, law)).real.max() > 0.0
    for h in np.geomspace(1e-4, 0.2, 12):
        for d in (0, 1, 5):
            assert L.closed_loop_spectral_radius(A, B, C, law, h, d) > 1.0
    assert math.isnan(L.critical_delay(bike, law, h=1e-3))


@pytest.mark.slow
def test_critical_delay_decreases_with_speed_and_matches_the_continuous_margin(bike):
    omegas = [6.5, 7.0, 8.0, 10.0]
    tau = L.critical_delay_vs_speed(bike, lin(7.0), omegas, h=1e-3)
    assert np.all(np.diff(tau) < 0.0)
    assert 0.05 < tau[-1] and tau[0] < 0.25
    for w, t in zip(omegas, tau):
        A, B, C = L.loop_model(bike, lin(w))
        margin = L.delay_margin_continuous(A, B, C, lin(w))
        # sampled loop (ZOH adds about h/2 of delay) vs continuous: within two steps
        assert t <= margin + 1e-9 and margin - t < 2e-3
    # the bisection found the first loss of stability: stable below, unstable just above
    A, B, C = L.loop_model(bike, lin(8.0))
    d = L.critical_delay_steps(A, B, C, lin(8.0), 1e-2)
    rho = [L.closed_loop_spectral_radius(A, B, C, lin(8.0), 1e-2, k) for k in range(d + 3)]
    assert all(r < 1.0 for r in rho[: d + 1]) and all(r > 1.0 for r in rho[d + 1:])


# -- monolithic reference -------------------------------------------------------------------

def test_monolithic_approaches_the_ideal_servo_law(bike):
    omega0, theta0, t_end = 7.0, 0.05, 3.0
    t = np.linspace(0.0, t_end, 61)
    ref = solve_ivp(LinearLawSystem(bike, C1, 0.0, omega0).rhs, (0.0, t_end), [theta0, 0.0],
                    method="DOP853", rtol=1e-11, atol=1e-12, t_eval=t)
    errors = []
    for wn in (50.0, 200.0):
        out = simulate_monolithic(bike, lin(omega0), SteerServo(wn=wn), theta0=theta0,
                                  delta0=C1 * theta0, t_end=t_end, t_eval=t)
        errors.append(np.abs(out["theta"] - ref.y[0]).max())
    assert errors[1] < 0.3 * errors[0] and errors[1] < 1e-3
    assert np.allclose(out["steer_command"], C1 * out["theta"])
    assert np.all(out["x"][1:] > 0.0)  # moving forward


def test_monolithic_small_motion_follows_the_linearisation(bike):
    omega0, wn = 8.0, 50.0
    theta0 = 1e-5
    t = np.linspace(0.0, 2.0, 21)
    out = simulate_monolithic(bike, lin(omega0), SteerServo(wn=wn), theta0=theta0, t_end=2.0,
                              t_eval=t)
    A, B, C = L.loop_model(bike, lin(omega0), SteerServo(wn=wn))
    Acl = L.continuous_closed_loop(A, B, C, lin(omega0))
    x0 = np.array([theta0, 0.0, 0.0, 0.0])
    theta_lin = np.array([(expm(Acl * ti) @ x0)[0] for ti in t])
    assert np.abs(out["theta"] - theta_lin).max() < 1e-4 * theta0 + 1e-12
