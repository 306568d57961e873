"""Second critical speed, first Lyapunov coefficient and limit cycle of the modified law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_controller.laws import ControlLaw
from fmu_plant.analysis import hopf as H
from fmu_plant.analysis.stability import critical_speed
from fmu_plant.model.params import get_parameters
from fmu_plant.model.whipple import Bicycle

C1, EPS, DELTA1 = -4.0, 0.01, 0.05


def modified(omega0=15.0, eps=EPS, delta1=DELTA1, c1=C1):
    """The modified law (delta_star = 0) at speed omega0."""
    return ControlLaw("modified", c1=c1, omega0=omega0, eps=eps, delta1=delta1)


@pytest.fixture(scope="module")
def bike():
    return Bicycle(get_parameters("paper"))


@pytest.fixture(scope="module")
def info(bike):
    return H.hopf(bike, modified())


# -- Lyapunov coefficient on systems with a known answer -----------------------------------
def normal_form(a, mu=0.0):
    def field(v):
        x, y = v[0], v[1]
        r2 = x * x + y * y
        return np.array([mu * x - y + a * x * r2, x + mu * y + a * y * r2])
    return field


@pytest.mark.parametrize("a", [-1.0, 0.5])
def test_lyapunov_normal_form(a):
    """With <q, q> = 1, z = <p, x> = (x + i y) / sqrt(2): z' = i z + 2a z |z|^2, so l1 = 2a.

    (l1 scales with |q|^2; the value a belongs to the normalisation |q|^2 = 1/2, z = x + i y.)
    """
    A = np.array([[0.0, -1.0], [1.0, 0.0]])
    l1 = H.first_lyapunov_coefficient(normal_form(a), np.zeros(2), A)
    assert l1 == pytest.approx(2 * a, abs=1e-6)


@pytest.mark.parametrize("a", [-1.0, 0.5])
def test_lyapunov_3d_embedding_and_rotation(a):
    planar = normal_form(a)

    def field(v):
        return np.array([*planar(v[:2]), -2.0 * v[2]])

    A = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -2.0]])
    assert H.first_lyapunov_coefficient(field, np.zeros(3), A) == pytest.approx(2 * a, abs=1e-6)
    # an orthogonal change of coordinates keeps <q, q> = 1, hence l1; also shift x0
    Q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    x0 = np.array([0.3, -0.2, 0.1])

    def rotated(v):
        return Q @ field(Q.T @ (v - x0))

    l1 = H.first_lyapunov_coefficient(rotated, x0, Q @ A @ Q.T)
    assert l1 == pytest.approx(2 * a, abs=1e-6)


def test_lyapunov_quadratic_terms():
    """x' = -y + x^2 + xy, y' = x + x^2 + y^2: the Guckenheimer-Holmes formula (omega = 1)
    a = [f_xy (f_xx + f_yy) - g_xy (g_xx + g_yy) - f_xx g_xx + f_yy g_yy] / 16 = -1/8,
    i.e. l1 = 2a = -1/4 with <q, q> = 1 (exercises the B terms of the formula)."""
    def field(v):
        x, y = v
        return np.array([-y + x * x + x * y, x + x * x + y * y])

    A = np.array([[0.0, -1.0], [1.0, 0.0]])
    assert H.first_lyapunov_coefficient(field, np.zeros(2), A) == pytest.approx(-0.25, abs=1e-6)


def test_lyapunov_needs_imaginary_pair():
    with pytest.raises(ValueError, match="imaginary axis"):
        H.first_lyapunov_coefficient(normal_form(-1.0), np.zeros(2),
                                     np.array([[0.1, -1.0], [1.0, 0.1]]))


# -- second critical speed ----------------------------------------------------------------
def test_second_critical_speed(bike, info):
    omega_c = critical_speed(bike, C1).omega_c
    w = H.second_critical_speed(bike, modified())
    assert w == info.omega_c_tilde
    assert omega_c < w < H.OMEGA_MAX
    A = H.upright_jacobian(bike, modified(w))
    a3, a2, a1, a0 = np.poly(A).real
    assert a0 > 0 and a2 > 0
    assert abs(a1 * a2 - a0 * a3) < 1e-9 * a1 * a2
    eig = np.linalg.eigvals(A)
    pair = eig[np.argmax(eig.imag)]
    assert abs(pair.real) < 1e-10
    assert info.frequency == pytest.approx(pair.imag, rel=1e-12)
    assert info.frequency == pytest.approx(math.sqrt(a1), rel=1e-9)
    # unstable just below, stable just above; only eps / delta1 enters the linearisation
    for dw, sign in ((-1e-3, 1), (1e-3, -1)):
        e = np.linalg.eigvals(H.upright_jacobian(bike, modified(w + dw)))
        assert sign * e.real.max() > 0
    assert H.second_critical_speed(bike, modified(eps=10 * EPS, delta1=10 * DELTA1)) == pytest.approx(w, rel=1e-12)
    assert info.crossing_rate < 0


def test_second_critical_speed_matches_stability_module(bike, info):
    from fmu_plant.analysis import stability
    w = info.omega_c_tilde

    def margin(omega0):  # their convention: a0 s^3 + a1 s^2 + a2 s + a3, a0 = 1
        a0, a1, a2, a3 = stability.hurwitz_upright(bike, C1, omega0, EPS, DELTA1)
        return a1 * a2 - a0 * a3

    assert abs(margin(w)) < 1e-9
    assert margin(w - 1e-3) < 0 < margin(w + 1e-3)
    k = EPS / DELTA1
    assert stability.alpha1(bike, C1, w + 1e-3) > k


def test_second_critical_speed_errors(bike, info):
    with pytest.raises(ValueError, match="no Hopf crossing"):
        H.second_critical_speed(bike, modified(), omega_max=info.omega_c_tilde - 1e-3)
    with pytest.raises(ValueError, match="c1"):
        H.second_critical_speed(bike, modified(c1=1.0))
    with pytest.raises(ValueError, match="eps = -0.01 is out of range; allowed: finite and > 0"):
        H.second_critical_speed(bike, modified(eps=-EPS))


# -- Hopf point of the bicycle ------------------------------------------------------------
def test_hopf_paper(info):
    assert info.supercritical is True
    assert info.lyapunov < 0
    assert info.omega_c_tilde > info.omega_c


def test_lyapunov_step_sizes_agree(bike, info):
    w = info.omega_c_tilde
    A = H.upright_jacobian(bike, modified(w))
    field = H.smooth_field(bike, modified(w))
    l1 = H.first_lyapunov_coefficient(field, np.zeros(3), A, h_b=1e-4, h_c=1e-3)
    l1_half = H.first_lyapunov_coefficient(field, np.zeros(3), A, h_b=5e-5, h_c=5e-4)
    assert l1 == pytest.approx(info.lyapunov, rel=1e-12)
    assert l1_half == pytest.approx(l1, rel=2e-5)
    # the stencil of the default steps stays inside the linear branch |delta| < delta1
    assert (abs(C1) + 1.0) * 3.0 * H.H_C < DELTA1


# -- limit cycle --------------------------------------------------------------------------
@pytest.mark.slow
def test_limit_cycle_paper(bike, info):
    """The study's scenario: below omega_c (and omega~_c) the saturated law oscillates.

    The amplitudes and the period are regression pins (this code's own measurement, not
    published values): the validation is the normal-form test below and the Hopf analysis.
    """
    lc = H.limit_cycle(bike, modified(6.0))
    assert lc.theta_amplitude == pytest.approx(0.1301, rel=2e-3)
    assert lc.delta_amplitude == pytest.approx(0.4899, rel=2e-3)
    assert lc.c0_amplitude == pytest.approx(0.07107, rel=2e-3)
    assert lc.period == pytest.approx(29.03, rel=2e-3)
    assert lc.delta_amplitude > DELTA1  # the saturation is active on this cycle
    # the same attractor from the other side and after a longer transient
    other = H.limit_cycle(bike, modified(6.0), t_transient=600.0, initial=(-2e-3, 0, 0))
    for key in ("theta_amplitude", "delta_amplitude", "c0_amplitude", "period"):
        assert getattr(other, key) == pytest.approx(getattr(lc, key), rel=2e-3)


def _start_on_cycle(bike, omega0, eps, delta1, amplitude):
    eig, vec = np.linalg.eig(H.upright_jacobian(bike, modified(omega0, eps, delta1)))
    q = vec[:, np.argmax(eig.imag)]
    return (q / q[0]).real * amplitude, eig[np.argmax(eig.imag)].real


@pytest.mark.slow
def test_limit_cycle_normal_form(bike, info):
    """amplitude^2 ~ linear in omega~_c - omega0, slope of the normal form, period -> 2pi/w.

    eps and delta1 are scaled by 10 (same eps / delta1, hence the same linearisation and l1)
    so that the saturation stays inactive on these cycles."""
    eps, delta1 = 10 * EPS, 10 * DELTA1
    w_t = info.omega_c_tilde
    ratios, periods = [], []
    for d in (0.01, 0.02, 0.04):
        pred = H.normal_form_amplitude(bike, modified(w_t - d, eps, delta1), info)
        x0, mu = _start_on_cycle(bike, w_t - d, eps, delta1, pred)
        lc = H.limit_cycle(bike, modified(w_t - d, eps, delta1), t_transient=min(3.0 / mu, 400.0),
                           t_measure=60.0, initial=x0)
        assert lc.delta_amplitude < delta1
        ratios.append(lc.theta_amplitude ** 2 / pred**2)
        periods.append(lc.period)
    dev = np.array(ratios) - 1.0
    assert 0 < dev[0] < dev[1] < dev[2] < 0.03
    # the deviation is O(d): doubling d doubles it (amplitude^2 linear in d to leading order)
    assert dev[1] / dev[0] == pytest.approx(2.0, rel=0.1)
    assert dev[2] / dev[1] == pytest.approx(2.0, rel=0.1)
    t0 = 2 * math.pi / info.frequency
    gaps = np.abs(np.array(periods) - t0) / t0
    assert gaps[0] < gaps[1] < gaps[2] and gaps[0] < 5e-4


def test_limit_cycle_normal_form_study_parameters(bike, info):
    """With the study's delta1 the normal form holds only very close to omega~_c."""
    w0 = info.omega_c_tilde - 0.0025
    pred = H.normal_form_amplitude(bike, modified(w0), info)
    x0, _ = _start_on_cycle(bike, w0, EPS, DELTA1, pred)
    lc = H.limit_cycle(bike, modified(w0), t_transient=200.0, initial=x0)
    assert lc.theta_amplitude == pytest.approx(pred, rel=2e-3)


def test_limit_cycle_none_above_second_critical_speed(bike, info):
    with pytest.raises(H.NoLimitCycleError):
        H.limit_cycle(bike, modified(info.omega_c_tilde + 1.0))
