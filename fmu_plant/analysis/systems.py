"""Vector fields of the bicycle: the full 5-D system and the servo-constrained reduced systems.

Full system, zeta = (theta, delta, theta_dot, delta_dot, phi_r_dot) driven by (tau_delta, tau_phi_r):
    u_dot = M^-1 (P + tau - c(u, u)).

Servo constraints delta = c1 theta + c0, phi_r_dot = omega0 restrict the lean equation (a = 1) to
    theta_ddot = h1 / (m11 + c1 m12),   h1 = P1(r) - c_1bg(r) s^b s^g,
    r = (theta, c1 theta + c0),   s = (theta_dot, c1 theta_dot, omega0).
The modified law adds c0~_dot = eps sat((delta - delta_star) / delta1) (the c0~_dot terms of
the lean equation are neglected, eps being small).  Units: rad, rad/s, rad/s^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fmu_controller.laws import sat

from ..model.whipple import Bicycle, quadratic_form


def _state(v):
    """The state's components, as Python floats for a single state (fast scalar arithmetic)."""
    return v.tolist() if isinstance(v, np.ndarray) and v.ndim == 1 else v


def lean_acceleration(bike: Bicycle, theta, theta_dot, delta, c1, omega0):
    """theta_ddot (rad/s^2) of the lean equation under the servo constraints (module docstring)."""
    m11, m12, P1, c11, c12, c13, c22, c23, c33 = bike.lean_row(theta, delta)
    q = quadratic_form(c11, c12, c13, c22, c23, c33, theta_dot, c1 * theta_dot, omega0)
    return (P1 - q) / (m11 + c1 * m12)


def lean_acceleration_gradient(bike: Bicycle, theta, theta_dot, delta, c1, omega0):
    """Partials of lean_acceleration along (theta at fixed delta, theta_dot, delta)."""
    m11, m12, P1, c11, c12, c13, c22, c23, c33 = bike.lean_row(theta, delta)
    partials = bike.lean_row_partials(theta, delta)
    s1, s2, s3 = theta_dot, c1 * theta_dot, omega0

    def numerator(row):
        _, _, p1, k11, k12, k13, k22, k23, k33 = row
        return p1 - quadratic_form(k11, k12, k13, k22, k23, k33, s1, s2, s3)

    N = numerator((m11, m12, P1, c11, c12, c13, c22, c23, c33))
    D = m11 + c1 * m12
    grads = []
    for row in (partials[:9], partials[9:]):
        N_r = numerator(row)
        D_r = row[0] + c1 * row[1]
        grads.append(N_r / D - N * D_r / D**2)
    dq_ds1 = 2.0 * (c11 * s1 + c12 * s2 + c13 * s3)
    dq_ds2 = 2.0 * (c12 * s1 + c22 * s2 + c23 * s3)
    return grads[0], -(dq_ds1 + c1 * dq_ds2) / D, grads[1]


@dataclass
class FullSystem:
    """zeta_dot for zeta = (theta, delta, theta_dot, delta_dot, phi_r_dot) with torques (N m)."""

    bike: Bicycle

    def rhs(self, t, zeta, tau_delta=0.0, tau_phi_r=0.0):
        theta, delta, *u = _state(zeta)
        u_dot = self.bike.accelerations(theta, delta, u, (0.0, tau_delta, tau_phi_r))
        return np.array([u[0], u[1], *u_dot])


@dataclass
class LinearLawSystem:
    """2-D system v = (theta, theta_dot) under delta = c1 theta + c0, phi_r_dot = omega0."""

    bike: Bicycle
    c1: float
    c0: float
    omega0: float

    def rhs(self, t, v):
        theta, theta_dot = _state(v)
        delta = self.c1 * theta + self.c0
        return np.array([theta_dot, lean_acceleration(self.bike, theta, theta_dot, delta,
                                                      self.c1, self.omega0)])

    def jacobian(self, v):
        theta, theta_dot = v
        delta = self.c1 * theta + self.c0
        f_t, f_td, f_d = lean_acceleration_gradient(self.bike, theta, theta_dot, delta,
                                                    self.c1, self.omega0)
        return np.array([[0.0, 1.0], [f_t + self.c1 * f_d, f_td]])


@dataclass
class ModifiedLawSystem:
    """3-D system v~ = (theta, theta_dot, c0~): delta = c1 theta + c0~, phi_r_dot = omega0,
    c0~_dot = eps sat((delta - delta_star) / delta1)."""

    bike: Bicycle
    c1: float
    omega0: float
    eps: float
    delta1: float
    delta_star: float = 0.0

    def rhs(self, t, v):
        theta, theta_dot, c0 = _state(v)
        delta = self.c1 * theta + c0
        return np.array([
            theta_dot,
            lean_acceleration(self.bike, theta, theta_dot, delta, self.c1, self.omega0),
            self.eps * sat((delta - self.delta_star) / self.delta1),
        ])

    def jacobian(self, v):
        """Analytic 3 x 3 Jacobian (the saturation's linear branch inside |u| < 1, else 0)."""
        theta, theta_dot, c0 = v
        delta = self.c1 * theta + c0
        f_t, f_td, f_d = lean_acceleration_gradient(self.bike, theta, theta_dot, delta,
                                                    self.c1, self.omega0)
        slope = self.eps / self.delta1 if abs(delta - self.delta_star) < self.delta1 else 0.0
        return np.array([
            [0.0, 1.0, 0.0],
            [f_t + self.c1 * f_d, f_td, f_d],
            [slope * self.c1, 0.0, slope],
        ])
