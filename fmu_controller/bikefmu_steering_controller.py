"""Steering controller of the autonomous bicycle as an FMI 2.0 co-simulation slave (pythonfmu).

This module is the FMU's slave module; its file name is unique on purpose (two pythonfmu FMUs
whose slave modules share a file name cannot be loaded in one process).  The control law itself
is not defined here: it is imported from the copy of ``fmu_controller/laws.py`` that the build
bundles into the FMU as ``bikefmu_controller_laws.py`` (see ``fmu_controller/build.py``).

Interface (units on every variable; value references in this order):

* inputs ``theta_measured`` (rad, lean, positive right) and ``delta_measured`` (rad, steer,
  positive left).  ``delta_measured`` is checked (it must be finite) but not used by the law:
  the steer servo is taken as ideal, so the intercept equation is driven by the commanded steer.
* outputs ``steer_command`` (rad), ``wheel_speed_command`` (rad/s) and ``intercept`` (rad, the
  intercept ``c0~``).
* fixed parameters ``law`` (String: ``"linear"`` or ``"modified"``), ``c1`` (rad/rad), ``c0``,
  ``delta1``, ``delta_star``, ``steer_limit`` (rad), ``omega0`` and ``eps`` (rad/s).

Semantics:

* The outputs are a direct feedthrough of the inputs currently set: they are computed in the
  getters whenever they are read, so ``steer_command = clip(c1*theta_measured + c0~,
  +-steer_limit)`` reflects a ``fmi2SetReal`` of ``theta_measured`` without a ``fmi2DoStep``.
  ``wheel_speed_command = omega0`` and ``intercept = c0~`` depend on no input; the build
  declares these dependencies in ModelStructure/Outputs.
* ``fmi2DoStep(t, h)`` advances ``c0~`` from ``t`` to ``t + h`` with the current
  ``theta_measured`` held constant over the step, using the exact solution
  ``advance_intercept`` (for the linear law ``c0~`` stays ``c0``).
* ``c0~`` starts at ``c0`` when initialization mode is left; before that, ``intercept`` reads
  ``c0``.
* Parameters are validated when initialization mode is left: a value out of range (including
  ``eps = 0`` with law ``"modified"``) makes ``fmi2ExitInitializationMode`` fail (fatal status)
  with a message naming the variable, its value and the allowed range.  Parameters are fixed:
  setting one after initialization is refused (logged as an error, value unchanged).
* ``fmi2DoStep`` refuses (returns ``fmi2Discard``, logs an error, state unchanged) a step with
  ``h <= 0`` or non-finite ``t``/``h``, a non-finite input, or a call before initialization.
  The instance stays usable: a later valid step continues from the unchanged state.
  (pythonfmu maps ``do_step`` returning False to ``fmi2Discard``; a Python exception would be
  ``fmi2Fatal`` and destroy the instance.)
* Every method the pythonfmu library calls is wrapped so that a Python exception (which the
  library reports as ``fmi2Fatal``) does not leave the interpreter with released references
  (see ``balance_exception_cleanup`` in ``fmu_controller/fmi/guard.py``, bundled as
  ``bikefmu_controller_guard``).
* Log messages reach the host only if the instance was created with ``loggingOn = fmi2True``
  (pythonfmu filters all of them otherwise, errors included).
* FMU state (get/set/serialize) holds ``c0~``, the time, the inputs, the parameters and the
  initialization flag, as JSON.
"""

from __future__ import annotations

import math
from typing import Any

from pythonfmu import (
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Slave,
    Fmi2Variability,
    Real,
    String,
)
from pythonfmu.enums import Fmi2Status

try:  # inside the FMU: the bundled copy of fmu_controller/fmi/guard.py
    import bikefmu_controller_guard as _guard
except ModuleNotFoundError:  # running from the source tree (not from an FMU)
    from fmu_controller.fmi import guard as _guard

# inside the FMU: the bundled copy of fmu_controller/laws.py
_laws = _guard.bundled_module("bikefmu_controller_laws", "fmu_controller.laws")

_guarded = _guard.guarded

ControlLaw = _laws.ControlLaw

_DEFAULTS = ControlLaw()

#: Real parameters: name -> (unit, description)
_REAL_PARAMETERS: dict[str, tuple] = {
    "c1": ("rad/rad", "Lean-to-steer gain; c1 < 0 steers toward the fall. Any finite value."),
    "c0": ("rad", ("Steer intercept: constant for law 'linear', initial value of the adapted "
                   "intercept c0~ for law 'modified'. Any finite value.")),
    "omega0": ("rad/s", "Commanded rear-wheel spin rate; finite and > 0."),
    "eps": ("rad/s", ("Intercept adaptation rate of law 'modified': d c0~/dt = eps*sat((delta - "
                      "delta_star)/delta1); finite and > 0 for 'modified', >= 0 for 'linear'.")),
    "delta1": ("rad", "Steer-error scale of the saturation in law 'modified'; finite and > 0."),
    "delta_star": ("rad", "Target steer angle of law 'modified'; finite."),
    "steer_limit": ("rad", ("The steer command is clipped to [-steer_limit, steer_limit]; > 0, "
                            "inf allowed.")),
}

#: name -> unit for every Real variable (read by the build to write the units into the XML)
UNITS: dict[str, str] = {
    "theta_measured": "rad",
    "delta_measured": "rad",
    "steer_command": "rad",
    "wheel_speed_command": "rad/s",
    "intercept": "rad",
    **{name: unit for name, (unit, _) in _REAL_PARAMETERS.items()},
}

#: output name -> names of the inputs it depends on (written into ModelStructure by the build)
OUTPUT_DEPENDENCIES: dict[str, tuple] = {
    "steer_command": ("theta_measured",),
    "wheel_speed_command": (),
    "intercept": (),
}

_INPUT_NAMES = ("theta_measured", "delta_measured")


@_guard.guard_entry_points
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
        # inputs
        self.theta_measured = 0.0
        self.delta_measured = 0.0
        # parameters (defaults of ControlLaw)
        self._params: dict[str, Any] = _DEFAULTS.as_dict()
        # internal state
        self._initialized = False
        self._time = 0.0
        self._c0_tilde = float(self._params["c0"])
        self._law: ControlLaw | None = None

        self.register_variable(Real(
            "theta_measured", causality=Fmi2Causality.input,
            variability=Fmi2Variability.continuous,
            description="Measured lean angle theta [rad], positive leaning right."))
        self.register_variable(Real(
            "delta_measured", causality=Fmi2Causality.input,
            variability=Fmi2Variability.continuous,
            description="Measured steer angle delta [rad], positive steering left. Must be "
                        "finite; not used by the law (ideal steer servo)."))
        self.register_variable(Real(
            "steer_command", causality=Fmi2Causality.output,
            variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact,
            getter=self._get_steer_command, setter=self._output_setter("steer_command"),
            description="Steer angle command [rad], positive left: clip(c1*theta_measured + c0~, "
                        "+-steer_limit); direct feedthrough of theta_measured."))
        self.register_variable(Real(
            "wheel_speed_command", causality=Fmi2Causality.output,
            variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact,
            getter=lambda: float(self._params["omega0"]),
            setter=self._output_setter("wheel_speed_command"),
            description="Rear-wheel spin rate command [rad/s] (= omega0)."))
        self.register_variable(Real(
            "intercept", causality=Fmi2Causality.output,
            variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact,
            getter=self._get_intercept, setter=self._output_setter("intercept"),
            description="Steer intercept c0~ [rad] (= c0 for law 'linear')."))
        self.register_variable(String(
            "law", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            getter=lambda: str(self._params["law"]), setter=self._make_setter("law"),
            description="Control law: 'linear' (constant intercept c0) or 'modified' "
                        "(adapted intercept c0~)."))
        for name, (unit, text) in _REAL_PARAMETERS.items():
            self.register_variable(Real(
                name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                getter=self._make_getter(name), setter=self._make_setter(name),
                description=f"{text} [{unit}]"))

    # --- parameter access --------------------------------------------------------------------

    def _make_getter(self, name: str):
        return lambda: float(self._params[name])

    def _make_setter(self, name: str):
        def setter(value: Any) -> None:
            if self._initialized:
                self.log(f"Parameter {name} is fixed: setting it to {value!r} after "
                         f"initialization is refused (value kept: {self._params[name]!r}).",
                         Fmi2Status.error)
                return
            self._params[name] = value
        return setter

    def _output_setter(self, name: str):
        def setter(value: Any) -> None:
            self.log(f"Output {name} cannot be set (value {value!r} ignored).", Fmi2Status.error)
        return setter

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
        return float(_laws.steer_command(law, float(self.theta_measured), self._intercept_value()))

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
            value = float(getattr(self, name))
            if not math.isfinite(value):
                return self._refuse(f"doStep refused at t = {t!r}: input {name} = {value!r} is "
                                    f"not finite; state unchanged")
        assert self._law is not None
        self._c0_tilde = _laws.advance_intercept(self._law, self._c0_tilde,
                                                 float(self.theta_measured), h)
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
            "inputs": {name: float(getattr(self, name)) for name in _INPUT_NAMES},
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
        for name in _INPUT_NAMES:
            setattr(self, name, float(state["inputs"][name]))
