"""Stability of upright straight running under the servo constraints.

Linearising theta_ddot = h1 / (m11 + c1 m12) about r = 0 (c0 = 0, subscripts = partials at 0):

    (m11 + c1 m12) theta_ddot + 2 (c113 + c1 c123) omega0 theta_dot
        - (P1_theta + c1 P1_delta - c1 c133_delta omega0^2) theta = 0

(c133_theta(0) = 0 by the lateral symmetry).  For c1 < 0 upright running is stable above
omega_c, omega_c^2 = (P1_theta + c1 P1_delta) / (c1 c133_delta) = a - b / c1, with
a = P1_delta / c133_delta and b = -P1_theta / c133_delta.

Also: relative equilibria (steady turns) of the linear and modified laws, the lean drift
from a measured steer angle, the Hurwitz coefficients of the upright modified-law system and
its bound alpha1 on eps/delta1, the (c1, omega0) region map and the self-stable speed range.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from ..model.linear import linearise
from ..model.whipple import Bicycle
from .systems import LinearLawSystem, ModifiedLawSystem

#: indices into Bicycle.lean_row_partials (theta partials first, then delta partials) of
#: P1_theta, P1_delta and c133_delta
P1_THETA, P1_DELTA, C133_DELTA = 2, 9 + 2, 9 + 8


def critical_speed_coefficients(bike: Bicycle):
    """(a, b) (rad^2/s^2) of omega_c^2 = a - b / c1."""
    partials = bike.lean_row_partials(0.0, 0.0)
    c133_delta = partials[C133_DELTA]
    return partials[P1_DELTA] / c133_delta, -partials[P1_THETA] / c133_delta


def critical_speed(bike: Bicycle, c1: float):
    """{"c1", "omega_c", "a", "b"}: the critical rear-wheel speed omega_c (rad/s) for gain c1 < 0."""
    if not c1 < 0:
        raise ValueError(f"c1 = {c1} is out of range: the critical speed needs c1 < 0")
    a, b = critical_speed_coefficients(bike)
    omega_c2 = a - b / c1
    if omega_c2 <= 0:
        raise ValueError(f"c1 = {c1}: upright running is stable at every speed (omega_c^2 = {omega_c2})")
    return {"c1": c1, "omega_c": math.sqrt(omega_c2), "a": a, "b": b}


# --------------------------------------------------------------------------------------------
# Relative equilibria, drift, Hurwitz conditions, region map, self-stable range
# --------------------------------------------------------------------------------------------

THETA_MAX = 1.0  # rad, |theta| bound of the equilibrium search (open interval)
DELTA_MAX = 1.5  # rad, |delta| bound of the equilibrium search (open interval)
SCAN_POINTS = 2001  # grid points of the sign-change scan
ROOT_XTOL = 1e-14  # rad, brentq tolerance
STRAIGHT_TOL = 1e-12  # 1/m, |curvature| below which the running is straight (radius None)
_MARGIN = 1e-9  # rad, keeps the scan strictly inside the open bounds


def _steady_residual(bike: Bicycle, theta, delta, omega0):
    """P1(r) - c133(r) omega0^2 at r = (theta, delta): the lean equation at theta_dot = 0."""
    row = bike.lean_row(theta, delta)
    return row[2] - row[8] * omega0 * omega0


def _scan_roots(f, lo, hi, n=SCAN_POINTS):
    """Roots of the vectorised f in (lo, hi): sign changes on a grid refined with brentq."""
    if not hi - lo > 2.0 * _MARGIN:
        return []
    grid = np.linspace(lo + _MARGIN, hi - _MARGIN, n)
    with np.errstate(all="ignore"):
        values = np.asarray(f(grid), dtype=float)
    roots = []
    for i in range(n - 1):
        f0, f1 = values[i], values[i + 1]
        if not (np.isfinite(f0) and np.isfinite(f1)):
            continue
        if f0 == 0.0:
            roots.append(float(grid[i]))
        elif f0 * f1 < 0.0:
            roots.append(brentq(lambda x: float(f(x)), grid[i], grid[i + 1],
                                xtol=ROOT_XTOL, rtol=4 * np.finfo(float).eps))
    if values[-1] == 0.0:
        roots.append(float(grid[-1]))
    return roots


def _path(bike: Bicycle, theta, delta, omega0):
    """(curvature 1/m, radius m or None) of the rear contact at a relative equilibrium.

    curvature = yaw_rate / speed with the rates of u = (0, 0, omega0) (positive: turning left).
    """
    rates = bike.rates(theta, delta, (0.0, 0.0, omega0))
    curvature = float(rates["yaw_rate"] / rates["speed"])
    if abs(curvature) < STRAIGHT_TOL:
        return 0.0, None
    return curvature, 1.0 / abs(curvature)


def _eigen_list(J):
    ev = np.linalg.eigvals(J)
    ev = ev[np.lexsort((ev.imag, ev.real))]
    return [[float(e.real), float(e.imag)] for e in ev], bool(np.all(ev.real < 0.0))


def _check_speed(omega0):
    if not (math.isfinite(omega0) and omega0 != 0.0):
        raise ValueError(f"omega0 = {omega0} is out of range: the rear-wheel speed must be "
                         "finite and nonzero (negative: running backward)")


def equilibria(bike: Bicycle, c0: float, c1: float, omega0: float):
    """Relative equilibria (theta0, 0) of the 2-D system under delta = c1 theta + c0.

    Roots of P1(r0) - c133(r0) omega0^2 = 0, r0 = (theta0, c1 theta0 + c0) (the lean equation
    at theta_dot = theta_ddot = 0), with |theta0| < 1 rad and |delta0| < 1.5 rad.  A list of
    {"theta", "delta", "stable", "eigenvalues" ([[re, im], ...] of LinearLawSystem.jacobian),
    "curvature" (1/m, positive turning left), "radius" (m, None when straight)}, sorted by |theta|.
    With c0 = 0 the upright theta0 = 0 is included exactly.
    """
    _check_speed(omega0)
    lo, hi = -THETA_MAX, THETA_MAX
    if c1 != 0.0:
        a, b = sorted(((-DELTA_MAX - c0) / c1, (DELTA_MAX - c0) / c1))
        lo, hi = max(lo, a), min(hi, b)
    elif not abs(c0) < DELTA_MAX:
        return []
    roots = _scan_roots(lambda th: _steady_residual(bike, th, c1 * th + c0, omega0), lo, hi)
    if c0 == 0.0:
        roots = [r for r in roots if abs(r) > 1e-10] + [0.0]
    system = LinearLawSystem(bike, c1, c0, omega0)
    result = []
    for theta in sorted(roots, key=abs):
        delta = c1 * theta + c0
        eigenvalues, stable = _eigen_list(system.jacobian((theta, 0.0)))
        curvature, radius = _path(bike, theta, delta, omega0)
        result.append({"theta": theta, "delta": delta, "stable": stable,
                       "eigenvalues": eigenvalues, "curvature": curvature, "radius": radius})
    return result


def equilibria_modified(bike: Bicycle, c1: float, omega0: float, eps: float, delta1: float,
                        delta_star: float):
    """Relative equilibria (theta0, 0, c0) of the 3-D modified-law system.

    c0~_dot = 0 forces delta = delta_star, so theta0 solves P1(theta0, delta_star)
    - c133(theta0, delta_star) omega0^2 = 0 (|theta0| < 1 rad, |delta_star| < 1.5 rad) and
    c0 = delta_star - c1 theta0.  A list of {"theta", "c0", "delta", "stable", "eigenvalues"
    (of ModifiedLawSystem.jacobian), "curvature", "radius"}, sorted by |theta|.
    """
    _check_speed(omega0)
    if not (math.isfinite(eps) and eps > 0.0):
        raise ValueError(f"eps = {eps} is out of range: must be > 0")
    if not (math.isfinite(delta1) and delta1 > 0.0):
        raise ValueError(f"delta1 = {delta1} is out of range: must be > 0")
    if not abs(delta_star) < DELTA_MAX:
        return []
    roots = _scan_roots(lambda th: _steady_residual(bike, th, delta_star, omega0),
                        -THETA_MAX, THETA_MAX)
    if delta_star == 0.0:
        roots = [r for r in roots if abs(r) > 1e-10] + [0.0]
    system = ModifiedLawSystem(bike, c1, omega0, eps, delta1, delta_star)
    result = []
    for theta in sorted(roots, key=abs):
        c0 = delta_star - c1 * theta
        eigenvalues, stable = _eigen_list(system.jacobian((theta, 0.0, c0)))
        curvature, radius = _path(bike, theta, delta_star, omega0)
        result.append({"theta": theta, "c0": c0, "delta": delta_star, "stable": stable,
                       "eigenvalues": eigenvalues, "curvature": curvature, "radius": radius})
    return result


def drift(bike: Bicycle, delta_measured: float, theta_measured: float, omega0: float):
    """{"theta", "drift"}: the steady lean theta for the measured steer D at speed W and the drift.

    theta is the root nearest zero (|theta| < 1 rad) of P1(theta, D) - c133(theta, D) W^2 = 0,
    drift = theta_measured - theta (e.g. a lean-sensor offset).
    """
    _check_speed(omega0)
    roots = _scan_roots(lambda th: _steady_residual(bike, th, delta_measured, omega0),
                        -THETA_MAX, THETA_MAX)
    if delta_measured == 0.0:
        roots = [r for r in roots if abs(r) > 1e-10] + [0.0]
    if not roots:
        raise ValueError(f"no steady lean with |theta| < {THETA_MAX} rad for delta = "
                         f"{delta_measured} rad at omega0 = {omega0} rad/s")
    theta = min(roots, key=abs)
    return {"theta": theta, "drift": theta_measured - theta}


def characteristic_coefficients(J):
    """(a0, a1, a2, a3) of det(lambda I - J) = a0 lambda^3 + a1 lambda^2 + a2 lambda + a3.

    Closed form of the 3 x 3 determinant: a0 = 1, a1 = -tr J, a2 = the sum of the principal
    2 x 2 minors, a3 = -det J (cofactor expansion along the first row).
    """
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = np.asarray(J, dtype=float)
    a1 = -(j00 + j11 + j22)
    a2 = (j00 * j11 - j01 * j10) + (j00 * j22 - j02 * j20) + (j11 * j22 - j12 * j21)
    det = (j00 * (j11 * j22 - j12 * j21) - j01 * (j10 * j22 - j12 * j20)
           + j02 * (j10 * j21 - j11 * j20))
    return 1.0, a1, a2, -det


def _upright_entries(bike: Bicycle, c1: float, omega0: float):
    """(A, B, C) of the upright 3-D Jacobian rows [[0, 1, 0], [A, B, C], [k c1, 0, k]]."""
    J = ModifiedLawSystem(bike, c1, omega0, 1.0, 1.0, 0.0).jacobian((0.0, 0.0, 0.0))
    return J[1, 0], J[1, 1], J[1, 2]


def hurwitz_upright(bike: Bicycle, c1: float, omega0: float, eps: float, delta1: float):
    """(a0, a1, a2, a3) of the upright (delta_star = 0) ModifiedLawSystem Jacobian.

    With J = [[0, 1, 0], [A, B, C], [k c1, 0, k]], k = eps / delta1:
    a0 = 1, a1 = -(B + k), a2 = B k - A, a3 = k (A - c1 C)   (characteristic_coefficients).
    """
    _check_speed(omega0)
    if not (math.isfinite(eps) and eps > 0.0):
        raise ValueError(f"eps = {eps} is out of range: must be > 0")
    if not (math.isfinite(delta1) and delta1 > 0.0):
        raise ValueError(f"delta1 = {delta1} is out of range: must be > 0")
    J = ModifiedLawSystem(bike, c1, omega0, eps, delta1, 0.0).jacobian((0.0, 0.0, 0.0))
    return characteristic_coefficients(J)


def alpha1(bike: Bicycle, c1: float, omega0: float):
    """Bound alpha1 on k = eps / delta1: upright modified-law running is stable iff 0 < k < alpha1.

    Hurwitz (a0 = 1): a1 > 0, a3 > 0, a1 a2 - a3 > 0 with the coefficients of hurwitz_upright,
    affine in k.  a1 a2 - a3 = -B k^2 + (c1 C - B^2) k + A B =: q(k); alpha1 is the smallest
    positive root of a1 = 0 (k = -B), a3 = 0 (k > 0 only if A - c1 C = 0) or q = 0 (closed form),
    math.inf if none.  Raises ValueError when upright is not stable for small k (the 2-D
    system must be stable: A < 0, B < 0, with A - c1 C > 0).
    """
    _check_speed(omega0)
    A, B, C = _upright_entries(bike, c1, omega0)
    if not (A < 0.0 and B < 0.0 and A - c1 * C > 0.0):
        raise ValueError(f"upright running at c1 = {c1}, omega0 = {omega0} rad/s is not stable "
                         "for small eps/delta1")
    candidates = [-B]
    qa, qb, qc = -B, c1 * C - B * B, A * B
    disc = qb * qb - 4.0 * qa * qc
    if disc >= 0.0:
        s = math.sqrt(disc)
        # numerically stable quadratic roots
        t = -0.5 * (qb + math.copysign(s, qb))
        candidates += [t / qa] + ([qc / t] if t != 0.0 else [])
    positive = [k for k in candidates if k > 0.0]
    return min(positive) if positive else math.inf


REGION_DEFINITIONS = {
    "I": "c1 < 0: upright stable running (forward, omega0 > omega_c(c1))",
    "II": "c1 > 0, omega0 < 0: upright stable backward running (below the singular gain c1*)",
    "III": "c1 > 0, omega0 > 0: upright stable forward running (beyond the singular gain c1*)",
}


def upright_coefficients(bike: Bicycle, c1, omega0):
    """(D, damping, stiffness) of D theta_ddot + damping theta_dot + stiffness theta = 0 at upright.

    D = m11 + c1 m12, damping = 2 (c113 + c1 c123) omega0,
    stiffness = -(P1_theta + c1 P1_delta - c1 c133_delta omega0^2) (module docstring).
    Arrays broadcast; omega0 < 0 is backward running.
    """
    row = bike.lean_row(0.0, 0.0)
    partials = bike.lean_row_partials(0.0, 0.0)
    D = row[0] + c1 * row[1]
    damping = 2.0 * (row[5] + c1 * row[7]) * omega0
    stiffness = -(partials[P1_THETA] + c1 * partials[P1_DELTA]
                  - c1 * partials[C133_DELTA] * omega0 * omega0)
    return D, damping, stiffness


def upright_stable(bike: Bicycle, c1, omega0):
    """The 2-D system is stable at upright: D, damping and stiffness share one strict sign."""
    D, damping, stiffness = upright_coefficients(bike, c1, omega0)
    return ((D > 0) & (damping > 0) & (stiffness > 0)) | ((D < 0) & (damping < 0) & (stiffness < 0))


def stiffness_speed(bike: Bicycle, c1):
    """|omega0| (rad/s) at which the upright stiffness changes sign for the gain c1: the
    critical speed omega_c for c1 < 0, the edge of Regions II and III for c1 > 0 (NaN where
    the stiffness keeps its sign at every speed).  Arrays broadcast."""
    partials = bike.lean_row_partials(0.0, 0.0)
    c1 = np.asarray(c1, dtype=float)
    with np.errstate(all="ignore"):
        w2 = (partials[P1_THETA] + c1 * partials[P1_DELTA]) / (c1 * partials[C133_DELTA])
    return np.where(w2 >= 0.0, np.sqrt(np.where(w2 >= 0.0, w2, 0.0)), np.nan)


def singular_gain(bike: Bicycle) -> float:
    """c1* = -m11/m12 (rad/rad), where the lean equation's inertia D = m11 + c1 m12 vanishes."""
    row = bike.lean_row(0.0, 0.0)
    return float(-row[0] / row[1]) if row[1] != 0 else math.inf


def _region_of(c1, omega0, stable):
    region = np.full(np.shape(stable), "unstable", dtype=object)
    region[stable & (c1 < 0)] = "I"
    region[stable & (c1 > 0) & (omega0 < 0)] = "II"
    region[stable & (c1 > 0) & (omega0 > 0)] = "III"
    return region


def region_map(bike: Bicycle, c1_values, omega0_values):
    """Classify each (c1, omega0) of the 2-D system at upright (c0 = 0; omega0 < 0: backward).

    Stable iff D, damping and stiffness (upright_coefficients) share one strict sign; the
    stable points are Region I (c1 < 0), II (c1 > 0, backward) or III (c1 > 0, forward)
    (REGION_DEFINITIONS), the others "unstable".  Returns {"c1", "omega0" (1-D arrays),
    "region", "stable" (2-D arrays indexed [i_c1, j_omega0]), "c1_star", "definitions",
    "summary" ({region: {"points", "c1_min", "c1_max", "omega0_min", "omega0_max"} over the
    grid, None where empty})}.
    """
    c1s = np.asarray(c1_values, dtype=float)
    omegas = np.asarray(omega0_values, dtype=float)
    C1, W = np.meshgrid(c1s, omegas, indexing="ij")
    stable = upright_stable(bike, C1, W)
    region = _region_of(C1, W, stable)
    summary = {}
    for name in REGION_DEFINITIONS:
        inside = region == name
        found = bool(inside.any())
        summary[name] = {"points": int(inside.sum()),
                         **{f"{k}_{m}": float(f(v[inside])) if found else None
                            for k, v in (("c1", C1), ("omega0", W))
                            for m, f in (("min", np.min), ("max", np.max))}}
    return {"c1": c1s, "omega0": omegas, "region": region, "stable": stable,
            "c1_star": singular_gain(bike), "definitions": dict(REGION_DEFINITIONS),
            "summary": summary}


def region_ii(bike: Bicycle, n: int = 4001):
    """The extent of Region II (upright stable backward running with c1 > 0) from its
    boundaries: the gains between the root of the zero-speed stiffness, c1 = -P1_theta /
    P1_delta, and c1*, and the speeds between -max stiffness_speed over those gains and 0.

    {"c1_min", "c1_max", "omega0_min", "omega0_max"} (rad/rad, rad/s), or None when the
    region is empty (checked with upright_stable at its centre).
    """
    partials = bike.lean_row_partials(0.0, 0.0)
    lo, hi = -partials[P1_THETA] / partials[P1_DELTA], singular_gain(bike)
    if not 0.0 < lo < hi:
        return None
    gains = np.linspace(lo, hi, n)[1:]
    w_max = float(np.nanmax(stiffness_speed(bike, gains)))
    if not (w_max > 0.0 and upright_stable(bike, 0.5 * (lo + hi), -0.25 * w_max)):
        return None
    return {"c1_min": float(lo), "c1_max": float(hi), "omega0_min": -w_max, "omega0_max": 0.0}


def self_stable(bike: Bicycle):
    """{"omega_min", "omega_max" (rad/s), "v_min", "v_max" (m/s)}: the uncontrolled bicycle's
    self-stable range (linear.LinearModel.self_stable_speeds, omega = v / R_r)."""
    v_min, v_max = linearise(bike).self_stable_speeds()
    R_r = bike.params.R_r
    return {"omega_min": v_min / R_r, "omega_max": v_max / R_r, "v_min": v_min, "v_max": v_max}
