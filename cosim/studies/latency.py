"""The latency study: co-simulated stability of the bicycle loop over (communication step,
loop delay) against the sampled-data prediction of :mod:`fmu_plant.analysis.sampled_loop`.

``latency_sweep(scenario_path)`` runs a grid of cells (communication step h, delay tau of the
plant -> controller ``theta_measured`` connection) and compares each run with the theory: the
loop is linearised about the equilibrium nearest upright, with every parameter taken from the
components' start values (:func:`loop_parameters`, a :class:`Loop`), the delay rounded to
whole steps plus the implicit delay of the coupling scheme (:func:`implicit_delay_steps`);
predicted stable iff the spectral radius rho < 1, the predicted growth rate of the error's
envelope is ln(rho) / h (1/s).  The theory has no steer rate limit and no travel limit.

Defaults, so that the runs ask the question the theory answers:

* the grid (:func:`default_grid`): the steps DEFAULT_STEP_MULTIPLES = (1, 2, 4) times the
  scenario's step; the delays 0, H, 2 H, ... (H the largest step, a multiple of every step)
  up to the first one >= DEFAULT_DELAY_SPAN = 1.5 times the largest predicted critical delay
  of the steps (:func:`critical_delays`), so every step has cells on both sides of its
  predicted boundary;
* the start (:func:`equilibrium_start`): the equilibrium the theory linearises about, lean
  perturbed by :func:`default_perturbation` (half the servo's linear band over |c1|, at most
  0.01 rad: the first command step stays off the rate limit);
* the observed class: the sign of the error envelope's growth rate after the transient, with
  a margin (:mod:`cosim.studies.growth`; a fall is unstable);
* near the boundary (:func:`near_boundary`): the predicted rate within NEAR_MARGINS = 2
  margins of the classifier at the run's nominal fitted span, |ln(rho) / h| <=
  2 ln(2) / (FIT_FRACTION (stop - start)) (0.046 1/s for the shipped 60 s runs): the
  envelope changes by less than a factor 4 over the fitted span, and a fit error of one
  margin could flip the class.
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
from cosim.project import is_controller, is_plant, load_scenario, plant_bicycle, start_values
from cosim.studies.distributed import DaskEngine
from cosim.studies.growth import FIT_FRACTION, GrowthRate, classify, margin
from cosim.studies.jobs import Job
from cosim.studies.runner import Executor

if TYPE_CHECKING:
    from fmu_controller.laws import ControlLaw
    from fmu_plant.analysis.sampled_loop import LoopEquilibrium
    from fmu_plant.analysis.servo import SteerServo
    from fmu_plant.model.whipple import Bicycle


def _find(scenario: Scenario, is_kind: Callable[[Component], bool], kind: str) -> Component:
    """The first project ``kind`` (plant or controller) component of the scenario
    (:func:`cosim.project.is_plant`, :func:`~cosim.project.is_controller`); ValueError if
    there is none."""
    for comp in scenario.components.values():
        if is_kind(comp):
            return comp
    raise ValueError(f"{scenario.path}: no {kind} component (type {kind} or native_{kind}) in "
                     "the scenario")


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

    plant = _find(scenario, is_plant, "plant")
    ctrl = _find(scenario, is_controller, "controller")
    p, c = start_values(plant), start_values(ctrl)
    if p.get("mode", "servo") != "servo":
        raise ValueError(f"{scenario.path}: the latency theory needs the plant in mode 'servo' "
                         f"(mode = {p.get('mode')!r})")
    bike = plant_bicycle(p)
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
    plant = _find(scenario, is_plant, "plant")
    ctrl = _find(scenario, is_controller, "controller")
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
    plant = _find(scenario, is_plant, "plant")
    ctrl = _find(scenario, is_controller, "controller")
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
    plant = _find(scenario, is_plant, "plant")
    ctrl = _find(scenario, is_controller, "controller")
    h = scenario.experiment.step
    worst = 0.0
    for label, latency in loop_latencies(scenario).items():
        names = label.split(" -> ")
        if plant.name in names and ctrl.name in names:
            worst = max(worst, latency)
    return round(worst / h)


#: the default grid's communication steps, in multiples of the scenario's step
DEFAULT_STEP_MULTIPLES = (1, 2, 4)
#: the default grid's delays reach this multiple of the largest predicted critical delay
DEFAULT_DELAY_SPAN = 1.5
#: the default perturbation: this fraction of the servo's linear band over |c1|...
PERTURBATION_BAND_FRACTION = 0.5
#: ... and at most this (rad)
MAX_DEFAULT_PERTURBATION = 0.01
#: near the boundary: the predicted rate within this many classifier margins of 0
NEAR_MARGINS = 2.0


def default_perturbation(loop: Loop) -> float:
    """The default lean perturbation (rad) of a start at the equilibrium: the first command
    step |c1| P is PERTURBATION_BAND_FRACTION of the servo's band (the steer error up to which
    its rate limit is inactive, :meth:`~fmu_plant.analysis.servo.SteerServo.band`), so
    P = 0.5 band / |c1|, at most MAX_DEFAULT_PERTURBATION (0.00524 rad for the shipped
    servo and c1 = -4)."""
    band = loop.servo.band(loop.bike)
    c1 = abs(loop.law.c1)
    p = PERTURBATION_BAND_FRACTION * band / c1 if c1 > 0.0 else math.inf
    return min(MAX_DEFAULT_PERTURBATION, p)


def near_boundary(rate, span: float):
    """True where a predicted growth rate ``rate`` (1/s, ln(rho) / h; array or number) lies
    within NEAR_MARGINS classifier margins of 0 for a fitted span ``span`` (s):
    |rate| <= NEAR_MARGINS :func:`cosim.studies.growth.margin` (span)."""
    return np.abs(np.asarray(rate, dtype=float)) <= NEAR_MARGINS * margin(span)


def nominal_fit_span(scenario: Scenario) -> float:
    """The fitted span (s) of a run of the whole experiment: FIT_FRACTION (stop - start)."""
    return FIT_FRACTION * (scenario.experiment.stop - scenario.experiment.start)


def _delay_steps_per_step(path: str, fixed: Mapping[str, Any], key: str,
                          steps: Sequence[float]) -> dict[float, int]:
    """{h: :func:`implicit_delay_steps` with the measured-lean connection undelayed}."""
    zero = 0 if key.endswith("delay_steps") else 0.0
    return {h: implicit_delay_steps(load_scenario(path, {**fixed, "experiment.step": h,
                                                         key: zero}))
            for h in steps}


def default_steps(scenario: Scenario) -> list[float]:
    """DEFAULT_STEP_MULTIPLES times the scenario's communication step (s)."""
    h0 = scenario.experiment.step
    return [round(m * h0, 12) for m in DEFAULT_STEP_MULTIPLES]


def default_delays(scenario_path: str | os.PathLike, steps: Sequence[float],
                   fixed: Mapping[str, Any] | None = None) -> list[float]:
    """The default delays (s) for ``steps`` (module docstring): 0, H, ..., n H with H the
    largest step and n the least with n H >= DEFAULT_DELAY_SPAN tau*, tau* the largest
    predicted critical delay over the steps (n >= 1).

    ValueError if a step does not divide H, or if the loop is predicted unstable at zero delay
    or stable up to 2 s at some step (no boundary to span): give the delays.
    """
    fixed = dict(fixed or {})
    path = str(scenario_path)
    base = load_scenario(path, fixed)
    loop = loop_parameters(base)
    _, key = measured_lean_connection(path, base)
    H = max(steps)
    for h in steps:
        if abs(H / h - round(H / h)) > 1e-9:
            raise ValueError(f"the step {h!r} s does not divide the largest step {H!r} s: "
                             "no default delays are multiples of every step")
    extra = _delay_steps_per_step(path, fixed, key, steps)
    critical = []
    for h in steps:
        tau = float(critical_delays(loop, [loop.law.omega0], h, extra[h])[0])
        if not math.isfinite(tau):
            where = "unstable at zero delay" if math.isnan(tau) else "stable up to 2 s of delay"
            raise ValueError(f"the loop is predicted {where} at the step {h!r} s: no "
                             "stability boundary for a default grid to span")
        critical.append(tau)
    n = max(1, math.ceil(DEFAULT_DELAY_SPAN * max(critical) / H - 1e-9))
    return [round(k * H, 12) for k in range(n + 1)]


def default_grid(scenario_path: str | os.PathLike, fixed: Mapping[str, Any] | None = None
                 ) -> tuple[list[float], list[float]]:
    """(steps, delays) of the default grid (module docstring; :func:`default_steps`,
    :func:`default_delays`)."""
    steps = default_steps(load_scenario(str(scenario_path), dict(fixed or {})))
    return steps, default_delays(scenario_path, steps, fixed)


def _compared(results: Sequence[Mapping[str, Any]], steps: Sequence[float],
              delays: Sequence[float], rho: np.ndarray, span: float) -> list[dict[str, Any]]:
    """The rows of :func:`latency_sweep` from the runs' rows (``step``, ``delay``, the
    metrics and :class:`~cosim.studies.growth.GrowthRate`'s columns; product order of
    ``steps`` x ``delays``), the predicted spectral radii ``rho[i_h, j_delay]`` and the
    nominal fitted span (s)."""
    rows = []
    runs = iter(results)
    for i, h in enumerate(steps):
        for j in range(len(delays)):
            row = dict(next(runs))
            row["observed"] = classify(row)
            row["rho"] = float(rho[i, j])
            row["predicted_rate"] = math.log(rho[i, j]) / h
            row["predicted"] = "stable" if rho[i, j] < 1.0 else "unstable"
            row["near_boundary"] = bool(near_boundary(row["predicted_rate"], span))
            row["agree"] = row["observed"] == row["predicted"]
            rows.append(row)
    return rows


def latency_sweep(scenario_path: str | os.PathLike, steps: Sequence[float] | None = None,
                  delays: Sequence[float] | None = None, workers: int | None = None,
                  fixed: Mapping[str, Any] | None = None, progress: bool | None = None,
                  perturbation: float | None = None, executor: Executor | None = None,
                  client=None, batch_size: int | None = None, simulate: Callable | None = None,
                  from_scenario: bool = False):
    """Co-simulate every (communication step h, delay tau of the plant -> controller
    theta_measured connection) and compare with the sampled-data prediction.

    steps, delays (s): the grid; None: :func:`default_steps`, :func:`default_delays`.
    perturbation (rad): start every run at the equilibrium the theory linearises about, lean
    perturbed by this much (:func:`equilibrium_start`; None: :func:`default_perturbation`);
    from_scenario: start at the scenario's own start values instead (perturbation must be
    None).  workers, progress, client, batch_size, simulate: as for
    :func:`~cosim.studies.runner.run_grid` (ignored with an ``executor``).

    Returns (rows, info): one row per (h, tau) in product order with ``step``, ``delay``, the
    metrics (envelope about the equilibrium lean), ``growth_rate``, ``fit_span`` and
    ``rate_limited_fraction`` (:class:`~cosim.studies.growth.GrowthRate`), ``observed``
    (:func:`cosim.studies.growth.classify`), ``rho`` (spectral radius,
    :func:`prediction_grid` with the scheme's implicit delay), ``predicted_rate``
    (ln(rho) / h), ``predicted`` (stable iff rho < 1), ``near_boundary``
    (:func:`near_boundary` at the nominal fitted span) and ``agree``; info holds the
    :class:`Loop` (``params``), the equilibrium lean, the connection key, the implicit delay
    steps per h, rho, the overrides of every run, the perturbation (None: the scenario's
    start) and the nominal fitted span.
    """
    fixed = dict(fixed or {})
    path = str(scenario_path)
    base = load_scenario(path, fixed)
    loop = loop_parameters(base)
    eq = equilibrium(loop)
    if from_scenario:
        if perturbation is not None:
            raise ValueError("a perturbation about the equilibrium and the scenario's start "
                             "values exclude each other")
    else:
        perturbation = default_perturbation(loop) if perturbation is None else perturbation
        fixed.update(equilibrium_start(base, loop, perturbation))
    steps = default_steps(base) if steps is None else [float(h) for h in steps]
    delays = (default_delays(path, steps, fixed) if delays is None
              else [float(tau) for tau in delays])
    _, key = measured_lean_connection(path, base)
    plant = _find(base, is_plant, "plant")
    ctrl = _find(base, is_controller, "controller")
    extra = _delay_steps_per_step(path, fixed, key, steps)

    def delay_value(h, tau):
        if key.endswith("delay_steps"):
            return round(tau / (h * ctrl.step_multiple))
        return float(tau)

    cells = [(float(h), float(tau)) for h in steps for tau in delays]
    jobs = [Job(i, {**fixed, "experiment.step": h, key: delay_value(h, tau)}, eq.theta,
                {"step": h, "delay": tau}) for i, (h, tau) in enumerate(cells)]
    evaluate = GrowthRate(eq.theta, eq.intercept if loop.law.law == "modified" else None,
                          plant.name, ctrl.name)
    executor = executor or DaskEngine(client, workers, batch_size, simulate, evaluate,
                                      progress, f"latency {Path(path).name}")
    results = executor.run(path, jobs)
    rho = np.empty((len(steps), len(delays)))
    for i, h in enumerate(steps):
        rho[i] = prediction_grid(loop, [h], delays, extra[h])[0]
    span = nominal_fit_span(base)
    info = {"params": loop, "theta_eq": eq.theta, "key": key, "extra_delay_steps": extra,
            "rho": rho, "overrides": fixed, "perturbation": perturbation, "fit_span": span}
    return _compared(results, steps, delays, rho, span), info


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
