"""The plant of ``BicyclePlant.fmu``: its vector field, its stepping, the sensor and the fall.

State ``z = (theta, delta, theta_dot, delta_dot, phi_r_dot, x, y, psi)`` (``variables.STATE``;
rad, rad/s, m), with (x, y) the rear contact point: x_dot = v cos psi, y_dot = v sin psi,
v = R_r (phi_r_dot + pitch rate), psi_dot = yaw rate.  Lean positive right, steer positive left.

Modes:

* ``servo``: the steer angle follows the command through the rate-limited second-order servo
  and the rear wheel is prescribed (the generated ``steer_clip``, ``servo_gains``,
  ``servo_field`` and ``servo_torque``: ``fmu_plant/model/codegen/derivation.py servo_kernels``).
  Rear wheel: ``wheel_speed_time_constant`` T = 0 is ideal (phi_r_dot is set to the command at
  the start of each communication step and held), T > 0 a first-order lag.
* ``torque``: the full 5-D Whipple system u_dot = M^-1 (P + tau - c(u, u)) driven by the steer
  and drive torques.

A communication step [t, t + h] holds the inputs and is integrated with scipy DOP853 (rtol
1e-10, atol 1e-12) or with classical RK4 over ``substeps(h, max_substep)`` equal substeps; in
mode 'servo' a substep crossing a rate-limit switch is split at the crossing so that RK4 only
integrates smooth pieces.  With the compiled accelerator a whole RK4 communication step is
``plant_advance`` of ``fmu_plant/fmu/native/plant_model.c`` (the stepping of BicyclePlantNative.fmu),
with the same arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

from ..model.generated import whipple as gen
from ..model.params import FIELD_INFO, BicycleParameters
from ..model.whipple import Bicycle
from .noise import NoiseGenerator
from .variables import INPUTS, MODES

RTOL = 1e-10
ATOL = 1e-12

#: boundary crossings handled within one RK4 substep
MAX_SWITCHES = 8
#: s, bracket width at which a crossing time is accepted
CROSSING_TOL = 1e-14
#: the most RK4 substeps of one communication step (more: the step is refused)
MAX_SUBSTEPS = 10**6


class Inputs(NamedTuple):
    """The plant's inputs, held over a communication step (rad, rad/s, N m)."""

    steer_command: float = 0.0
    wheel_speed_command: float = 15.0
    steer_torque_input: float = 0.0
    drive_torque: float = 0.0


assert Inputs._fields == INPUTS  # the record is the variable table's inputs


class Servo(NamedTuple):
    """The servo for one held command: clipped command (rad), gains (1/s), rate limit (rad/s)."""

    delta_c: float
    ref_gain: float
    rate_gain: float
    rate_limit: float

    @property
    def band(self) -> float:
        """Half-width (rad) of the steer error band in which the rate limit is not active."""
        return self.rate_limit / self.ref_gain


def substeps(h: float, max_substep: float) -> int:
    """Number of equal RK4 substeps of a communication step h: ceil(h / max_substep), >= 1.

    A quotient within 1e-12 (relative) above an integer counts as that integer (h = 7 ms with
    max_substep = 1 ms gives 7 substeps although 0.007 / 0.001 = 7.000000000000001).
    """
    return max(1, math.ceil(h / max_substep * (1.0 - 1e-12)))


def substep_refusal(h: float, max_substep: float) -> str | None:
    """Why RK4 refuses a communication step h (s) with ``max_substep`` (s): more than
    MAX_SUBSTEPS substeps; None if it does not."""
    if h / max_substep * (1.0 - 1e-12) <= MAX_SUBSTEPS:
        return None
    return (f"h = {h!r} s with max_substep = {max_substep!r} s needs more than {MAX_SUBSTEPS} "
            f"RK4 substeps, the limit per communication step (max_substep >= h / "
            f"{MAX_SUBSTEPS})")


def finite_state(z: list[float]) -> list[float]:
    """z, or RuntimeError if a component is not finite."""
    if not all(map(math.isfinite, z)):
        raise RuntimeError(f"RK4 produced a non-finite state {z}")
    return z


class Plant:
    """The vector field and the stepping for fixed parameters and settings.

    ``values``: the physical parameters (file keys) and the settings of ``variables.SETTINGS``
    (checked beforehand with ``variables.validate``); ``compiled=False`` evaluates the
    generated Python code instead of the compiled kernels.  The only state kept is the pitch
    warm start of ``bike``; :meth:`configure` takes new values of the tunable settings.
    """

    def __init__(self, values: Mapping[str, Any], compiled: bool = True):
        self._physical = tuple(float(values[info.key]) for info in FIELD_INFO)
        self.bike = Bicycle(BicycleParameters(*self._physical), compiled=compiled)
        self.configure(values)

    def configure(self, values: Mapping[str, Any]) -> None:
        """The settings of ``values`` (the physical parameters are those of the construction):
        the servo, the wheel, the substep and the fall angle; the pitch warm start is kept."""
        physical = self._physical
        self.mode = values["mode"]
        self.integrator = values["integrator"]
        self.max_substep = float(values["max_substep"])
        self.rate_limit = float(values["steer_rate_limit"])
        self.travel = float(values["steer_travel"])
        self.tau_w = float(values["wheel_speed_time_constant"])
        self.fall_angle = float(values["fall_angle"])
        self.ref_gain, self.rate_gain = gen.servo_gains(
            float(values["actuator_frequency"]), float(values["actuator_damping"]), self.bike.K)
        ext = self.bike.ext
        self._compiled_servo = self.mode == "servo" and self.tau_w == 0.0 and ext is not None
        #: the compiled plant_model.c for integrator rk4 (None: the Python loop)
        self._model = None if ext is None else ext.plant_model(
            physical, MODES.index(self.mode), float(values["actuator_frequency"]),
            float(values["actuator_damping"]), self.rate_limit, self.travel, self.tau_w,
            self.max_substep)

    def servo(self, steer_command: float) -> Servo:
        """The servo for the held ``steer_command`` (rad)."""
        delta_c, = gen.steer_clip(float(steer_command), self.travel, self.bike.K)
        return Servo(delta_c, self.ref_gain, self.rate_gain, self.rate_limit)

    def fell(self, z) -> bool:
        """|theta| > fall_angle."""
        return abs(z[0]) > self.fall_angle

    # --- vector fields -----------------------------------------------------------------------

    def servo_field(self, z, servo: Servo, wheel_speed_command: float) -> tuple[float, ...]:
        """z_dot of mode 'servo' (the generated ``servo_field``) from one pitch solve."""
        theta, delta, thd, dd, w, _, _, psi = z
        bike = self.bike
        w_dot = (wheel_speed_command - w) / self.tau_w if self.tau_w > 0.0 else 0.0
        if bike.ext is not None:
            mu, *z_dot = bike.ext.servo_field(z, w_dot, *servo, bike.last_pitch, bike.K_array)
            bike.last_pitch = mu
            return z_dot
        return gen.servo_field(*bike.trig(theta, delta), delta, thd, dd, w, w_dot,
                               math.sin(psi), math.cos(psi), *servo, bike.K)

    def torque_field(self, z, steer_torque: float, drive_torque: float) -> tuple[float, ...]:
        """z_dot of mode 'torque' (the generated ``torque_field``) from one pitch solve."""
        theta, delta, thd, dd, w, _, _, psi = z
        bike = self.bike
        if bike.ext is not None:
            mu, *z_dot = bike.ext.torque_field(z, steer_torque, drive_torque, bike.last_pitch,
                                               bike.K_array)
            bike.last_pitch = mu
            return z_dot
        return gen.torque_field(*bike.trig(theta, delta), thd, dd, w, steer_torque,
                                drive_torque, math.sin(psi), math.cos(psi), bike.K)

    def field(self, inputs: Inputs) -> Callable[[Any], tuple[float, ...]]:
        """f(z) -> z_dot with the inputs held: the vector field of the mode."""
        if self.mode == "servo":
            servo, wc = self.servo(inputs.steer_command), inputs.wheel_speed_command
            return lambda z: self.servo_field(z, servo, wc)
        tau_d, tau_w = inputs.steer_torque_input, inputs.drive_torque
        return lambda z: self.torque_field(z, tau_d, tau_w)

    def rhs(self, t, z, inputs: Inputs) -> list[float]:
        """z_dot as a list (scipy signature; z a sequence or an array)."""
        return list(self.field(inputs)(z.tolist() if isinstance(z, np.ndarray) else z))

    def steer_torque(self, z, inputs: Inputs) -> float:
        """The output steer_torque at state z with the held inputs: the servo's torque (the
        generated ``servo_torque``) or the applied input.  Leaves the pitch warm start."""
        if self.mode == "torque":
            return float(inputs.steer_torque_input)
        bike = self.bike
        last_pitch = bike.last_pitch
        try:
            servo = self.servo(inputs.steer_command)
            w = z[4]
            w_dot = (inputs.wheel_speed_command - w) / self.tau_w if self.tau_w > 0.0 else 0.0
            if bike.ext is not None:
                return bike.ext.servo_torque(z, w_dot, *servo, bike.last_pitch, bike.K_array)[1]
            return float(gen.servo_torque(*bike.trig(z[0], z[1]), z[1], z[2], z[3], w, w_dot,
                                          *servo, bike.K)[0])
        finally:
            bike.last_pitch = last_pitch

    # --- stepping ----------------------------------------------------------------------------

    def advance(self, t: float, h: float, z, inputs: Inputs) -> list[float]:
        """The state at t + h with the inputs held; RuntimeError (or the pitch solver's
        ArithmeticError) if the integration fails or RK4 would need more than MAX_SUBSTEPS
        substeps (:func:`substep_refusal`)."""
        if self.integrator == "rk4":
            refusal = substep_refusal(h, self.max_substep)
            if refusal is not None:
                raise RuntimeError(refusal)
        z = [float(v) for v in z]
        if self.mode == "servo" and self.tau_w == 0.0:
            z[4] = float(inputs.wheel_speed_command)
        if self.integrator == "rk4":
            return finite_state(self._rk4(z, h, inputs))
        field = self.field(inputs)  # the servo of the held command, once per step
        sol = solve_ivp(lambda _, y: list(field(y.tolist())), (t, t + h), z, method="DOP853",
                        rtol=RTOL, atol=ATOL)
        if not sol.success:
            raise RuntimeError(sol.message)
        return sol.y[:, -1].tolist()

    def _rk4(self, z, h, inputs: Inputs):
        """RK4 over substeps(h, max_substep) equal substeps, split at rate-limit switches:
        the compiled ``plant_advance``, else this loop with the same arithmetic."""
        bike = self.bike
        if self._model is not None:
            mu, *z = bike.ext.plant_advance(self._model, z, h, inputs, bike.last_pitch)
            bike.last_pitch = mu
            return z
        n = substeps(h, self.max_substep)
        dt = h / n
        step = self.rk4_stepper(inputs)
        if self.mode != "servo":
            for _ in range(n):
                z = step(z, dt)
            return z
        servo = self.servo(inputs.steer_command)
        for _ in range(n):  # with no rate limit (band = inf) a split substep is one step
            z = split_substep(step, z, dt, servo.delta_c, servo.band)
        return z

    def rk4_stepper(self, inputs: Inputs) -> Callable:
        """step(z, dt) -> z after one RK4 step with the inputs held: the accelerator's
        ``servo_rk4`` (the arithmetic of `rk4_step` on the compiled ``servo_field``) or
        `rk4_step` on `field`."""
        if not self._compiled_servo:
            f = self.field(inputs)
            return lambda z, dt: rk4_step(f, z, dt)
        bike, servo = self.bike, self.servo(inputs.steer_command)

        def step(z, dt):
            mu, *z = bike.ext.servo_rk4(z, dt, *servo, bike.last_pitch, bike.K_array)
            bike.last_pitch = mu
            return z
        return step


def rk4_step(f, z, dt):
    """One classical RK4 step of length dt for z_dot = f(z) (sequences of floats)."""
    half, sixth = 0.5 * dt, dt / 6.0
    k1 = f(z)
    k2 = f([a + half * b for a, b in zip(z, k1)])
    k3 = f([a + half * b for a, b in zip(z, k2)])
    k4 = f([a + dt * b for a, b in zip(z, k3)])
    return [a + sixth * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(z, k1, k2, k3, k4)]


def split_substep(step, z, dt, delta_c, band):
    """One RK4 substep of length dt, split where the rate limit engages or releases.

    The servo's right-hand side has a kink where delta crosses delta_c -+ band (the reference
    rate enters or leaves +-rate_limit); each piece is integrated with ``step`` separately.
    """
    def region(delta):  # +1: reference clipped at +rate_limit, -1: at -rate_limit, 0: free
        e = delta_c - delta
        return 1 if e > band else (-1 if e < -band else 0)

    r0 = region(z[1])
    for _ in range(MAX_SWITCHES):
        z1 = step(z, dt)
        r1 = region(z1[1])
        if r1 == r0:
            return z1
        # the boundary next to the region at the start of the piece
        boundary = delta_c - band * (r0 if r0 != 0 else r1)
        tau, z = _crossing(step, z, dt, z[1] - boundary, z1, z1[1] - boundary, boundary)
        dt -= tau
        r0 = r1 if r0 == 0 else 0  # the region entered at the boundary
        if dt <= 0.0:
            return z
    return step(z, dt)


def _crossing(step, z, dt, g0, z1, g1, boundary):
    """(tau, z(tau)): where the RK4 step ``step(z, tau)`` puts delta on the boundary.

    g0 = delta(0) - boundary and g1 = delta(dt) - boundary have opposite signs (or g0 = 0);
    Illinois (modified regula falsi) on tau -> delta(tau) - boundary with the RK4 solution.
    """
    a, ga, b, gb, zb = 0.0, g0, dt, g1, z1
    side = 0
    for _ in range(60):
        if gb == 0.0 or b - a <= CROSSING_TOL:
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


class Sensor:
    """The lean and steer sensors: theta_measured = theta + gyro_drift + b + noise_std n1,
    delta_measured = delta + steer_noise_std n2, with the bias random walk
    b(t + h) = b(t) + bias_walk_std sqrt(h) n3, b(0) = 0.

    n1, n2, n3 are standard normal samples of :class:`fmu_plant.fmu.noise.NoiseGenerator` seeded
    with ``seed`` (the same samples as its C copy in BicyclePlantNative.fmu), drawn at every
    :meth:`draw` (once per accepted step and once at initialization); nothing is drawn when
    the three standard deviations are 0.
    """

    def __init__(self, values: Mapping[str, Any]):
        self.configure(values)
        self.generator = NoiseGenerator.from_seed(int(values["seed"]))
        self.bias = 0.0
        self.noise = [0.0, 0.0]

    def configure(self, values: Mapping[str, Any]) -> None:
        """The drift and the standard deviations of ``values``: the drift in the next reading,
        the deviations from the next :meth:`draw` (the samples drawn are kept)."""
        self.drift = float(values["gyro_drift"])
        self.stds = (float(values["noise_std"]), float(values["steer_noise_std"]),
                     float(values["bias_walk_std"]))

    def draw(self, h: float) -> None:
        """New noise samples and the bias walk over a step of h (s)."""
        std, steer_std, walk = self.stds
        if std == steer_std == walk == 0.0:
            return
        n = [self.generator.normal() for _ in range(3)]
        self.bias += walk * math.sqrt(h) * n[2]
        self.noise = [std * n[0], steer_std * n[1]]

    def theta_measured(self, theta: float) -> float:
        return theta + self.drift + self.bias + self.noise[0]

    def delta_measured(self, delta: float) -> float:
        return delta + self.noise[1]

    def state(self) -> dict[str, Any]:
        """The sensor's state (generator state, bias, noise samples) as JSON-able values."""
        return {"rng": list(self.generator.s), "bias": self.bias, "noise": list(self.noise)}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state`."""
        self.generator = NoiseGenerator([int(v) for v in state["rng"]])
        self.bias = float(state["bias"])
        self.noise = [float(v) for v in state["noise"]]
