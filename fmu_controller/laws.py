"""Steering control laws of the autonomous bicycle: the one definition.

Sign conventions (shared by the whole project):

* lean ``theta`` is positive when the bicycle leans to the right (rad);
* steer ``delta`` is positive when the handlebar is turned to the left (rad);
* rear-wheel spin rate ``omega`` is in rad/s.

"Steering toward the fall" therefore means ``delta = c1 * theta`` with ``c1 < 0``.

Two laws are provided, both with a commanded rear-wheel speed ``omega0``:

``linear``
    ``delta = c1 * theta + c0`` with a constant intercept ``c0``.

``modified``
    ``delta = c1 * theta + c0~`` where the intercept ``c0~`` is a state that starts at ``c0``
    and evolves as::

        d c0~ / dt = eps * sat((delta - delta_star) / delta1)

    with ``sat(u) = min(1, max(-1, u))``.

Which ``delta`` enters the intercept equation: the steer servo is taken as ideal, so the steer
angle equals the command, and the intercept equation is driven by the *commanded* steer
``c1 * theta_measured + c0~`` **before** the clipping to ``steer_limit`` (see
:func:`linear_steer`).  This keeps the definition free of any extra parameter; with the default
limit (1.5 rad) the clip is inactive in normal operation.  The measured steer angle is not used.

The steer command sent to the actuator is ``clip(c1 * theta_measured + c0~, -steer_limit,
steer_limit)`` (:func:`steer_command`).

Note on the intercept dynamics: with ``theta`` held fixed, ``u = (c1*theta + c0~ - delta_star) /
delta1`` obeys ``du/dt = (eps/delta1) * sat(u)``, i.e. in open loop ``u`` moves *away* from zero
(exponentially inside ``|u| < 1``, as a ramp of slope ``eps/delta1`` once saturated).  This is
the law as specified: the closed loop is stabilised through the lean dynamics (a larger
intercept steers left, the bicycle leans right, ``c1 * theta`` pulls the steer back).
:func:`advance_intercept` gives the exact solution of this held-input equation over one step,
so a step changes ``c0~`` by at most ``eps * h``.

This module is pure Python + numpy; it is also bundled (under another module name) inside the
controller FMU, which imports the law from that copy.  Its scalar core (the end of the module:
:func:`clipped_steer`, :func:`advanced_intercept`, the parameter predicates) is written in a
restricted subset of Python that ``python -m fmu_controller.codegen.native_law`` translates to
C for the native controller FMU (``SteeringControllerNative.fmu``, no Python needed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from fmukit.table import (
    is_finite,
    is_finite_nonnegative,
    is_finite_positive,
    is_positive,
)

__all__ = [
    "LAWS",
    "ControlLaw",
    "advance_intercept",
    "advanced_intercept",
    "clipped_steer",
    "intercept_rate",
    "linear_steer",
    "parameter_checks",
    "sat",
    "steer_command",
]

#: The accepted values of :attr:`ControlLaw.law`.
LAWS: tuple[str, ...] = ("linear", "modified")


def _as_output(x: Any) -> Any:
    """Return a Python float for scalar input, an ndarray otherwise."""
    arr = np.asarray(x, dtype=float)
    return float(arr) if arr.ndim == 0 else arr


def _real(name: str, value: Any, allowed: str) -> float:
    """Coerce ``value`` to float or raise a ValueError naming the field."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        # ValueError (not TypeError) so that every invalid parameter raises the same exception
        raise ValueError(f"{name} = {value!r} is not a real number; allowed: {allowed}")  # noqa: TRY004
    return float(value)


@dataclass(frozen=True)
class ControlLaw:
    """Parameters of a steering control law (validated on construction).

    Attributes:
        law: ``"linear"`` (constant intercept) or ``"modified"`` (adapted intercept ``c0~``).
        c1: lean-to-steer gain (rad/rad); ``c1 < 0`` steers toward the fall.  Any finite value.
        c0: constant intercept of the linear law, and initial value of ``c0~`` for the modified
            law (rad).  Any finite value.
        omega0: commanded rear-wheel spin rate (rad/s), finite and > 0.
        eps: intercept adaptation rate (rad/s), finite and >= 0; must be > 0 for ``"modified"``
            (use ``"linear"`` for a constant intercept).  Unused by ``"linear"``.
        delta1: steer-error scale of the saturation (rad), finite and > 0.
        delta_star: target steer angle of the modified law (rad), finite.
        steer_limit: the steer command is clipped to ``[-steer_limit, steer_limit]`` (rad);
            > 0, ``inf`` allowed (no clipping).

    The defaults are the main job's law (``scenarios/modified_straight.toml``), the start values
    of the controller FMUs.

    Raises:
        ValueError: on construction, naming the field, its value and the allowed range.
    """

    law: str = "modified"
    c1: float = -4.0
    c0: float = -0.1
    omega0: float = 7.0
    eps: float = 0.01
    delta1: float = 0.05
    delta_star: float = 0.0
    steer_limit: float = 1.5

    def __post_init__(self) -> None:
        if not isinstance(self.law, str) or self.law not in LAWS:
            raise ValueError(f"law = {self.law!r} is not allowed; allowed: one of {list(LAWS)}")
        checks = parameter_checks(self.law)
        for name, (allowed, ok) in checks.items():
            value = _real(name, getattr(self, name), allowed)
            if not ok(value):
                hint = ""
                if name == "eps" and self.law == "modified" and value == 0.0:
                    hint = " (use law 'linear' for a constant intercept)"
                raise ValueError(f"{name} = {value!r} is out of range; allowed: {allowed}{hint}")
            object.__setattr__(self, name, value)

    def as_dict(self) -> dict[str, Any]:
        """The parameters as a plain dict (field name -> value)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def sat(u: Any) -> Any:
    """Unit saturation ``min(1, max(-1, u))``; NaN propagates. Scalars or arrays."""
    if isinstance(u, float | int):  # the hot path of the vector fields
        return 1.0 if u > 1.0 else -1.0 if u < -1.0 else float(u)
    return _as_output(np.clip(np.asarray(u, dtype=float), -1.0, 1.0))


def linear_steer(law: ControlLaw, theta_measured: Any, c0_tilde: Any) -> Any:
    """Unclipped commanded steer ``c1 * theta_measured + c0_tilde`` (rad).

    This is the ``delta`` that drives the intercept equation (ideal steer servo).
    """
    return _as_output(law.c1 * np.asarray(theta_measured, dtype=float)
                      + np.asarray(c0_tilde, dtype=float))


def steer_command(law: ControlLaw, theta_measured: Any, c0_tilde: Any) -> Any:
    """Steer command ``clip(c1 * theta_measured + c0_tilde, -steer_limit, steer_limit)`` (rad).

    For the linear law pass ``c0_tilde = law.c0``. Scalars or arrays (:func:`clipped_steer`
    element by element).
    """
    if isinstance(theta_measured, float) and isinstance(c0_tilde, float):  # the FMU's hot path
        return float(clipped_steer(law.c1, theta_measured, c0_tilde, law.steer_limit))
    return _as_output(_clipped_steer_array(law.c1, np.asarray(theta_measured, dtype=float),
                                           np.asarray(c0_tilde, dtype=float), law.steer_limit))


def intercept_rate(law: ControlLaw, delta: Any) -> Any:
    """Right-hand side of the intercept equation, ``d c0~/dt`` (rad/s).

    ``eps * sat((delta - delta_star) / delta1)`` for the modified law, ``0`` for the linear law.
    ``delta`` is the commanded steer *before* clipping, ``linear_steer(law, theta, c0_tilde)``;
    this is the piece of the closed-loop vector field contributed by the controller.
    Scalars or arrays.
    """
    d = np.asarray(delta, dtype=float)
    if law.law == "linear":
        return _as_output(np.zeros_like(d))
    return _as_output(law.eps * np.clip((d - law.delta_star) / law.delta1, -1.0, 1.0))


def advance_intercept(law: ControlLaw, c0_tilde: float, theta_measured: float, h: float) -> float:
    """Exact value of ``c0~`` after a step of length ``h`` with ``theta_measured`` held constant.

    With ``e = c1*theta + c0~ - delta_star`` (so ``u = e/delta1``) and ``k = eps/delta1``, the
    held-input equation ``d c0~/dt = eps*sat(u)`` gives ``de/dt = eps*sat(e/delta1)``:

    * ``|e| >= delta1`` (saturated): ``e`` ramps at ``sign(e)*eps``, ``c0~ += sign(e)*eps*h``;
    * ``|e| < delta1`` (linear branch): ``e(t) = e0*exp(k*t)``, ``c0~ += e0*expm1(k*h)``, until
      ``|e|`` reaches ``delta1`` at ``t* = ln(delta1/|e0|)/k``; a step that crosses ``t*`` continues
      with the saturated ramp for the remaining ``h - t*``;
    * ``e0 = 0`` is an equilibrium; the linear law (or ``eps = 0``) leaves ``c0~`` unchanged.

    Hence ``|c0~(h) - c0~(0)| <= eps*h``.

    Raises:
        ValueError: if ``h`` is negative or not finite, or an input is not finite.
    """
    c0 = float(c0_tilde)
    theta = float(theta_measured)
    h = float(h)
    if not math.isfinite(h) or h < 0.0:
        raise ValueError(f"h = {h!r} is out of range; allowed: finite and >= 0")
    if not math.isfinite(theta):
        raise ValueError(f"theta_measured = {theta!r} is not finite")
    if not math.isfinite(c0):
        raise ValueError(f"c0_tilde = {c0!r} is not finite")
    return advanced_intercept(law.law == "modified", law.c1, law.eps, law.delta1,
                              law.delta_star, c0, theta, h)


# --- the scalar core -------------------------------------------------------------------------
# The functions below are written in a restricted subset of Python (float and bool arguments,
# float arithmetic, comparisons, and/or/not, if/else, single assignments, return,
# math.isfinite/fabs/copysign/expm1/log and calls of each other) so that the generator
# (python -m fmu_controller.codegen.native_law) can translate them to C for the native
# controller FMU (fmu_controller/native/controller_law.c); the Python FMU and the native FMU
# thus compute from this one definition.  parameter_checks is not translated: the generator
# evaluates it.

def parameter_checks(law: str) -> dict[str, tuple[str, Any]]:
    """Real parameter name -> (allowed range as text, predicate) for the law named ``law``.

    The names are the fields of :class:`ControlLaw` after ``law``, in their order.
    """
    modified = law == "modified"
    return {
        "c1": ("a finite real number", is_finite),
        "c0": ("a finite real number", is_finite),
        "omega0": ("finite and > 0", is_finite_positive),
        "eps": (("finite and > 0 for law 'modified'", is_finite_positive) if modified
                else ("finite and >= 0", is_finite_nonnegative)),
        "delta1": ("finite and > 0", is_finite_positive),
        "delta_star": ("a finite real number", is_finite),
        "steer_limit": ("> 0 (inf allowed)", is_positive),
    }


def clipped_steer(c1: float, theta_measured: float, c0_tilde: float,
                  steer_limit: float) -> float:
    """``clip(c1*theta_measured + c0_tilde, -steer_limit, steer_limit)`` (rad); NaN propagates."""
    raw = c1 * theta_measured + c0_tilde
    if raw > steer_limit:
        return steer_limit
    if raw < -steer_limit:
        return -steer_limit
    return raw


def advanced_intercept(modified: bool, c1: float, eps: float, delta1: float,
                       delta_star: float, c0_tilde: float, theta_measured: float,
                       h: float) -> float:
    """``c0~`` after a step ``h`` with ``theta_measured`` held (see :func:`advance_intercept`).

    Inputs are finite and ``h >= 0``; ``modified`` is False for the linear law.
    """
    if not modified or eps == 0.0 or h == 0.0:
        return c0_tilde
    e0 = c1 * theta_measured + c0_tilde - delta_star
    a = math.fabs(e0)
    if a >= delta1:  # saturated for the whole step (|u| only grows)
        return c0_tilde + math.copysign(eps * h, e0)
    if e0 == 0.0:  # equilibrium of the held-input equation
        return c0_tilde
    k = eps / delta1
    growth = math.expm1(k * h)
    if a * (1.0 + growth) <= delta1:  # stays in the linear branch
        return c0_tilde + e0 * growth
    t_star = math.log(delta1 / a) / k  # time at which |e| reaches delta1, 0 < t* < h
    return c0_tilde + math.copysign((delta1 - a) + eps * (h - t_star), e0)


_clipped_steer_array = np.vectorize(clipped_steer, otypes=[float])
