"""Steering control of the autonomous bicycle: the control laws and the controller FMUs.

    from fmu_controller import ControlLaw, steer_command, advance_intercept
    law = ControlLaw(law="modified", c1=-4.0, c0=-0.1, omega0=7.0, eps=0.01, delta1=0.05)
    steer_command(law, theta_measured=0.03, c0_tilde=law.c0)      # rad

Also the code generator of the native controller's law (``fmu_controller.codegen``); the FMU
toolkit the controller FMUs are built with is :mod:`fmukit`.
"""

from .build import build_controller_fmu
from .build_native import build_native_controller_fmu
from .laws import (
    LAWS,
    ControlLaw,
    advance_intercept,
    intercept_rate,
    linear_steer,
    sat,
    steer_command,
)
from .variables import TABLE as VARIABLES

__all__ = [
    "LAWS", "VARIABLES", "ControlLaw", "advance_intercept", "build_controller_fmu",
    "build_native_controller_fmu", "intercept_rate", "linear_steer", "sat", "steer_command",
]
