"""Hopf bifurcation of upright running under the modified steering law.

The 3-D system v~ = (theta, theta_dot, c0~) of :class:`~fmu_plant.analysis.systems.ModifiedLawSystem`
(delta = c1 theta + c0~, phi_r_dot = omega0, c0~_dot = eps sat((delta - delta_star) / delta1))
has the upright equilibrium v~ = 0 when delta_star = 0.  Its Jacobian there has the
characteristic polynomial a3 s^3 + a2 s^2 + a1 s + a0 (a3 = 1); by Hurwitz it is stable iff
a2 > 0, a0 > 0 and a1 a2 - a0 a3 > 0.  Above the critical speed omega_c of the linear law
(c1 < 0) the term a1 a2 - a0 a3 changes sign at a second critical speed omega~_c > omega_c,
where a complex pair crosses the imaginary axis: a Hopf bifurcation.  Its first Lyapunov
coefficient l1 (Kuznetsov's eq. (3.20)) decides whether it is supercritical (l1 < 0: a stable
limit cycle exists just below omega~_c, where upright is unstable) or subcritical.

The law is a :class:`~fmu_controller.laws.ControlLaw` of law 'modified' with delta_star = 0
(upright running); its c0 and steer_limit are not used (the system has no steer clip, and the
initial state of :func:`limit_cycle` is its own argument).

Units: rad, rad/s; speeds are rear-wheel spin rates omega0 (rad/s).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from fmu_controller.laws import ControlLaw
from fmukit.errors import BikefmuError

from ..model.whipple import Bicycle
from .stability import critical_speed
from .systems import ModifiedLawSystem, lean_acceleration

#: Upper end (rad/s) of the speed range searched for the second critical speed.
OMEGA_MAX = 100.0
#: Finite-difference steps of the second (B) and third (C) derivative stencils.
H_B = 1e-4
H_C = 1e-3


class NoLimitCycleError(BikefmuError, RuntimeError):
    """The simulation does not settle on an oscillation (decays to upright, falls, or drifts)."""


@dataclass(frozen=True)
class HopfPoint:
    """The Hopf bifurcation of upright running (:func:`hopf`): the critical speeds omega_c
    and omega_c_tilde (rad/s), the frequency (rad/s) of the critical pair, the first Lyapunov
    coefficient lyapunov, supercritical (l1 < 0) and the crossing_rate d Re(lambda) / d omega0
    (1/rad) at omega_c_tilde."""

    omega_c: float
    omega_c_tilde: float
    frequency: float
    lyapunov: float
    supercritical: bool
    crossing_rate: float


@dataclass(frozen=True)
class LimitCycle:
    """A limit cycle measured by :func:`limit_cycle`: the half peak-to-peak amplitudes of
    theta, delta and c0~ (rad), the period (s, mean interval between upward zero crossings of
    theta) and t_end (s), the end of the simulation."""

    theta_amplitude: float
    delta_amplitude: float
    c0_amplitude: float
    period: float
    t_end: float


def _upright_modified(law: ControlLaw) -> ControlLaw:
    """``law`` if it is the modified law about upright (delta_star = 0), else ValueError."""
    if not isinstance(law, ControlLaw):
        raise TypeError(f"law = {law!r} is not a ControlLaw")
    if law.law != "modified":
        raise ValueError(f"law = {law.law!r} is not allowed; allowed: 'modified' (the Hopf "
                         "analysis is of the adapted intercept)")
    if law.delta_star != 0.0:
        raise ValueError(f"delta_star = {law.delta_star!r} is out of range; allowed: 0 "
                         "(the analysis is of upright running)")
    return law


# -- linearisation --------------------------------------------------------------------------
def upright_jacobian(bike: Bicycle, law: ControlLaw):
    """3 x 3 Jacobian of the modified-law system at upright (delta_star = 0), speed law.omega0."""
    law = _upright_modified(law)
    return ModifiedLawSystem(bike, law.c1, law.omega0, law.eps, law.delta1).jacobian(
        [0.0, 0.0, 0.0])


def hurwitz_margin(bike: Bicycle, law: ControlLaw) -> float:
    """a1 a2 - a0 a3 of the upright characteristic polynomial at law.omega0 (> 0 with a0,
    a2 > 0: stable)."""
    a3, a2, a1, a0 = np.poly(upright_jacobian(bike, law)).real
    return float(a1 * a2 - a0 * a3)


def second_critical_speed(bike: Bicycle, law: ControlLaw,
                          omega_max: float = OMEGA_MAX) -> float:
    """omega~_c (rad/s): the lowest speed above omega_c where a1 a2 - a0 a3 turns positive.

    The speed is searched: law.omega0 is not used.  The margin is scanned on a grid over
    (omega_c, omega_max] and the first sign change from negative to positive is refined by
    brentq (xtol 1e-12).  ValueError if there is none, or if a0 <= 0 (a real eigenvalue >= 0
    at every speed: no Hopf crossing).
    """
    law = _upright_modified(law)
    c1, eps, delta1 = law.c1, law.eps, law.delta1
    omega_c = critical_speed(bike, c1).omega_c
    if not omega_max > omega_c:
        raise ValueError(f"omega_max = {omega_max} rad/s is not above omega_c = {omega_c} rad/s")
    a0 = np.poly(upright_jacobian(bike, replace(law, omega0=omega_c))).real[3]
    if a0 <= 0:
        raise ValueError(f"c1 = {c1}, eps = {eps}, delta1 = {delta1}: a0 = {a0} <= 0, upright "
                         "has a real unstable eigenvalue at every speed (no Hopf bifurcation)")

    def margin(w):
        return hurwitz_margin(bike, replace(law, omega0=float(w)))

    grid = omega_c + (omega_max - omega_c) * np.linspace(0.0, 1.0, 401) ** 2
    grid[0] = omega_c * (1.0 + 1e-9)
    prev_w, prev_m = grid[0], margin(grid[0])
    for w in grid[1:]:
        m = margin(w)
        if prev_m < 0.0 <= m:
            if m == 0.0:
                return float(w)
            return float(brentq(margin, prev_w, w, xtol=1e-12, rtol=4 * np.finfo(float).eps))
        prev_w, prev_m = w, m
    raise ValueError(f"c1 = {c1}, eps = {eps}, delta1 = {delta1}: no Hopf crossing "
                     f"(a1 a2 - a0 a3 = 0) between omega_c = {omega_c:.6g} and "
                     f"{omega_max:.6g} rad/s")


# -- first Lyapunov coefficient -----------------------------------------------------------
def _bilinear_real(field, x0, x, y, h):
    """B(x, y) for real directions: central mixed second difference (error O(h^2))."""
    return (field(x0 + h * (x + y)) - field(x0 + h * (x - y))
            - field(x0 - h * (x - y)) + field(x0 - h * (x + y))) / (4.0 * h * h)


def _trilinear_real(field, x0, x, y, z, h):
    """C(x, y, z) for real directions: sum of s1 s2 s3 f(x0 + h(s1 x + s2 y + s3 z)) / 8h^3."""
    total = 0.0
    for s in itertools.product((1.0, -1.0), repeat=3):
        total = total + s[0] * s[1] * s[2] * field(x0 + h * (s[0] * x + s[1] * y + s[2] * z))
    return total / (8.0 * h**3)


def _complexify(real_form, *args):
    """Extend a real symmetric multilinear form to complex arguments by multilinearity."""
    parts = [((1.0, np.real(a)), (1j, np.imag(a))) for a in args]
    total = np.zeros(len(args[0]), dtype=complex)
    for combo in itertools.product(*parts):
        coeff = np.prod([c for c, _ in combo])
        vecs = [v for _, v in combo]
        if all(np.any(v) for v in vecs):
            total = total + coeff * real_form(*vecs)
    return total


def first_lyapunov_coefficient(field, x0, A, h_b: float = H_B, h_c: float = H_C):
    """First Lyapunov coefficient l1 at a Hopf point (Kuznetsov, Elements of Applied
    Bifurcation Theory, eq. (3.20)).

    ``field(x)`` is the (real, smooth) vector field, ``x0`` the equilibrium and ``A`` the
    Jacobian there, with a simple pair of eigenvalues +-i w (w > 0).  With A q = i w q,
    A^T p = -i w p, <q, q> = 1 and <p, q> = 1 (<p, q> = conj(p).q)::

        l1 = Re[<p, C(q,q,qbar)> - 2 <p, B(q, A^-1 B(q,qbar))>
                + <p, B(qbar, (2iw I - A)^-1 B(q,q))>] / (2 w)

    B and C, the second and third derivative forms of ``field`` at x0, come from central
    finite-difference stencils in real directions (extended to complex arguments by
    multilinearity), steps ``h_b`` and ``h_c`` (errors O(h^2) + rounding O(eps_mach / h^2)).
    The stencils evaluate ``field`` up to 2 h_b (B) and 3 h_c (C) from x0 along unit
    directions: ``field`` must be smooth over that ball.  l1 < 0: supercritical.

    Normalisation: l1 scales with |q|^2 (its sign does not).  With <q, q> = 1 the stable cycle
    near the bifurcation is x ~ 2 Re(z q), |z|^2 = -mu / (w l1), mu = Re(lambda); e.g. the
    planar normal form x' = -y + a x r^2, y' = x + a y r^2 gives l1 = 2a here (z = (x + iy)/sqrt 2),
    and l1 = a under the alternative |q|^2 = 1/2 (z = x + iy).
    """
    x0 = np.asarray(x0, dtype=float)
    A = np.asarray(A, dtype=float)
    n = len(x0)
    eigvals, right = np.linalg.eig(A)
    k = int(np.argmin(np.abs(eigvals.real) + np.where(eigvals.imag > 0, 0.0, np.inf)))
    omega = float(eigvals[k].imag)
    if not omega > 0 or abs(eigvals[k].real) > 1e-6 * max(1.0, omega):
        raise ValueError(f"A has no eigenvalue pair +-i w on the imaginary axis: {eigvals}")
    q = right[:, k] / np.linalg.norm(right[:, k])
    eig_t, left = np.linalg.eig(A.T)
    p = left[:, int(np.argmin(np.abs(eig_t - (-1j * omega))))]
    p = p / np.conj(np.vdot(p, q))

    def B(x, y):
        return _complexify(lambda u, v: _bilinear_real(field, x0, u, v, h_b), x, y)

    def C(x, y, z):
        return _complexify(lambda u, v, w: _trilinear_real(field, x0, u, v, w, h_c), x, y, z)

    qbar = np.conj(q)
    b_qq = B(q, q)
    b_qqbar = B(q, qbar)
    term1 = np.vdot(p, C(q, q, qbar))
    term2 = np.vdot(p, B(q, np.linalg.solve(A, b_qqbar)))
    term3 = np.vdot(p, B(qbar, np.linalg.solve(2j * omega * np.eye(n) - A, b_qq)))
    return float((term1 - 2.0 * term2 + term3).real / (2.0 * omega))


def smooth_field(bike: Bicycle, law: ControlLaw):
    """The modified-law field at speed law.omega0 with the saturation's linear branch
    eps delta / delta1.

    It equals the true field where |delta| < delta1 (delta_star = 0), and is smooth
    everywhere, so the derivative stencils never meet the kink of ``sat``.  Every evaluation
    starts the pitch solver from the upright pitch, so that the value at a point does not depend
    on the points evaluated before (the stencils would amplify that difference).
    """
    law = _upright_modified(law)
    c1, omega0 = law.c1, law.omega0
    slope = law.eps / law.delta1
    upright_pitch = bike.pitch(0.0, 0.0, guess=0.0)

    def field(v):
        theta, theta_dot, c0 = v
        delta = c1 * theta + c0
        bike.last_pitch = upright_pitch
        return np.array([theta_dot,
                         lean_acceleration(bike, theta, theta_dot, delta, c1, omega0),
                         slope * delta])
    return field


def hopf(bike: Bicycle, law: ControlLaw) -> HopfPoint:
    """The Hopf point of upright running at the second critical speed (law.omega0 is not used).

    ``frequency`` (rad/s) is the imaginary part of the critical eigenvalue pair, ``lyapunov``
    the first Lyapunov coefficient l1 (1/rad^2 units of the normal form, Kuznetsov's
    normalisation <q, q> = 1), ``supercritical`` is l1 < 0.  Also returned: ``omega_c`` and
    ``crossing_rate`` d Re(lambda) / d omega0 at omega~_c (< 0: stability is gained with speed).

    The stencils reach |delta| <= (|c1| + 1) 3 H_C; the steps are shrunk if that would leave
    the linear branch |delta| < delta1 of the saturation (the real system is smooth there).
    """
    law = _upright_modified(law)
    c1, delta1 = law.c1, law.delta1
    omega_t = second_critical_speed(bike, law)
    at_crossing = replace(law, omega0=omega_t)
    A = upright_jacobian(bike, at_crossing)
    eig = np.linalg.eigvals(A)
    k = int(np.argmin(np.abs(eig.real) + np.where(eig.imag > 0, 0.0, np.inf)))
    frequency = float(eig[k].imag)
    reach = (abs(c1) + 1.0) * 3.0
    scale = min(1.0, 0.5 * delta1 / (reach * H_C))
    l1 = first_lyapunov_coefficient(smooth_field(bike, at_crossing),
                                    np.zeros(3), A, h_b=H_B * scale, h_c=H_C * scale)
    dw = 1e-6 * omega_t

    def re_pair(w):
        e = np.linalg.eigvals(upright_jacobian(bike, replace(law, omega0=w)))
        return e[np.argmin(np.abs(e - eig[k]))].real

    return HopfPoint(
        omega_c=critical_speed(bike, c1).omega_c,
        omega_c_tilde=omega_t,
        frequency=frequency,
        lyapunov=l1,
        supercritical=bool(l1 < 0),
        crossing_rate=float((re_pair(omega_t + dw) - re_pair(omega_t - dw)) / (2 * dw)),
    )


def normal_form_amplitude(bike: Bicycle, law: ControlLaw, info: HopfPoint | None = None):
    """Leading-order Hopf normal-form prediction of the theta amplitude (rad) at law.omega0
    (``info``: :func:`hopf` of the law, computed if None).

    |z|^2 = -mu / (w l1) with mu = Re(lambda) of the upright pair at omega0, x = 2 Re(z q):
    theta amplitude = 2 |q_theta| |z| with <q, q> = 1 (Kuznetsov's normalisation).
    """
    info = hopf(bike, law) if info is None else info
    A = upright_jacobian(bike, law)
    eig, vec = np.linalg.eig(A)
    k = int(np.argmin(np.abs(eig - 1j * info.frequency)))
    q = vec[:, k] / np.linalg.norm(vec[:, k])
    mu = eig[k].real
    r2 = -mu / (info.frequency * info.lyapunov)
    if r2 <= 0:
        raise ValueError(f"omega0 = {law.omega0}: no limit cycle predicted (mu = {mu}, "
                         f"l1 = {info.lyapunov})")
    return float(2.0 * abs(q[0]) * math.sqrt(r2))


# -- limit cycle ---------------------------------------------------------------------------
def _cycle_events(system: ModifiedLawSystem, theta_fall: float) -> list:
    """solve_ivp events: upward lean zero crossings, extrema of theta, delta and c0~, and the
    fall |theta| = theta_fall (terminal)."""
    c1 = system.c1

    def ev_theta_up(t, v):
        return v[0]
    ev_theta_up.direction = 1.0

    def ev_theta_ext(t, v):
        return v[1]

    def ev_delta_ext(t, v):
        return c1 * v[1] + system.rhs(0.0, v)[2]

    def ev_c0_ext(t, v):
        return c1 * v[0] + v[2] - system.delta_star

    def ev_fall(t, v):
        return abs(v[0]) - theta_fall
    ev_fall.terminal = True

    return [ev_theta_up, ev_theta_ext, ev_delta_ext, ev_c0_ext, ev_fall]


def _amplitudes(sol, system: ModifiedLawSystem, t_measure: float):
    """(half peak-to-peak amplitudes of theta, delta, c0~ (rad), mean period (s)) of one
    measurement window of events of :func:`_cycle_events`."""
    ups = sol.t_events[0]
    theta_ext = sol.y_events[1][:, 0] if len(sol.t_events[1]) else np.zeros(0)
    d_ext = sol.y_events[2]
    delta_ext = system.c1 * d_ext[:, 0] + d_ext[:, 2] if len(d_ext) else np.zeros(0)
    c0_ext = sol.y_events[3][:, 2] if len(sol.t_events[3]) else np.zeros(0)
    if len(ups) < 3 or min(len(theta_ext), len(delta_ext), len(c0_ext)) < 4:
        raise NoLimitCycleError(f"omega0 = {system.omega0}: no sustained oscillation (only "
                                f"{len(ups)} upward lean crossings in {t_measure} s)")
    amp = np.array([np.ptp(theta_ext), np.ptp(delta_ext), np.ptp(c0_ext)]) / 2.0
    return amp, (ups[-1] - ups[0]) / (len(ups) - 1)


def limit_cycle(bike: Bicycle, law: ControlLaw, t_transient: float = 300.0, t_measure: float = 100.0, *,
                initial=(1e-3, 0.0, 0.0), rtol_amplitude: float = 1e-3,
                t_max: float = 5000.0, theta_fall: float = 1.2) -> LimitCycle:
    """Simulate the modified-law system at speed law.omega0 to its limit cycle and measure it.

    Integrates (solve_ivp DOP853, rtol 1e-8, atol 1e-10, the true saturation) from ``initial``
    (default a 1 mrad lean off upright), discards ``t_transient`` s, then measures over
    successive windows of ``t_measure`` s until the theta, delta and c0~ amplitudes of two
    successive windows agree to ``rtol_amplitude`` (relative), extending the run up to
    ``t_max`` s.  Extrema and zero crossings are located by solve_ivp events (exact to the
    integration tolerance).

    Returns a :class:`LimitCycle`.  Raises NoLimitCycleError if the motion decays to upright, falls (|theta| > theta_fall)
    or does not converge by ``t_max``.
    """
    law = _upright_modified(law)
    omega0 = law.omega0
    system = ModifiedLawSystem(bike, law.c1, omega0, law.eps, law.delta1)
    events = _cycle_events(system, theta_fall)

    def run(t0, t1, y0):
        sol = solve_ivp(system.rhs, (t0, t1), y0, method="DOP853", rtol=1e-8, atol=1e-10,
                        events=events)
        if sol.status == 1:
            raise NoLimitCycleError(f"omega0 = {omega0}: the bicycle falls "
                                    f"(|theta| > {theta_fall} rad) at t = {sol.t[-1]:.4g} s")
        if sol.status != 0:
            raise NoLimitCycleError(f"integration failed: {sol.message}")
        return sol

    sol = run(0.0, t_transient, np.asarray(initial, dtype=float))
    t, y = t_transient, sol.y[:, -1]
    sol = run(t, t + t_measure, y)
    t, y = t + t_measure, sol.y[:, -1]
    prev_amp, _ = _amplitudes(sol, system, t_measure)
    while True:
        sol = run(t, t + t_measure, y)
        t, y = t + t_measure, sol.y[:, -1]
        amp, period = _amplitudes(sol, system, t_measure)
        if amp[0] < 1e-7:
            raise NoLimitCycleError(f"omega0 = {omega0}: the oscillation decays to upright")
        if np.all(np.abs(amp - prev_amp) <= rtol_amplitude * np.abs(amp)):
            break
        if t + t_measure > t_max:
            raise NoLimitCycleError(f"omega0 = {omega0}: amplitudes not converged by "
                                    f"t = {t:.4g} s ({prev_amp} -> {amp})")
        prev_amp = amp
    return LimitCycle(theta_amplitude=float(amp[0]), delta_amplitude=float(amp[1]),
                      c0_amplitude=float(amp[2]), period=float(period), t_end=float(t))
