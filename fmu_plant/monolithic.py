"""Monolithic reference of the closed loop: plant and control law integrated together in-process.

The plant is the servo mode of ``fmu_plant/bikefmu_bicycle_plant.py`` with the ideal wheel
(phi_r_dot = omega0, no wheel lag); the control law (``fmu_controller/laws.py``) is applied
continuously instead of at communication points:

    theta_m        = theta + drift
    delta_c        = clip(c1 theta_m + c0~, +-steer_travel)
    c0~_dot        = eps sat((c1 theta_m + c0~ - delta_star) / delta1)     (eps = 0: linear law)
    delta_dot_ref  = clip(wn / (2 zeta) (delta_c - delta), +-rate_limit)
    delta_ddot     = 2 zeta wn (delta_dot_ref - delta_dot)
    theta_ddot     = (P1 - c_1bg s^b s^g - m12 delta_ddot) / m11,   s = (theta_dot, delta_dot, omega0)
    x_dot = v cos psi,  y_dot = v sin psi,  psi_dot = yaw_rate,  v = R_r (omega0 + pitch_rate)

(the controller's steer_limit and the plant's steer_travel are one clip here).  Integration:
scipy ``solve_ivp`` DOP853, rtol 1e-11 (atol 1e-12).  Units: rad, rad/s, m, s.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from fmu_plant.whipple import Bicycle

RTOL = 1e-11
ATOL = 1e-12
METHOD = "DOP853"

#: names of the state components, in order
STATE = ("theta", "delta", "theta_dot", "delta_dot", "x", "y", "psi", "c0")


def _clip(v, lim):
    return min(max(v, -lim), lim)


def monolithic_rhs(bike: Bicycle, c1, omega0, eps, delta1, delta_star, drift, wn, zeta,
                   rate_limit, steer_travel):
    """The vector field f(t, z) of the closed loop, z ordered as ``STATE``."""
    R_r = bike.params.R_r
    gain = wn / (2.0 * zeta)
    w = omega0

    def rhs(t, z):
        theta, delta, thd, dd, _, _, psi, c0 = z.tolist()
        raw = c1 * (theta + drift) + c0
        c0_dot = eps * _clip((raw - delta_star) / delta1, 1.0) if eps != 0.0 else 0.0
        dc = _clip(raw, steer_travel)
        ref = _clip(gain * (dc - delta), rate_limit)
        dd_dot = 2.0 * zeta * wn * (ref - dd)
        m11, m12, P1, c11, c12, c13, c22, c23, c33 = bike.lean_row(theta, delta)
        q = (c11 * thd * thd + c22 * dd * dd + c33 * w * w
             + 2.0 * (c12 * thd * dd + c13 * thd * w + c23 * dd * w))
        thdd = (P1 - q - m12 * dd_dot) / m11
        r = bike.rates(theta, delta, (thd, dd, w))
        v = R_r * (w + r["pitch_rate"])
        return [thd, dd, thdd, dd_dot, v * math.cos(psi), v * math.sin(psi), r["yaw_rate"],
                c0_dot]

    return rhs


def simulate_monolithic(bike: Bicycle, c1: float, c0: float, omega0: float, eps: float = 0.0,
                        delta1: float = 0.1, delta_star: float = 0.0, drift: float = 0.0,
                        wn: float = 50.0, zeta: float = 1.0, rate_limit: float = math.inf,
                        theta0: float = 0.0, t_end: float = 5.0, t_eval=None, *,
                        theta_dot0: float = 0.0, delta0: float = 0.0, delta_dot0: float = 0.0,
                        steer_travel: float = 1.5, rtol: float = RTOL,
                        atol: float = ATOL) -> dict[str, np.ndarray]:
    """Integrate the monolithic loop (module docstring) from t = 0 to t_end (s).

    eps = 0 is the linear law (c0~ = c0 throughout).  Initial state: theta0, theta_dot0,
    delta0, delta_dot0, x = y = psi = 0, c0~ = c0.  Returns {"t", each name of ``STATE``,
    "theta_measured", "steer_command"} (arrays at t_eval, or at the solver's steps).
    Raises RuntimeError if the integration fails.
    """
    if not (math.isfinite(wn) and wn > 0.0 and math.isfinite(zeta) and zeta > 0.0):
        raise ValueError(f"wn = {wn}, zeta = {zeta}: both must be finite and > 0")
    if not (eps >= 0.0 and math.isfinite(eps)) or not delta1 > 0.0:
        raise ValueError(f"eps = {eps} must be finite and >= 0, delta1 = {delta1} > 0")
    if not (rate_limit > 0.0 and steer_travel > 0.0):
        raise ValueError(f"rate_limit = {rate_limit}, steer_travel = {steer_travel}: must be > 0")
    rhs = monolithic_rhs(bike, float(c1), float(omega0), float(eps), float(delta1),
                         float(delta_star), float(drift), float(wn), float(zeta),
                         float(rate_limit), float(steer_travel))
    z0 = [theta0, delta0, theta_dot0, delta_dot0, 0.0, 0.0, 0.0, c0]
    sol = solve_ivp(rhs, (0.0, t_end), [float(v) for v in z0], method=METHOD, rtol=rtol,
                    atol=atol, t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(f"monolithic integration failed: {sol.message}")
    out = {"t": sol.t}
    out.update({name: sol.y[i] for i, name in enumerate(STATE)})
    out["theta_measured"] = out["theta"] + drift
    out["steer_command"] = np.clip(c1 * out["theta_measured"] + out["c0"],
                                   -steer_travel, steer_travel)
    return out
