"""The critical speed of many parameter sets at once.

omega_c^2 = a - b / c1 with a = P1_delta / c133_delta and b = -P1_theta / c133_delta, the
partials of the lean row at upright (:mod:`fmu_plant.analysis.stability`).  Here the generated code
(:mod:`fmu_plant.model.generated.whipple`) is evaluated on numpy arrays of parameter sets, one
element per set: ``constants`` with numpy's functions in place of ``math`` (its sines and
cosines are the only non-arithmetic calls), the upright pitch by Newton's method from 0 and
its partials as in :meth:`fmu_plant.model.whipple.Bicycle.lean_row_partials`, and of
``lean_row_partials`` only the statements the three partials need (a slice of the generated
function, found from its syntax tree).  It is the scalar path's arithmetic element by element
(test: 1e-12 relative against :func:`fmu_plant.analysis.stability.critical_speed`).

:func:`valid_mask` is :meth:`fmu_plant.model.params.BicycleParameters.validate` on arrays.

"""

from __future__ import annotations

import ast
import inspect
import math
from collections.abc import Mapping, Sequence

import numpy as np

from ..model.generated import whipple as gen
from ..model.params import FIELD_INFO, POSITIVE_KEYS, TRIANGLE_RTOL, BicycleParameters
from ..model.whipple import PITCH_MAX_ITER, PITCH_TOL
from .stability import C133_DELTA, P1_DELTA, P1_THETA

#: parameter sets evaluated per numpy pass (keeps the temporaries in cache)
CHUNK = 4096
#: the physical parameters (file keys) in the argument order of ``constants``
KEYS = tuple(info.key for info in FIELD_INFO)
#: names of the lean row partials, in lean_row_partials' output order
_PARTIAL_NAMES = tuple(f"{n}_{d}" for d in "td" for n in (
    "m11", "m12", "P1", "c111", "c112", "c113", "c122", "c123", "c133"))
_NEEDED = tuple(_PARTIAL_NAMES[i] for i in (P1_THETA, P1_DELTA, C133_DELTA))


def _slice(func, outputs: Sequence[str]):
    """``func`` (a generated straight-line function) reduced to the assignments the named
    outputs depend on, returning them in this order."""
    tree = ast.parse(inspect.getsource(func))
    fn = tree.body[0]
    needed, kept = set(outputs), []
    for stmt in reversed(fn.body[:-1]):
        if not isinstance(stmt, ast.Assign):
            continue  # the docstring
        targets = {n.id for t in stmt.targets for n in ast.walk(t) if isinstance(n, ast.Name)}
        if targets & needed:
            kept.append(stmt)
            needed |= {n.id for n in ast.walk(stmt.value) if isinstance(n, ast.Name)}
    fn.body = kept[::-1] + [ast.parse(f"return ({', '.join(outputs)},)").body[0]]
    namespace = dict(vars(gen))
    exec(compile(ast.fix_missing_locations(tree), gen.__file__, "exec"), namespace)  # noqa: S102
    return namespace[fn.name]


_upright_partials = _slice(gen.lean_row_partials, _NEEDED)


#: ``constants`` of the generated code on arrays (numpy in place of math)
_array_constants = type(gen.constants)(gen.constants.__code__, {**vars(gen), "math": np})


def _coefficients_chunk(values: Mapping[str, np.ndarray]):
    K = _array_constants(*(values[k] for k in KEYS))
    n = len(values[KEYS[0]])
    s_theta, c_theta, s_delta, c_delta = 0.0, 1.0, 0.0, 1.0
    mu = np.zeros(n)
    for _ in range(PITCH_MAX_ITER):  # Bicycle.pitch, from the scalar path's start 0
        f, f_mu = gen.pitch_residual(s_theta, c_theta, s_delta, c_delta, np.sin(mu),
                                     np.cos(mu), K)
        step = f / f_mu
        mu = mu - step
        if np.all(np.abs(step) < PITCH_TOL):
            break
    trig = (s_theta, c_theta, s_delta, c_delta, np.sin(mu), np.cos(mu))
    partials = gen.pitch_partials(*trig, K)
    third = gen.pitch_partials_3(*trig, *partials, K)
    p1_theta, p1_delta, c133_delta = _upright_partials(*trig, *partials, *third, K)
    return p1_delta / c133_delta, -p1_theta / c133_delta


def parameter_arrays(params: BicycleParameters,
                     values: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Full parameter sets as {file key: float array}: ``values`` where given (equal
    lengths), the nominal ``params`` elsewhere."""
    nominal = params.to_dict()
    unknown = [k for k in values if k not in nominal]
    if unknown:
        raise ValueError(f"unknown parameter key(s): {', '.join(unknown)}")
    lengths = {len(np.atleast_1d(v)) for v in values.values()} or {1}
    if len(lengths) != 1:
        raise ValueError("parameter arrays of different lengths")
    (n,) = lengths
    return {k: np.broadcast_to(np.asarray(values.get(k, nominal[k]), dtype=float), (n,))
            for k in KEYS}


def critical_speed_coefficients_batch(values: Mapping[str, np.ndarray]):
    """(a, b) arrays (rad^2/s^2) of omega_c^2 = a - b / c1 for arrays of full parameter sets
    ({file key: array}, e.g. from :func:`parameter_arrays`)."""
    n = len(values[KEYS[0]])
    a, b = np.empty(n), np.empty(n)
    for lo in range(0, n, CHUNK):
        part = {k: np.ascontiguousarray(values[k][lo:lo + CHUNK]) for k in KEYS}
        a[lo:lo + CHUNK], b[lo:lo + CHUNK] = _coefficients_chunk(part)
    return a, b


def critical_speeds(a: np.ndarray, b: np.ndarray, c1: float) -> np.ndarray:
    """omega_c (rad/s) = sqrt(a - b / c1) for c1 < 0; NaN where omega_c^2 <= 0 (stable at
    every speed)."""
    if not c1 < 0:
        raise ValueError(f"c1 = {c1} is out of range: the critical speed needs c1 < 0")
    w2 = a - b / c1
    with np.errstate(invalid="ignore"):
        return np.where(w2 > 0.0, np.sqrt(np.where(w2 > 0.0, w2, 1.0)), np.nan)


def valid_mask(values: Mapping[str, np.ndarray]) -> np.ndarray:
    """Boolean array: which parameter sets pass :meth:`BicycleParameters.validate`."""
    v = {k: np.asarray(values[k], dtype=float) for k in KEYS}
    ok = np.logical_and.reduce([np.isfinite(v[k]) for k in KEYS])
    for key in POSITIVE_KEYS:
        ok &= v[key] > 0.0
    ok &= np.abs(v["lambda"]) < math.pi / 2
    ok &= (v["z_s"] > 0.0) & (v["z_h"] > 0.0)
    with np.errstate(invalid="ignore"):
        for body in ("s", "h"):
            ixx, iyy, izz, ixz = (v[f"I_{body}_{ax}"] for ax in ("xx", "yy", "zz", "xz"))
            tol = TRIANGLE_RTOL * (ixx + iyy + izz)
            ok &= ixz * ixz < ixx * izz
            ok &= iyy <= ixx + izz + tol
            ok &= np.hypot(ixx - izz, 2.0 * ixz) <= iyy + tol
        for wheel in ("r", "f"):
            ok &= v[f"I_{wheel}_yy"] <= 2.0 * v[f"I_{wheel}_xx"] * (1.0 + TRIANGLE_RTOL)
    return ok
