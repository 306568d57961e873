"""Monolithic reference of the closed loop: plant and control law integrated together in-process.

The plant is the servo mode of ``fmu_plant.fmu.plant`` with the ideal wheel (phi_r_dot = omega0):
its vector field ``Plant.servo_field``; the control law (``fmu_controller.laws``) is applied
continuously instead of at communication points:

    theta_m  = theta + drift
    delta_c  = clip(c1 theta_m + c0~, +-steer_travel)     (the plant's clip to its travel)
    c0~_dot  = laws.intercept_rate(c1 theta_m + c0~)     (eps = 0: linear law)

(the controller's steer_limit and the plant's steer_travel are one clip here).  Integration:
scipy ``solve_ivp`` DOP853, rtol 1e-11 (atol 1e-12).  Units: rad, rad/s, m, s.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from fmu_controller.laws import ControlLaw, intercept_rate, steer_command
from fmu_plant.fmu.plant import Plant
from fmu_plant.fmu.variables import defaults
from fmu_plant.model.whipple import Bicycle

RTOL = 1e-11
ATOL = 1e-12
METHOD = "DOP853"

#: names of the state components, in order
STATE = ("theta", "delta", "theta_dot", "delta_dot", "x", "y", "psi", "c0")


def monolithic_rhs(plant: Plant, law: ControlLaw, drift: float):
    """The vector field f(t, z) of the closed loop, z ordered as ``STATE``."""
    omega0 = law.omega0

    def rhs(t, z):
        theta, delta, thd, dd, x, y, psi, c0 = z.tolist()
        raw = law.c1 * (theta + drift) + c0
        d = plant.servo_field([theta, delta, thd, dd, omega0, x, y, psi], plant.servo(raw),
                              omega0)
        return [d[0], d[1], d[2], d[3], d[5], d[6], d[7], intercept_rate(law, raw)]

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
    plant = Plant(defaults(bike.params) | {
        "mode": "servo", "actuator_frequency": float(wn), "actuator_damping": float(zeta),
        "steer_rate_limit": float(rate_limit), "steer_travel": float(steer_travel)})
    law = ControlLaw(law="modified" if eps > 0.0 else "linear", c1=float(c1), c0=float(c0),
                     omega0=float(omega0), eps=float(eps), delta1=float(delta1),
                     delta_star=float(delta_star), steer_limit=float(steer_travel))
    z0 = [theta0, delta0, theta_dot0, delta_dot0, 0.0, 0.0, 0.0, c0]
    sol = solve_ivp(monolithic_rhs(plant, law, float(drift)), (0.0, t_end),
                    [float(v) for v in z0], method=METHOD, rtol=rtol, atol=atol, t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(f"monolithic integration failed: {sol.message}")
    out = {"t": sol.t}
    out.update({name: sol.y[i] for i, name in enumerate(STATE)})
    out["theta_measured"] = out["theta"] + drift
    out["steer_command"] = steer_command(law, out["theta_measured"], out["c0"])
    return out
