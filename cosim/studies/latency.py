"""The latency study: co-simulated stability of the bicycle loop over (communication step,
loop delay) against the sampled-data prediction of :mod:`fmu_plant.analysis.sampled_loop`.

``latency_sweep(scenario_path, steps, delays)`` runs the grid (communication step h, delay of
the plant -> controller ``theta_measured`` connection), classifies each run with
:func:`cosim.studies.metrics.classify` and compares it with the theory: the loop is
linearised about the equilibrium nearest upright, with every parameter taken from the
components' start values (:func:`loop_parameters`, a :class:`Loop`), the delay rounded to
whole steps plus the implicit delay of the coupling scheme (:func:`implicit_delay_steps`);
predicted stable iff the spectral radius rho < 1.  The theory has no steer rate limit and no travel limit.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cosim.engine.graph import loop_latencies
from cosim.engine.model import Component, Scenario
from cosim.project import load_scenario
from cosim.studies.distributed import DaskEngine
from cosim.studies.jobs import Job
from cosim.studies.metrics import classify
from cosim.studies.runner import Executor

if TYPE_CHECKING:
    from fmu_controller.laws import ControlLaw
    from fmu_plant.analysis.sampled_loop import LoopEquilibrium
    from fmu_plant.analysis.servo import SteerServo
    from fmu_plant.model.whipple import Bicycle

#: component types the latency sweep looks for (model names of the project's FMUs)
PLANT_MODEL = "BicyclePlant"
CONTROLLER_MODEL = "SteeringController"


def _find(scenario: Scenario, model: str, ctype: str) -> Component:
    for comp in scenario.components.values():
        if comp.type == ctype or comp.model_name == model:
            return comp
    raise ValueError(f"{scenario.path}: no {ctype} component ({model}) in the scenario")


def start_values(component: Component) -> dict[str, Any]:
    """The component's parameter/input start values: modelDescription defaults, then the
    scenario's ``start`` table."""
    values = {name: v.start for name, v in component.variables.items() if v.start is not None}
    values.update(component.start)
    return values


@dataclass(frozen=True)
class Loop:
    """The plant-controller loop as :mod:`fmu_plant.analysis.sampled_loop` sees it: the
    bicycle, the controller's law (its omega0 the loop's rear-wheel speed, rad/s), the plant's
    steer servo and the plant's lean-sensor drift (rad)."""

    bike: Bicycle
    law: ControlLaw
    servo: SteerServo
    drift: float


def loop_parameters(scenario: Scenario) -> Loop:
    """The plant-controller loop of the scenario, from the start values of its plant and
    controller.

    The law's omega0 is the controller's when it feeds ``plant.wheel_speed_command``, else the
    plant's ``wheel_speed_command`` start value; drift is the plant's ``gyro_drift``.
    ValueError if the plant is not in mode 'servo' or a value is out of range (naming it).
    """
    from fmu_controller.laws import ControlLaw
    from fmu_plant.analysis.servo import SteerServo
    from fmu_plant.model.params import FIELD_INFO, BicycleParameters
    from fmu_plant.model.whipple import Bicycle

    plant = _find(scenario, PLANT_MODEL, "plant")
    ctrl = _find(scenario, CONTROLLER_MODEL, "controller")
    p, c = start_values(plant), start_values(ctrl)
    if p.get("mode", "servo") != "servo":
        raise ValueError(f"{scenario.path}: the latency theory needs the plant in mode 'servo' "
                         f"(mode = {p.get('mode')!r})")
    bike = Bicycle(BicycleParameters.from_dict({info.key: p[info.key] for info in FIELD_INFO}))
    omega0 = p.get("wheel_speed_command", 15.0)
    for conn in scenario.connections:
        if conn.dst == plant.name and conn.dst_var == "wheel_speed_command" and \
                conn.src == ctrl.name:
            omega0 = c["omega0"]
    law = ControlLaw(**{f.name: c[f.name] for f in fields(ControlLaw) if f.name in c}
                     | {"omega0": omega0})
    return Loop(bike, law, SteerServo.from_settings(p), float(p.get("gyro_drift", 0.0)))


def equilibrium(loop: Loop) -> LoopEquilibrium:
    """(theta, delta, intercept) of the loop's equilibrium nearest upright (the one
    :mod:`fmu_plant.analysis.sampled_loop` linearises about, its ``loop_equilibrium``), rad;
    the intercept is c0 for the linear law and the equilibrium value of c0~
    (delta = c1 (theta + drift) + c0~ = delta_star) for 'modified'."""
    from fmu_plant.analysis import sampled_loop

    return sampled_loop.loop_equilibrium(loop.bike, loop.law, loop.drift)


def equilibrium_lean(loop: Loop) -> float:
    """Lean (rad) of :func:`equilibrium`."""
    return equilibrium(loop).theta


def equilibrium_start(scenario: Scenario, loop: Loop, perturbation: float
                      ) -> dict[str, float]:
    """Overrides that start the loop at its equilibrium with the lean perturbed by
    ``perturbation`` (rad): the plant's theta0 and delta0 and, for law 'modified', the
    controller's c0 (the initial intercept)."""
    plant = _find(scenario, PLANT_MODEL, "plant")
    ctrl = _find(scenario, CONTROLLER_MODEL, "controller")
    theta, delta, c0 = equilibrium(loop)
    out = {f"components.{plant.name}.start.theta0": theta + float(perturbation),
           f"components.{plant.name}.start.delta0": delta}
    if loop.law.law == "modified":
        out[f"components.{ctrl.name}.start.c0"] = c0
    return out


def measured_lean_connection(scenario_path: str | os.PathLike,
                             scenario: Scenario) -> tuple[int, str]:
    """(index, override key) of the plant -> controller ``theta_measured`` connection; the key
    is ``connections.<i>.delay`` (or ``.delay_steps`` if the file gives the delay in steps)."""
    plant = _find(scenario, PLANT_MODEL, "plant")
    ctrl = _find(scenario, CONTROLLER_MODEL, "controller")
    for i, conn in enumerate(scenario.connections):
        if conn.src == plant.name and conn.src_var == "theta_measured" and \
                conn.dst == ctrl.name and conn.dst_var == "theta_measured":
            with open(scenario_path, "rb") as fh:
                raw = tomllib.load(fh).get("connections", [])
            steps = i < len(raw) and isinstance(raw[i], dict) and "delay_steps" in raw[i]
            return i, f"connections.{i}.{'delay_steps' if steps else 'delay'}"
    raise ValueError(f"{scenario.path}: no connection {plant.name}.theta_measured -> "
                     f"{ctrl.name}.theta_measured")


def implicit_delay_steps(scenario: Scenario) -> int:
    """Samples of loop delay the coupling scheme and the other connections add to the
    plant -> controller -> plant loop (0 under feedthrough without delays; 1 under Jacobi)."""
    plant = _find(scenario, PLANT_MODEL, "plant")
    ctrl = _find(scenario, CONTROLLER_MODEL, "controller")
    h = scenario.experiment.step
    worst = 0.0
    for label, latency in loop_latencies(scenario).items():
        names = label.split(" -> ")
        if plant.name in names and ctrl.name in names:
            worst = max(worst, latency)
    return round(worst / h)


def near_boundary(predicted: np.ndarray) -> np.ndarray:
    """Cells of a 2-D boolean grid with a 4-neighbour of the other value."""
    p = np.asarray(predicted, dtype=bool)
    out = np.zeros_like(p)
    out[1:, :] |= p[1:, :] != p[:-1, :]
    out[:-1, :] |= p[:-1, :] != p[1:, :]
    out[:, 1:] |= p[:, 1:] != p[:, :-1]
    out[:, :-1] |= p[:, :-1] != p[:, 1:]
    return out


def _delay_steps_per_step(path: str, fixed: Mapping[str, Any], key: str,
                          steps: Sequence[float]) -> dict[float, int]:
    """{h: :func:`implicit_delay_steps` with the measured-lean connection undelayed}."""
    zero = 0 if key.endswith("delay_steps") else 0.0
    return {h: implicit_delay_steps(load_scenario(path, {**fixed, "experiment.step": h,
                                                         key: zero}))
            for h in steps}


def _compared(results: Sequence[Mapping[str, Any]], steps: Sequence[float],
              delays: Sequence[float], rho: np.ndarray) -> list[dict[str, Any]]:
    """The rows of :func:`latency_sweep` from the runs' rows (``step``, ``delay``, the
    metrics; product order of ``steps`` x ``delays``) and the predicted spectral radii
    ``rho[i_h, j_delay]``."""
    predicted_stable = rho < 1.0
    near = near_boundary(predicted_stable)
    rows = []
    runs = iter(results)
    for i in range(len(steps)):
        for j in range(len(delays)):
            row = dict(next(runs))
            row["observed"] = classify(row)
            row["rho"] = float(rho[i, j])
            row["predicted"] = "stable" if predicted_stable[i, j] else "unstable"
            row["near_boundary"] = bool(near[i, j])
            row["agree"] = row["observed"] == row["predicted"]
            rows.append(row)
    return rows


def latency_sweep(scenario_path: str | os.PathLike, steps: Sequence[float],
                  delays: Sequence[float], workers: int | None = None,
                  fixed: Mapping[str, Any] | None = None, progress: bool | None = None,
                  perturbation: float | None = None, executor: Executor | None = None,
                  client=None, batch_size: int | None = None, simulate: Callable | None = None):
    """Co-simulate every (communication step h, delay tau of the plant -> controller
    theta_measured connection) and compare with the sampled-data prediction.

    perturbation (rad): start every run at the equilibrium the theory linearises about, lean
    perturbed by this much (:func:`equilibrium_start`); None keeps the scenario's start values.
    workers, progress, client, batch_size, simulate: as for
    :func:`~cosim.studies.runner.run_grid` (ignored with an ``executor``).

    Returns (rows, info): one row per (h, tau) in product order with ``step``, ``delay``, the
    metrics (envelope about the equilibrium lean), ``final_abs_dev`` / ``initial_abs_dev``
    (|theta - equilibrium lean| at the end / start), ``observed`` (:func:`classify`),
    ``rho`` (spectral radius, :func:`prediction_grid` with the scheme's implicit delay),
    ``predicted`` (stable iff rho < 1), ``near_boundary`` (a grid neighbour is predicted the
    other way) and ``agree``; info holds the :class:`Loop` (``params``), the equilibrium
    lean, the connection key and the implicit delay steps per h.
    """
    fixed = dict(fixed or {})
    path = str(scenario_path)
    base = load_scenario(path, fixed)
    loop = loop_parameters(base)
    theta_eq = equilibrium_lean(loop)
    if perturbation is not None:
        fixed.update(equilibrium_start(base, loop, perturbation))
    _, key = measured_lean_connection(path, base)
    ctrl = _find(base, CONTROLLER_MODEL, "controller")
    extra = _delay_steps_per_step(path, fixed, key, steps)

    def delay_value(h, tau):
        if key.endswith("delay_steps"):
            return round(tau / (h * ctrl.step_multiple))
        return float(tau)

    cells = [(float(h), float(tau)) for h in steps for tau in delays]
    jobs = [Job(i, {**fixed, "experiment.step": h, key: delay_value(h, tau)}, theta_eq,
                {"step": h, "delay": tau}) for i, (h, tau) in enumerate(cells)]
    executor = executor or DaskEngine(client, workers, batch_size, simulate, None, progress,
                                      f"latency {Path(path).name}")
    results = executor.run(path, jobs)
    rho = np.empty((len(steps), len(delays)))
    for i, h in enumerate(steps):
        rho[i] = prediction_grid(loop, [h], delays, extra[h])[0]
    info = {"params": loop, "theta_eq": theta_eq, "key": key, "extra_delay_steps": extra,
            "rho": rho, "overrides": fixed}
    return _compared(results, steps, delays, rho), info


def prediction_grid(loop: Loop, steps: Sequence[float], delays: Sequence[float],
                    extra_delay_steps: int = 0) -> np.ndarray:
    """Spectral radii rho[i_h, j_delay] of the sampled loop
    (:func:`fmu_plant.analysis.sampled_loop.stability_map`)."""
    from fmu_plant.analysis import sampled_loop
    return sampled_loop.stability_map(loop.bike, loop.law, loop.servo, list(steps), list(delays),
                                      drift=loop.drift, extra_delay_steps=extra_delay_steps)


def _loop_model(loop: Loop, law: ControlLaw):
    """(A, B, C) of :func:`fmu_plant.analysis.sampled_loop.loop_model` with ``law``."""
    from fmu_plant.analysis import sampled_loop
    return sampled_loop.loop_model(loop.bike, law, loop.servo, loop.drift)


def fine_prediction(loop: Loop, steps: Sequence[float], delays: Sequence[float],
                    extra_delay_steps: Sequence[int]) -> np.ndarray:
    """prediction_grid on a fine grid: the model is linearised once and each distinct
    (h, whole delay steps) evaluated once; extra_delay_steps per step."""
    from fmu_plant.analysis import sampled_loop
    A, B, C = _loop_model(loop, loop.law)
    rho = np.empty((len(steps), len(delays)))
    for i, (h, extra) in enumerate(zip(steps, extra_delay_steps)):
        cache: dict[int, float] = {}
        for j, tau in enumerate(delays):
            d = round(tau / h) + int(extra)
            if d not in cache:
                cache[d] = sampled_loop.closed_loop_spectral_radius(A, B, C, loop.law, h, d)
            rho[i, j] = cache[d]
    return rho


def critical_delays(loop: Loop, omegas: Sequence[float], h: float,
                    extra_delay_steps: int = 0, max_delay: float = 2.0) -> np.ndarray:
    """Largest stable delay (s) of the theta_measured connection at each omega0 (rad/s) and
    step h (:func:`fmu_plant.analysis.sampled_loop.critical_delay_steps` less the scheme's implicit
    delay; NaN where the loop is unstable at zero delay, has no equilibrium or omega0 is not
    > 0, inf if stable up to max_delay)."""
    from fmu_plant.analysis import sampled_loop
    out = np.empty(len(omegas))
    for i, w in enumerate(omegas):
        try:
            law = replace(loop.law, omega0=float(w))
            A, B, C = _loop_model(loop, law)
        except ValueError:
            out[i] = math.nan
            continue
        steps = max(1, math.ceil(max_delay / h))
        # stable with total delay extra + d for d = 0..d*: shift the critical total delay
        d = sampled_loop.critical_delay_steps(A, B, C, law, h, steps + extra_delay_steps)
        d -= extra_delay_steps
        if d < 0:
            out[i] = math.nan
        elif d >= steps:
            out[i] = math.inf
        else:
            out[i] = d * h
    return out
