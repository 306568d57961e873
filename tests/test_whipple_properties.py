"""Properties of the nonlinear Whipple model: energy, mirror symmetry, pitch, derivatives, kinematics."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmu_plant.model.generated import whipple as gen
from fmu_plant.model.params import benchmark, paper
from fmu_plant.model.whipple import Bicycle

SETS = {"benchmark": benchmark, "paper": paper}
S3 = np.array([-1.0, -1.0, 1.0])  # left-right mirror: lean and steer odd, rear-wheel angle even


@pytest.fixture(params=sorted(SETS))
def bike(request):
    return Bicycle(SETS[request.param]())


def _random_states(n, seed=0):
    """n configurations (theta, delta) with |theta| < 0.8 rad, |delta| < 1 rad."""
    rng = np.random.default_rng(seed)
    return list(zip(rng.uniform(-0.8, 0.8, n), rng.uniform(-1.0, 1.0, n)))


# -- energy ------------------------------------------------------------------------------------


def _simulate(bike, x0, tau, t_end):
    """Integrate (theta, delta, theta_dot, delta_dot, phi_r_dot, work of tau); energy at 501 times."""
    tau = np.asarray(tau, dtype=float)

    def rhs(t, x):
        u = x[2:5]
        return np.concatenate([u[:2], bike.accelerations(x[0], x[1], u, tau), [tau @ u]])

    sol = solve_ivp(rhs, (0.0, t_end), [*x0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=np.linspace(0.0, t_end, 501))
    assert sol.success, sol.message
    energy = np.array([bike.energy(x[0], x[1], x[2:5]) for x in sol.y.T])
    return sol, energy


# Large-lean initial states (theta, delta, theta_dot, delta_dot, phi_r_dot) at rear-wheel speeds
# inside the self-stable ranges (benchmark 14.3..20.1 rad/s, paper 10.3..20.5 rad/s).  The
# benchmark starts steered into the lean: steered out of it (delta = +0.2) it falls and
# jackknifes (delta < -1.2 rad) within 0.5 s.
ENERGY_CASES = {
    "benchmark": (0.3, -0.2, 0.5, -0.3, 15.0),
    "paper": (0.3, 0.2, 0.5, -0.3, 15.0),
}


@pytest.mark.parametrize("name", sorted(ENERGY_CASES))
def test_energy_is_conserved_without_torques(name):
    bike = Bicycle(SETS[name]())
    sol, energy = _simulate(bike, ENERGY_CASES[name], (0.0, 0.0, 0.0), 5.0)
    assert np.max(np.abs(sol.y[0])) < 0.7 and np.max(np.abs(sol.y[1])) < 0.6, "the bicycle fell"
    drift = np.max(np.abs(energy - energy[0])) / abs(energy[0])
    assert drift < 1e-9, f"relative energy drift {drift:.3g}"


def test_steer_torque_changes_energy_by_its_work():
    bike = Bicycle(benchmark())
    sol, energy = _simulate(bike, ENERGY_CASES["benchmark"], (0.0, 1.0, 0.0), 1.0)
    assert np.max(np.abs(sol.y[1])) < 0.6, "the bicycle fell"
    change = np.max(np.abs(energy - energy[0])) / abs(energy[0])
    assert change > 1e-6, f"a steer torque of 1 N m changed the energy by only {change:.3g}"
    balance = np.max(np.abs(energy - energy[0] - sol.y[5])) / abs(energy[0])
    assert balance < 1e-9, f"E - E0 - work: {balance:.3g} (relative)"


# -- lateral symmetry ----------------------------------------------------------------------------


@pytest.mark.parametrize(("theta", "delta"), _random_states(5, seed=1))
def test_mirror_symmetry(bike, theta, delta):
    M, C, P = bike.equations(theta, delta)
    Mm, Cm, Pm = bike.equations(-theta, -delta)
    mirror = S3[:, None, None] * S3[None, :, None] * S3[None, None, :]
    for name, got, want in [
        ("M", Mm, np.outer(S3, S3) * M), ("P", Pm, S3 * P), ("C", Cm, mirror * C),
    ]:  # fmt: skip
        err = np.max(np.abs(got - want)) / np.max(np.abs(want))
        assert err < 1e-12, f"{name}(-r) vs mirrored {name}(r): relative error {err:.3g}"
    assert abs(bike.pitch(-theta, -delta) - bike.pitch(theta, delta)) < 1e-12


# -- pitch ---------------------------------------------------------------------------------------


def test_pitch_is_zero_without_steer(bike):
    for theta in np.linspace(-1.2, 1.2, 25):
        assert abs(bike.pitch(theta, 0.0)) < 1e-14, theta


@pytest.mark.parametrize(("theta", "delta"), _random_states(4, seed=2))
def test_front_contact_on_ground_at_the_pitch(bike, theta, delta):
    mu = bike.pitch(theta, delta)
    trig = (math.sin(theta), math.cos(theta), math.sin(delta), math.cos(delta),
            math.sin(mu), math.cos(mu))  # fmt: skip
    height, _ = gen.pitch_residual(*trig, bike.K)
    assert abs(height) < 1e-14, height


@pytest.mark.parametrize(("theta", "delta"), _random_states(4, seed=3))
def test_pitch_partials_against_finite_differences(bike, theta, delta):
    trig, partials = bike.configuration(theta, delta)
    mu = bike.pitch
    h, H = 1e-5, 2e-4  # steps (rad) for the first and second differences
    first = [
        (mu(theta + h, delta) - mu(theta - h, delta)) / (2 * h),
        (mu(theta, delta + h) - mu(theta, delta - h)) / (2 * h),
    ]
    mu0 = mu(theta, delta)
    second = [
        (mu(theta + H, delta) - 2 * mu0 + mu(theta - H, delta)) / H**2,
        (mu(theta + H, delta + H) - mu(theta + H, delta - H)
         - mu(theta - H, delta + H) + mu(theta - H, delta - H)) / (4 * H**2),
        (mu(theta, delta + H) - 2 * mu0 + mu(theta, delta - H)) / H**2,
    ]  # fmt: skip
    err = np.abs(np.array(first + second) - partials)
    assert np.all(err < 1e-7), f"|error| of (mu_t, mu_d, mu_tt, mu_td, mu_dd): {err}"

    def second_partials(t, d):  # (mu_tt, mu_td, mu_dd)
        return np.array(bike.configuration(t, d)[1][2:])

    d_t = (second_partials(theta + h, delta) - second_partials(theta - h, delta)) / (2 * h)
    d_d = (second_partials(theta, delta + h) - second_partials(theta, delta - h)) / (2 * h)
    mu_ttt, mu_ttd, mu_tdd, mu_ddd = gen.pitch_partials_3(*trig, *partials, bike.K)
    for got, fd in [(mu_ttt, d_t[0]), (mu_ttd, d_t[1]), (mu_ttd, d_d[0]),
                    (mu_tdd, d_t[2]), (mu_tdd, d_d[1]), (mu_ddd, d_d[2])]:  # fmt: skip
        assert abs(got - fd) < 1e-6, (got, fd)


# -- lean row and its derivatives ------------------------------------------------------------------


def _lean_row_of_equations(bike, theta, delta):
    M, C, P = bike.equations(theta, delta)
    return np.array([M[0, 0], M[0, 1], P[0],
                     C[0, 0, 0], C[0, 0, 1], C[0, 0, 2], C[0, 1, 1], C[0, 1, 2], C[0, 2, 2]])  # fmt: skip


@pytest.mark.parametrize(("theta", "delta"), _random_states(4, seed=4))
def test_lean_row_matches_equations(bike, theta, delta):
    np.testing.assert_allclose(
        bike.lean_row(theta, delta), _lean_row_of_equations(bike, theta, delta),
        rtol=1e-13, atol=1e-14,
    )  # fmt: skip


@pytest.mark.parametrize(("theta", "delta"), _random_states(4, seed=5))
def test_lean_row_partials_against_finite_differences(bike, theta, delta):
    h = 1e-5

    def row(t, d):
        return np.array(bike.lean_row(t, d))

    fd = np.concatenate([
        (row(theta + h, delta) - row(theta - h, delta)) / (2 * h),
        (row(theta, delta + h) - row(theta, delta - h)) / (2 * h),
    ])  # fmt: skip
    np.testing.assert_allclose(bike.lean_row_partials(theta, delta), fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize(("theta", "delta"), _random_states(4, seed=6))
def test_lean_row_complex_step_equals_partials(bike, theta, delta):
    step = 1e-30
    cs = np.concatenate([
        np.array(bike.lean_row(theta + step * 1j, delta)).imag / step,
        np.array(bike.lean_row(theta, delta + step * 1j)).imag / step,
    ])  # fmt: skip
    np.testing.assert_allclose(cs, bike.lean_row_partials(theta, delta), rtol=1e-10, atol=1e-13)


def test_lean_row_batch_equals_scalar(bike):
    rng = np.random.default_rng(7)
    theta, delta = rng.uniform(-0.8, 0.8, 1000), rng.uniform(-1.0, 1.0, 1000)
    batch = np.array(bike.lean_row(theta, delta))
    assert batch.shape == (9, 1000)
    scalar = np.array([bike.lean_row(float(t), float(d)) for t, d in zip(theta, delta)]).T
    # per output, relative to its largest magnitude over the batch (entries pass through zero)
    err = np.max(np.abs(batch - scalar), axis=1) / np.max(np.abs(scalar), axis=1)
    assert np.all(err < 1e-13), err


# -- kinematics ------------------------------------------------------------------------------------


def test_front_contact_upright(bike):
    x, y = bike.front_contact(0.0, 0.0)
    assert abs(x - bike.params.w) < 1e-14 and abs(y) < 1e-14, (x, y)


def test_yaw_rate_of_small_steer(bike):
    """psi_dot = v delta cos(lambda) / w upright; steer left (delta > 0) turns left (psi_dot > 0)."""
    p, delta, omega = bike.params, 1e-6, 15.0
    psi_dot = bike.rates(0.0, delta, (0.0, 0.0, omega))["yaw_rate"]
    expected = p.R_r * omega * delta * math.cos(p.lambda_) / p.w
    assert psi_dot > 0
    assert abs(psi_dot / expected - 1) < 1e-5, (psi_dot, expected)
