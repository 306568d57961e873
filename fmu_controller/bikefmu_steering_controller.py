"""Steering controller of the autonomous bicycle as an FMI 2.0 co-simulation slave (pythonfmu).

The FMU's slave module (its file name is unique: two pythonfmu FMUs whose slave modules share a
file name cannot be loaded in one process).  The variables are ``fmu_controller.variables``;
the law is ``fmu_controller.laws`` (both bundled into the FMU, see ``fmu_controller/build.py``).

* The outputs are a direct feedthrough of the inputs currently set, computed when read:
  ``steer_command = clip(c1*theta_measured + c0~, +-steer_limit)``; ``wheel_speed_command =
  omega0`` and ``intercept = c0~`` depend on no input.  Before initialization ``intercept``
  reads ``c0``.
* ``fmi2DoStep(t, h)`` advances ``c0~`` exactly over the step with ``theta_measured`` held
  (``laws.advance_intercept``); the linear law keeps ``c0~ = c0``.
* Tunable parameters (``c1``, ``omega0``, ``eps``, ``delta1``, ``delta_star``,
  ``steer_limit``) set between steps are used from then on: by the outputs at their next read
  and by the next ``fmi2DoStep``; ``c0~`` keeps its value.  ``delta_measured`` is
  checked (finite) but unused: the steer servo is taken as ideal.
* Errors (the status contract of ``fmukit.slave``): a parameter out of range
  makes ``fmi2ExitInitializationMode`` fail (fmi2Error) with a message naming the variable,
  its value and the allowed range, the instance staying in initialization mode; setting a
  fixed parameter (``law``, ``c0``) after initialization or an output, a tunable one out of
  its range (the same message), an unknown value reference and a call out of the FMI life
  cycle are refused (fmi2Error, the value kept); ``fmi2DoStep`` refuses (``fmi2Discard``, state
  unchanged) ``h <= 0`` and non-finite ``t``/``h`` or inputs.  Messages reach the host only
  with ``loggingOn``.
* FMU state (get/set/serialize): ``c0~``, the time, the inputs, the parameters and the
  initialization flag.
"""

from __future__ import annotations

import math
from typing import Any

from pythonfmu import Fmi2Slave

from fmu_controller import laws as _laws
from fmu_controller.variables import TABLE
from fmukit import slave as _slave

_guarded = _slave.guarded

ControlLaw = _laws.ControlLaw

@_slave.guard_entry_points
class SteeringController(Fmi2Slave):
    """Steer-into-the-fall controller: linear law or law with an adapted intercept.

    Outputs are direct feedthrough of the inputs (computed when read); fmi2DoStep advances the
    intercept c0~ exactly with theta_measured held over the step.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._law: ControlLaw | None = None
        self._values = _slave.TableValues(self, TABLE, {
            "steer_command": self._get_steer_command, "intercept": self._intercept_value,
            "wheel_speed_command": lambda: float(self._values.parameters["omega0"])},
            tune=self._tune)
        self._c0_tilde = float(self._values.parameters["c0"])

    def _tune(self, name: str, value: Any) -> None:
        """A tunable parameter set after initialization: the law of the new values (its
        ValueError refuses the set), used from then on; c0~ keeps its value."""
        self._law = ControlLaw(**{**self._values.parameters, name: value})

    def _current_law(self) -> ControlLaw | None:
        """The validated law (cached after initialization); None if parameters are invalid."""
        if self._law is not None:
            return self._law
        try:
            return ControlLaw(**self._values.parameters)
        except ValueError:
            return None

    # --- output getters (direct feedthrough) ---------------------------------------------------

    def _intercept_value(self) -> float:
        if self._values.initialized:
            return self._c0_tilde
        return float(self._values.parameters["c0"])

    def _get_steer_command(self) -> float:
        law = self._current_law()
        if law is None:  # parameters not (yet) valid: no command
            return math.nan
        return float(_laws.steer_command(law, self._values.input("theta_measured"),
                                         self._intercept_value()))

    # --- FMI life cycle --------------------------------------------------------------------------

    @_guarded
    def exit_initialization_mode(self) -> None:
        self._law = self._values.start(lambda: ControlLaw(**self._values.parameters))
        self._c0_tilde = self._law.c0

    @_guarded
    def do_step(self, current_time: float, step_size: float) -> bool:
        t, h = float(current_time), float(step_size)
        if self._values.refuse_step(t, h):
            return False
        self._c0_tilde = _laws.advance_intercept(self._law, self._c0_tilde,
                                                 self._values.input("theta_measured"), h)
        self._time = t + h
        return True

    # --- FMU state ----------------------------------------------------------------------------

    @_guarded
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"time": self._time, "c0_tilde": self._c0_tilde, **self._values.state()}

    @_guarded
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        law = ControlLaw(**state["parameters"]) if state["initialized"] else None
        self._values.restore(state)
        self._law = law
        self._time = float(state["time"])
        self._c0_tilde = float(state["c0_tilde"])
