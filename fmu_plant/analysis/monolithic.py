"""Monolithic reference of the closed loop: plant and control law integrated together in-process.

The plant is the servo mode of ``fmu_plant.fmu.plant`` with the ideal wheel (phi_r_dot = omega0):
its vector field ``Plant.servo_field``; the control law (``fmu_controller.laws``) is applied
continuously instead of at communication points:

    theta_m  = theta + drift
    delta_c  = clip(clip(c1 theta_m + c0~, +-steer_limit), +-travel)
    c0~_dot  = laws.intercept_rate(c1 theta_m + c0~)     (0 for the linear law)

(the controller's clip to its steer_limit, then the plant's to the servo's travel).
Integration: scipy ``solve_ivp`` DOP853, rtol 1e-11 (atol 1e-12).  Units: rad, rad/s, m, s.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from fmu_controller.laws import ControlLaw, clipped_steer, intercept_rate, steer_command
from fmu_plant.analysis.servo import DEFAULT_SERVO, SteerServo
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
    omega0, c1, steer_limit = law.omega0, law.c1, law.steer_limit

    def rhs(t, z):
        theta, delta, thd, dd, x, y, psi, c0 = z.tolist()
        theta_m = theta + drift
        raw = c1 * theta_m + c0
        command = clipped_steer(c1, theta_m, c0, steer_limit)
        d = plant.servo_field([theta, delta, thd, dd, omega0, x, y, psi], plant.servo(command),
                              omega0)
        return [d[0], d[1], d[2], d[3], d[5], d[6], d[7], intercept_rate(law, raw)]

    return rhs


def simulate_monolithic(bike: Bicycle, law: ControlLaw, servo: SteerServo = DEFAULT_SERVO,
                        drift: float = 0.0, t_end: float = 5.0, t_eval=None, *,
                        theta0: float = 0.0, theta_dot0: float = 0.0, delta0: float = 0.0,
                        delta_dot0: float = 0.0, rtol: float = RTOL,
                        atol: float = ATOL) -> dict[str, np.ndarray]:
    """Integrate the monolithic loop (module docstring) from t = 0 to t_end (s).

    The wheel turns at the law's omega0; drift (rad) offsets the measured lean.  Initial
    state: theta0, theta_dot0, delta0, delta_dot0, x = y = psi = 0, c0~ = law.c0 (c0~ stays
    c0 under the linear law).  Returns {"t", each name of ``STATE``, "theta_measured",
    "steer_command"} (arrays at t_eval, or at the solver's steps).
    Raises RuntimeError if the integration fails.
    """
    plant = Plant(defaults(bike.params) | {"mode": "servo", **servo.settings()})
    z0 = [theta0, delta0, theta_dot0, delta_dot0, 0.0, 0.0, 0.0, law.c0]
    sol = solve_ivp(monolithic_rhs(plant, law, float(drift)), (0.0, t_end),
                    [float(v) for v in z0], method=METHOD, rtol=rtol, atol=atol, t_eval=t_eval)
    if not sol.success:
        raise RuntimeError(f"monolithic integration failed: {sol.message}")
    out = {"t": sol.t}
    out.update({name: sol.y[i] for i, name in enumerate(STATE)})
    out["theta_measured"] = out["theta"] + drift
    out["steer_command"] = steer_command(law, out["theta_measured"], out["c0"])
    return out
