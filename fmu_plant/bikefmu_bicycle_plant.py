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

from pythonfmu import DefaultExperiment, Fmi2Slave
from pythonfmu.enums import Fmi2Status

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
_STATE_INDEX = {name: i for i, name in enumerate(_variables.STATE)}


@_slave.guard_entry_points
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
        self._p: dict[str, Any] = {v.name: v.start for v in TABLE if v.causality == "parameter"}
        self._inputs = list(Inputs())  # the inputs as set, in the order of Inputs
        self._held = Inputs()  # the inputs held during the last step
        self._initialized = False
        self._fallen = False
        self._time = 0.0
        self._plant: Plant | None = None
        self._sensor = Sensor(self._p)
        self._z = self._initial_state()
        self._steer_torque: float | None = 0.0
        _slave.register_table(self, TABLE, self._getter, self._setter)

    # --- variable access -------------------------------------------------------------------

    def _getter(self, v):
        name = v.name
        if v.causality == "input":
            i = Inputs._fields.index(name)
            return lambda: self._inputs[i]
        if v.causality == "parameter":
            convert = {"Real": float, "Integer": int, "String": str}[v.type]
            return lambda: convert(self._p[name])
        if name in _STATE_INDEX:
            i = _STATE_INDEX[name]
            return lambda: float(self._z[i])
        return {"theta_measured": self._get_theta_measured,
                "delta_measured": lambda: float(self._sensor.delta_measured(self._z[1])),
                "steer_torque": self._get_steer_torque,
                "fallen": lambda: bool(self._fallen)}[name]

    def _setter(self, v):
        name = v.name
        if v.causality == "input":
            i = Inputs._fields.index(name)

            def set_input(value):
                self._inputs[i] = float(value)
            return set_input
        if v.causality == "output":
            def refuse(value):
                self.log(f"Output {name} cannot be set (value {value!r} ignored).",
                         Fmi2Status.error)
            return refuse

        def set_parameter(value):
            if self._initialized:
                self.log(f"Parameter {name} is fixed: setting it to {value!r} after "
                         f"initialization is refused (value kept: {self._p[name]!r}).",
                         Fmi2Status.error)
                return
            self._p[name] = value
        return set_parameter

    def _get_theta_measured(self) -> float:
        """The sensor's lean; before initialization the lean with the drift as set."""
        if not self._initialized:
            return float(self._z[0] + float(self._p["gyro_drift"]))
        return float(self._sensor.theta_measured(self._z[0]))

    def _get_steer_torque(self) -> float:
        """The output steer_torque, computed at the first read after a step (then cached)."""
        if self._steer_torque is None:
            try:
                self._steer_torque = self._plant.steer_torque(self._z, self._held)
            except (ArithmeticError, ValueError) as exc:
                self.log(f"BicyclePlant: steer_torque at t = {self._time!r} could not be "
                         f"evaluated ({exc}); nan returned", Fmi2Status.error)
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
            message = f"BicyclePlant: invalid parameter: {exc}"
            self.log(message, Fmi2Status.error)
            raise ValueError(message) from None
        self._plant = plant
        self._z = self._initial_state()
        self._held = Inputs._make(self._inputs)
        if plant.mode == "servo" and plant.tau_w == 0.0:
            self._z[4] = self._held.wheel_speed_command
        self._sensor = Sensor(self._p)
        self._sensor.draw(0.0)
        self._fallen = False
        self._steer_torque = None  # computed when read
        self._initialized = True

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
        inputs = Inputs._make(self._inputs)
        if not all(map(math.isfinite, inputs)):
            name = next(n for n, value in zip(inputs._fields, inputs) if not math.isfinite(value))
            return self._refuse(f"doStep refused at t = {t!r}: input {name} = "
                                f"{getattr(inputs, name)!r} is not finite; state unchanged")
        plant = self._plant
        last_pitch = plant.bike.last_pitch
        try:
            z = plant.advance(t, h, self._z, inputs)
        except (RuntimeError, ArithmeticError, ValueError) as exc:
            plant.bike.last_pitch = last_pitch
            return self._refuse(f"doStep refused at t = {t!r}, h = {h!r}: integration "
                                f"failed ({exc}); state unchanged")
        self._z = z
        self._steer_torque = None  # computed when read
        self._held = inputs
        self._time = t + h
        self._sensor.draw(h)
        if plant.fell(z):
            self._fallen = True
            return self._refuse(f"the bicycle fell: |theta| = {abs(z[0]):.6g} rad > fall_angle "
                                f"= {plant.fall_angle:.6g} rad at t = {t + h:.6g} s")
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
            "inputs": Inputs._make(self._inputs)._asdict(),
            "held": self._held._asdict(),
            "parameters": dict(self._p),
            "sensor": self._sensor.state(),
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
        sensor = Sensor(params)
        sensor.restore(state["sensor"])
        if plant is not None:
            plant.bike.last_pitch = float(state["last_pitch"])
        self._p = params
        self._plant = plant
        self._initialized = initialized
        self._sensor = sensor
        self._time = float(state["time"])
        self._z = [float(v) for v in state["z"]]
        self._inputs = [float(state["inputs"][k]) for k in Inputs._fields]
        self._held = Inputs(**{k: float(v) for k, v in state["held"].items()})
        torque = state["steer_torque"]
        self._steer_torque = None if torque is None else float(torque)
        self._fallen = bool(state["fallen"])
