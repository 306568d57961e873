"""Steering controller of the autonomous bicycle as an FMI 2.0 co-simulation slave (pythonfmu).

The FMU's slave module (its file name is unique: two pythonfmu FMUs whose slave modules share a
file name cannot be loaded in one process).  The variables are ``fmu_controller.variables``;
the law is ``fmu_controller.laws`` (both bundled into the FMU, see ``fmu_controller/build.py``).

* The outputs are a direct feedthrough of the inputs currently set, computed when read:
  ``steer_command = clip(c1*theta_measured + c0~, +-steer_limit)``; ``wheel_speed_command =
  omega0`` and ``intercept = c0~`` depend on no input.  Before initialization ``intercept``
  reads ``c0``.
* ``fmi2DoStep(t, h)`` advances ``c0~`` exactly over the step with ``theta_measured`` held
  (``laws.advance_intercept``); the linear law keeps ``c0~ = c0``.  ``delta_measured`` is
  checked (finite) but unused: the steer servo is taken as ideal.
* Errors: a parameter out of range makes ``fmi2ExitInitializationMode`` fail with a message
  naming the variable, its value and the allowed range; setting a parameter after
  initialization or an output is refused (logged); ``fmi2DoStep`` refuses (``fmi2Discard``,
  state unchanged) ``h <= 0``, non-finite ``t``/``h`` or inputs, and a call before
  initialization.  Messages reach the host only with ``loggingOn``.
* FMU state (get/set/serialize): ``c0~``, the time, the inputs, the parameters and the
  initialization flag.
"""

from __future__ import annotations

import math
from typing import Any

from pythonfmu import DefaultExperiment, Fmi2Slave
from pythonfmu.enums import Fmi2Status

from fmu_controller import laws as _laws
from fmu_controller.fmi import slave as _slave
from fmu_controller.fmi.table import of_causality
from fmu_controller.variables import TABLE

_guarded = _slave.guarded

ControlLaw = _laws.ControlLaw

_INPUT_NAMES = tuple(v.name for v in of_causality(TABLE, "input"))


@_slave.guard_entry_points
class SteeringController(Fmi2Slave):
    """Steer-into-the-fall controller: linear law or law with an adapted intercept.

    Outputs are direct feedthrough of the inputs (computed when read); fmi2DoStep advances the
    intercept c0~ exactly with theta_measured held over the step.
    """

    author = "bikefmu contributors"
    description = (
        "Bicycle steering controller (lean positive right, steer positive left). "
        "steer_command = clip(c1*theta_measured + c0~, +-steer_limit), computed from the current "
        "input whenever read (direct feedthrough); wheel_speed_command = omega0; intercept = c0~. "
        "Law 'linear': c0~ = c0. Law 'modified': d c0~/dt = eps*sat((c1*theta_measured + c0~ - "
        "delta_star)/delta1), c0~(start) = c0, advanced exactly over each communication step with "
        "theta_measured held at its value at the step start. delta_measured is checked but unused "
        "(ideal steer servo). Bad parameters fail initialization; non-finite inputs or h <= 0 make "
        "doStep return fmi2Discard without changing the state."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._inputs = {v.name: float(v.start) for v in of_causality(TABLE, "input")}
        self._params: dict[str, Any] = {v.name: v.start for v in of_causality(TABLE, "parameter")}
        self._initialized = False
        self._time = 0.0
        self._c0_tilde = float(self._params["c0"])
        self._law: ControlLaw | None = None
        outputs = {"steer_command": self._get_steer_command, "intercept": self._get_intercept,
                   "wheel_speed_command": lambda: float(self._params["omega0"])}
        _slave.register_table(self, TABLE, lambda v: self._getter(v, outputs),
                              self._setter)

    # --- variable access ----------------------------------------------------------------------

    def _getter(self, v, outputs: dict):
        if v.causality == "output":
            return outputs[v.name]
        if v.causality == "input":
            return lambda: self._inputs[v.name]
        convert = str if v.type == "String" else float
        return lambda: convert(self._params[v.name])

    def _setter(self, v):
        name = v.name
        if v.causality == "input":
            def set_input(value: Any) -> None:
                self._inputs[name] = float(value)
            return set_input
        if v.causality == "output":
            def refuse(value: Any) -> None:
                self.log(f"Output {name} cannot be set (value {value!r} ignored).",
                         Fmi2Status.error)
            return refuse

        def set_parameter(value: Any) -> None:
            if self._initialized:
                self.log(f"Parameter {name} is fixed: setting it to {value!r} after "
                         f"initialization is refused (value kept: {self._params[name]!r}).",
                         Fmi2Status.error)
                return
            self._params[name] = value
        return set_parameter

    def _current_law(self) -> ControlLaw | None:
        """The validated law (cached after initialization); None if parameters are invalid."""
        if self._law is not None:
            return self._law
        try:
            return ControlLaw(**self._params)
        except ValueError:
            return None

    # --- output getters (direct feedthrough) ---------------------------------------------------

    def _intercept_value(self) -> float:
        return self._c0_tilde if self._initialized else float(self._params["c0"])

    def _get_intercept(self) -> float:
        return self._intercept_value()

    def _get_steer_command(self) -> float:
        law = self._current_law()
        if law is None:  # parameters not (yet) valid: no command
            return math.nan
        return float(_laws.steer_command(law, self._inputs["theta_measured"],
                                         self._intercept_value()))

    # --- FMI life cycle --------------------------------------------------------------------------

    @_guarded
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None) -> None:
        self._time = float(start_time)

    @_guarded
    def exit_initialization_mode(self) -> None:
        try:
            law = ControlLaw(**self._params)
        except ValueError as exc:
            message = f"SteeringController: invalid parameter: {exc}"
            self.log(message, Fmi2Status.error)
            # pythonfmu turns the exception into fmi2Fatal and passes its text to the logger
            raise ValueError(message) from None
        self._law = law
        self._c0_tilde = law.c0
        self._initialized = True

    @_guarded
    def do_step(self, current_time: float, step_size: float) -> bool:
        t, h = float(current_time), float(step_size)
        if not self._initialized:
            return self._refuse("doStep called before initialization was completed")
        if not (math.isfinite(t) and math.isfinite(h)) or h <= 0.0:
            return self._refuse(f"doStep refused: communication step size h = {h!r} at "
                                f"t = {t!r}; allowed: finite t and finite h > 0")
        for name in _INPUT_NAMES:
            value = self._inputs[name]
            if not math.isfinite(value):
                return self._refuse(f"doStep refused at t = {t!r}: input {name} = {value!r} is "
                                    f"not finite; state unchanged")
        assert self._law is not None
        self._c0_tilde = _laws.advance_intercept(self._law, self._c0_tilde,
                                                 self._inputs["theta_measured"], h)
        self._time = t + h
        return True

    def _refuse(self, message: str) -> bool:
        self.log(f"SteeringController: {message}", Fmi2Status.error)
        return False

    # --- FMU state ----------------------------------------------------------------------------

    @_guarded
    def _get_fmu_state(self) -> dict[str, Any]:
        return {
            "time": self._time,
            "c0_tilde": self._c0_tilde,
            "initialized": self._initialized,
            "inputs": dict(self._inputs),
            "parameters": dict(self._params),
        }

    @_guarded
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        params = dict(state["parameters"])
        initialized = bool(state["initialized"])
        law = ControlLaw(**params) if initialized else None
        self._params = params
        self._law = law
        self._initialized = initialized
        self._time = float(state["time"])
        self._c0_tilde = float(state["c0_tilde"])
        self._inputs = {name: float(state["inputs"][name]) for name in _INPUT_NAMES}
