"""The growth rate of a run's error envelope after its transient, and the stability class of
the run it gives: the co-simulated side of the latency study.

About an equilibrium the linearised loop's error is a sum of modes e^{(sigma_i + j w_i) t};
after the transient the slowest-decaying (or fastest-growing) mode dominates, so the envelope
of |e(t)| grows like e^{sigma t} with sigma = max sigma_i, the rate the sampled-data theory
predicts as ln(rho) / h (rho the spectral radius of the transition matrix,
:mod:`fmu_plant.analysis.sampled_loop`).

:func:`envelope_growth_rate` measures sigma from a sampled error e(t_i):

* the *signal part* of the run ends at the last sample with |e| >= FLOOR_REL max |e| (an error
  that decayed by more than 1/FLOOR_REL is at the level of rounding; the rest carries no rate);
* the *fitted span* is the later FIT_FRACTION of the signal part (the transient is the rest);
* it is cut into WINDOWS equal windows; the envelope point of each is the window's largest
  |e| (a window spans several periods of the loop's oscillation at the shipped settings: the
  fitted span of a 60 s run is 30 s, a window 5 s, the slow lean-intercept mode's |e| period
  5 s, the delay mode's 0.45 s; it also covers a monotonic, non-oscillating decay);
* sigma is the slope of the least-squares line through (time of the window maximum, log of
  it).

:func:`classify` decides the sign of sigma with a margin: the fit resolves a rate only if it
changes the envelope by at least a factor RESOLVED = 2 over the fitted span S,
|sigma| S >= ln 2, so the margin is m = ln(2) / S (0.023 1/s for the shipped 60 s runs):
"stable" if sigma < -m, "unstable" if sigma > m, "undecided" in between.  A run that fell is
"unstable" (its lean left the linear region growing); a run that failed otherwise is
"unstable" if its rows up to the failure grew (sigma > m: e.g. the plant refusing a step in
the middle of a fall), else "failed" (a run that did not finish shows no decay).

The latency study measures sigma of the lean error theta - theta_eq and, for the modified
law, of the intercept error c0~ - c0~_eq, and takes the larger (the dominant mode is in
both; a signal without a rate, e.g. the constant intercept of the linear law, is left out):
:class:`GrowthRate`, an :class:`~cosim.studies.jobs.Evaluation` of the study's runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

#: the fitted span is this later fraction of the signal part of the run
FIT_FRACTION = 0.5
#: windows of the fitted span, one envelope point each
WINDOWS = 6
#: samples below this fraction of max |e| are rounding, not signal
FLOOR_REL = 1e-9
#: a rate is resolved if the envelope changes by this factor over the fitted span
RESOLVED = 2.0
#: the classes of :func:`classify`
CLASSES = ("stable", "unstable", "undecided", "failed")


def margin(span: float) -> float:
    """The classifier's margin (1/s) for a fitted span (s): ln(RESOLVED) / span (module
    docstring); inf for a span that is not > 0."""
    return math.log(RESOLVED) / span if span > 0.0 else math.inf


def envelope_growth_rate(t, e) -> tuple[float, float]:
    """(sigma in 1/s, fitted span S in s) of the error samples e(t) (module docstring).

    NaN rate (and the span found) if the fitted span holds fewer than WINDOWS samples or the
    error is 0 throughout; non-finite samples are left out.
    """
    t = np.asarray(t, dtype=float)
    a = np.abs(np.asarray(e, dtype=float))
    ok = np.isfinite(a) & np.isfinite(t)
    t, a = t[ok], a[ok]
    if len(a) < WINDOWS or not a.max() > 0.0:
        return math.nan, 0.0
    signal = np.nonzero(a >= FLOOR_REL * a.max())[0]
    end = signal[-1] + 1
    t, a = t[:end], a[:end]
    start = t[0] + (1.0 - FIT_FRACTION) * (t[-1] - t[0])
    keep = t >= start
    t, a = t[keep], a[keep]
    span = float(t[-1] - t[0]) if len(t) else 0.0
    if len(t) < WINDOWS or span <= 0.0:
        return math.nan, span
    cuts = np.searchsorted(t, np.linspace(t[0], t[-1], WINDOWS + 1)[1:-1])
    points = [(wt[np.argmax(wa)], wa.max()) for wt, wa in zip(np.split(t, cuts), np.split(a, cuts))
              if len(wa)]
    pt, pv = np.array(points).T
    if len(pt) < 3 or not np.all(pv > 0.0):
        return math.nan, span
    return float(np.polyfit(pt, np.log(pv), 1)[0]), span


def classify(row: Mapping[str, Any]) -> str:
    """The class (module docstring) of a row with ``status``, ``fallen``, ``growth_rate``
    (1/s) and ``fit_span`` (s): "unstable" if the run fell or its growth rate exceeds the
    margin (:func:`margin`); else "failed" if the run failed; else "stable" below minus the
    margin and "undecided" within it or without a rate."""
    rate = row.get("growth_rate", math.nan)
    if not (isinstance(rate, (int, float)) and math.isfinite(rate)):
        rate = math.nan
    m = margin(float(row.get("fit_span", 0.0)))
    if row.get("fallen") or rate > m:
        return "unstable"
    if row.get("status", "ok") != "ok":
        return "failed"
    return "stable" if rate < -m else "undecided"


def _column(data: np.ndarray, name: str) -> np.ndarray | None:
    return np.asarray(data[name], dtype=float) if name in (data.dtype.names or ()) else None


@dataclass(frozen=True)
class GrowthRate:
    """The :class:`~cosim.studies.jobs.Evaluation` of a latency-study run: ``growth_rate``
    (the larger of the lean's and the intercept's, module docstring), ``fit_span`` (of the
    signal giving it) and ``rate_limited_fraction``
    (:func:`cosim.rate_limit.rate_limited_fractions` of the plant).

    theta_eq (rad): the equilibrium lean; intercept_eq (rad): the controller's equilibrium
    intercept, None for the linear law (its intercept is constant); plant, controller: the
    component names.
    """

    theta_eq: float
    intercept_eq: float | None
    plant: str = "plant"
    controller: str = "controller"
    columns: ClassVar[tuple[str, ...]] = ("growth_rate", "fit_span", "rate_limited_fraction")

    def rate(self, data: np.ndarray) -> tuple[float, float]:
        """(growth_rate, fit_span) of the recorded columns ``data``."""
        if not len(data):
            return math.nan, 0.0
        t = np.asarray(data["time"], dtype=float)
        errors = []
        theta = _column(data, f"{self.plant}.theta")
        if theta is not None:
            errors.append(theta - self.theta_eq)
        intercept = _column(data, f"{self.controller}.intercept")
        if intercept is not None and self.intercept_eq is not None:
            errors.append(intercept - self.intercept_eq)
        fits = [envelope_growth_rate(t, e) for e in errors]
        fits = [f for f in fits if math.isfinite(f[0])]
        return max(fits) if fits else (math.nan, 0.0)

    def __call__(self, scenario, result, metrics: dict[str, Any]) -> dict[str, Any]:
        from cosim.rate_limit import rate_limited_fractions

        rate, span = self.rate(result.data)
        fraction = rate_limited_fractions(scenario, result).get(self.plant, math.nan)
        return {"growth_rate": rate, "fit_span": span, "rate_limited_fraction": fraction}

    def failed(self, metrics: dict[str, Any]) -> dict[str, Any]:
        return {"growth_rate": math.nan, "fit_span": 0.0, "rate_limited_fraction": math.nan}
