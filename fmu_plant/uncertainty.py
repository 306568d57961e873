"""The critical speed of many parameter sets at once, and its Monte-Carlo uncertainty study.

omega_c^2 = a - b / c1 with a = P1_delta / c133_delta and b = -P1_theta / c133_delta, the
partials of the lean row at upright (:mod:`fmu_plant.stability`).  Here the generated code
(:mod:`fmu_plant.generated.whipple`) is evaluated on numpy arrays of parameter sets, one
element per set: ``constants`` with numpy's functions in place of ``math`` (its sines and
cosines are the only non-arithmetic calls), the upright pitch by Newton's method from 0 and
its partials as in :meth:`fmu_plant.whipple.Bicycle.lean_row_partials`, and of
``lean_row_partials`` only the statements the three partials need (a slice of the generated
function, found from its syntax tree).  It is the scalar path's arithmetic element by element
(test: 1e-12 relative against :func:`fmu_plant.stability.critical_speed`).

:func:`valid_mask` is :meth:`fmu_plant.params.BicycleParameters.validate` on arrays.

:func:`critical_speed_study` samples parameter sets (:mod:`fmu_plant.sampling`) and compares
the distribution of the exact omega_c with the first-order bound of
:func:`fmu_plant.sensitivity.sensitivity` (omega_c (1 -+ sum |L_i| gamma_i)), for each gain c1,
and evaluates omega_c at every vertex of the box of relative errors.
"""

from __future__ import annotations

import ast
import inspect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .generated import whipple as gen
from .params import FIELD_INFO, POSITIVE_KEYS, TRIANGLE_RTOL, BicycleParameters
from .sampling import RandomVariable, RelativeUniform, draw
from .sensitivity import sensitivity
from .stability import C133_DELTA, P1_DELTA, P1_THETA
from .whipple import PITCH_MAX_ITER, PITCH_TOL

#: parameter sets evaluated per numpy pass (keeps the temporaries in cache)
CHUNK = 4096
#: most random keys whose 2^n box vertices are evaluated
MAX_CORNER_KEYS = 20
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


@dataclass(frozen=True)
class CriticalSpeedStudy:
    """Samples of omega_c for gains c1 and the first-order bounds.

    omega_c[i, j]: omega_c (rad/s) of sample j at c1[i]; nominal[i]: of the nominal set;
    bound[i]: sum |L_k| gamma_k (relative; NaN unless every variable is relative_uniform);
    values: the sampled parameters {file key: array}; valid: which samples are physical
    parameter sets; attempts: the redraws each sample took (0 unless invalid = "redraw");
    corners[i]: omega_c at the 2^n vertices of the box of relative errors (every p_k at
    p_k (1 -+ gamma_k); empty unless every variable is relative_uniform and n <= MAX_CORNER_KEYS).
    """

    c1: np.ndarray
    nominal: np.ndarray
    bound: np.ndarray
    omega_c: np.ndarray
    values: dict[str, np.ndarray]
    valid: np.ndarray
    attempts: np.ndarray
    corners: np.ndarray

    def summary(self) -> list[dict[str, float]]:
        """One row per c1: the nominal omega_c, the first-order range, the sampled range,
        mean and standard deviation, the largest relative deviation and the fraction of
        samples outside the first-order range (and of invalid samples)."""
        rows = []
        for i, c1 in enumerate(self.c1):
            w, w0, g = self.omega_c[i], self.nominal[i], self.bound[i]
            lo, hi = w0 * (1.0 - g), w0 * (1.0 + g)
            finite = w[np.isfinite(w)]
            rows.append({
                "c1": float(c1), "omega_c": float(w0), "bound": float(g),
                "bound_low": float(lo), "bound_high": float(hi),
                "samples": len(w), "min": float(finite.min()), "max": float(finite.max()),
                "mean": float(finite.mean()), "std": float(finite.std(ddof=1)),
                "max_rel_deviation": float(np.max(np.abs(finite / w0 - 1.0))),
                "fraction_outside": float(np.mean((w < lo) | (w > hi))),
                "fraction_invalid": float(np.mean(~self.valid)),
                "corner_min": float(self.corners[i].min()) if self.corners.size else math.nan,
                "corner_max": float(self.corners[i].max()) if self.corners.size else math.nan,
                "corners_outside": float(np.mean((self.corners[i] < lo) |
                                                 (self.corners[i] > hi)))
                if self.corners.size else math.nan,
            })
        return rows


def critical_speed_study(params: BicycleParameters, variables: Mapping[str, RandomVariable],
                         c1_values: Sequence[float], samples: int, seed: int,
                         invalid: str = "keep") -> CriticalSpeedStudy:
    """Draw ``samples`` parameter sets ({file key: random variable}; relative_uniform about
    ``params``) from ``seed`` (run indices 0..samples-1) and evaluate omega_c at each c1 < 0.

    invalid: "keep" evaluates every sample (the formula is defined for non-physical sets too;
    ``valid`` marks them); "redraw" redraws the samples that fail validation.
    """
    if invalid not in ("keep", "redraw"):
        raise ValueError(f"invalid = {invalid!r}: allowed: 'keep', 'redraw'")
    if samples < 1:
        raise ValueError(f"samples = {samples}: allowed: an integer >= 1")
    nominal = params.to_dict()

    def valid(sampled):
        return valid_mask(parameter_arrays(params, sampled))

    d = draw(seed, range(samples), variables, nominal, valid if invalid == "redraw" else None)
    full = parameter_arrays(params, d.values)
    a, b = critical_speed_coefficients_batch(full)
    c1s = np.asarray(c1_values, dtype=float)
    a0, b0 = critical_speed_coefficients_batch(parameter_arrays(params, {}))
    relative = all(isinstance(v, RelativeUniform) for v in variables.values())
    gammas = {k: v.gamma for k, v in variables.items()} if relative else None
    bounds = [sensitivity(params, float(c1), gammas)["bound"] if relative else math.nan
              for c1 in c1s]
    corners = np.empty((len(c1s), 0))
    if relative and len(gammas) <= MAX_CORNER_KEYS:
        signs = (np.arange(2 ** len(gammas))[:, None] >> np.arange(len(gammas))) & 1
        vertex = {k: nominal[k] * (1.0 + gammas[k] * (2.0 * signs[:, j] - 1.0))
                  for j, k in enumerate(gammas)}
        ca, cb = critical_speed_coefficients_batch(parameter_arrays(params, vertex))
        corners = np.array([critical_speeds(ca, cb, float(c1)) for c1 in c1s])
    return CriticalSpeedStudy(
        c1=c1s, nominal=np.array([critical_speeds(a0, b0, float(c1))[0] for c1 in c1s]),
        bound=np.array(bounds), omega_c=np.array([critical_speeds(a, b, float(c1))
                                                  for c1 in c1s]),
        values=dict(d.values), valid=valid_mask(full), attempts=d.attempts, corners=corners)
