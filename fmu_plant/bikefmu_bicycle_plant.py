"""The nonlinear Whipple bicycle as an FMI 2.0 co-simulation slave (pythonfmu): ``BicyclePlant``.

The FMU's slave module (its file name is unique: two pythonfmu FMUs whose slave modules share a
file name cannot be loaded in one process): the FMI adapter of ``fmu_plant.plant`` with the
variables of ``fmu_plant.variables``, both bundled into the FMU (``fmu_plant/build.py``).

* Outputs are functions of the state and of the inputs held during the last step (no direct
  feedthrough); ``steer_torque`` is computed when first read after a step.
* Errors: a parameter out of range makes ``fmi2ExitInitializationMode`` fail with a message
  naming the variable, its value and the allowed range; setting a parameter after
  initialization or an output is refused (logged); ``fmi2DoStep`` refuses (``fmi2Discard``,
  message logged, state unchanged) h <= 0, non-finite t/h or inputs, a call before
  initialization or after a fall, and an integration failure; when |theta| exceeds
  ``fall_angle`` at the end of a step, ``fallen`` becomes true, the time and lean are logged
  and doStep returns ``fmi2Discard``.  Messages reach the host only with ``loggingOn``.
* FMU state (get/set/serialize, JSON): time, state, inputs and held inputs, parameters, the
  sensor's state, the steer torque (null until computed), the pitch warm start, ``fallen`` and
  the initialization flag.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from pythonfmu import Fmi2Slave

from fmu_controller.fmi import slave as _slave
from fmu_plant import params as _params
from fmu_plant import variables as _variables
from fmu_plant.plant import Inputs, Plant, Sensor

_guarded = _slave.guarded


def _default_physical() -> _params.BicycleParameters:
    """The physical parameter set the FMU was built with (``defaults.json`` beside the bundled
    model), else ``paper``."""
    path = Path(_variables.__file__).with_name("defaults.json")
    if path.is_file():
        return _params.BicycleParameters.from_dict(json.loads(path.read_text()))
    return _params.paper()


TABLE = _variables.table(_default_physical())


@_slave.guard_entry_points
class BicyclePlant(Fmi2Slave):
    """Nonlinear Whipple bicycle with a steer servo (mode 'servo') or torque inputs."""

    description = (
        "Nonlinear Whipple bicycle (lean positive right, steer positive left). Mode 'servo': "
        "rate-limited second-order steer servo following steer_command and prescribed rear-wheel "
        "speed; mode 'torque': full 5-D model driven by steer and drive torques. Each "
        "communication step is integrated with scipy solve_ivp DOP853 (rtol 1e-10, atol 1e-12) "
        "or, with integrator 'rk4', fixed-step RK4 (substeps <= max_substep). "
        "Lean sensor with drift, white noise and random-walk bias. A fall (|theta| > fall_angle) "
        "sets 'fallen' and makes doStep return fmi2Discard."
    )

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._held = Inputs()  # the inputs held during the last step
        self._fallen = False
        self._time = 0.0
        self._plant: Plant | None = None
        self._values = _slave.TableValues(self, TABLE, self._output_getters())
        self._p = self._values.parameters
        self._sensor = Sensor(self._p)
        self._z = self._initial_state()
        self._steer_torque: float | None = 0.0

    def _output_getters(self) -> dict:
        state = {name: (lambda i=i: float(self._z[i])) for i, name in enumerate(_variables.STATE)}
        return {**state, "theta_measured": self._get_theta_measured,
                "delta_measured": lambda: float(self._sensor.delta_measured(self._z[1])),
                "steer_torque": self._get_steer_torque, "fallen": lambda: bool(self._fallen)}

    def _get_theta_measured(self) -> float:
        """The sensor's lean; before initialization the lean with the drift as set."""
        if not self._values.initialized:
            return float(self._z[0] + float(self._p["gyro_drift"]))
        return float(self._sensor.theta_measured(self._z[0]))

    def _get_steer_torque(self) -> float:
        """The output steer_torque, computed at the first read after a step (then cached)."""
        if self._steer_torque is None:
            try:
                self._steer_torque = self._plant.steer_torque(self._z, self._held)
            except (ArithmeticError, ValueError) as exc:
                self._values.log_error(f"steer_torque at t = {self._time!r} could not be "
                                       f"evaluated ({exc}); nan returned")
                return math.nan
        return self._steer_torque

    def _initial_state(self) -> list[float]:
        return [float(self._p[f"{name}0"]) for name in _variables.STATE]

    # --- FMI life cycle ----------------------------------------------------------------------

    @_guarded
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None) -> None:
        self._time = float(start_time)

    @_guarded
    def exit_initialization_mode(self) -> None:
        try:
            _variables.validate(self._p)
            plant = Plant(self._p)
        except (ValueError, TypeError) as exc:
            message = f"invalid parameter: {exc}"
            self._values.log_error(message)
            raise ValueError(f"BicyclePlant: {message}") from None
        self._plant = plant
        self._z = self._initial_state()
        self._held = Inputs._make(self._values.inputs)
        if plant.mode == "servo" and plant.tau_w == 0.0:
            self._z[4] = self._held.wheel_speed_command
        self._sensor = Sensor(self._p)
        self._sensor.draw(0.0)
        self._fallen = False
        self._steer_torque = None  # computed when read
        self._values.initialized = True

    @_guarded
    def do_step(self, current_time: float, step_size: float) -> bool:
        t, h = float(current_time), float(step_size)
        refusal = self._values.step_refusal(t, h)
        if refusal is None and self._fallen:
            refusal = f"doStep refused at t = {t!r}: the bicycle has fallen"
        if refusal:
            self._values.log_error(refusal)
            return False
        plant, inputs = self._plant, Inputs._make(self._values.inputs)
        last_pitch = plant.bike.last_pitch
        try:
            z = plant.advance(t, h, self._z, inputs)
        except (RuntimeError, ArithmeticError, ValueError) as exc:
            plant.bike.last_pitch = last_pitch
            self._values.log_error(f"doStep refused at t = {t!r}, h = {h!r}: integration "
                                   f"failed ({exc}); state unchanged")
            return False
        self._z = z
        self._steer_torque = None  # computed when read
        self._held = inputs
        self._time = t + h
        self._sensor.draw(h)
        if plant.fell(z):
            self._fallen = True
            self._values.log_error(f"the bicycle fell: |theta| = {abs(z[0]):.6g} rad > "
                                   f"fall_angle = {plant.fall_angle:.6g} rad at t = "
                                   f"{t + h:.6g} s")
            return False
        return True

    # --- FMU state --------------------------------------------------------------------------

    @_guarded
    def _get_fmu_state(self) -> dict[str, Any]:
        return {
            "time": self._time,
            "z": list(self._z),
            "held": self._held._asdict(),
            "sensor": self._sensor.state(),
            "steer_torque": self._steer_torque,  # None: not computed yet
            "last_pitch": self._plant.bike.last_pitch if self._plant else 0.0,
            "fallen": self._fallen,
            **self._values.state(),
        }

    @_guarded
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        params = dict(state["parameters"])
        plant = Plant(params) if state["initialized"] else None
        sensor = Sensor(params)
        sensor.restore(state["sensor"])
        if plant is not None:
            plant.bike.last_pitch = float(state["last_pitch"])
        self._values.restore(state)
        self._p = self._values.parameters
        self._plant = plant
        self._sensor = sensor
        self._time = float(state["time"])
        self._z = [float(v) for v in state["z"]]
        self._held = Inputs(**{k: float(v) for k, v in state["held"].items()})
        torque = state["steer_torque"]
        self._steer_torque = None if torque is None else float(torque)
        self._fallen = bool(state["fallen"])
