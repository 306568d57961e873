"""The variables of ``BicyclePlant.fmu`` (and of its native twin), in value-reference order.

:func:`table` gives the table with the physical parameters starting at a given parameter set;
:func:`validate` checks a complete set of parameter values (each against its variable, then
the conditions between them) before the plant starts; :func:`validate_tuned` a tunable one set
after it.

The start values are the plant settings of the main job (``scenarios/modified_straight.toml``:
0.02 rad initial lean, 0.03 rad lean-sensor drift, RK4 with substeps <= 2.5 ms, the wheel at
7 rad/s), and the controller's are its law (:class:`fmu_controller.laws.ControlLaw`): a host
that connects the two FMUs and sets no start value runs the main job (tests/test_defaults_only.py).

Tunable (may be set between steps, :data:`TUNABLE`): what can change on a real bicycle or rig
during a run, the servo (``actuator_frequency``, ``actuator_damping``, ``steer_rate_limit``,
``steer_travel``), the sensor's faults (``gyro_drift``, ``noise_std``, ``bias_walk_std``,
``steer_noise_std``) and the fall threshold ``fall_angle``.  Fixed: the physical parameters
(the constant pool of the equations), the initial state (it is used once), ``mode`` and
``wheel_speed_time_constant`` (they choose the state equations: the ideal wheel is not a
lag of time constant 0 mid-run), ``integrator`` and ``max_substep`` (the numerics, not the
bicycle), ``seed`` (the noise sequence is one realisation).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from fmukit.table import (
    Enumeration,
    Item,
    RangeError,
    Variable,
    is_finite,
    is_finite_nonnegative,
    is_finite_positive,
    is_positive,
    named,
)

from ..model.params import FIELD_INFO, POSITIVE_KEYS, BicycleParameters, paper

MODES = ("servo", "torque")  # in the order of PLANT_SERVO, PLANT_TORQUE of native/plant_model.h
INTEGRATORS = ("rk4", "dop853")
DEFAULT_MAX_SUBSTEP = 2.5e-3  # s

#: FMI unit names of the parameter file units
_FMI_UNIT = {"m": "m", "rad": "rad", "kg": "kg", "kg m^2": "kg.m2", "m/s^2": "m/s2"}


HALF_PI = 1.5707963267948966  # rad, the largest fall angle


def is_fall_angle(v: float) -> bool:
    """``0 < v <= pi/2``."""
    return v > 0.0 and v <= 1.5707963267948966


def is_lean_angle(v: float) -> bool:
    """``|v| < pi/2``: below every allowed fall angle (NaN fails)."""
    return math.fabs(v) < 1.5707963267948966


#: the largest seed: the largest FMI Integer (the noise generator takes any 64-bit seed)
SEED_MAX = 2**31 - 1


def is_seed(v: int) -> bool:
    """An integer seed in [0, SEED_MAX]."""
    return v >= 0 and v <= SEED_MAX


_INPUTS = (
    Variable("steer_command", "input", "Steer angle command of the servo (mode 'servo')",
             unit="rad", start=0.0),
    Variable("wheel_speed_command", "input", "Rear-wheel spin rate command (mode 'servo')",
             unit="rad/s", start=7.0),
    Variable("steer_torque_input", "input", "Steer torque applied (mode 'torque')",
             unit="N.m", start=0.0),
    Variable("drive_torque", "input", "Rear-wheel drive torque applied (mode 'torque')",
             unit="N.m", start=0.0),
)

#: the state outputs, in the order of the state vector z
STATE = ("theta", "delta", "theta_dot", "delta_dot", "phi_r_dot", "x", "y", "psi")

def _state_output(name: str, text: str, unit: str) -> Variable:
    """An output of the state component ``name``: initially the parameter ``<name>0``."""
    return Variable(name, "output", text, unit=unit, initial_depends_on=(f"{name}0",))


_OUTPUTS = (
    _state_output("theta", "Lean angle, positive right", "rad"),
    _state_output("theta_dot", "Lean rate", "rad/s"),
    _state_output("delta", "Steer angle, positive left", "rad"),
    _state_output("delta_dot", "Steer rate", "rad/s"),
    Variable("phi_r_dot", "output", "Rear-wheel spin rate (the ideal wheel of mode 'servo' "
             "starts at wheel_speed_command)", unit="rad/s",
             initial_depends_on=("wheel_speed_command", "mode", "wheel_speed_time_constant",
                                 "phi_r_dot0")),
    _state_output("x", "Rear contact point x (ground frame)", "m"),
    _state_output("y", "Rear contact point y (ground frame)", "m"),
    _state_output("psi", "Heading (yaw) angle", "rad"),
    Variable("theta_measured", "output", "Measured lean: theta + gyro_drift + bias + noise",
             unit="rad"),
    Variable("delta_measured", "output", "Measured steer: delta + noise", unit="rad"),
    Variable("steer_torque", "output", "Steer torque: required by the servo (mode 'servo') or "
             "the applied input held in the last step (mode 'torque')", unit="N.m"),
    Variable("fallen", "output", "True once a step would take |theta| beyond fall_angle: that "
             "step is refused (doStep returns fmi2Discard, the state stays at its start)",
             type="Boolean", initial_depends_on=()),
)

#: what each mode and each integrator does
_TEXTS = {
    "servo": "The steer angle follows steer_command through a rate-limited second-order servo "
             "and the rear wheel spins at wheel_speed_command (ideal, or through a first-order "
             "lag); steer_torque is the torque the servo needs",
    "torque": "The full 5-D model driven by the inputs steer_torque_input and drive_torque",
    "rk4": "Classical fixed-step RK4, ceil(h / max_substep) equal substeps per communication "
           "step h",
    "dop853": "scipy solve_ivp DOP853, rtol 1e-10, atol 1e-12 (BicyclePlant.fmu only: "
              "BicyclePlantNative.fmu refuses it)",
}
#: the enumerations of the parameters mode and integrator, their items MODES and INTEGRATORS
MODE = Enumeration("Mode", "What drives the plant",
                   tuple(Item(name, _TEXTS[name]) for name in MODES))
INTEGRATOR = Enumeration("Integrator", "How each communication step is integrated",
                         tuple(Item(name, _TEXTS[name]) for name in INTEGRATORS))

_SETTINGS = (
    Variable("mode", "parameter", "'servo' (steer servo + prescribed wheel speed) or 'torque' "
             "(torques)", type="Enumeration", start="servo", allowed=MODE.allowed,
             enumeration=MODE),
    Variable("integrator", "parameter", "Integrator of each communication step: 'rk4' "
             "(classical RK4, substeps <= max_substep) or 'dop853' (scipy solve_ivp, rtol "
             "1e-10; BicyclePlant.fmu only, BicyclePlantNative.fmu refuses it)",
             type="Enumeration", start="rk4", allowed=INTEGRATOR.allowed,
             enumeration=INTEGRATOR),
)


#: the check of each allowed range written in words
_CHECK = {"finite": is_finite, "finite and > 0": is_finite_positive,
          "finite and >= 0": is_finite_nonnegative, "> 0 (inf allowed)": is_positive,
          "0 < fall_angle <= pi/2": is_fall_angle}


#: the bounds of each allowed range written in words (the Variable fields)
_BOUNDS = {"finite": {}, "finite and > 0": {"minimum": 0.0}, "finite and >= 0": {"minimum": 0.0},
           "> 0 (inf allowed)": {"minimum": 0.0},
           "0 < fall_angle <= pi/2": {"minimum": 0.0, "maximum": HALF_PI}}


def _setting(name, start, unit, allowed, text, check=None, bounds=None,
             tunable=False) -> Variable:
    """A Real parameter, checked by ``check`` or else by the check of ``allowed``, within
    ``bounds`` ({"minimum": ..., "maximum": ...}) or else those of ``allowed``."""
    return Variable(name, "parameter", text, unit=unit, start=start, allowed=allowed,
                    check=check or _CHECK[allowed], tunable=tunable,
                    **(_BOUNDS[allowed] if bounds is None else bounds))


_OTHER_PARAMETERS = (
    _setting("theta0", 0.02, "rad", "finite and |theta0| < fall_angle (<= pi/2)",
             "Initial lean angle",
             is_lean_angle, bounds={"minimum": -HALF_PI, "maximum": HALF_PI}),
    _setting("theta_dot0", 0.0, "rad/s", "finite", "Initial lean rate"),
    _setting("delta0", 0.0, "rad", "finite (|delta0| <= steer_travel in mode 'servo')",
             "Initial steer angle", is_finite, bounds={}),
    _setting("delta_dot0", 0.0, "rad/s", "finite", "Initial steer rate"),
    _setting("phi_r_dot0", 7.0, "rad/s", "finite",
             "Initial rear-wheel spin rate (mode 'torque', or servo with a wheel lag; the ideal "
             "servo sets it to wheel_speed_command at each step start)"),
    _setting("psi0", 0.0, "rad", "finite", "Initial heading (yaw) angle"),
    _setting("x0", 0.0, "m", "finite", "Initial rear contact x (ground frame)"),
    _setting("y0", 0.0, "m", "finite", "Initial rear contact y (ground frame)"),
    _setting("actuator_frequency", 50.0, "rad/s", "finite and > 0",
             "Natural frequency wn of the steer servo (mode 'servo')", tunable=True),
    _setting("actuator_damping", 1.0, "1", "finite and > 0",
             "Damping ratio zeta of the steer servo (mode 'servo')", tunable=True),
    _setting("steer_rate_limit", 1.047, "rad/s", "> 0 (inf allowed)",
             "Steer rate limit of the servo (mode 'servo'); inf: none", tunable=True),
    _setting("steer_travel", 1.5, "rad", "> 0 (inf allowed)",
             "Steer travel: the servo command is clipped to +-steer_travel", tunable=True),
    _setting("max_substep", DEFAULT_MAX_SUBSTEP, "s", "finite and > 0",
             "Largest RK4 substep (integrator 'rk4'): each communication step h is split into "
             "ceil(h / max_substep) equal substeps"),
    _setting("wheel_speed_time_constant", 0.0, "s", "finite and >= 0",
             "Time constant of the rear-wheel speed lag (0: ideal)"),
    _setting("gyro_drift", 0.03, "rad", "finite", "Constant offset of theta_measured",
             tunable=True),
    _setting("noise_std", 0.0, "rad", "finite and >= 0",
             "Standard deviation of the white noise on theta_measured (per doStep)", tunable=True),
    _setting("bias_walk_std", 0.0, "rad/sqrt(s)", "finite and >= 0",
             "Intensity of the random-walk bias on theta_measured", tunable=True),
    _setting("steer_noise_std", 0.0, "rad", "finite and >= 0",
             "Standard deviation of the white noise on delta_measured (per doStep)", tunable=True),
    _setting("fall_angle", 1.0, "rad", "0 < fall_angle <= pi/2",
             "The bicycle has fallen when |theta| > fall_angle", tunable=True),
)

_SEED = Variable("seed", "parameter", "Seed of the sensor noise generator (xoshiro256**, "
                 "fmu_plant/fmu/noise.py)", type="Integer", start=0,
                 allowed=f"an integer in [0, {SEED_MAX}]", check=is_seed, minimum=0,
                 maximum=SEED_MAX)


#: the bounds of the physical parameters that have them (the Variable fields;
#: :meth:`BicycleParameters.validate`: > 0, |lambda| < pi/2, mass centres above the ground)
PHYSICAL_BOUNDS = {**{key: {"minimum": 0.0} for key in (*POSITIVE_KEYS, "z_s", "z_h")},
                   "lambda": {"minimum": -HALF_PI, "maximum": HALF_PI}}


def physical_parameters(params: BicycleParameters) -> tuple[Variable, ...]:
    """The 26 physical parameters as FMU parameters starting at ``params``."""
    values = params.to_dict()
    return tuple(Variable(info.key, "parameter", f"{info.doc} (bicycle parameter file key "
                          f"'{info.key}')", unit=_FMI_UNIT[info.unit], start=values[info.key],
                          **PHYSICAL_BOUNDS.get(info.key, {}))
                 for info in FIELD_INFO)


def table(params: BicycleParameters | None = None) -> tuple[Variable, ...]:
    """The plant's variables in value-reference order, the physical parameters starting at
    ``params`` (default: the ``paper`` set)."""
    physical = physical_parameters(paper() if params is None else params)
    return (*_INPUTS, *_OUTPUTS, *_SETTINGS, *physical, *_OTHER_PARAMETERS, _SEED)


#: the table with the ``paper`` set's physical parameters
TABLE = table()

def defaults(params: BicycleParameters | None = None) -> dict[str, Any]:
    """{name: start value} of every parameter (the physical ones from ``params``, default
    ``paper``): a complete set of values for :class:`fmu_plant.fmu.plant.Plant`."""
    return {v.name: v.start for v in table(params) if v.causality == "parameter"}


#: the names of the inputs, in table order
INPUTS = tuple(v.name for v in _INPUTS)
#: the names of the actuator, sensor, integrator and initial-state settings
SETTINGS = tuple(v.name for v in (*_SETTINGS, *_OTHER_PARAMETERS, _SEED))


#: the names of the tunable parameters, in table order
TUNABLE = tuple(v.name for v in _OTHER_PARAMETERS if v.tunable)


def validate_tuned(name: str, value: Any) -> None:
    """Raise RangeError unless ``value`` is allowed for the tunable parameter ``name`` after
    initialization: the range of its variable, the message of :func:`validate`.  The
    conditions between parameters are those of the start (|theta0| < fall_angle, |delta0| <=
    steer_travel): they do not apply to a later value (a state beyond a smaller fall_angle is
    a fall at the end of the next step; the servo drives a steer beyond a smaller travel back
    to it)."""
    named(TABLE)[name].validate(value)


def validate(values: Mapping[str, Any]) -> None:
    """Raise RangeError naming the first setting out of range (physical parameters aside:
    they are checked by :class:`BicycleParameters`), then the conditions between settings."""
    variables = named(TABLE)
    for name in SETTINGS:
        variables[name].validate(values[name])
    if abs(values["theta0"]) >= values["fall_angle"]:
        raise RangeError(f"theta0 = {values['theta0']!r} rad is out of range: must satisfy "
                         f"|theta0| < fall_angle = {values['fall_angle']!r} rad")
    if values["mode"] == "servo" and abs(values["delta0"]) > values["steer_travel"]:
        raise RangeError(f"delta0 = {values['delta0']!r} rad is out of range: must satisfy "
                         f"|delta0| <= steer_travel = {values['steer_travel']!r} rad")
