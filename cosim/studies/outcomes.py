"""Outcome classes of a closed-loop bicycle run, computed from its recorded columns.

Over the last ``tail`` seconds of the run (the whole run if shorter):

* ``tail_amplitude`` (rad): half the range max - min of the lean ``plant.theta``;
* ``tail_curvature`` (1/m): mean path curvature of the rear contact, the heading change
  psi(end) - psi(start) over the path length sum |(dx, dy)| (``plant.psi``, ``plant.x``,
  ``plant.y``; positive turning left, NaN without those columns or without motion);
* ``final_intercept_error`` (rad): how far the controller's intercept is from cancelling the
  lean-sensor drift at the end of the run: with the effective intercept of the law acting on
  the true lean, c0_eff = intercept + c1 drift (``controller.intercept``, the controller's
  c1, the plant's gyro_drift), the error is c0_eff - c0_target with c0_target = c0 for the
  linear law and delta_star - c1 theta*(delta_star) for the modified law (theta*: the steady
  lean of the equilibrium with steer delta_star, :func:`cosim.studies.latency.equilibrium`); NaN if
  the scenario has no project plant and controller.

The class (``outcome``): ``fell`` (the run failed because the bicycle fell, or it fell), else
``failed`` (any other failure), else ``weave`` (tail_amplitude > weave_amplitude), else
``circle`` (|tail_curvature| > straight_curvature), else ``straight``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from cosim.studies.latency import equilibrium, loop_parameters

#: the outcome classes, in report order
CLASSES = ("straight", "circle", "weave", "fell", "failed")

#: the recorded columns the outcomes use, by component model name
NEEDED = {"BicyclePlant": ("theta", "psi", "x", "y", "fallen"),
          "SteeringController": ("intercept",)}


def _col(data: np.ndarray, name: str) -> np.ndarray | None:
    return np.asarray(data[name], dtype=float) if name in (data.dtype.names or ()) else None


def tail_curvature(t, x, y, psi, tail: float) -> float:
    """Mean curvature (1/m) of the path (x, y) with heading psi over the last ``tail`` s."""
    t = np.asarray(t, dtype=float)
    keep = t >= t[-1] - tail
    x, y, psi = (np.asarray(v, dtype=float)[keep] for v in (x, y, psi))
    length = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
    return float(psi[-1] - psi[0]) / length if length > 0.0 else math.nan


def intercept_error(scenario, intercept: float) -> float:
    """final_intercept_error (module docstring) for the controller's final intercept."""
    try:
        loop = loop_parameters(scenario)
        if loop.law.law == "modified":
            return float(intercept - equilibrium(loop).intercept)
        return float(intercept + loop.law.c1 * loop.drift - loop.law.c0)
    except ValueError:
        return math.nan


@dataclass(frozen=True)
class Outcomes:
    """The classification thresholds: tail (s), straight_curvature (1/m), weave_amplitude
    (rad).  An :class:`~cosim.studies.jobs.Evaluation` of
    :func:`cosim.studies.distributed.run_jobs`."""

    tail: float = 20.0
    straight_curvature: float = 0.02
    weave_amplitude: float = 0.005
    columns: ClassVar[tuple[str, ...]] = ("outcome", "tail_amplitude", "tail_curvature",
                                          "final_intercept_error")

    def classify(self, metrics: dict[str, Any], amplitude: float, curvature: float) -> str:
        """The class (module docstring) of a run with these metrics and tail values."""
        if metrics.get("fallen"):
            return "fell"
        if metrics.get("status", "ok") != "ok":
            return "failed"
        if amplitude > self.weave_amplitude:
            return "weave"
        if abs(curvature) > self.straight_curvature:
            return "circle"
        return "straight"

    def __call__(self, scenario, result, metrics: dict[str, Any]) -> dict[str, Any]:
        data = result.data
        plant = next((c.name for c in scenario.components.values()
                      if c.model_name == "BicyclePlant"), "plant")
        ctrl = next((c.name for c in scenario.components.values()
                     if c.model_name == "SteeringController"), None)
        amplitude = curvature = error = math.nan
        if len(data):
            t = np.asarray(data["time"], dtype=float)
            theta = _col(data, f"{plant}.theta")
            if theta is not None:
                tail = theta[t >= t[-1] - self.tail]
                amplitude = 0.5 * float(np.max(tail) - np.min(tail))
            xyp = [_col(data, f"{plant}.{v}") for v in ("x", "y", "psi")]
            if all(v is not None for v in xyp):
                curvature = tail_curvature(t, *xyp, self.tail)
            intercept = _col(data, f"{ctrl}.intercept") if ctrl else None
            if intercept is not None:
                error = intercept_error(scenario, float(intercept[-1]))
        return {"outcome": self.classify(metrics, amplitude, curvature),
                "tail_amplitude": amplitude, "tail_curvature": curvature,
                "final_intercept_error": error}

    def failed(self, metrics: dict[str, Any]) -> dict[str, Any]:
        return {"outcome": self.classify(metrics, math.nan, math.nan),
                "tail_amplitude": math.nan, "tail_curvature": math.nan,
                "final_intercept_error": math.nan}
