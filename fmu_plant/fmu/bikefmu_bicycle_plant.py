"""The nonlinear Whipple bicycle as an FMI 2.0 co-simulation slave (pythonfmu): ``BicyclePlant``.

The FMU's slave module (its file name is unique: two pythonfmu FMUs whose slave modules share a
file name cannot be loaded in one process): the FMI adapter of ``fmu_plant.fmu.plant`` with the
variables of ``fmu_plant.fmu.variables``, both bundled into the FMU (``fmu_plant/fmu/build.py``).

* Outputs are functions of the state and of the inputs held during the last step (no direct
  feedthrough); ``steer_torque`` is computed when first read after a step.  Before
  fmi2ExitInitializationMode the outputs are those of the state the plant will start from with
  the current parameters and inputs (:meth:`BicyclePlant._now`: the ideal wheel at
  ``wheel_speed_command``; with invalid parameters the sensor outputs and ``steer_torque`` are
  nan).
* Errors (the status contract of ``fmukit.slave``): a parameter out of range makes
  ``fmi2ExitInitializationMode`` fail (fmi2Error) with a message naming the variable, its
  value and the allowed range, the instance staying in initialization mode; setting a
  fixed parameter after initialization or an output, a tunable one out of its range (the
  message of initialization), an unknown value reference and a call out of the FMI life cycle
  are refused (fmi2Error, the value kept); ``fmi2DoStep`` refuses (``fmi2Discard``, message
  logged, state unchanged) h <= 0, non-finite t/h or inputs, a call after a fall, and an
  integration failure.  A step in which |theta| would exceed ``fall_angle`` is refused too:
  ``fallen`` becomes true, the time and lean are logged, the state and time stay those of the
  step's start (fmi2LastSuccessfulTime) and doStep returns ``fmi2Discard``.  Messages reach
  the host only with ``loggingOn``.
* Tunable parameters (``fmu_plant.fmu.variables.TUNABLE``: the servo, the sensor's drift and
  noise, ``fall_angle``) set between steps are used from then on: ``theta_measured`` shows a
  new ``gyro_drift`` at its next read, ``steer_torque`` is computed again with the new servo,
  the next ``fmi2DoStep`` integrates with the new servo and ends with the new fall check, and
  its noise draw has the new deviations.
* FMU state (get/set/serialize, JSON): time, state, inputs and held inputs, parameters, the
  sensor's state, the steer torque (null until computed), the pitch warm start, ``fallen`` and
  the initialization flag.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pythonfmu import Fmi2Slave

from fmu_plant.fmu import variables as _variables
from fmu_plant.fmu.plant import Inputs, Plant, Sensor
from fmu_plant.model import params as _params
from fmukit import slave as _slave

_guarded = _slave.guarded


def _default_physical() -> _params.BicycleParameters:
    """The physical parameter set the FMU was built with (``defaults.json`` beside the bundled
    model), else ``paper``."""
    path = Path(_variables.__file__).with_name("defaults.json")
    if path.is_file():
        return _params.BicycleParameters.from_dict(json.loads(path.read_text()))
    return _params.paper()


TABLE = _variables.table(_default_physical())


@dataclass
class Motion:
    """What the plant carries from one communication point to the next: the model of the
    parameters and the sensor (both None: invalid parameters, before initialization), the state
    z, the inputs held in the last step and the output steer_torque (None until computed)."""

    plant: Plant | None
    z: list[float]
    held: Inputs
    sensor: Sensor | None
    steer_torque: float | None = None


def initial_state(values: dict[str, Any], inputs: Inputs) -> list[float]:
    """The initial state z of the parameter ``values``, the ideal wheel at the commanded speed."""
    z = [float(values[f"{name}0"]) for name in _variables.STATE]
    if values["mode"] == "servo" and values["wheel_speed_time_constant"] == 0.0:
        z[4] = float(inputs.wheel_speed_command)
    return z


def starting_motion(values: dict[str, Any], inputs: Inputs) -> Motion:
    """The motion the plant starts from with the parameter ``values`` and the current
    ``inputs``: the initial state, the inputs held, the sensor's first draw.

    Raises:
        ValueError, TypeError: the parameters are invalid (the message names the first one).
    """
    _variables.validate(values)
    plant = Plant(values)
    sensor = Sensor(values)
    sensor.draw(0.0)
    return Motion(plant, initial_state(values, inputs), inputs, sensor)


@_slave.guard_entry_points
class BicyclePlant(Fmi2Slave):
    """Nonlinear Whipple bicycle with a steer servo (mode 'servo') or torque inputs."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._fallen = False
        self._values = _slave.TableValues(self, TABLE, self._output_getters(),
                                          tune=self._tune)
        self._p = self._values.parameters
        self._motion: Motion | None = None  # set in fmi2ExitInitializationMode
        self._start: tuple[tuple, Motion] | None = None  # (values, their starting motion)

    def _tune(self, name: str, value: Any) -> None:
        """A tunable parameter set after initialization (``_variables.validate_tuned``: its
        RangeError refuses it): the plant and the sensor take it; the steer torque is computed
        again at its next read."""
        _variables.validate_tuned(name, value)
        values = {**self._p, name: value}
        m = self._motion
        m.plant.configure(values)
        m.sensor.configure(values)
        m.steer_torque = None

    # --- outputs ------------------------------------------------------------------------------

    def _now(self) -> Motion:
        """The motion the outputs show: the plant's, or before initialization the one it
        would start from (cached while the parameters and inputs stay the same)."""
        if self._values.initialized:
            return self._motion
        key = (tuple(self._p.values()), tuple(self._values.inputs))
        if self._start is None or self._start[0] != key:
            inputs = Inputs._make(self._values.inputs)
            try:
                motion = starting_motion(self._p, inputs)
            except (ValueError, TypeError):
                motion = Motion(None, initial_state(self._p, inputs), inputs, None)
            self._start = (key, motion)
        return self._start[1]

    def _output_getters(self) -> dict:
        state = {name: (lambda i=i: float(self._now().z[i]))
                 for i, name in enumerate(_variables.STATE)}
        return {**state, "theta_measured": self._get_theta_measured,
                "delta_measured": self._get_delta_measured,
                "steer_torque": self._get_steer_torque, "fallen": lambda: bool(self._fallen)}

    def _get_theta_measured(self) -> float:
        m = self._now()
        return math.nan if m.sensor is None else float(m.sensor.theta_measured(m.z[0]))

    def _get_delta_measured(self) -> float:
        m = self._now()
        return math.nan if m.sensor is None else float(m.sensor.delta_measured(m.z[1]))

    def _get_steer_torque(self) -> float:
        """The output steer_torque, computed at the first read after a step (then cached)."""
        m = self._now()
        if m.plant is None:
            return math.nan
        if m.steer_torque is None:
            try:
                m.steer_torque = m.plant.steer_torque(m.z, m.held)
            except (ArithmeticError, ValueError) as exc:
                self._values.log_error(f"steer_torque at t = {self._time!r} could not be "
                                       f"evaluated ({exc}); nan returned")
                return math.nan
        return m.steer_torque

    # --- FMI life cycle ----------------------------------------------------------------------

    @_guarded
    def exit_initialization_mode(self) -> None:
        self._motion = self._values.start(
            lambda: starting_motion(self._p, Inputs._make(self._values.inputs)))
        self._fallen = False

    @_guarded
    def do_step(self, current_time: float, step_size: float) -> bool:
        t, h = float(current_time), float(step_size)
        if self._fallen:
            self._values.log_error(f"doStep refused at t = {t!r}: the bicycle has fallen")
            return False
        if self._values.refuse_step(t, h):
            return False
        m = self._motion
        plant, inputs = m.plant, Inputs._make(self._values.inputs)
        last_pitch = plant.bike.last_pitch
        try:
            z = plant.advance(t, h, m.z, inputs)
        except (RuntimeError, ArithmeticError, ValueError) as exc:
            plant.bike.last_pitch = last_pitch
            self._values.log_error(f"doStep refused at t = {t!r}, h = {h!r}: integration "
                                   f"failed ({exc}); state unchanged")
            return False
        if plant.fell(z):
            plant.bike.last_pitch = last_pitch
            self._fallen = True
            self._values.log_error(f"the bicycle fell: |theta| = {abs(z[0]):.6g} rad > "
                                   f"fall_angle = {plant.fall_angle:.6g} rad at t = "
                                   f"{t + h:.6g} s; the state stays at t = {t:.6g} s")
            return False
        m.z, m.held, m.steer_torque = z, inputs, None
        m.sensor.draw(h)
        self._time = t + h
        return True

    # --- FMU state --------------------------------------------------------------------------

    @_guarded
    def _get_fmu_state(self) -> dict[str, Any]:
        m = self._now()
        return {
            "time": self._time,
            "z": list(m.z),
            "held": m.held._asdict(),
            "sensor": m.sensor.state() if m.sensor is not None else None,
            "steer_torque": m.steer_torque,  # None: not computed yet
            "last_pitch": m.plant.bike.last_pitch if m.plant is not None else 0.0,
            "fallen": self._fallen,
            **self._values.state(),
        }

    @_guarded
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        params = dict(state["parameters"])
        motion = None
        if state["initialized"]:
            sensor = Sensor(params)
            sensor.restore(state["sensor"])
            plant = Plant(params)
            plant.bike.last_pitch = float(state["last_pitch"])
            torque = state["steer_torque"]
            motion = Motion(plant, [float(v) for v in state["z"]],
                            Inputs(**{k: float(v) for k, v in state["held"].items()}), sensor,
                            None if torque is None else float(torque))
        self._values.restore(state)
        self._p = self._values.parameters
        self._motion = motion
        self._start = None
        self._time = float(state["time"])
        self._fallen = bool(state["fallen"])
