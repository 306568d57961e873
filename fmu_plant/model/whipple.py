"""The Whipple bicycle: pitch, equations of motion, dependent rates and energy.

Equations of motion (Kane's method with the independent speeds u = sigma_dot,
sigma = (theta lean, delta steer, phi_r rear-wheel angle)):

    M(r) u_dot + c(r)(u, u) = P(r) + tau,   r = (theta, delta),   tau = (0, tau_delta, tau_phi_r)

with c(r)(u, u)_a = c_abg(r) u^b u^g.  The coefficients come from the symbolic
derivation ``fmu_plant.model.codegen`` (module ``fmu_plant.model.generated.whipple``).  Signs:
lean positive to the right, steer positive to the left, z up (docs/theory.md).
Angles in rad, rates in rad/s, lengths in m, torques in N m.

The functions accept floats, numpy arrays (batch evaluation over many states) and
complex numbers (complex-step derivatives).
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np

from fmukit.errors import BikefmuError

from .generated import whipple as gen
from .params import BicycleParameters, paper

try:  # compiled from the same generated code (generated/whipple.h) at install
    from . import _whipple_ext
except ImportError:  # no C compiler at install time: the generated Python code is used
    _whipple_ext = None
#: the kernels the model calls: an extension built from other sources lacks some, and is not used
EXT_FUNCTIONS = ("lean_row", "lean_row_batch", "equations", "torque_field", "servo_field",
                 "servo_torque", "servo_rk4", "servo_rk4_steps", "set_pitch_error", "constants",
                 "plant_model", "plant_advance")
if not all(hasattr(_whipple_ext, name) for name in EXT_FUNCTIONS):
    _whipple_ext = None

PITCH_TOL = 1e-14  # rad, Newton step size at which the pitch is converged
PITCH_MAX_ITER = 50


def _record(name: str, fields_: tuple[str, ...], doc: str) -> type:
    record = NamedTuple(name, [(f, float) for f in fields_])
    record.__doc__ = doc
    return record


#: the lean equation's coefficients (``Bicycle.lean_row``) and their partials along theta (_t)
#: and delta (_d) (``Bicycle.lean_row_partials``), by name
LeanRow = _record("LeanRow", gen.OUTPUTS["lean_row"], "m11, m12, P1 and c_1bg (b <= g).")
LeanRowPartials = _record("LeanRowPartials", gen.OUTPUTS["lean_row_partials"],
                          "Partials of the LeanRow entries along theta (_t) and delta (_d).")


def quadratic_form(c11, c12, c13, c22, c23, c33, u1, u2, u3):
    """c_bg u^b u^g for the symmetric c stored as its upper triangle (one row of c(u, u))."""
    return (c11 * u1 * u1 + c22 * u2 * u2 + c33 * u3 * u3
            + 2.0 * (c12 * u1 * u2 + c13 * u1 * u3 + c23 * u2 * u3))


class PitchError(BikefmuError, ArithmeticError):
    """The front-contact condition has no solution near the guess (Newton failed)."""


if _whipple_ext is not None:
    _whipple_ext.set_pitch_error(PitchError)  # also right for the copy bundled in the FMU


def _sincos(x):
    if isinstance(x, float | int):
        return math.sin(x), math.cos(x)
    if isinstance(x, complex):
        return cmath.sin(x), cmath.cos(x)
    return np.sin(x), np.cos(x)


@dataclass
class Bicycle:
    """A parameter set with its precomputed constants and the last pitch (warm start).

    Real scalar and float64-array evaluations use the compiled kernels when they are
    installed (`compiled=False` forces the Python code; both come from one derivation).
    """

    params: BicycleParameters = field(default_factory=paper)
    compiled: bool = True

    def __post_init__(self):
        self.K = gen.constants(*(getattr(self.params, f.name) for f in fields(self.params)))
        self.K_array = np.array(self.K)
        self.last_pitch = 0.0
        self.ext = _whipple_ext if self.compiled else None

    def _compiled(self, theta, delta):
        return self.ext is not None and isinstance(theta, float) and isinstance(delta, float)

    # -- holonomic constraint ---------------------------------------------------
    def pitch(self, theta, delta, guess=None):
        """Rear-frame pitch mu (rad, nose down) solving the front-contact condition f = 0.

        Newton's method, warm-started from the previous solution (or `guess`).
        """
        st, ct = _sincos(theta)
        sd, cd = _sincos(delta)
        mu = self.last_pitch if guess is None else guess
        for _ in range(PITCH_MAX_ITER):
            sm, cm = _sincos(mu)
            f, f_mu = gen.pitch_residual(st, ct, sd, cd, sm, cm, self.K)
            step = f / f_mu
            mu = mu - step
            if np.all(np.abs(step) < PITCH_TOL):
                break
        else:
            raise PitchError(f"no pitch found at theta = {theta}, delta = {delta} rad")
        if isinstance(mu, float):
            self.last_pitch = mu
        return mu

    def trig(self, theta, delta):
        """(s_theta, c_theta, s_delta, c_delta, s_mu, c_mu) at r, the pitch mu solved."""
        mu = self.pitch(theta, delta)
        return (*_sincos(theta), *_sincos(delta), *_sincos(mu))

    def configuration(self, theta, delta):
        """(trig, pitch partials): the arguments of the generated functions at r."""
        trig = self.trig(theta, delta)
        return trig, gen.pitch_partials(*trig, self.K)

    # -- equations of motion --------------------------------------------------------
    def lean_row(self, theta, delta):
        """m11, m12, P1, c111, c112, c113, c122, c123, c133 (the lean equation, a = 1)."""
        if self._compiled(theta, delta):
            mu, *row = self.ext.lean_row(theta, delta, self.last_pitch, self.K_array)
            self.last_pitch = mu
            return row
        if self.ext is not None and isinstance(theta, np.ndarray) and theta.dtype == float:
            theta, delta = np.broadcast_arrays(theta, np.asarray(delta, dtype=float))
            out = np.empty(theta.shape + (10,))
            self.ext.lean_row_batch(np.ascontiguousarray(theta), np.ascontiguousarray(delta),
                                    self.K_array, out)
            return tuple(np.moveaxis(out[..., 1:], -1, 0))
        trig, partials = self.configuration(theta, delta)
        return gen.lean_row(*trig, *partials, self.K)

    def lean_row_partials(self, theta, delta):
        """Partials of lean_row along theta (first 9) and delta (last 9)."""
        trig, partials = self.configuration(theta, delta)
        third = gen.pitch_partials_3(*trig, *partials, self.K)
        return gen.lean_row_partials(*trig, *partials, *third, self.K)

    def equations(self, theta, delta):
        """M (3, 3), C (3, 3, 3) with C[a, b, g] = c_abg, and P (3,) at r = (theta, delta)."""
        if self._compiled(theta, delta):
            mu, *values = self.ext.equations(theta, delta, self.last_pitch, self.K_array)
            self.last_pitch = mu
            return unpack_equations(values)
        trig, partials = self.configuration(theta, delta)
        return unpack_equations(gen.equations(*trig, *partials, self.K))

    def accelerations(self, theta, delta, u, tau=(0.0, 0.0, 0.0)):
        """u_dot = M^-1 (P + tau - c(u, u)) for speeds u = (theta_dot, delta_dot, phi_r_dot)."""
        if self._compiled(theta, delta):
            mu, *values = self.ext.equations(theta, delta, self.last_pitch, self.K_array)
            self.last_pitch = mu
            return _solve_equations(values, *u, *tau)
        M, C, P = self.equations(theta, delta)
        u = np.asarray(u)
        return np.linalg.solve(M, P + np.asarray(tau) - np.einsum("abg,b,g->a", C, u, u))

    # -- kinematics and energy ---------------------------------------------------
    def rates(self, theta, delta, u):
        """Dependent rates: yaw_rate, pitch_rate, phi_f_dot (rad/s), speed of the rear contact (m/s)."""
        trig, (mu_t, mu_d, *_) = self.configuration(theta, delta)
        psi1, psi2, psi3, phf1, phf2, phf3, _, _ = gen.kinematics(*trig, mu_t, mu_d, self.K)
        pitch_rate = mu_t * u[0] + mu_d * u[1]
        return {
            "yaw_rate": psi1 * u[0] + psi2 * u[1] + psi3 * u[2],
            "pitch_rate": pitch_rate,
            "phi_f_dot": phf1 * u[0] + phf2 * u[1] + phf3 * u[2],
            "speed": self.params.R_r * (u[2] + pitch_rate),
        }

    def front_contact(self, theta, delta):
        """Front contact (m) relative to the rear contact, in heading axes (forward, left)."""
        trig, (mu_t, mu_d, *_) = self.configuration(theta, delta)
        return gen.kinematics(*trig, mu_t, mu_d, self.K)[6:]

    def energy(self, theta, delta, u):
        """Total mechanical energy T + V (J): T = u.M.u / 2, V relative to the ground."""
        M, _, _ = self.equations(theta, delta)
        u = np.asarray(u)
        return 0.5 * u @ M @ u + gen.potential(*self.trig(theta, delta), self.K)[0]


def _solve_equations(values, u1, u2, u3, tau1, tau2, tau3):
    """u_dot from the flat equations output for one state (Cramer's rule, M symmetric)."""
    return np.array(solve_flat(values, u1, u2, u3, tau1, tau2, tau3))


def solve_flat(values, u1, u2, u3, tau1, tau2, tau3):
    """u_dot = M^-1 (P + tau - c(u, u)) as a tuple of floats from the flat equations output.

    ``values``: the 27 values of the generated ``equations`` (M upper triangle, c_abg for
    b <= g, P); Cramer's rule with the symmetric M.
    """
    m11, m12, m13, m22, m23, m33 = values[:6]
    rhs = []
    for a, tau in enumerate((tau1, tau2, tau3)):
        c11, c12, c13, c22, c23, c33 = values[6 + 6 * a: 12 + 6 * a]
        q = quadratic_form(c11, c12, c13, c22, c23, c33, u1, u2, u3)
        rhs.append(values[24 + a] + tau - q)
    b1, b2, b3 = rhs
    A11 = m22 * m33 - m23 * m23
    A12 = m13 * m23 - m12 * m33
    A13 = m12 * m23 - m13 * m22
    det = m11 * A11 + m12 * A12 + m13 * A13
    A22 = m11 * m33 - m13 * m13
    A23 = m12 * m13 - m11 * m23
    A33 = m11 * m22 - m12 * m12
    return ((A11 * b1 + A12 * b2 + A13 * b3) / det,
            (A12 * b1 + A22 * b2 + A23 * b3) / det,
            (A13 * b1 + A23 * b2 + A33 * b3) / det)


def unpack_equations(values):
    """Arrays M, C, P from the flat output of generated.whipple.equations."""
    m = values[:6]
    M = np.array([[m[0], m[1], m[2]], [m[1], m[3], m[4]], [m[2], m[4], m[5]]])
    C = np.empty((3, 3, 3), dtype=M.dtype)
    for a in range(3):
        c = values[6 + 6 * a: 12 + 6 * a]
        C[a] = [[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]]
    return M, C, np.array(values[24:27])
