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
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq

from ..model.linear import linearise
from ..model.whipple import Bicycle
from .systems import LinearLawSystem, ModifiedLawSystem

#: indices into Bicycle.lean_row_partials (theta partials first, then delta partials) of
#: P1_theta, P1_delta and c133_delta
P1_THETA, P1_DELTA, C133_DELTA = 2, 9 + 2, 9 + 8


class SpeedCoefficients(NamedTuple):
    """a, b (rad^2/s^2) of omega_c^2 = a - b / c1."""

    a: float
    b: float


@dataclass(frozen=True)
class CriticalSpeed:
    """The critical rear-wheel speed omega_c (rad/s) of the gain c1 (rad/rad), with the
    coefficients a, b (rad^2/s^2) of omega_c^2 = a - b / c1."""

    c1: float
    omega_c: float
    a: float
    b: float


def critical_speed_coefficients(bike: Bicycle) -> SpeedCoefficients:
    """(a, b) (rad^2/s^2) of omega_c^2 = a - b / c1."""
    partials = bike.lean_row_partials(0.0, 0.0)
    c133_delta = partials[C133_DELTA]
    return SpeedCoefficients(partials[P1_DELTA] / c133_delta, -partials[P1_THETA] / c133_delta)


def critical_speed(bike: Bicycle, c1: float) -> CriticalSpeed:
    """The critical rear-wheel speed omega_c (rad/s) for gain c1 < 0."""
    if not c1 < 0:
        raise ValueError(f"c1 = {c1} is out of range: the critical speed needs c1 < 0")
    a, b = critical_speed_coefficients(bike)
    omega_c2 = a - b / c1
    if omega_c2 <= 0:
        raise ValueError(f"c1 = {c1}: upright running is stable at every speed (omega_c^2 = {omega_c2})")
    return CriticalSpeed(c1, math.sqrt(omega_c2), a, b)


# --------------------------------------------------------------------------------------------
# Relative equilibria, drift, Hurwitz conditions, region map, self-stable range
# --------------------------------------------------------------------------------------------

THETA_MAX = 1.0  # rad, |theta| bound of the equilibrium search (open interval)
DELTA_MAX = 1.5  # rad, |delta| bound of the equilibrium search (open interval)
SCAN_POINTS = 2001  # grid points of the sign-change scan
ROOT_XTOL = 1e-14  # rad, brentq tolerance
STRAIGHT_TOL = 1e-12  # 1/m, |curvature| below which the running is straight (radius None)
_MARGIN = 1e-9  # rad, keeps the scan strictly inside the open bounds


@dataclass(frozen=True)
class Equilibrium:
    """A relative equilibrium of the linear law: lean theta and steer delta (rad), stable,
    the eigenvalues ([[re, im], ...], 1/s), the path curvature (1/m, positive turning left)
    and radius (m, None when straight)."""

    theta: float
    delta: float
    stable: bool
    eigenvalues: list
    curvature: float
    radius: float | None


@dataclass(frozen=True)
class ModifiedEquilibrium:
    """A relative equilibrium of the modified law: as :class:`Equilibrium`, with the
    intercept c0 (rad) at which c0~ rests."""

    theta: float
    c0: float
    delta: float
    stable: bool
    eigenvalues: list
    curvature: float
    radius: float | None


@dataclass(frozen=True)
class Drift:
    """The steady lean theta (rad) of a measured steer angle and the drift (rad) of the
    measured lean from it."""

    theta: float
    drift: float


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
    :class:`Equilibrium` (eigenvalues of LinearLawSystem.jacobian), sorted by |theta|.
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
        result.append(Equilibrium(theta, delta, stable, eigenvalues, curvature, radius))
    return result


def equilibria_modified(bike: Bicycle, c1: float, omega0: float, eps: float, delta1: float,
                        delta_star: float):
    """Relative equilibria (theta0, 0, c0) of the 3-D modified-law system.

    c0~_dot = 0 forces delta = delta_star, so theta0 solves P1(theta0, delta_star)
    - c133(theta0, delta_star) omega0^2 = 0 (|theta0| < 1 rad, |delta_star| < 1.5 rad) and
    c0 = delta_star - c1 theta0.  A list of :class:`ModifiedEquilibrium` (eigenvalues of
    ModifiedLawSystem.jacobian), sorted by |theta|.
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
        result.append(ModifiedEquilibrium(theta, c0, delta_star, stable, eigenvalues, curvature,
                                          radius))
    return result


def drift(bike: Bicycle, delta_measured: float, theta_measured: float, omega0: float):
    """The steady lean theta for the measured steer D at speed W and the drift (:class:`Drift`).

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
    return Drift(theta, theta_measured - theta)


class Coefficients(NamedTuple):
    """a0, a1, a2, a3 of a0 lambda^3 + a1 lambda^2 + a2 lambda + a3."""

    a0: float
    a1: float
    a2: float
    a3: float


def characteristic_coefficients(J) -> Coefficients:
    """(a0, a1, a2, a3) of det(lambda I - J) = a0 lambda^3 + a1 lambda^2 + a2 lambda + a3.

    Closed form of the 3 x 3 determinant: a0 = 1, a1 = -tr J, a2 = the sum of the principal
    2 x 2 minors, a3 = -det J (cofactor expansion along the first row).
    """
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = np.asarray(J, dtype=float)
    a1 = -(j00 + j11 + j22)
    a2 = (j00 * j11 - j01 * j10) + (j00 * j22 - j02 * j20) + (j11 * j22 - j12 * j21)
    det = (j00 * (j11 * j22 - j12 * j21) - j01 * (j10 * j22 - j12 * j20)
           + j02 * (j10 * j21 - j11 * j20))
    return Coefficients(1.0, a1, a2, -det)


def _upright_entries(bike: Bicycle, c1: float, omega0: float):
    """(A, B, C) of the upright 3-D Jacobian rows [[0, 1, 0], [A, B, C], [k c1, 0, k]]."""
    J = ModifiedLawSystem(bike, c1, omega0, 1.0, 1.0, 0.0).jacobian((0.0, 0.0, 0.0))
    return J[1, 0], J[1, 1], J[1, 2]


def hurwitz_upright(bike: Bicycle, c1: float, omega0: float, eps: float,
                    delta1: float) -> Coefficients:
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


class UprightCoefficients(NamedTuple):
    """D, damping, stiffness of D theta_ddot + damping theta_dot + stiffness theta = 0."""

    D: float
    damping: float
    stiffness: float


def upright_coefficients(bike: Bicycle, c1, omega0) -> UprightCoefficients:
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
    return UprightCoefficients(D, damping, stiffness)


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


@dataclass(frozen=True)
class RegionExtent:
    """The extent of a region: gains c1_min..c1_max (rad/rad), speeds omega0_min..omega0_max
    (rad/s)."""

    c1_min: float
    c1_max: float
    omega0_min: float
    omega0_max: float


@dataclass(frozen=True)
class RegionSummary:
    """The grid points of a region of :func:`region_map` and their extent (None where empty)."""

    points: int
    c1_min: float | None
    c1_max: float | None
    omega0_min: float | None
    omega0_max: float | None


@dataclass(frozen=True, eq=False)
class RegionMap:
    """The regions of :func:`region_map`: the grid c1 (rad/rad) and omega0 (rad/s) (1-D
    arrays), region and stable (2-D arrays indexed [i_c1, j_omega0]), the singular gain
    c1_star, the definitions of the regions and a summary {region: RegionSummary}."""

    c1: np.ndarray
    omega0: np.ndarray
    region: np.ndarray
    stable: np.ndarray
    c1_star: float
    definitions: dict
    summary: dict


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
    (REGION_DEFINITIONS), the others "unstable".  Returns a :class:`RegionMap`.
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
        summary[name] = RegionSummary(int(inside.sum()),
                                      **{f"{k}_{m}": float(f(v[inside])) if found else None
                                         for k, v in (("c1", C1), ("omega0", W))
                                         for m, f in (("min", np.min), ("max", np.max))})
    return RegionMap(c1s, omegas, region, stable, singular_gain(bike), dict(REGION_DEFINITIONS),
                     summary)


def region_ii(bike: Bicycle, n: int = 4001):
    """The extent of Region II (upright stable backward running with c1 > 0) from its
    boundaries: the gains between the root of the zero-speed stiffness, c1 = -P1_theta /
    P1_delta, and c1*, and the speeds between -max stiffness_speed over those gains and 0.

    A :class:`RegionExtent`, or None when the region is empty (checked with upright_stable
    at its centre).
    """
    partials = bike.lean_row_partials(0.0, 0.0)
    lo, hi = -partials[P1_THETA] / partials[P1_DELTA], singular_gain(bike)
    if not 0.0 < lo < hi:
        return None
    gains = np.linspace(lo, hi, n)[1:]
    w_max = float(np.nanmax(stiffness_speed(bike, gains)))
    if not (w_max > 0.0 and upright_stable(bike, 0.5 * (lo + hi), -0.25 * w_max)):
        return None
    return RegionExtent(float(lo), float(hi), -w_max, 0.0)


@dataclass(frozen=True)
class SelfStableRange:
    """Self-stable rear-wheel speeds omega_min..omega_max (rad/s), forward speeds
    v_min..v_max (m/s)."""

    omega_min: float
    omega_max: float
    v_min: float
    v_max: float


def self_stable(bike: Bicycle) -> SelfStableRange:
    """The uncontrolled bicycle's self-stable range (linear.LinearModel.self_stable_speeds,
    omega = v / R_r)."""
    v_min, v_max = linearise(bike).self_stable_speeds()
    R_r = bike.params.R_r
    return SelfStableRange(v_min / R_r, v_max / R_r, v_min, v_max)
