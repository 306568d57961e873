"""Metrics of one co-simulation run of the bicycle, reduced from its lean.

``metrics(result)`` reduces one run (a :class:`cosim.engine.results.Result`, or any object
whose ``data`` is a structured array with a ``time`` field and ``"component.variable"``
fields) to the numbers of :data:`METRICS`, from the lean column ``plant.theta`` (else the
first column named ``*.theta``):

* ``final_abs_theta``: |theta| at the last sample (rad);
* ``max_abs_theta``: max |theta| over the run (rad);
* ``settling_time``: the first sample time t_s such that |theta(t) - theta_final| <= band for
  every sample t >= t_s, with band = max(SETTLE_FRACTION * max |theta - theta_final|,
  SETTLE_ABS) = max(2 % of the largest deviation, 1e-3 rad) (s, from the run's start time;
  NaN for a failed run);
* ``fallen``: the ``plant.fallen`` column (any component's ``*.fallen``) was ever true, or the
  failure reason says the component fell;
* ``envelope_rate`` (1/s): the slope of a least-squares line through (t_i, log p_i), p_i the
  successive local maxima of |theta - reference| (each refined by a parabola through the
  sample and its two neighbours), peaks below PEAK_FLOOR_REL * max |theta - reference| left
  out; negative for a decaying, positive for a growing oscillation; NaN with fewer than
  MIN_PEAKS = 3 peaks (e.g. a monotonic approach).  ``reference`` (rad, default 0) is the
  lean the oscillation is about, e.g. the equilibrium lean under a sensor drift;
* ``n_peaks``: the number of peaks used;
* ``initial_abs_dev``, ``final_abs_dev``: |theta - reference| at the first and last sample;
* ``status`` ("ok" / "failed"), ``reason`` and ``fail_time`` (s, NaN if none) of the run.

The latency study classifies its runs from the growth rate of :mod:`cosim.studies.growth`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: settling band: the larger of this fraction of the largest deviation from the final value...
SETTLE_FRACTION = 0.02
#: ... and this absolute band (rad)
SETTLE_ABS = 1e-3
#: fewer peaks than this give envelope_rate = NaN
MIN_PEAKS = 3
#: peaks below this fraction of the largest |theta - reference| are numerical noise
PEAK_FLOOR_REL = 1e-9
#: the metric columns of a row, in order
METRICS = ("status", "reason", "fail_time", "fallen", "final_abs_theta", "max_abs_theta",
           "settling_time", "envelope_rate", "n_peaks", "initial_abs_dev", "final_abs_dev")

#: numeric metrics usable in a heat map
NUMERIC_METRICS = ("final_abs_theta", "max_abs_theta", "settling_time", "envelope_rate",
                   "n_peaks", "fallen", "fail_time", "initial_abs_dev", "final_abs_dev")


def _data(result) -> np.ndarray:
    return result.data if hasattr(result, "data") else np.asarray(result)


def _column(data: np.ndarray, var: str, preferred: str) -> str | None:
    names = data.dtype.names or ()
    if preferred in names:
        return preferred
    for name in names:
        if name.endswith("." + var):
            return name
    return None


def envelope_peaks(t, x, reference: float = 0.0):
    """(peak times, peak values) of |x - reference|: interior local maxima (a[i-1] < a[i] >=
    a[i+1]), each refined by the parabola through it and its two neighbours; peaks below
    PEAK_FLOOR_REL times the largest value are left out."""
    t = np.asarray(t, dtype=float)
    a = np.abs(np.asarray(x, dtype=float) - reference)
    if len(a) < 3 or not np.all(np.isfinite(a)):
        ok = np.isfinite(a)
        t, a = t[ok], a[ok]
        if len(a) < 3:
            return np.empty(0), np.empty(0)
    idx = np.nonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]))[0] + 1
    floor = PEAK_FLOOR_REL * float(a.max()) if len(a) else 0.0
    times, values = [], []
    for i in idx:
        y0, y1, y2 = a[i - 1], a[i], a[i + 1]
        if y1 <= floor:
            continue
        denom = y0 - 2.0 * y1 + y2
        dt0, dt1 = t[i] - t[i - 1], t[i + 1] - t[i]
        if denom < 0.0 and abs(dt0 - dt1) <= 1e-9 * max(dt0, dt1):
            s = 0.5 * (y0 - y2) / denom  # offset in samples, in [-0.5, 0.5]
            times.append(t[i] + s * dt1)
            values.append(y1 - 0.25 * (y0 - y2) * s)
        else:
            times.append(t[i])
            values.append(y1)
    return np.asarray(times), np.asarray(values)


def envelope_rate(t, x, reference: float = 0.0) -> tuple[float, int]:
    """(rate in 1/s, number of peaks): slope of log(peak) against peak time (module docstring);
    NaN with fewer than MIN_PEAKS peaks."""
    pt, pv = envelope_peaks(t, x, reference)
    if len(pt) < MIN_PEAKS:
        return math.nan, len(pt)
    slope = np.polyfit(pt, np.log(pv), 1)[0]
    return float(slope), len(pt)


def settling_time(t, x) -> float:
    """First time after which |x - x_final| stays within the band (module docstring)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if len(x) == 0 or not np.all(np.isfinite(x)):
        return math.nan
    dev = np.abs(x - x[-1])
    band = max(SETTLE_FRACTION * float(dev.max()), SETTLE_ABS)
    outside = np.nonzero(dev > band)[0]
    if len(outside) == 0:
        return float(t[0] - t[0])
    return float(t[outside[-1] + 1] - t[0])


def _row(status: str, reason: str, fail_time: float, fallen: bool) -> dict[str, Any]:
    """A row of METRICS with no lean metric yet (NaN, no peaks)."""
    return {"status": status, "reason": reason, "fail_time": fail_time, "fallen": fallen,
            "final_abs_theta": math.nan, "max_abs_theta": math.nan, "settling_time": math.nan,
            "envelope_rate": math.nan, "n_peaks": 0, "initial_abs_dev": math.nan,
            "final_abs_dev": math.nan}


def metrics(result, reference: float = 0.0) -> dict[str, Any]:
    """The metrics of one run (module docstring) as {name: value}, keys in METRICS order."""
    data = _data(result)
    status = getattr(result, "status", "ok")
    reason = getattr(result, "reason", "") or ""
    fail_time = getattr(result, "fail_time", None)
    theta_col = _column(data, "theta", "plant.theta")
    fallen_col = _column(data, "fallen", "plant.fallen")
    fallen = bool(fallen_col is not None and len(data) and np.any(data[fallen_col] > 0.5))
    fallen = fallen or (status != "ok" and " fell" in f" {reason}")
    out = _row(status, reason, math.nan if fail_time is None else float(fail_time), fallen)
    if theta_col is None or len(data) == 0:
        if theta_col is None and not out["reason"]:
            out["reason"] = "no lean column (plant.theta) recorded"
        return out
    t = np.asarray(data["time"], dtype=float)
    theta = np.asarray(data[theta_col], dtype=float)
    finite = np.isfinite(theta)
    if finite.any():
        out["final_abs_theta"] = float(abs(theta[finite][-1]))
        out["max_abs_theta"] = float(np.max(np.abs(theta[finite])))
        out["initial_abs_dev"] = float(abs(theta[finite][0] - reference))
        out["final_abs_dev"] = float(abs(theta[finite][-1] - reference))
    if status == "ok":
        out["settling_time"] = settling_time(t, theta)
    out["envelope_rate"], out["n_peaks"] = envelope_rate(t, theta, reference)
    return out


def failed_row(reason: str) -> dict[str, Any]:
    """The metrics of a run that produced no result (an exception)."""
    return _row("failed", " ".join(str(reason).split()), math.nan, False)
