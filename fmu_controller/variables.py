"""The variables of ``SteeringController.fmu`` (and of its native twin), in value-reference order.

The allowed ranges of the Real parameters depend on the law and are checked by
:class:`fmu_controller.laws.ControlLaw` (``laws.parameter_checks``); the texts here describe them
and the bounds (``minimum``) are those of every law.

Tunable (may be set between steps; the controller uses the value from then on): the gain
``c1``, ``omega0``, the adaptation ``eps``, ``delta1``, ``delta_star`` and ``steer_limit``.
Fixed: ``law`` (it selects the equations and the ranges of the others) and ``c0``, the
initial value of the state ``c0~`` of law 'modified' (changing it mid-run would reset a
state, not tune a parameter; one variable cannot be tunable for one law only).
"""

from __future__ import annotations

from fmukit.table import Enumeration, Item, Variable

from .laws import LAWS, ControlLaw

_DEFAULTS = ControlLaw()

#: what each law does
_LAW_TEXTS = {
    "linear": "steer_command = clip(c1*theta_measured + c0, +-steer_limit): a constant "
              "intercept c0",
    "modified": "steer_command = clip(c1*theta_measured + c0~, +-steer_limit) with the "
                "intercept adapted, d c0~/dt = eps*sat((c1*theta_measured + c0~ - "
                "delta_star)/delta1), c0~(0) = c0: it cancels a constant lean-sensor drift",
}
#: the enumeration of the parameter law, its items those of laws.LAWS
LAW = Enumeration("Law", "The steering law",
                  tuple(Item(name, _LAW_TEXTS[name]) for name in LAWS))

TABLE: tuple[Variable, ...] = (
    Variable("theta_measured", "input", "Measured lean angle theta, positive leaning right",
             unit="rad", start=0.0),
    Variable("delta_measured", "input", "Measured steer angle delta, positive steering left; "
             "must be finite, not used by the law (ideal steer servo)", unit="rad", start=0.0),
    Variable("steer_command", "output", "Steer angle command, positive left: "
             "clip(c1*theta_measured + c0~, +-steer_limit); direct feedthrough of "
             "theta_measured", unit="rad", depends_on=("theta_measured",)),
    Variable("wheel_speed_command", "output", "Rear-wheel spin rate command (= omega0)",
             unit="rad/s", initial_depends_on=("omega0",)),
    Variable("intercept", "output", "Steer intercept c0~ (= c0 for law 'linear')", unit="rad",
             initial_depends_on=("c0",)),
    Variable("law", "parameter", "Control law: 'linear' (constant intercept c0) or 'modified' "
             "(adapted intercept c0~)", type="Enumeration", start=_DEFAULTS.law,
             allowed=LAW.allowed, enumeration=LAW),
    Variable("c1", "parameter", "Lean-to-steer gain; c1 < 0 steers toward the fall",
             unit="rad/rad", start=_DEFAULTS.c1, allowed="any finite value", tunable=True),
    Variable("c0", "parameter", "Steer intercept: constant for law 'linear', initial value of "
             "the adapted intercept c0~ for law 'modified'", unit="rad", start=_DEFAULTS.c0,
             allowed="any finite value"),
    Variable("omega0", "parameter", "Commanded rear-wheel spin rate", unit="rad/s",
             start=_DEFAULTS.omega0, allowed="finite and > 0", minimum=0.0, tunable=True),
    Variable("eps", "parameter", "Intercept adaptation rate of law 'modified': d c0~/dt = "
             "eps*sat((delta - delta_star)/delta1)", unit="rad/s", start=_DEFAULTS.eps,
             allowed="finite and > 0 for 'modified', >= 0 for 'linear'", minimum=0.0,
             tunable=True),
    Variable("delta1", "parameter", "Steer-error scale of the saturation in law 'modified'",
             unit="rad", start=_DEFAULTS.delta1, allowed="finite and > 0", minimum=0.0,
             tunable=True),
    Variable("delta_star", "parameter", "Target steer angle of law 'modified'", unit="rad",
             start=_DEFAULTS.delta_star, allowed="finite", tunable=True),
    Variable("steer_limit", "parameter", "The steer command is clipped to [-steer_limit, "
             "steer_limit]", unit="rad", start=_DEFAULTS.steer_limit,
             allowed="> 0, inf allowed", minimum=0.0, tunable=True),
)
