"""Sampled-data linear theory of the co-simulated loop: plant FMU (servo mode) + controller FMU.

Continuous plant.  The servo-mode plant (``fmu_plant.fmu.plant``) without an active rate or
travel limit, the wheel speed prescribed (phi_r_dot = omega0), linearised about a relative
equilibrium (theta0, delta0) (theta_dot = delta_dot = 0, delta_c = delta0):

    x = (theta, theta_dot, delta, delta_dot),   u = delta_c,   y = theta_measured
    delta_ddot = rate_gain (ref_gain (delta_c - delta) - delta_dot)

with the servo's gains of the generated ``servo_gains`` (ref_gain rate_gain = wn^2,
rate_gain = 2 zeta wn)
    theta_ddot = (P1 - c_1bg s^b s^g - m12 delta_ddot) / m11,   s = (theta_dot, delta_dot, omega0)

The lean row is linearised with the analytic partials ``Bicycle.lean_row_partials``:

    d theta_ddot = [dP1/dr - dc_1bg/dr s^b s^g] dr / m11 - 2 c_1bg s^g ds^b / m11
                   - (m12 / m11) d delta_ddot

at s = (0, 0, omega0), r = (theta, delta) (the terms carrying P1 - c133 omega0^2 or
delta_ddot vanish at the equilibrium).  A constant sensor drift shifts y but not (A, B, C).

Discrete loop.  The master exchanges values at t_k = k h; the plant integrates [t_k, t_k + h]
with its input held (zero-order hold: Ad = expm(A h), Bd = int_0^h expm(A s) ds B, from the
exponential of the augmented matrix [[A, B], [0, 0]] h).  The controller's measured input is
y_{k-d} (loop delay of d samples; d = 0: the controller acts on the current sample, as with
the 'feedthrough' master which sets the controller's input, reads its direct-feedthrough
output and sets the plant's input at the same communication point).  The loop is closed with

    u_k = c1 y_{k-d} + c0_k
    c0_{k+1} = c0_k + expm1(eps h / delta1) (c1 y_{k-d} + c0_k - delta_star)   (law 'modified')

the second line being ``laws.advance_intercept`` in its linear branch (held input over the
step, exact); for the linear law c0 is constant and drops out of the perturbation dynamics.
A Jacobi master reads the controller's output before setting its new input, so it adds
``JACOBI_EXTRA_DELAY`` = 1 sample of delay to the loop: a Jacobi run with a transport delay of
d samples has the spectrum of ``closed_loop_spectral_radius(..., delay_steps=d + 1)``.

Stability of the sampled loop: spectral radius of the closed-loop transition matrix < 1.

A continuous-time cross-check (no sampling) is ``delay_margin_continuous``: with
K(s) = c1 (law 'linear') or c1 s / (s - eps/delta1) (law 'modified', the intercept equation's
linear branch) and G(s) = C (sI - A)^-1 B, a root of 1 - K G e^{-s tau} crosses the imaginary
axis at s = j w only where |K G(j w)| = 1, at tau = arg(K G(j w)) / w (mod 2 pi / w).

The law is a :class:`~fmu_controller.laws.ControlLaw` (its omega0 is the prescribed wheel
speed; its steer_limit is not used: no clip is active about the equilibrium), the servo a
:class:`~fmu_plant.analysis.servo.SteerServo` (its rate_limit and travel are not used).

Units: rad, rad/s, s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

from fmu_controller.laws import ControlLaw
from fmu_plant.analysis.servo import DEFAULT_SERVO, SteerServo
from fmu_plant.analysis.stability import equilibria, equilibria_modified
from fmu_plant.model.generated import whipple as gen
from fmu_plant.model.whipple import Bicycle, LeanRow, LeanRowPartials

#: extra samples of loop delay added by a Jacobi master (the controller's output is read at t_k
#: before its input y_k is set, so the plant receives c1 y_{k-1} + c0)
JACOBI_EXTRA_DELAY = 1

#: |theta_ddot| (rad/s^2) at the linearisation point above which it is not an equilibrium
EQUILIBRIUM_TOL = 1e-8


class LoopEquilibrium(NamedTuple):
    """The loop's relative equilibrium: lean theta, steer delta and the law's intercept
    (rad)."""

    theta: float
    delta: float
    intercept: float



# -- continuous plant ---------------------------------------------------------------------------

def servo_plant_linearisation(bike: Bicycle, theta0: float, delta0: float, omega0: float,
                              servo: SteerServo, tol: float = EQUILIBRIUM_TOL):
    """(A (4 x 4), B (4 x 1), C (1 x 4)) of the servo-mode plant about (theta0, delta0).

    State x = (theta, theta_dot, delta, delta_dot), input delta_c, output theta_measured
    (module docstring); the servo's wn and zeta (its limits are inactive).  Raises ValueError
    if (theta0, delta0) is not a relative equilibrium at omega0: |P1 - c133 omega0^2| / m11 > tol.
    """
    theta0, delta0, w = float(theta0), float(delta0), float(omega0)
    row = LeanRow._make(bike.lean_row(theta0, delta0))
    partials = LeanRowPartials._make(bike.lean_row_partials(theta0, delta0))
    m11, m12 = row.m11, row.m12
    residual = (row.P1 - row.c133 * w * w) / m11
    if not abs(residual) <= tol:
        raise ValueError(f"(theta0, delta0) = ({theta0}, {delta0}) rad is not a relative "
                         f"equilibrium at omega0 = {w} rad/s: theta_ddot = {residual} rad/s^2")
    # r-partials of P1 - c_1bg s s at s = (0, 0, omega0): only c133 contributes
    n_theta = partials.P1_t - partials.c133_t * w * w
    n_delta = partials.P1_d - partials.c133_d * w * w
    r = m12 / m11
    ref_gain, rate_gain = gen.servo_gains(servo.wn, servo.zeta, bike.K)
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[3, 2] = -rate_gain * ref_gain
    A[3, 3] = -rate_gain
    A[1, 0] = n_theta / m11
    A[1, 1] = -2.0 * row.c113 * w / m11
    A[1, 2] = n_delta / m11 - r * A[3, 2]
    A[1, 3] = -2.0 * row.c123 * w / m11 - r * A[3, 3]
    B = np.zeros((4, 1))
    B[3, 0] = rate_gain * ref_gain
    B[1, 0] = -r * B[3, 0]
    C = np.array([[1.0, 0.0, 0.0, 0.0]])
    return A, B, C


def loop_equilibrium(bike: Bicycle, law: ControlLaw, drift: float = 0.0) -> LoopEquilibrium:
    """The loop's relative equilibrium nearest upright at the law's speed omega0, with the
    law acting on theta + drift (drift: the lean sensor's offset, rad).

    Law 'linear': delta = c1 (theta + drift) + c0, the intercept is c0; law 'modified': the
    equilibrium has delta = delta_star and the intercept is the value of c0~ there,
    delta_star - c1 (theta + drift).  Raises ValueError if there is none (|theta| < 1 rad,
    |delta| < 1.5 rad).
    """
    c1, omega0 = law.c1, law.omega0
    if law.law == "modified":
        # eps and delta1 only enter the equilibria's eigenvalues, not their location
        eqs = equilibria_modified(bike, c1, omega0, 1.0, 1.0, law.delta_star)
        if not eqs:
            raise ValueError(f"no relative equilibrium with delta = {law.delta_star} at "
                             f"omega0 = {omega0}")
        theta, delta = float(eqs[0].theta), float(eqs[0].delta)
        return LoopEquilibrium(theta, delta, delta - c1 * (theta + drift))
    c0 = law.c0 + c1 * drift
    eqs = equilibria(bike, c0, c1, omega0)
    if not eqs:
        raise ValueError(f"no relative equilibrium at c1 = {c1}, c0 = {c0}, omega0 = {omega0}")
    return LoopEquilibrium(float(eqs[0].theta), float(eqs[0].delta), law.c0)


def continuous_closed_loop(A, B, C, law: ControlLaw):
    """State matrix of the continuous loop u = c1 y + c0 (no delay, no sampling).

    Law 'modified' appends the intercept state: c0_dot = (eps/delta1) (c1 y + c0 - delta_star).
    """
    c1 = law.c1
    n = A.shape[0]
    Acl = A + c1 * B @ C
    if law.law == "linear":
        return Acl
    k = law.eps / law.delta1
    out = np.zeros((n + 1, n + 1))
    out[:n, :n] = Acl
    out[:n, n] = B[:, 0]
    out[n, :n] = k * c1 * C[0]
    out[n, n] = k
    return out


# -- sampled loop -------------------------------------------------------------------------------

def zoh(A, B, h: float):
    """(Ad, Bd): zero-order-hold discretisation at step h (s), exact (matrix exponential)."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]


def closed_loop_matrix(A, B, C, law: ControlLaw, h: float, delay_steps: int = 0):
    """Transition matrix of the sampled closed loop (module docstring).

    State z_k = (x_k, y_{k-1}, ..., y_{k-d}, [c0_k]) (d = delay_steps registers; the intercept
    perturbation for law 'modified').
    """
    d = int(delay_steps)
    if d != delay_steps or d < 0:
        raise ValueError(f"delay_steps = {delay_steps!r}: must be an integer >= 0")
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"h = {h!r}: must be finite and > 0")
    Ad, Bd = zoh(A, B, h)
    n = A.shape[0]
    modified = law.law == "modified"
    N = n + d + (1 if modified else 0)
    T = np.zeros((N, N))
    T[:n, :n] = Ad
    # the controller's measured input y_{k-d} as a row over z_k
    y_row = np.zeros(N)
    if d == 0:
        y_row[:n] = C[0]
    else:
        y_row[n + d - 1] = 1.0
        T[n, :n] = C[0]  # y_{k} -> register 1
        for i in range(1, d):
            T[n + i, n + i - 1] = 1.0
    u_row = law.c1 * y_row
    if modified:
        ic = N - 1
        u_row = u_row.copy()
        u_row[ic] += 1.0
        g = math.expm1(law.eps * h / law.delta1)
        T[ic] = g * u_row
        T[ic, ic] += 1.0
    T[:n] += Bd @ u_row[None, :]
    return T


def spectral_radius(T) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(T))))


def closed_loop_spectral_radius(A, B, C, law: ControlLaw, h: float,
                                delay_steps: int = 0) -> float:
    """Spectral radius of the sampled closed loop: < 1 iff the co-simulated loop is stable.

    h: communication step (s); delay_steps: loop delay in samples (add JACOBI_EXTRA_DELAY for a
    Jacobi master); law 'modified' includes the intercept with rate eps (rad/s), scale delta1.
    """
    return spectral_radius(closed_loop_matrix(A, B, C, law, h, delay_steps))


# -- maps and critical delays -----------------------------------------------------------------

def loop_model(bike: Bicycle, law: ControlLaw, servo: SteerServo = DEFAULT_SERVO,
               drift: float = 0.0):
    """(A, B, C) about the loop's equilibrium nearest upright (:func:`loop_equilibrium`) at the
    law's speed omega0.

    Law 'linear': delta = c1 (theta + drift) + c0; law 'modified': the equilibrium has
    delta = delta_star (the law's c0 is then not used).
    """
    theta0, delta0, _ = loop_equilibrium(bike, law, drift)
    return servo_plant_linearisation(bike, theta0, delta0, law.omega0, servo)


def stability_map(bike: Bicycle, law: ControlLaw, servo: SteerServo, steps: Sequence[float],
                  delays: Sequence[float], drift: float = 0.0,
                  extra_delay_steps: int = 0) -> np.ndarray:
    """Spectral radii rho[i, j] at communication step steps[i] (s) and loop delay delays[j] (s).

    The delay is rounded to a whole number of steps, d = round(delay / h), plus
    extra_delay_steps (JACOBI_EXTRA_DELAY for a Jacobi master).  Stable where rho < 1.
    """
    A, B, C = loop_model(bike, law, servo, drift)
    rho = np.empty((len(steps), len(delays)))
    for i, h in enumerate(steps):
        for j, tau in enumerate(delays):
            d = round(tau / h) + int(extra_delay_steps)
            rho[i, j] = closed_loop_spectral_radius(A, B, C, law, h, d)
    return rho


def critical_delay_steps(A, B, C, law: ControlLaw, h: float, max_steps: int = 4000) -> int:
    """Largest d such that the sampled loop is stable with delays 0..d found by doubling and
    bisection (the first stability loss; -1 if unstable at d = 0, max_steps if still stable).

    Bisection assumes stability is lost once; ``critical_delay`` checks the neighbours.
    """
    def stable(d):
        return closed_loop_spectral_radius(A, B, C, law, h, d) < 1.0

    if not stable(0):
        return -1
    lo, hi = 0, 1
    while stable(hi):
        lo = hi
        if hi >= max_steps:
            return max_steps
        hi = min(2 * hi, max_steps)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo


def critical_delay(bike: Bicycle, law: ControlLaw, servo: SteerServo = DEFAULT_SERVO,
                   h: float = 1e-3, drift: float = 0.0, max_delay: float = 2.0) -> float:
    """Largest stable loop delay (s) of the sampled loop at step h: d* h with d* from
    ``critical_delay_steps`` (the true boundary lies in [d* h, (d* + 1) h)).

    nan if the loop is unstable at zero delay, inf if it is stable up to max_delay.
    """
    A, B, C = loop_model(bike, law, servo, drift)
    max_steps = max(1, math.ceil(max_delay / h))
    d = critical_delay_steps(A, B, C, law, h, max_steps)
    if d < 0:
        return math.nan
    if d >= max_steps:
        return math.inf
    return d * h


def critical_delay_vs_speed(bike: Bicycle, law: ControlLaw, omegas: Sequence[float],
                            servo: SteerServo = DEFAULT_SERVO, h: float = 1e-3,
                            drift: float = 0.0, max_delay: float = 2.0) -> np.ndarray:
    """critical_delay at each rear-wheel speed in omegas (rad/s, > 0; the law's omega0 is not
    used) (nan where unstable at d = 0)."""
    return np.array([critical_delay(bike, replace(law, omega0=float(w)), servo, h, drift,
                                    max_delay) for w in omegas])


def delay_margin_continuous(A, B, C, law: ControlLaw, w_max: float = 1e3,
                            n: int = 20000) -> float:
    """Smallest continuous loop delay tau (s) at which a root of 1 - K(s) G(s) e^{-s tau}
    reaches the imaginary axis (module docstring); inf if |K G(j w)| never crosses 1 on
    (0, w_max].  The zero-delay loop must be stable (not checked here)."""
    c1, linear = law.c1, law.law == "linear"
    k = 0.0 if linear else law.eps / law.delta1

    def L(w):
        s = 1j * w
        G = (C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B))[0, 0]
        K = c1 if linear else c1 * s / (s - k)
        return K * G

    ws = np.geomspace(1e-4, w_max, n)
    mag = np.array([abs(L(w)) for w in ws]) - 1.0
    taus = []
    for w0, w1, m0, m1 in zip(ws, ws[1:], mag, mag[1:]):
        if m0 == 0.0 or m0 * m1 < 0.0:
            wc = w0 if m0 == 0.0 else brentq(lambda w: abs(L(w)) - 1.0, w0, w1, xtol=1e-13)
            taus.append((np.angle(L(wc)) % (2.0 * math.pi)) / wc)
    return min(taus) if taus else math.inf
