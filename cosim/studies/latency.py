"""The latency study: co-simulated stability of the bicycle loop over (communication step,
loop delay) against the sampled-data prediction of :mod:`fmu_plant.sampled_loop`.

``latency_sweep(scenario_path, steps, delays)`` runs the grid (communication step h, delay of
the plant -> controller ``theta_measured`` connection), classifies each run with
:func:`cosim.studies.metrics.classify` and compares it with the theory: the loop is
linearised about the equilibrium nearest upright, with every parameter taken from the
components' start values (:func:`loop_parameters`), the delay rounded to whole steps plus the
implicit delay of the coupling scheme (:func:`implicit_delay_steps`); predicted stable iff the
spectral radius rho < 1.  The theory has no steer rate limit and no travel limit.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.engine.graph import loop_latencies
from cosim.engine.model import Component, Scenario
from cosim.project import load_scenario
from cosim.studies.distributed import DaskEngine
from cosim.studies.jobs import Job
from cosim.studies.metrics import classify
from cosim.studies.runner import Executor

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


def loop_parameters(scenario: Scenario) -> dict[str, Any]:
    """Parameters of the plant-controller loop for :mod:`fmu_plant.sampled_loop`, from the
    start values of the scenario's plant and controller: {"bike", "c1", "c0", "omega0", "wn",
    "zeta", "law", "eps", "delta1", "delta_star", "drift", "theta0", "rate_limit"}.

    omega0 is the controller's when it feeds ``plant.wheel_speed_command``, else the plant's
    ``wheel_speed_command`` start value; drift is the plant's ``gyro_drift``.
    """
    from fmu_plant.params import FIELD_INFO, BicycleParameters
    from fmu_plant.whipple import Bicycle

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
    return {"bike": bike, "c1": float(c["c1"]), "c0": float(c["c0"]), "omega0": float(omega0),
            "wn": float(p["actuator_frequency"]), "zeta": float(p["actuator_damping"]),
            "law": str(c["law"]), "eps": float(c.get("eps", 0.0)),
            "delta1": float(c.get("delta1", 0.1)), "delta_star": float(c.get("delta_star", 0.0)),
            "drift": float(p.get("gyro_drift", 0.0)), "theta0": float(p.get("theta0", 0.0)),
            "rate_limit": float(p.get("steer_rate_limit", math.inf))}


def equilibrium(params: Mapping[str, Any]) -> tuple[float, float, float]:
    """(theta, delta, intercept) of the loop's equilibrium nearest upright (the one
    :mod:`fmu_plant.sampled_loop` linearises about), rad; the intercept is c0 for the linear
    law and the equilibrium value of c0~ (delta = c1 (theta + drift) + c0~ = delta_star) for
    'modified'."""
    from fmu_plant import sampled_loop
    from fmu_plant.stability import equilibria_modified

    bike, c1, omega0 = params["bike"], params["c1"], params["omega0"]
    if params["law"] == "modified":
        eqs = equilibria_modified(bike, c1, omega0, 1.0, 1.0, params["delta_star"])
        if not eqs:
            raise ValueError(f"no relative equilibrium with delta = {params['delta_star']} at "
                             f"omega0 = {omega0}")
        theta, delta = float(eqs[0]["theta"]), float(eqs[0]["delta"])
        return theta, delta, delta - c1 * (theta + params["drift"])
    theta, delta = sampled_loop.upright_or_nearest_equilibrium(
        bike, c1, params["c0"] + c1 * params["drift"], omega0)
    return float(theta), float(delta), float(params["c0"])


def equilibrium_lean(params: Mapping[str, Any]) -> float:
    """Lean (rad) of :func:`equilibrium`."""
    return equilibrium(params)[0]


def equilibrium_start(scenario: Scenario, params: Mapping[str, Any], perturbation: float
                      ) -> dict[str, float]:
    """Overrides that start the loop at its equilibrium with the lean perturbed by
    ``perturbation`` (rad): the plant's theta0 and delta0 and, for law 'modified', the
    controller's c0 (the initial intercept)."""
    plant = _find(scenario, PLANT_MODEL, "plant")
    ctrl = _find(scenario, CONTROLLER_MODEL, "controller")
    theta, delta, c0 = equilibrium(params)
    out = {f"components.{plant.name}.start.theta0": theta + float(perturbation),
           f"components.{plant.name}.start.delta0": delta}
    if params["law"] == "modified":
        out[f"components.{ctrl.name}.start.c0"] = c0
    return out


def theory_kwargs(params: Mapping[str, Any]) -> dict[str, Any]:
    """Keyword arguments of :func:`fmu_plant.sampled_loop.stability_map` / ``critical_delay``
    from loop_parameters (without bike, c1, omega0)."""
    kw = {k: params[k] for k in ("c0", "wn", "zeta", "law", "delta_star", "drift")}
    if params["law"] == "modified":
        kw.update(eps=params["eps"], delta1=params["delta1"])
    return kw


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
    other way) and ``agree``; info holds the loop parameters, the equilibrium lean, the
    connection key and the implicit delay steps per h.
    """
    fixed = dict(fixed or {})
    path = str(scenario_path)
    base = load_scenario(path, fixed)
    params = loop_parameters(base)
    theta_eq = equilibrium_lean(params)
    if perturbation is not None:
        fixed.update(equilibrium_start(base, params, perturbation))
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
        rho[i] = prediction_grid(params, [h], delays, extra[h])[0]
    info = {"params": params, "theta_eq": theta_eq, "key": key, "extra_delay_steps": extra,
            "rho": rho, "overrides": fixed}
    return _compared(results, steps, delays, rho), info


def prediction_grid(params: Mapping[str, Any], steps: Sequence[float],
                    delays: Sequence[float], extra_delay_steps: int = 0) -> np.ndarray:
    """Spectral radii rho[i_h, j_delay] of the sampled loop
    (:func:`fmu_plant.sampled_loop.stability_map`)."""
    from fmu_plant import sampled_loop
    return sampled_loop.stability_map(
        params["bike"], params["c1"], params["c0"], params["omega0"], params["wn"],
        params["zeta"], list(steps), list(delays), law=params["law"],
        eps=params["eps"] if params["law"] == "modified" else 0.0, delta1=params["delta1"],
        delta_star=params["delta_star"], drift=params["drift"],
        extra_delay_steps=extra_delay_steps)


def _loop_model(params: Mapping[str, Any], omega0: float):
    """(A, B, C) of :func:`fmu_plant.sampled_loop.loop_model` at rear-wheel speed omega0."""
    from fmu_plant import sampled_loop
    kw = theory_kwargs(params)
    return sampled_loop.loop_model(params["bike"], params["c1"], omega0, kw["c0"], kw["wn"],
                                   kw["zeta"], kw["law"], kw["delta_star"], kw["drift"])


def fine_prediction(params: Mapping[str, Any], steps: Sequence[float], delays: Sequence[float],
                    extra_delay_steps: Sequence[int]) -> np.ndarray:
    """prediction_grid on a fine grid: the model is linearised once and each distinct
    (h, whole delay steps) evaluated once; extra_delay_steps per step."""
    from fmu_plant import sampled_loop
    kw = theory_kwargs(params)
    A, B, C = _loop_model(params, params["omega0"])
    rho = np.empty((len(steps), len(delays)))
    for i, (h, extra) in enumerate(zip(steps, extra_delay_steps)):
        cache: dict[int, float] = {}
        for j, tau in enumerate(delays):
            d = round(tau / h) + int(extra)
            if d not in cache:
                cache[d] = sampled_loop.closed_loop_spectral_radius(
                    A, B, C, params["c1"], h, d, kw["law"], kw.get("eps", 0.0),
                    kw.get("delta1", 0.1))
            rho[i, j] = cache[d]
    return rho


def critical_delays(params: Mapping[str, Any], omegas: Sequence[float], h: float,
                    extra_delay_steps: int = 0, max_delay: float = 2.0) -> np.ndarray:
    """Largest stable delay (s) of the theta_measured connection at each omega0 (rad/s) and
    step h (:func:`fmu_plant.sampled_loop.critical_delay_steps` less the scheme's implicit
    delay; NaN where the loop is unstable at zero delay or has no equilibrium, inf if stable
    up to max_delay)."""
    from fmu_plant import sampled_loop
    out = np.empty(len(omegas))
    kw = theory_kwargs(params)
    for i, w in enumerate(omegas):
        try:
            A, B, C = _loop_model(params, float(w))
        except ValueError:
            out[i] = math.nan
            continue
        steps = max(1, math.ceil(max_delay / h))
        # stable with total delay extra + d for d = 0..d*: shift the critical total delay
        d = sampled_loop.critical_delay_steps(A, B, C, params["c1"], h, kw["law"],
                                              kw.get("eps", 0.0), kw.get("delta1", 0.1),
                                              steps + extra_delay_steps)
        d -= extra_delay_steps
        if d < 0:
            out[i] = math.nan
        elif d >= steps:
            out[i] = math.inf
        else:
            out[i] = d * h
    return out
