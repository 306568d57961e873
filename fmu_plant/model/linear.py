"""The uncontrolled bicycle linearised about upright straight running.

    M q_ddot + v C1 q_dot + (g K0 + v^2 K2) q = f,   q = (theta, delta),   f = (T_theta, T_delta)

(Meijaard et al. 2007, eq. (5.2), in this project's signs: lean right, steer left), with
v = R_r * omega the forward speed (m/s) and omega the rear-wheel speed (rad/s).  From the
nonlinear equations at r = 0, u = (0, 0, omega):

    M = m_ab(0),  v C1_ab = 2 c_ab3(0) omega,  g K0_ab = -dP_a/dr_b,  v^2 K2_ab = dc_a33/dr_b omega^2

for a, b in (lean, steer).  The r-derivatives are complex-step derivatives of the generated
equations (exact to rounding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from fmukit.errors import BikefmuError

from .whipple import Bicycle

COMPLEX_STEP = 1e-30  # rad


class NotSelfStableError(BikefmuError, ValueError):
    """The linearised bicycle has no self-stable speed range."""


@dataclass(frozen=True)
class LinearModel:
    """The matrices M, C1, K0, K2 (2 x 2) of the linearised uncontrolled bicycle."""

    M: np.ndarray
    C1: np.ndarray
    K0: np.ndarray
    K2: np.ndarray
    g: float
    R_r: float

    def state_matrix(self, speed):
        """A (4 x 4) of x_dot = A x, x = (theta, delta, theta_dot, delta_dot), at v = speed (m/s)."""
        Minv = np.linalg.inv(self.M)
        K = self.g * self.K0 + speed**2 * self.K2
        return np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ K, -speed * Minv @ self.C1]])

    def eigenvalues(self, speed):
        """Eigenvalues (1/s) at v = speed (m/s), sorted by real part then imaginary part."""
        ev = np.linalg.eigvals(self.state_matrix(speed))
        return ev[np.lexsort((ev.imag, ev.real))]

    def characteristic(self, speed):
        """Coefficients (a4, a3, a2, a1, a0) of det(M s^2 + v C1 s + g K0 + v^2 K2)."""
        M, C, K = self.M, speed * self.C1, self.g * self.K0 + speed**2 * self.K2

        def det2(a, b):  # coefficient pair products for 2 x 2 polynomial determinants
            return a[0, 0] * b[1, 1] + b[0, 0] * a[1, 1] - a[0, 1] * b[1, 0] - b[0, 1] * a[1, 0]

        a4 = np.linalg.det(M)
        a3 = det2(M, C)
        a2 = det2(M, K) + np.linalg.det(C)
        a1 = det2(C, K)
        a0 = np.linalg.det(K)
        return a4, a3, a2, a1, a0

    def capsize_speed(self):
        """Speed (m/s) where the capsize root crosses zero: det(g K0 + v^2 K2) = 0."""
        g = self.g
        # det(g K0 + s K2) = det(K2) s^2 + g det2(K0, K2) s + g^2 det(K0), s = v^2
        K0, K2 = self.K0, self.K2
        cross = K0[0, 0] * K2[1, 1] + K2[0, 0] * K0[1, 1] - K0[0, 1] * K2[1, 0] - K2[0, 1] * K0[1, 0]
        roots = np.roots([np.linalg.det(K2), g * cross, g**2 * np.linalg.det(K0)])
        s = [r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0]
        if not s:
            raise ValueError("no capsize speed: det(g K0 + v^2 K2) has no positive root")
        return float(np.sqrt(min(s)))

    def hurwitz_weave(self, speed):
        """a1 a2 a3 - a0 a3^2 - a4 a1^2: changes sign where the weave pair crosses the axis."""
        a4, a3, a2, a1, a0 = self.characteristic(speed)
        return a1 * a2 * a3 - a0 * a3**2 - a4 * a1**2

    def weave_speed(self, v_max=None):
        """Lowest speed (m/s) above which the weave pair is stable (Hurwitz condition)."""
        v_max = self.capsize_speed() if v_max is None else v_max
        grid = np.linspace(1e-3, v_max, 400)
        values = [self.hurwitz_weave(v) for v in grid]
        for v0, v1, h0, h1 in zip(grid, grid[1:], values, values[1:]):
            if h0 < 0 <= h1:
                return brentq(self.hurwitz_weave, v0, v1, xtol=1e-14, rtol=1e-15)
        raise NotSelfStableError("no weave speed: the weave mode never becomes stable below "
                                 "v_max")

    def self_stable_speeds(self):
        """(v_min, v_max) m/s: the speed range in which every eigenvalue has Re < 0."""
        v_max = self.capsize_speed()
        v_min = self.weave_speed(v_max)
        mid = 0.5 * (v_min + v_max)
        if np.max(self.eigenvalues(mid).real) >= 0:
            raise NotSelfStableError("the bicycle is not self-stable between weave and capsize "
                                     "speeds")
        return v_min, v_max


def _complex_step(bike, index):
    """(dC/dr, dP/dr) at upright along r[index] (0: lean, 1: steer)."""
    r = [0.0, 0.0]
    r[index] = COMPLEX_STEP * 1j
    _, C, P = bike.equations(*r)
    return C.imag / COMPLEX_STEP, P.imag / COMPLEX_STEP


def linearise(bike: Bicycle) -> LinearModel:
    """Linearised uncontrolled bicycle about upright straight running (module docstring)."""
    M, C, _ = bike.equations(0.0, 0.0)
    (dC_lean, dP_lean), (dC_steer, dP_steer) = (_complex_step(bike, b) for b in range(2))
    dC, dP = (dC_lean, dC_steer), (dP_lean, dP_steer)
    bike.last_pitch = 0.0
    R_r, g = bike.params.R_r, bike.params.g
    lean_steer = slice(0, 2)
    return LinearModel(
        M=M[lean_steer, lean_steer].copy(),
        C1=2.0 * C[lean_steer, lean_steer, 2] / R_r,
        K0=-np.array([dP[0][lean_steer], dP[1][lean_steer]]).T / g,
        K2=np.array([dC[0][lean_steer, 2, 2], dC[1][lean_steer, 2, 2]]).T / R_r**2,
        g=g,
        R_r=R_r,
    )
