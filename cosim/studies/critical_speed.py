"""The Monte-Carlo study of the critical speed under parameter uncertainty.

:func:`critical_speed_study` samples parameter sets (:mod:`cosim.studies.sampling`), evaluates
the exact omega_c of each on arrays (:mod:`fmu_plant.analysis.uncertainty`) and compares its
distribution with the first-order bound of :func:`fmu_plant.analysis.sensitivity.sensitivity`
(omega_c (1 -+ sum |L_i| gamma_i)), for each gain c1, and evaluates omega_c at every vertex of
the box of relative errors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fmu_plant.analysis.sensitivity import sensitivity
from fmu_plant.analysis.uncertainty import (
    critical_speed_coefficients_batch,
    critical_speeds,
    parameter_arrays,
    valid_mask,
)
from fmu_plant.model.params import BicycleParameters

from .sampling import RandomVariable, RelativeUniform, draw

#: most random keys whose 2^n box vertices are evaluated
MAX_CORNER_KEYS = 20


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
