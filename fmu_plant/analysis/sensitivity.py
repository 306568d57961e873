"""Sensitivity of the critical speed omega_c to the bicycle parameters.

The relative sensitivity index of parameter p is L = (d omega_c / d p) p / omega_c (other
parameters held), the logarithmic derivative d ln omega_c / d ln p, computed by a central
difference in ln p (relative step ~1e-5) on critical_speed(Bicycle(params'), c1).omega_c.
Given relative parameter tolerances gamma_i (|dp_i / p_i| <= gamma_i), the linearised
relative uncertainty of omega_c is bounded by sum_i |L_i| gamma_i.

A parameter whose value is 0 (e.g. a zero product of inertia) has L = 0 by definition (the
factor p); it is perturbed by an absolute step instead, and counts as one omega_c does not
depend on only if that absolute derivative is ~0.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Mapping
from dataclasses import replace

from ..model.params import FIELD_INFO, BicycleParameters, ParameterError, read_table
from ..model.whipple import Bicycle
from .stability import critical_speed

#: Default relative tolerances of the parameters (file keys).
DEFAULT_GAMMAS: Mapping[str, float] = {
    "w": 0.01, "c": 0.01, "lambda": 0.01, "R_r": 0.01, "m_r": 0.01, "m_s": 0.01,
    "m_h": 0.01, "R_f": 0.01, "m_f": 0.01,
    "x_s": 0.05, "z_s": 0.05, "z_h": 0.05,
    "x_h": 0.025,
    "I_r_yy": 0.2, "I_f_yy": 0.2,
}  # fmt: skip

#: File keys of the 25 physical parameters (gravity excluded).
PARAMETER_KEYS: tuple[str, ...] = tuple(info.key for info in FIELD_INFO if info.key != "g")
_NAMES = {info.key: info.name for info in FIELD_INFO}

REL_STEP = 1e-5  # relative step in ln p
ABS_STEP = 1e-6  # absolute step for zero-valued parameters (SI units of the parameter)
INDEPENDENT_TOL = 1e-9  # |L| below which omega_c does not depend on p
ABS_INDEPENDENT_TOL = 1e-7  # |d omega_c / d p| / omega_c (per SI unit) for zero-valued p


def _check_gammas(gammas: Mapping[str, object], source: str = "gammas") -> dict[str, float]:
    # ValueError (not TypeError) so that every invalid tolerance raises the same exception
    if not isinstance(gammas, Mapping):
        raise ValueError(  # noqa: TRY004
            f"{source}: expected a table of key = gamma, got {type(gammas).__name__}")
    allowed = {info.key for info in FIELD_INFO}
    out = {}
    for key, value in gammas.items():
        if key not in allowed:
            raise ValueError(f"{source}: unknown parameter key {key!r} (expected one of "
                             f"{', '.join(sorted(allowed))})")
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(  # noqa: TRY004
                f"{source}: gamma of {key} = {value!r} is not a real number")
        value = float(value)
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{source}: gamma of {key} = {value!r} is out of range: "
                             "must be finite and >= 0")
        out[key] = value
    return out


def load_gammas(path: str | os.PathLike[str]) -> dict[str, float]:
    """Read relative tolerances {file key: gamma} from a flat ``.toml`` or ``.json`` file.

    Unknown keys and values that are not finite numbers >= 0 are ValueErrors naming the key.
    The file gives the complete set used (it is not merged with DEFAULT_GAMMAS).
    """
    try:
        data = read_table(path, kind="gamma")
    except ParameterError as err:
        raise ValueError(f"{path}: {err}") from err
    return _check_gammas(data, source=str(path))


def _omega_c(params: BicycleParameters, c1: float, key: str, value: float) -> float:
    return critical_speed(Bicycle(replace(params, **{_NAMES[key]: value})), c1).omega_c


def _log_derivative(params, c1, key, omega_c, rel_step):
    """d ln omega_c / d ln p: central difference, one-sided 3-point if a side is invalid."""
    p = getattr(params, _NAMES[key])

    def log_omega(k):
        return math.log(_omega_c(params, c1, key, p * math.exp(k * rel_step)))

    try:
        return (log_omega(1) - log_omega(-1)) / (2.0 * rel_step)
    except ParameterError:
        pass
    for side in (1, -1):
        try:
            return side * (-3.0 * math.log(omega_c) + 4.0 * log_omega(side)
                           - log_omega(2 * side)) / (2.0 * rel_step)
        except ParameterError:
            continue
    raise ParameterError(f"{key} = {p}: cannot perturb it by a relative {rel_step} either way")


def _abs_derivative(params, c1, key, abs_step):
    """d omega_c / d p (per SI unit) at a zero-valued parameter, central absolute step."""
    try:
        return (_omega_c(params, c1, key, abs_step)
                - _omega_c(params, c1, key, -abs_step)) / (2.0 * abs_step)
    except ParameterError:
        base = _omega_c(params, c1, key, 0.0)
        return (_omega_c(params, c1, key, abs_step) - base) / abs_step


def sensitivity(params: BicycleParameters, c1: float, gammas: Mapping[str, float] | None = None,
                rel_step: float = REL_STEP, abs_step: float = ABS_STEP):
    """Relative sensitivity indices of omega_c (rad/s) at gain c1 < 0 and the tolerance bound.

    Returns {"omega_c", "indices" ({key: L} for the keys of ``gammas``, default
    DEFAULT_GAMMAS), "bound" (sum |L_i| gamma_i), "omega_c_range" ([omega_c (1 - bound),
    omega_c (1 + bound)]), "independent" (file keys of the 25 parameters with |L| < 1e-9, or,
    for zero-valued ones, |d omega_c / d p| / omega_c < 1e-7 per SI unit), "all_indices"
    ({key: L} for all 25 parameters), "zero_valued" ({key: d omega_c / d p} for those at 0)}.
    """
    gammas = _check_gammas(DEFAULT_GAMMAS if gammas is None else gammas)
    omega_c = critical_speed(Bicycle(params), c1).omega_c
    keys = list(PARAMETER_KEYS) + [k for k in gammas if k not in PARAMETER_KEYS]  # e.g. "g"
    all_indices, zero_valued, independent = {}, {}, []
    for key in keys:
        if getattr(params, _NAMES[key]) == 0.0:
            deriv = _abs_derivative(params, c1, key, abs_step)
            zero_valued[key] = deriv
            all_indices[key] = 0.0
            if abs(deriv) / omega_c < ABS_INDEPENDENT_TOL and key in PARAMETER_KEYS:
                independent.append(key)
            continue
        L = _log_derivative(params, c1, key, omega_c, rel_step)
        all_indices[key] = L
        if abs(L) < INDEPENDENT_TOL and key in PARAMETER_KEYS:
            independent.append(key)
    bound = sum(abs(all_indices[k]) * g for k, g in gammas.items())
    return {
        "omega_c": omega_c,
        "indices": {k: all_indices[k] for k in gammas},
        "bound": bound,
        "omega_c_range": [omega_c * (1.0 - bound), omega_c * (1.0 + bound)],
        "independent": independent,
        "all_indices": {k: all_indices[k] for k in PARAMETER_KEYS},
        "zero_valued": zero_valued,
    }
