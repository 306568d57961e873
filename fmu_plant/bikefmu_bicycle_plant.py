"""The nonlinear Whipple bicycle as an FMI 2.0 co-simulation slave (pythonfmu): ``BicyclePlant``.

The slave module's file name is unique on purpose (two pythonfmu FMUs whose slave modules share
a file name cannot be loaded in one process).  The model is the bundled copy of
``fmu_plant/whipple.py`` (with ``whipple_generated.py``, ``params.py`` and, when it was built,
the compiled accelerator ``_whipple_ext*.so``), packaged inside the FMU's resources as the
package ``bikefmu_plant_model`` (see ``fmu_plant/build.py``).  If the accelerator cannot be
imported (other platform or Python), ``whipple.py`` falls back to the generated Python code.
Only numpy and scipy are needed from the host.

Signs and units: lean theta positive right, steer delta positive left, rad, rad/s, m, N.m.
State z = (theta, delta, theta_dot, delta_dot, phi_r_dot, x, y, psi); (x, y) is the rear
contact point, x_dot = v cos psi, y_dot = v sin psi with v = R_r (phi_r_dot + pitch_rate) and
psi_dot = yaw_rate (``Bicycle.rates``).

Modes (String parameter ``mode``):

* ``"servo"`` (default): the steer angle is driven by a rate-limited second-order actuator and
  the rear wheel spin rate is prescribed.  With the command clipped to the travel,
  ``delta_c = clip(steer_command, +-steer_travel)``, wn = actuator_frequency,
  zeta = actuator_damping and L = steer_rate_limit:

      delta_dot_ref = clip(wn / (2 zeta) (delta_c - delta), +-L)
      delta_ddot    = 2 zeta wn (delta_dot_ref - delta_dot)

  Unsaturated this is exactly delta_ddot = wn^2 (delta_c - delta) - 2 zeta wn delta_dot; when
  saturated, delta_dot is a first-order lag (time constant 1/(2 zeta wn)) of a reference
  bounded by L, so |delta_dot| never exceeds max(|delta_dot(0)|, L).  The right-hand side is
  continuous (Lipschitz).  L = inf disables the rate limit.  The travel limit acts on the
  command; the actuator itself may overshoot it by the second-order overshoot (none for step
  commands with zeta >= 1, the default zeta = 1).
  Rear wheel: ``wheel_speed_time_constant`` T = 0 (default) is ideal: phi_r_dot is set to
  ``wheel_speed_command`` at the start of each communication step and held (phi_r_ddot = 0
  inside the step); T > 0 is a first-order lag phi_r_ddot = (command - phi_r_dot) / T.
  Lean: theta_ddot = (P1 - c_1bg s^b s^g - m12 delta_ddot - m13 phi_r_ddot) / m11 with
  s = (theta_dot, delta_dot, phi_r_dot) (coefficients from ``Bicycle.lean_row``, and m13 from
  ``Bicycle.equations`` when T > 0).
  Output ``steer_torque`` is the torque the servo applies: row 2 of M u_dot + c(u, u) - P at
  the end of the step, evaluated with the inputs held during that step (nan, with an error
  logged, if the pitch cannot be solved there).
* ``"torque"``: the full 5-D Whipple system u_dot = M^-1 (P + tau - c(u, u)) driven by the
  inputs ``steer_torque_input`` and ``drive_torque`` (N.m; the input names differ from the
  output ``steer_torque`` because FMI names are unique), which ``steer_torque`` echoes.

Integration (String parameter ``integrator``), inputs held constant over each communication
step [t, t + h]; canHandleVariableCommunicationStepSize is true:

* ``"dop853"`` (default): scipy ``solve_ivp`` with DOP853 (rtol 1e-10, atol 1e-12) per step.
* ``"rk4"``: classical fourth-order Runge-Kutta, the step split into n = ceil(h / max_substep)
  equal substeps (``max_substep`` default 1 ms; ``substeps``).  In mode 'servo' a substep that
  crosses a rate-limit switch (delta_dot_ref entering or leaving +-L) is split at the crossing,
  so RK4 keeps its order on the piecewise-smooth servo.  Measured against "dop853"
  (tests/test_plant_fmu.py), max_substep = 1 ms: closed loop steer_command = -4 theta,
  theta0 = 0.05, 7 rad/s, wn = 50 rad/s, zeta = 1, L = 1.047 rad/s, 5 s at h = 1 ms and 10 ms:
  lean 8e-11 rad, steer 4e-9 rad, lean rate 8e-9 rad/s, steer rate 3.5e-7 rad/s (the servo's
  initial rate transient, time constant 10 ms), x, y, psi < 4e-9; torque mode, 2 s at
  h = 10 ms: 1e-11; the saturating servo of the servo-mode test (wn = 20 rad/s, zeta = 0.7,
  L = 0.5 rad/s, falling bicycle), first 0.5 s: 7e-10 (4e-11 with max_substep = 0.5 ms);
  to the fall at 0.57 s (lean rate up to 7 rad/s): 2e-9 (1.3e-10 with 0.5 ms).  It costs a fixed
  4 right-hand sides per substep (see benchmarks/bench_fmu.py for the costs).  It is not the default because its error at wn = 20 rad/s with
  large lean rates (2e-9 over the state in the servo-mode test) exceeds the 1e-9 guaranteed
  there for the default (1 ms substeps).

The right-hand side takes the pitch, the lean row (or the full equations with a wheel lag or in
mode 'torque') and the rate coefficients from one call (``Bicycle.lean_state``,
``Bicycle.dynamics_state``).  The servo law, the lean equation solved for theta_ddot and the
steer torque have one definition (``servo_kernels`` in tools/derive_whipple.py), generated as
``servo_field`` and ``servo_torque`` into whipple_generated.py and whipple_generated.h; the
compiled accelerator evaluates the C copy (``servo_field``; with integrator 'rk4' a whole
communication step is ``plant_advance`` of fmu_plant/native/plant_model.c, the stepping of
BicyclePlantNative.fmu).  The output ``steer_torque`` is computed when it is first read after
a step (it does not change the warm start of the pitch solver, so reading it or not leaves the
trajectory bit-identical).

Sensor: theta_measured = theta + gyro_drift + b + noise_std n1 and delta_measured = delta +
steer_noise_std n2, with n1, n2 standard normal samples of the generator of
``fmu_plant/noise.py`` (xoshiro256** seeded with the Integer ``seed`` in [0, 2^31 - 1],
Box-Muller; the same samples as its C copy in BicyclePlantNative.fmu) drawn once per accepted
doStep (and once at initialization), and the bias random walk b(t + h) = b(t) +
bias_walk_std sqrt(h) n3, b(0) = 0.  With noise_std, steer_noise_std and bias_walk_std all 0
nothing is drawn.

No output depends directly on an input (the outputs are functions of the state and of the
inputs held during the last step), so ModelStructure declares empty dependencies.

Errors:

* a parameter out of range makes fmi2ExitInitializationMode fail (fatal status) with a message
  naming the variable, its value and the allowed range;
* ``fmi2DoStep`` refuses (fmi2Discard, message logged, state unchanged) h <= 0, non-finite t/h
  or inputs, a call before initialization or after a fall, and an integration failure;
* when |theta| exceeds ``fall_angle`` at the end of a step, the step is kept, ``fallen``
  becomes true, the time and lean are logged and doStep returns fmi2Discard;
* log messages reach the host only if the instance was created with ``loggingOn``.

FMU state (get/set/serialize, JSON): time, continuous state, inputs, inputs held in the last
step, parameters, generator state (``NoiseGenerator.s``), bias and noise samples, the steer torque
(null until computed), ``Bicycle.last_pitch``, ``fallen`` and the initialization flag.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from pythonfmu import (
    Boolean,
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
    String,
)
from pythonfmu.enums import Fmi2Status
from scipy.integrate import solve_ivp

try:  # inside the FMU: the bundled copy of cosim/fmu_guard.py (standard library only)
    import bikefmu_plant_guard as _guard
except ModuleNotFoundError:  # running from the source tree (not from an FMU)
    from cosim import fmu_guard as _guard

# inside the FMU: the bundled package bikefmu_plant_model
_params = _guard.bundled_module("bikefmu_plant_model.params", "fmu_plant.params")
_whipple = _guard.bundled_module("bikefmu_plant_model.whipple", "fmu_plant.whipple")
_noise = _guard.bundled_module("bikefmu_plant_model.noise", "fmu_plant.noise")

_guarded = _guard.guarded

RTOL = 1e-10
ATOL = 1e-12
METHOD = "DOP853"

INTEGRATORS = ("dop853", "rk4")
DEFAULT_INTEGRATOR = "dop853"
DEFAULT_MAX_SUBSTEP = 1e-3

MODES = ("servo", "torque")  # in the order of PLANT_SERVO, PLANT_TORQUE of plant_model.h
SEED_MAX = 2**31 - 1  # the largest FMI Integer: seeds are 0 .. SEED_MAX

#: FMI unit names of the parameter file units
_FMI_UNIT = {"m": "m", "rad": "rad", "kg": "kg", "kg m^2": "kg.m2", "m/s^2": "m/s2"}


def _default_physical() -> dict[str, float]:
    """Defaults of the physical parameters: the set the FMU was built with, else 'paper'.

    The build writes the set as ``defaults.json`` into the bundled model package.
    """
    path = Path(_whipple.__file__).with_name("defaults.json")
    if path.is_file():
        return _params.BicycleParameters.from_dict(json.loads(path.read_text())).to_dict()
    return _params.paper().to_dict()


PHYSICAL_DEFAULTS: dict[str, float] = _default_physical()


def _finite(v):
    return math.isfinite(v)


#: other Real parameters: name -> (default, unit, allowed range text, check, description)
_OTHER_PARAMETERS: dict[str, tuple] = {
    "theta0": (0.0, "rad", "finite and |theta0| < fall_angle", _finite, "Initial lean angle."),
    "theta_dot0": (0.0, "rad/s", "finite", _finite, "Initial lean rate."),
    "delta0": (0.0, "rad", "finite (|delta0| <= steer_travel in mode 'servo')", _finite,
               "Initial steer angle."),
    "delta_dot0": (0.0, "rad/s", "finite", _finite, "Initial steer rate."),
    "phi_r_dot0": (15.0, "rad/s", "finite", _finite,
                   "Initial rear-wheel spin rate (mode 'torque', or servo with a wheel lag; "
                   "the ideal servo sets it to wheel_speed_command at each step start)."),
    "psi0": (0.0, "rad", "finite", _finite, "Initial heading (yaw) angle."),
    "x0": (0.0, "m", "finite", _finite, "Initial rear contact x (ground frame)."),
    "y0": (0.0, "m", "finite", _finite, "Initial rear contact y (ground frame)."),
    "actuator_frequency": (50.0, "rad/s", "finite and > 0", lambda v: _finite(v) and v > 0,
                           "Natural frequency wn of the steer servo (mode 'servo')."),
    "actuator_damping": (1.0, "1", "finite and > 0", lambda v: _finite(v) and v > 0,
                         "Damping ratio zeta of the steer servo (mode 'servo')."),
    "steer_rate_limit": (1.047, "rad/s", "> 0 (inf allowed)", lambda v: v > 0,
                         "Steer rate limit of the servo (mode 'servo'); inf: none."),
    "steer_travel": (1.5, "rad", "> 0 (inf allowed)", lambda v: v > 0,
                     "Steer travel: the servo command is clipped to +-steer_travel."),
    "max_substep": (DEFAULT_MAX_SUBSTEP, "s", "finite and > 0", lambda v: _finite(v) and v > 0,
                    "Largest RK4 substep (integrator 'rk4'): each communication step h is split "
                    "into ceil(h / max_substep) equal substeps."),
    "wheel_speed_time_constant": (0.0, "s", "finite and >= 0", lambda v: _finite(v) and v >= 0,
                                  "Time constant of the rear-wheel speed lag (0: ideal)."),
    "gyro_drift": (0.0, "rad", "finite", _finite, "Constant offset of theta_measured."),
    "noise_std": (0.0, "rad", "finite and >= 0", lambda v: _finite(v) and v >= 0,
                  "Standard deviation of the white noise on theta_measured (per doStep)."),
    "bias_walk_std": (0.0, "rad/sqrt(s)", "finite and >= 0", lambda v: _finite(v) and v >= 0,
                      "Intensity of the random-walk bias on theta_measured."),
    "steer_noise_std": (0.0, "rad", "finite and >= 0", lambda v: _finite(v) and v >= 0,
                        "Standard deviation of the white noise on delta_measured (per doStep)."),
    "fall_angle": (1.0, "rad", "0 < fall_angle <= pi/2", lambda v: 0 < v <= math.pi / 2,
                   "The bicycle has fallen when |theta| > fall_angle."),
}

#: inputs: name -> (start, unit, description)
_INPUTS: dict[str, tuple] = {
    "steer_command": (0.0, "rad", "Steer angle command of the servo (mode 'servo')."),
    "wheel_speed_command": (15.0, "rad/s", "Rear-wheel spin rate command (mode 'servo')."),
    "steer_torque_input": (0.0, "N.m", "Steer torque applied (mode 'torque')."),
    "drive_torque": (0.0, "N.m", "Rear-wheel drive torque applied (mode 'torque')."),
}

#: Real outputs: name -> (unit, description)
_OUTPUTS: dict[str, tuple] = {
    "theta": ("rad", "Lean angle, positive right."),
    "theta_dot": ("rad/s", "Lean rate."),
    "delta": ("rad", "Steer angle, positive left."),
    "delta_dot": ("rad/s", "Steer rate."),
    "phi_r_dot": ("rad/s", "Rear-wheel spin rate."),
    "x": ("m", "Rear contact point x (ground frame)."),
    "y": ("m", "Rear contact point y (ground frame)."),
    "psi": ("rad", "Heading (yaw) angle."),
    "theta_measured": ("rad", "Measured lean: theta + gyro_drift + bias + noise."),
    "delta_measured": ("rad", "Measured steer: delta + noise."),
    "steer_torque": ("N.m", "Steer torque: required by the servo (mode 'servo') or the "
                            "applied input held in the last step (mode 'torque')."),
}
_STATE_INDEX = {"theta": 0, "delta": 1, "theta_dot": 2, "delta_dot": 3, "phi_r_dot": 4,
                "x": 5, "y": 6, "psi": 7}

UNITS: dict[str, str] = {
    **{k: _FMI_UNIT[_params.FIELD_INFO[i].unit] for i, k in enumerate(PHYSICAL_DEFAULTS)},
    **{k: v[1] for k, v in _OTHER_PARAMETERS.items()},
    **{k: v[1] for k, v in _INPUTS.items()},
    **{k: v[0] for k, v in _OUTPUTS.items()},
}

OUTPUT_DEPENDENCIES: dict[str, tuple] = {**{k: () for k in _OUTPUTS}, "fallen": ()}


class ParameterRangeError(ValueError):
    pass


def _check_settings(p: dict[str, Any]) -> None:
    """Raise ParameterRangeError naming the first actuator/sensor/initial value out of range."""
    if p["mode"] not in MODES:
        raise ParameterRangeError(f"mode = {p['mode']!r} is out of range: must be one of "
                                  f"{', '.join(repr(m) for m in MODES)}")
    if p["integrator"] not in INTEGRATORS:
        raise ParameterRangeError(f"integrator = {p['integrator']!r} is out of range: must be one "
                                  f"of {', '.join(repr(m) for m in INTEGRATORS)}")
    for name, (_, unit, rule, check, _) in _OTHER_PARAMETERS.items():
        value = p[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                math.isnan(value) or not check(float(value)):
            raise ParameterRangeError(f"{name} = {value!r} {unit} is out of range: must be {rule}")
    if abs(p["theta0"]) >= p["fall_angle"]:
        raise ParameterRangeError(f"theta0 = {p['theta0']!r} rad is out of range: must satisfy "
                                  f"|theta0| < fall_angle = {p['fall_angle']!r} rad")
    if p["mode"] == "servo" and abs(p["delta0"]) > p["steer_travel"]:
        raise ParameterRangeError(f"delta0 = {p['delta0']!r} rad is out of range: must satisfy "
                                  f"|delta0| <= steer_travel = {p['steer_travel']!r} rad")
    seed = p["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= SEED_MAX:
        raise ParameterRangeError(f"seed = {seed!r} is out of range: must be an integer in "
                                  f"[0, {SEED_MAX}]")


# generated by tools/derive_whipple.py (servo_kernels) from the one definition of the servo mode
_servo_field = _whipple.gen.servo_field
_servo_torque = _whipple.gen.servo_torque


def substeps(h: float, max_substep: float) -> int:
    """Number of equal RK4 substeps of a communication step h: ceil(h / max_substep), >= 1.

    A quotient within 1e-12 (relative) above an integer counts as that integer, so that
    h = 7 ms with max_substep = 1 ms gives 7 substeps despite 0.007 / 0.001 = 7.000000000000001.
    """
    return max(1, math.ceil(h / max_substep * (1.0 - 1e-12)))


class Plant:
    """The plant's vector field for fixed parameters (usable without the FMI layer)."""

    def __init__(self, p: dict[str, Any]):
        physical = {k: float(p[k]) for k in PHYSICAL_DEFAULTS}
        self.bike = _whipple.Bicycle(_params.BicycleParameters.from_dict(physical))
        self.R_r = physical["R_r"]
        self.mode = p["mode"]
        self.integrator = p.get("integrator", DEFAULT_INTEGRATOR)
        self.max_substep = float(p.get("max_substep", DEFAULT_MAX_SUBSTEP))
        self.wn = float(p["actuator_frequency"])
        self.zeta = float(p["actuator_damping"])
        self.rate_limit = float(p["steer_rate_limit"])
        self.travel = float(p["steer_travel"])
        self.tau_w = float(p["wheel_speed_time_constant"])
        self._ref_gain = self.wn / (2.0 * self.zeta)  # delta_dot_ref per rad of steer error
        self._rate_gain = 2.0 * self.zeta * self.wn   # delta_ddot per rad/s of rate error
        ext = self.bike.ext  # the compiled plant_model.c (fmu_plant/native) for integrator rk4
        self._model = None if ext is None else ext.plant_model(
            tuple(physical.values()), MODES.index(self.mode), self.wn, self.zeta,
            self.rate_limit, self.travel, self.tau_w, self.max_substep)

    def servo_accelerations(self, z, steer_command, wheel_speed_command):
        """(theta_ddot, delta_ddot, phi_r_ddot) of the servo mode."""
        dc = min(max(steer_command, -self.travel), self.travel)
        return self._servo(z, dc, wheel_speed_command)[2:5]

    def _servo(self, z, dc, wc):
        """z_dot of the servo mode for the clipped command dc: the generated ``servo_field``.

        Its arguments come from one pitch solve: ``Bicycle.lean_state`` with the ideal wheel
        (phi_r_ddot = 0, so m13 is not needed), ``Bicycle.dynamics_state`` with a wheel lag.
        The ideal wheel with the compiled accelerator: its ``servo_field`` (the same generated
        kernel in C, one call).
        """
        theta, delta, thd, dd, w, _, _, psi = z
        servo = (dc, self._ref_gain, self._rate_gain, self.rate_limit)
        bike = self.bike
        if self.tau_w == 0.0 and bike.ext is not None:
            mu, *z_dot = bike.ext.servo_field(z, *servo, bike.last_pitch, bike.K_array)
            bike.last_pitch = mu
            return z_dot
        if self.tau_w > 0.0:  # the lean row with m13 and the yaw coefficients picked out
            s = bike.dynamics_state(theta, delta)
            return _servo_field(s[3], s[4], s[5], s[27], *s[9:15], *s[30:33], s[1], s[2],
                                delta, thd, dd, w, (wc - w) / self.tau_w, math.sin(psi),
                                math.cos(psi), *servo, bike.K)
        s = bike.lean_state(theta, delta)
        return _servo_field(s[3], s[4], 0.0, *s[5:15], s[1], s[2], delta, thd, dd, w, 0.0,
                            math.sin(psi), math.cos(psi), *servo, bike.K)

    def _torque(self, theta, delta, thd, dd, w, tau_d, tau_w):
        """(theta_ddot, delta_ddot, phi_r_ddot, yaw_rate, v) of the torque mode."""
        s = self.bike.dynamics_state(theta, delta)
        thdd, dd_dot, w_dot = _whipple.solve_flat(s[3:30], thd, dd, w, 0.0, tau_d, tau_w)
        v = self.R_r * (w + s[1] * thd + s[2] * dd)
        return thdd, dd_dot, w_dot, s[30] * thd + s[31] * dd + s[32] * w, v

    def _field(self, inputs):
        """f(z) -> z_dot (a tuple) with the inputs held: the vector field of the mode."""
        if self.mode == "servo":
            dc = min(max(inputs[0], -self.travel), self.travel)
            wc = inputs[1]
            servo = self._servo
            return lambda z: servo(z, dc, wc)
        tau_d, tau_w = inputs[2], inputs[3]
        torque = self._torque
        cos, sin = math.cos, math.sin

        def f(z):
            theta, delta, thd, dd, w, _, _, psi = z
            thdd, dd_dot, w_dot, yaw, v = torque(theta, delta, thd, dd, w, tau_d, tau_w)
            return thd, dd, thdd, dd_dot, w_dot, v * cos(psi), v * sin(psi), yaw
        return f

    def rhs(self, t, z, inputs):
        """z_dot as a list (scipy signature; z a sequence or an array)."""
        return list(self._field(inputs)(z.tolist() if isinstance(z, np.ndarray) else z))

    def steer_torque(self, z, inputs) -> float:
        """Output steer_torque at state z with the held inputs (leaves ``bike.last_pitch``)."""
        if self.mode == "torque":
            return float(inputs[2])
        last_pitch = self.bike.last_pitch
        try:
            return self._servo_torque(z, inputs)
        finally:
            self.bike.last_pitch = last_pitch

    def _servo_torque(self, z, inputs) -> float:
        """The generated ``servo_torque`` from ``Bicycle.dynamics_state`` (rows 1 and 2), or
        the accelerator's (one call)."""
        theta, delta, thd, dd, w = z[0], z[1], z[2], z[3], z[4]
        servo = (min(max(inputs[0], -self.travel), self.travel), self._ref_gain,
                 self._rate_gain, self.rate_limit)
        w_dot = (inputs[1] - w) / self.tau_w if self.tau_w > 0.0 else 0.0
        bike = self.bike
        if bike.ext is not None:
            return bike.ext.servo_torque(z, w_dot, *servo, bike.last_pitch, bike.K_array)[1]
        s = bike.dynamics_state(theta, delta)
        return float(_servo_torque(s[3], s[4], s[5], s[27], *s[9:15], s[6], s[7], s[28],
                                   *s[15:21], delta, thd, dd, w, w_dot, *servo, bike.K)[0])

    def advance(self, t, h, z, inputs):
        """The state at t + h as a list (``integrator``); raises RuntimeError on failure."""
        z = [float(v) for v in z]
        if self.mode == "servo" and self.tau_w == 0.0:
            z[4] = float(inputs[1])
        if self.integrator == "rk4":
            return self._rk4(z, h, inputs)
        sol = solve_ivp(self.rhs, (t, t + h), z, method=METHOD, rtol=RTOL, atol=ATOL,
                        args=(tuple(inputs),))
        if not sol.success:
            raise RuntimeError(sol.message)
        return sol.y[:, -1].tolist()

    def _rk4(self, z, h, inputs):
        """Classical RK4 over substeps(h, max_substep) equal substeps.

        Servo mode with a finite rate limit: the right-hand side has a kink where delta_dot_ref
        enters or leaves the limit, i.e. where delta crosses dc -+ L / (wn / (2 zeta)) (dc is
        held over the step).  A substep that crosses such a boundary is split at the crossing
        (located by the Illinois method on the RK4 solution), so that RK4 only integrates
        smooth pieces and keeps its fourth order.  With the compiled accelerator the whole
        step is ``plant_advance`` of fmu_plant/native/plant_model.c (the stepping of
        BicyclePlantNative.fmu), the arithmetic of this loop on the compiled kernels.
        """
        bike = self.bike
        if bike.ext is not None:
            mu, *z = bike.ext.plant_advance(self._model, z, h, inputs, bike.last_pitch)
            bike.last_pitch = mu
            return z
        n = substeps(h, self.max_substep)
        dt = h / n
        step = self._rk4_stepper(inputs)
        if self.mode == "servo" and math.isfinite(self.rate_limit):
            dc = min(max(inputs[0], -self.travel), self.travel)
            band = self.rate_limit / self._ref_gain  # half-width of the unsaturated band
            for _ in range(n):
                z = self._split_substep(step, z, dt, dc, band)
        else:
            for _ in range(n):
                z = step(z, dt)
        return self._finite(z)

    @staticmethod
    def _finite(z):
        """z, or RuntimeError if a component is not finite."""
        if not all(map(math.isfinite, z)):
            raise RuntimeError(f"RK4 produced a non-finite state {z}")
        return z

    def _rk4_stepper(self, inputs):
        """step(z, dt) -> z after one RK4 step with the inputs held.

        Servo mode with the ideal wheel and the compiled accelerator: ``servo_rk4`` (one call
        per step: the arithmetic of `_rk4_step` on the compiled ``servo_field``, generated
        from the same definition as the Python one); otherwise `_rk4_step` on `_field`.
        """
        bike = self.bike
        steps = getattr(bike.ext, "servo_rk4_steps", None)  # None: Python code (or older build)
        if self.mode == "servo" and self.tau_w == 0.0 and steps is not None:
            servo_rk4 = bike.ext.servo_rk4
            dc = min(max(float(inputs[0]), -self.travel), self.travel)
            servo = (dc, self._ref_gain, self._rate_gain, self.rate_limit)
            K = bike.K_array

            def step(z, dt):
                mu, *z = servo_rk4(z, dt, *servo, bike.last_pitch, K)
                bike.last_pitch = mu
                return z
            return step
        f = self._field(inputs)
        return lambda z, dt: _rk4_step(f, z, dt)

    def _split_substep(self, step, z, dt, dc, band):
        """One RK4 substep of length dt, split where the rate limit engages or releases."""
        def region(delta):  # +1: ref clipped at +L, -1: at -L, 0: unsaturated
            e = dc - delta
            return 1 if e > band else (-1 if e < -band else 0)

        r0 = region(z[1])
        for _ in range(_MAX_SWITCHES):
            z1 = step(z, dt)
            r1 = region(z1[1])
            if r1 == r0:
                return z1
            # the boundary next to the region at the start of the piece
            boundary = dc - band * (r0 if r0 != 0 else r1)
            tau, z = _crossing(step, z, dt, z[1] - boundary, z1, z1[1] - boundary, boundary)
            dt -= tau
            r0 = r1 if r0 == 0 else 0  # the region entered at the boundary
            if dt <= 0.0:
                return z
        return step(z, dt)


_MAX_SWITCHES = 8      # boundary crossings handled within one substep
_CROSSING_TOL = 1e-14  # s, bracket width at which a crossing time is accepted


def _rk4_step(f, z, dt):
    """One classical RK4 step of length dt for z_dot = f(z) (tuples/lists of floats)."""
    half, sixth = 0.5 * dt, dt / 6.0
    k1 = f(z)
    k2 = f([a + half * b for a, b in zip(z, k1)])
    k3 = f([a + half * b for a, b in zip(z, k2)])
    k4 = f([a + dt * b for a, b in zip(z, k3)])
    return [a + sixth * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(z, k1, k2, k3, k4)]


def _crossing(step, z, dt, g0, z1, g1, boundary):
    """(tau, z(tau)): where the RK4 step ``step(z, tau)`` puts delta on the boundary.

    g0 = delta(0) - boundary and g1 = delta(dt) - boundary have opposite signs (or g0 = 0);
    Illinois (modified regula falsi) on tau -> delta(tau) - boundary with the RK4 solution.
    """
    a, ga, b, gb, zb = 0.0, g0, dt, g1, z1
    side = 0
    for _ in range(60):
        if gb == 0.0 or b - a <= _CROSSING_TOL:
            break
        tau = b - gb * (b - a) / (gb - ga) if gb != ga else 0.5 * (a + b)
        if not a < tau < b:
            tau = 0.5 * (a + b)
        zt = step(z, tau)
        gt = zt[1] - boundary
        if gt == 0.0:
            return tau, zt
        if (gt > 0.0) == (gb > 0.0):  # tau replaces b (the crossing lies in [a, tau])
            b, gb, zb = tau, gt, zt
            if side == 1:
                ga *= 0.5
            side = 1
        else:  # tau replaces a
            a, ga = tau, gt
            if side == -1:
                gb *= 0.5
            side = -1
        if abs(gt) < 1e-15:
            return tau, zt
    return b, zb


@_guard.guard_entry_points
class BicyclePlant(Fmi2Slave):
    """Nonlinear Whipple bicycle with a steer servo (mode 'servo') or torque inputs."""

    author = "bikefmu contributors"
    description = (
        "Nonlinear Whipple bicycle (lean positive right, steer positive left). Mode 'servo': "
        "rate-limited second-order steer servo following steer_command and prescribed rear-wheel "
        "speed; mode 'torque': full 5-D model driven by steer and drive torques. Each "
        "communication step is integrated with scipy solve_ivp DOP853 (rtol 1e-10, atol 1e-12) "
        "or, with integrator 'rk4', fixed-step RK4 (substeps <= max_substep). "
        "Lean sensor with drift, white noise and random-walk bias. A fall (|theta| > fall_angle) "
        "sets 'fallen' and makes doStep return fmi2Discard."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._p: dict[str, Any] = {**PHYSICAL_DEFAULTS, "mode": "servo", "seed": 0,
                                   "integrator": DEFAULT_INTEGRATOR, **{k: v[0] for k, v in _OTHER_PARAMETERS.items()}}
        self._inputs = {k: float(v[0]) for k, v in _INPUTS.items()}
        self._held = tuple(self._inputs.values())  # inputs held during the last step
        self._initialized = False
        self._fallen = False
        self._time = 0.0
        self._plant: Plant | None = None
        self._rng = _noise.NoiseGenerator.from_seed(0)
        self._bias = 0.0
        self._noise = [0.0, 0.0]
        self._z = self._initial_state()
        self._steer_torque = 0.0

        for name, (_, unit, text) in _INPUTS.items():
            self.register_variable(Real(
                name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                getter=self._input_getter(name), setter=self._input_setter(name),
                description=f"{text} [{unit}]"))
        for name, (unit, text) in _OUTPUTS.items():
            self.register_variable(Real(
                name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                initial=Fmi2Initial.exact, getter=self._output_getter(name),
                setter=self._output_setter(name), description=f"{text} [{unit}]"))
        self.register_variable(Boolean(
            "fallen", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
            initial=Fmi2Initial.exact, getter=lambda: bool(self._fallen),
            setter=self._output_setter("fallen"),
            description="True once |theta| > fall_angle (doStep then returns fmi2Discard)."))
        self.register_variable(String(
            "mode", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            getter=lambda: str(self._p["mode"]), setter=self._param_setter("mode"),
            description="'servo' (steer servo + prescribed wheel speed) or 'torque' (torques)."))
        self.register_variable(String(
            "integrator", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            getter=lambda: str(self._p["integrator"]), setter=self._param_setter("integrator"),
            description="Integrator of each communication step: 'dop853' (scipy solve_ivp, "
                        "rtol 1e-10) or 'rk4' (classical RK4, substeps <= max_substep)."))
        for info in _params.FIELD_INFO:
            self.register_variable(Real(
                info.key, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                getter=self._param_getter(info.key), setter=self._param_setter(info.key),
                description=f"{info.doc} [{UNITS[info.key]}] (bicycle parameter file key "
                            f"'{info.key}')"))
        for name, (_, unit, rule, _, text) in _OTHER_PARAMETERS.items():
            self.register_variable(Real(
                name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                getter=self._param_getter(name), setter=self._param_setter(name),
                description=f"{text} [{unit}]; {rule}."))
        self.register_variable(Integer(
            "seed", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            getter=lambda: int(self._p["seed"]), setter=self._param_setter("seed"),
            description=f"Seed of the sensor noise generator (xoshiro256**, "
                        f"fmu_plant/noise.py); integer in [0, {SEED_MAX}]."))

    # --- variable access -------------------------------------------------------------------

    def _input_getter(self, name):
        return lambda: self._inputs[name]

    def _input_setter(self, name):
        def setter(value):
            self._inputs[name] = float(value)
        return setter

    def _param_getter(self, name):
        return lambda: float(self._p[name])

    def _param_setter(self, name):
        def setter(value):
            if self._initialized:
                self.log(f"Parameter {name} is fixed: setting it to {value!r} after "
                         f"initialization is refused (value kept: {self._p[name]!r}).",
                         Fmi2Status.error)
                return
            self._p[name] = value
        return setter

    def _output_setter(self, name):
        def setter(value):
            self.log(f"Output {name} cannot be set (value {value!r} ignored).", Fmi2Status.error)
        return setter

    def _output_getter(self, name):
        if name in _STATE_INDEX:
            i = _STATE_INDEX[name]
            return lambda: float(self._z[i])
        if name == "theta_measured":
            return lambda: float(self._z[0] + float(self._p["gyro_drift"]) + self._bias
                                 + self._noise[0])
        if name == "delta_measured":
            return lambda: float(self._z[1] + self._noise[1])
        return self._get_steer_torque

    def _get_steer_torque(self) -> float:
        """The output steer_torque, computed at the first read after a step (then cached)."""
        if self._steer_torque is None:
            try:
                self._steer_torque = self._plant.steer_torque(self._z, self._held_tuple())
            except (ArithmeticError, ValueError) as exc:
                self.log(f"BicyclePlant: steer_torque at t = {self._time!r} could not be "
                         f"evaluated ({exc}); nan returned", Fmi2Status.error)
                return math.nan
        return self._steer_torque

    def _initial_state(self) -> list[float]:
        p = self._p
        return [float(p[k]) for k in ("theta0", "delta0", "theta_dot0", "delta_dot0",
                                      "phi_r_dot0", "x0", "y0", "psi0")]

    # --- FMI life cycle ----------------------------------------------------------------------

    @_guarded
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None) -> None:
        self._time = float(start_time)

    @_guarded
    def exit_initialization_mode(self) -> None:
        try:
            _check_settings(self._p)
            plant = Plant(self._p)
        except (ValueError, TypeError) as exc:
            message = f"BicyclePlant: invalid parameter: {exc}"
            self.log(message, Fmi2Status.error)
            raise ValueError(message) from None
        self._plant = plant
        self._z = self._initial_state()
        if plant.mode == "servo" and plant.tau_w == 0.0:
            self._z[4] = self._inputs["wheel_speed_command"]
        self._held = tuple(self._inputs.values())
        self._cache_settings()
        self._rng = _noise.NoiseGenerator.from_seed(int(self._p["seed"]))
        self._bias = 0.0
        self._noise = [0.0, 0.0]
        self._fallen = False
        self._draw_noise(0.0)
        self._steer_torque = None  # computed when read
        self._initialized = True

    def _held_tuple(self):
        return self._held

    def _cache_settings(self) -> None:
        """Per-step constants from the (then fixed) parameters."""
        p = self._p
        self._fall_angle = float(p["fall_angle"])
        self._noise_stds = (float(p["noise_std"]), float(p["steer_noise_std"]),
                            float(p["bias_walk_std"]))
        self._noise_free = self._noise_stds == (0.0, 0.0, 0.0)

    def _draw_noise(self, h: float) -> None:
        if self._noise_free:
            return  # noise-free sensors: nothing to draw (bias and noise stay 0)
        std, steer_std, walk = self._noise_stds
        n = [self._rng.normal() for _ in range(3)]
        self._bias += walk * math.sqrt(h) * n[2]
        self._noise = [std * n[0], steer_std * n[1]]

    @_guarded
    def do_step(self, current_time: float, step_size: float) -> bool:
        t, h = float(current_time), float(step_size)
        if not self._initialized:
            return self._refuse("doStep called before initialization was completed")
        if self._fallen:
            return self._refuse(f"doStep refused at t = {t!r}: the bicycle has fallen")
        if not (math.isfinite(t) and math.isfinite(h)) or h <= 0.0:
            return self._refuse(f"doStep refused: communication step size h = {h!r} at "
                                f"t = {t!r}; allowed: finite t and finite h > 0")
        inputs = tuple(self._inputs.values())  # in the order of _INPUTS
        if not all(map(math.isfinite, inputs)):
            for name, value in self._inputs.items():
                if not math.isfinite(value):
                    return self._refuse(f"doStep refused at t = {t!r}: input {name} = "
                                        f"{value!r} is not finite; state unchanged")
        assert self._plant is not None
        last_pitch = self._plant.bike.last_pitch
        try:
            z = self._plant.advance(t, h, self._z, inputs)
        except (RuntimeError, ArithmeticError, ValueError) as exc:
            self._plant.bike.last_pitch = last_pitch
            return self._refuse(f"doStep refused at t = {t!r}, h = {h!r}: integration "
                                f"failed ({exc}); state unchanged")
        self._z = z
        self._steer_torque = None  # computed when read
        self._held = inputs
        self._time = t + h
        self._draw_noise(h)
        if abs(z[0]) > self._fall_angle:
            self._fallen = True
            return self._refuse(f"the bicycle fell: |theta| = {abs(z[0]):.6g} rad > fall_angle "
                                f"= {float(self._p['fall_angle']):.6g} rad at t = {t + h:.6g} s")
        return True

    def _refuse(self, message: str) -> bool:
        self.log(f"BicyclePlant: {message}", Fmi2Status.error)
        return False

    # --- FMU state --------------------------------------------------------------------------

    @_guarded
    def _get_fmu_state(self) -> dict[str, Any]:
        return {
            "time": self._time,
            "z": list(self._z),
            "inputs": dict(self._inputs),
            "held": dict(zip(_INPUTS, self._held)),
            "parameters": dict(self._p),
            "rng": list(self._rng.s),
            "bias": self._bias,
            "noise": list(self._noise),
            "steer_torque": self._steer_torque,  # None: not computed yet
            "last_pitch": self._plant.bike.last_pitch if self._plant else 0.0,
            "fallen": self._fallen,
            "initialized": self._initialized,
        }

    @_guarded
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        params = dict(state["parameters"])
        initialized = bool(state["initialized"])
        plant = Plant(params) if initialized else None
        rng = _noise.NoiseGenerator([int(v) for v in state["rng"]])
        if plant is not None:
            plant.bike.last_pitch = float(state["last_pitch"])
        self._p = params
        self._plant = plant
        self._initialized = initialized
        self._rng = rng
        self._time = float(state["time"])
        self._z = [float(v) for v in state["z"]]
        self._inputs = {k: float(state["inputs"][k]) for k in _INPUTS}
        self._held = tuple(float(state["held"][k]) for k in _INPUTS)
        self._bias = float(state["bias"])
        self._noise = [float(v) for v in state["noise"]]
        torque = state["steer_torque"]
        self._steer_torque = None if torque is None else float(torque)
        self._fallen = bool(state["fallen"])
        if initialized:
            self._cache_settings()
