"""Parameter sweeps of a co-simulation scenario: run metrics, parallel grids, CSV and heat maps.

``metrics(result)`` reduces one run (a :class:`cosim.results.Result`, or any object whose
``data`` is a structured array with a ``time`` field and ``"component.variable"`` fields) to
the numbers of :data:`METRICS`, from the lean column ``plant.theta`` (else the first column
named ``*.theta``):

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

``run_grid(scenario_path, grid)`` runs every combination of the override values in ``grid``
({dotted scenario key: [values]}, see :func:`cosim.scenario.load_scenario`) in worker processes
and returns one row per combination (the override values, then the metrics), in the order of
``itertools.product`` over the keys.  A combination that cannot be loaded, raises, fails or
falls is a row with status "failed" and its reason; the sweep carries on.

``latency_sweep(scenario_path, steps, delays)`` runs the grid (communication step h, delay of
the plant -> controller ``theta_measured`` connection), classifies each run with
:func:`classify` and compares it with :mod:`fmu_plant.sampled_loop`: the loop is linearised about the
equilibrium nearest upright, with every parameter taken from the components' start values
(:func:`loop_parameters`), the delay rounded to whole steps plus the implicit delay of the
coupling scheme (:func:`implicit_delay_steps`); predicted stable iff the spectral radius
rho < 1.  The theory has no steer rate limit and no travel limit.
"""

from __future__ import annotations

import concurrent.futures
import itertools
import math
import multiprocessing
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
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


# -- metrics of one run -----------------------------------------------------------------------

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
    out: dict[str, Any] = {
        "status": status, "reason": reason,
        "fail_time": math.nan if fail_time is None else float(fail_time),
        "fallen": fallen, "final_abs_theta": math.nan, "max_abs_theta": math.nan,
        "settling_time": math.nan, "envelope_rate": math.nan, "n_peaks": 0,
        "initial_abs_dev": math.nan, "final_abs_dev": math.nan,
    }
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
    return {"status": "failed", "reason": " ".join(str(reason).split()), "fail_time": math.nan,
            "fallen": False, "final_abs_theta": math.nan, "max_abs_theta": math.nan,
            "settling_time": math.nan, "envelope_rate": math.nan, "n_peaks": 0,
            "initial_abs_dev": math.nan, "final_abs_dev": math.nan}


# -- grids ------------------------------------------------------------------------------------

def combinations(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, {key: value}, in itertools.product order."""
    keys = list(grid)
    for key in keys:
        if len(grid[key]) == 0:
            raise ValueError(f"grid key {key!r} has no values")
    return [dict(zip(keys, values)) for values in itertools.product(*(grid[k] for k in keys))]


def run_one(scenario_path: str, overrides: dict[str, Any], reference: float = 0.0,
            simulate: Callable | None = None) -> dict[str, Any]:
    """Load ``scenario_path`` with ``overrides``, simulate it and return its metrics.

    Never raises (except KeyboardInterrupt): an exception becomes a failed row naming it.
    ``simulate`` (default :func:`cosim.master.simulate`) takes the Scenario and returns a
    Result; ``reference`` is passed to :func:`metrics`.
    """
    try:
        from cosim.scenario import load_scenario
        if simulate is None:
            from cosim.master import simulate
        scenario = load_scenario(scenario_path, overrides)
        result = simulate(scenario)
        return metrics(result, reference)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - every failure becomes a row
        return failed_row(f"{type(exc).__name__}: {exc}")


def _progress(total: int, desc: str, enabled: bool | None):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="run", disable=enabled is False, leave=False)


def _quiet_worker() -> None:
    """Worker initializer: the master's log messages stay out of the progress bar (the failure
    reason is in the row)."""
    import logging
    logging.getLogger("bikefmu.cosim").addHandler(logging.NullHandler())
    logging.getLogger("bikefmu.cosim").propagate = False


def _execute(path: str, jobs: list[tuple[dict[str, Any], float]], workers: int | None,
             simulate: Callable | None, progress: bool | None, desc: str
             ) -> list[dict[str, Any]]:
    """run_one for each (overrides, reference) of jobs, in worker processes; results in the
    order of jobs."""
    workers = max(1, int(workers or os.cpu_count() or 1))
    results: list[dict[str, Any]] = [{}] * len(jobs)
    with _progress(len(jobs), desc, progress) as bar:
        if workers == 1 or len(jobs) <= 1:
            for i, (overrides, ref) in enumerate(jobs):
                results[i] = run_one(path, overrides, ref, simulate)
                bar.update(1)
            return results
        ctx = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx,
                                                    initializer=_quiet_worker) as pool:
            futures = {pool.submit(run_one, path, overrides, ref, simulate): i
                       for i, (overrides, ref) in enumerate(jobs)}
            for fut in concurrent.futures.as_completed(futures):
                i = futures[fut]
                try:
                    results[i] = fut.result()
                except Exception as exc:  # noqa: BLE001 - a dead worker
                    results[i] = failed_row(f"worker failed: {type(exc).__name__}: {exc}")
                bar.update(1)
    return results


def run_grid(scenario_path: str | os.PathLike, grid: Mapping[str, Sequence[Any]],
             workers: int | None = None, *, fixed: Mapping[str, Any] | None = None,
             reference: float | Callable[[dict], float] = 0.0,
             simulate: Callable | None = None, progress: bool | None = None,
             ) -> list[dict[str, Any]]:
    """Run every combination of ``grid`` and return the rows (module docstring).

    workers: number of worker processes (default ``os.cpu_count()``; 1 runs in this process).
    fixed: overrides applied to every run (the grid's values win).  reference: the lean the
    envelope is measured about, a number or a function of the combination.  simulate: a
    picklable replacement of :func:`cosim.master.simulate` (tests).  progress: False hides
    the tqdm bar.
    """
    path = str(Path(scenario_path))
    combos = combinations(grid)
    jobs = []
    for combo in combos:
        ref = reference(combo) if callable(reference) else float(reference)
        jobs.append(({**(fixed or {}), **combo}, ref))
    results = _execute(path, jobs, workers, simulate, progress, f"sweep {Path(path).name}")
    return [{**combo, **res} for combo, res in zip(combos, results)]


# -- output -----------------------------------------------------------------------------------

def _cell(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, np.floating):
        return repr(float(value))
    text = " ".join(str(value).split())
    if any(ch in text for ch in ',"'):
        text = '"' + text.replace('"', '""') + '"'
    return text


def columns_of(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """Every key of the rows, in order of first appearance."""
    cols: dict[str, None] = {}
    for row in rows:
        cols.update(dict.fromkeys(row))
    return list(cols)


def write_rows_csv(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike) -> Path:
    """Write the rows as CSV (a header, then one line per row; floats as repr, booleans as
    true/false, missing cells empty); return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = columns_of(rows)
    lines = [",".join(_cell(c) for c in cols)]
    for row in rows:
        lines.append(",".join(_cell(row[c]) if c in row else "" for c in cols))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _sorted_values(values) -> list:
    uniq = list(dict.fromkeys(values))
    try:
        return sorted(uniq)
    except TypeError:
        return uniq


def grid_matrix(rows: Sequence[Mapping[str, Any]], key_x: str, key_y: str, metric: str):
    """(xs, ys, Z) with Z[i_y, i_x] the metric at (xs[i_x], ys[i_y]) (NaN where missing).

    Raises ValueError if a key is missing or two rows fall on the same cell (a grid of more
    than two keys)."""
    for key in (key_x, key_y, metric):
        if rows and key not in rows[0]:
            raise ValueError(f"no column {key!r} in the rows (columns: "
                             f"{', '.join(columns_of(rows))})")
    xs = _sorted_values(r[key_x] for r in rows)
    ys = _sorted_values(r[key_y] for r in rows)
    Z = np.full((len(ys), len(xs)), np.nan)
    seen = set()
    for r in rows:
        i, j = ys.index(r[key_y]), xs.index(r[key_x])
        if (i, j) in seen:
            raise ValueError(f"two rows at {key_x} = {r[key_x]!r}, {key_y} = {r[key_y]!r}: a "
                             "heat map needs a 2-D grid")
        seen.add((i, j))
        v = r[metric]
        Z[i, j] = float(v) if isinstance(v, (int, float, np.number)) and v is not None else np.nan
    return xs, ys, Z


def heatmap(rows: Sequence[Mapping[str, Any]], key_x: str, key_y: str, metric: str,
            path: str | os.PathLike, title: str | None = None) -> Path:
    """PNG heat map of ``metric`` over the 2-D grid (key_x, key_y); failed runs hatched,
    every cell annotated with its value."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    xs, ys, Z = grid_matrix(rows, key_x, key_y, metric)
    failed = np.zeros_like(Z, dtype=bool)
    for r in rows:
        if r.get("status", "ok") != "ok":
            failed[ys.index(r[key_y]), xs.index(r[key_x])] = True
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(max(5.0, 0.9 * len(xs) + 3.0), max(4.0, 0.6 * len(ys) + 2.5)),
                 layout="constrained")
    ax = fig.subplots()
    masked = np.ma.masked_invalid(Z)
    im = ax.imshow(masked, origin="lower", aspect="auto", cmap="viridis",
                   extent=(-0.5, len(xs) - 0.5, -0.5, len(ys) - 0.5))
    fig.colorbar(im, ax=ax, label=metric)
    for i in range(len(ys)):
        for j in range(len(xs)):
            text = "nan" if not np.isfinite(Z[i, j]) else f"{Z[i, j]:.3g}"
            if failed[i, j]:
                text += "\nfailed"
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False,
                                                          hatch="//", edgecolor="red", lw=0))
            ax.text(j, i, text, ha="center", va="center", fontsize=7, color="white"
                    if np.isfinite(Z[i, j]) else "black")
    ax.set_xticks(range(len(xs)), [str(x) for x in xs])
    ax.set_yticks(range(len(ys)), [str(y) for y in ys])
    ax.set_xlabel(key_x)
    ax.set_ylabel(key_y)
    ax.set_title(title or metric, fontsize=10)
    fig.savefig(path, dpi=100)
    return path


# -- latency sweeps: co-simulation against the sampled-data theory --------------------------------

#: component types the latency sweep looks for (model names of the project's FMUs)
PLANT_MODEL = "BicyclePlant"
CONTROLLER_MODEL = "SteeringController"


def _find(scenario, model: str, ctype: str):
    for comp in scenario.components.values():
        if comp.type == ctype or comp.model_name == model:
            return comp
    raise ValueError(f"{scenario.path}: no {ctype} component ({model}) in the scenario")


def start_values(component) -> dict[str, Any]:
    """The component's parameter/input start values: modelDescription defaults, then the
    scenario's ``start`` table."""
    from fmpy import read_model_description
    md = read_model_description(str(component.fmu))
    values: dict[str, Any] = {}
    for v in md.modelVariables:
        if v.start is None:
            continue
        if v.type == "Real":
            values[v.name] = float(v.start)
        elif v.type in ("Integer", "Enumeration"):
            values[v.name] = int(v.start)
        elif v.type == "Boolean":
            values[v.name] = str(v.start).lower() in ("true", "1")
        else:
            values[v.name] = v.start
    values.update(component.start)
    return values


def loop_parameters(scenario) -> dict[str, Any]:
    """Parameters of the plant-controller loop for :mod:`fmu_plant.sampled_loop`, from the start values
    of the scenario's plant and controller: {"bike", "c1", "c0", "omega0", "wn", "zeta",
    "law", "eps", "delta1", "delta_star", "drift", "theta0", "rate_limit"}.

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
    fmu_plant.sampled_loop linearises about), rad; the intercept is c0 for the linear law and the
    equilibrium value of c0~ (delta = c1 (theta + drift) + c0~ = delta_star) for 'modified'."""
    from fmu_plant import sampled_loop as latency
    from fmu_plant.stability import equilibria_modified

    bike, c1, omega0 = params["bike"], params["c1"], params["omega0"]
    if params["law"] == "modified":
        eqs = equilibria_modified(bike, c1, omega0, 1.0, 1.0, params["delta_star"])
        if not eqs:
            raise ValueError(f"no relative equilibrium with delta = {params['delta_star']} at "
                             f"omega0 = {omega0}")
        theta, delta = float(eqs[0]["theta"]), float(eqs[0]["delta"])
        return theta, delta, delta - c1 * (theta + params["drift"])
    theta, delta = latency.upright_or_nearest_equilibrium(
        bike, c1, params["c0"] + c1 * params["drift"], omega0)
    return float(theta), float(delta), float(params["c0"])


def equilibrium_lean(params: Mapping[str, Any]) -> float:
    """Lean (rad) of :func:`equilibrium`."""
    return equilibrium(params)[0]


def equilibrium_start(scenario, params: Mapping[str, Any], perturbation: float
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
    """Keyword arguments of fmu_plant.sampled_loop.stability_map / critical_delay from loop_parameters
    (without bike, c1, omega0)."""
    kw = {k: params[k] for k in ("c0", "wn", "zeta", "law", "delta_star", "drift")}
    if params["law"] == "modified":
        kw.update(eps=params["eps"], delta1=params["delta1"])
    return kw


def measured_lean_connection(scenario_path: str | os.PathLike, scenario) -> tuple[int, str]:
    """(index, override key) of the plant -> controller ``theta_measured`` connection; the key
    is ``connections.<i>.delay`` (or ``.delay_steps`` if the file gives the delay in steps)."""
    import tomllib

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


def implicit_delay_steps(scenario) -> int:
    """Samples of loop delay the coupling scheme and the other connections add to the
    plant -> controller -> plant loop (0 under feedthrough without delays; 1 under Jacobi)."""
    from cosim.master import loop_latencies

    plant = _find(scenario, PLANT_MODEL, "plant")
    ctrl = _find(scenario, CONTROLLER_MODEL, "controller")
    h = scenario.experiment.step
    worst = 0.0
    for label, latency in loop_latencies(scenario).items():
        names = label.split(" -> ")
        if plant.name in names and ctrl.name in names:
            worst = max(worst, latency)
    return round(worst / h)


def classify(row: Mapping[str, Any]) -> str:
    """"stable" or "unstable" for one co-simulation row of :func:`metrics`.

    Unstable if the run failed or fell; else, with an envelope rate (>= MIN_PEAKS peaks),
    unstable iff the rate is > 0; else (no oscillation to fit) unstable iff the final
    deviation from the reference lean exceeds the initial one.
    """
    if row.get("status", "ok") != "ok" or row.get("fallen"):
        return "unstable"
    rate = row.get("envelope_rate", math.nan)
    if isinstance(rate, (int, float)) and math.isfinite(rate):
        return "unstable" if rate > 0.0 else "stable"
    final, initial = row.get("final_abs_dev", math.nan), row.get("initial_abs_dev", math.nan)
    return "unstable" if not final <= initial else "stable"


def near_boundary(predicted: np.ndarray) -> np.ndarray:
    """Cells of a 2-D boolean grid with a 4-neighbour of the other value."""
    p = np.asarray(predicted, dtype=bool)
    out = np.zeros_like(p)
    out[1:, :] |= p[1:, :] != p[:-1, :]
    out[:-1, :] |= p[:-1, :] != p[1:, :]
    out[:, 1:] |= p[:, 1:] != p[:, :-1]
    out[:, :-1] |= p[:, :-1] != p[:, 1:]
    return out


def latency_sweep(scenario_path: str | os.PathLike, steps: Sequence[float],
                  delays: Sequence[float], workers: int | None = None,
                  fixed: Mapping[str, Any] | None = None, progress: bool | None = None,
                  perturbation: float | None = None):
    """Co-simulate every (communication step h, delay tau of the plant -> controller
    theta_measured connection) and compare with the sampled-data prediction.

    perturbation (rad): start every run at the equilibrium the theory linearises about, lean
    perturbed by this much (:func:`equilibrium_start`); None keeps the scenario's start values.

    Returns (rows, info): one row per (h, tau) in product order with ``step``, ``delay``, the
    metrics (envelope about the equilibrium lean), ``final_abs_dev`` / ``initial_abs_dev``
    (|theta - equilibrium lean| at the end / start), ``observed`` (:func:`classify`),
    ``rho`` (spectral radius, fmu_plant.sampled_loop.stability_map with the scheme's implicit delay),
    ``predicted`` (stable iff rho < 1), ``near_boundary`` (a grid neighbour is predicted the
    other way) and ``agree``; info holds the loop parameters, the equilibrium lean, the
    connection key and the implicit delay steps per h.
    """
    from cosim.scenario import load_scenario

    fixed = dict(fixed or {})
    path = str(scenario_path)
    base = load_scenario(path, fixed)
    params = loop_parameters(base)
    theta_eq = equilibrium_lean(params)
    if perturbation is not None:
        fixed.update(equilibrium_start(base, params, perturbation))
    _, key = measured_lean_connection(path, base)
    ctrl = _find(base, CONTROLLER_MODEL, "controller")
    extra = {}
    for h in steps:
        zero = 0 if key.endswith("delay_steps") else 0.0
        sc = load_scenario(path, {**fixed, "experiment.step": h, key: zero})
        extra[h] = implicit_delay_steps(sc)

    def delay_value(h, tau):
        if key.endswith("delay_steps"):
            return round(tau / (h * ctrl.step_multiple))
        return float(tau)

    combos = [{"experiment.step": h, key: delay_value(h, tau)} for h in steps for tau in delays]
    jobs = [({**fixed, **c}, theta_eq) for c in combos]
    results = _execute(path, jobs, workers, None, progress, f"latency {Path(path).name}")
    rho = np.empty((len(steps), len(delays)))
    for i, h in enumerate(steps):
        rho[i] = prediction_grid(params, [h], delays, extra[h])[0]
    predicted_stable = rho < 1.0
    near = near_boundary(predicted_stable)
    rows = []
    k = 0
    for i, h in enumerate(steps):
        for j, tau in enumerate(delays):
            res = results[k]
            k += 1
            row = {"step": float(h), "delay": float(tau), **res}
            row["observed"] = classify(row)
            row["rho"] = float(rho[i, j])
            row["predicted"] = "stable" if predicted_stable[i, j] else "unstable"
            row["near_boundary"] = bool(near[i, j])
            row["agree"] = row["observed"] == row["predicted"]
            rows.append(row)
    info = {"params": params, "theta_eq": theta_eq, "key": key, "extra_delay_steps": extra,
            "rho": rho, "overrides": fixed}
    return rows, info


def prediction_grid(params: Mapping[str, Any], steps: Sequence[float],
                    delays: Sequence[float], extra_delay_steps: int = 0) -> np.ndarray:
    """Spectral radii rho[i_h, j_delay] of the sampled loop (fmu_plant.sampled_loop.stability_map)."""
    from fmu_plant import sampled_loop as latency
    return latency.stability_map(params["bike"], params["c1"], params["c0"], params["omega0"],
                                 params["wn"], params["zeta"], list(steps), list(delays),
                                 law=params["law"],
                                 eps=params["eps"] if params["law"] == "modified" else 0.0,
                                 delta1=params["delta1"], delta_star=params["delta_star"],
                                 drift=params["drift"], extra_delay_steps=extra_delay_steps)


def fine_prediction(params: Mapping[str, Any], steps: Sequence[float], delays: Sequence[float],
                    extra_delay_steps: Sequence[int]) -> np.ndarray:
    """prediction_grid on a fine grid: the model is linearised once and each distinct
    (h, whole delay steps) evaluated once; extra_delay_steps per step."""
    from fmu_plant import sampled_loop as latency
    kw = theory_kwargs(params)
    A, B, C = latency.loop_model(params["bike"], params["c1"], params["omega0"], kw["c0"],
                                 kw["wn"], kw["zeta"], kw["law"], kw["delta_star"], kw["drift"])
    rho = np.empty((len(steps), len(delays)))
    for i, (h, extra) in enumerate(zip(steps, extra_delay_steps)):
        cache: dict[int, float] = {}
        for j, tau in enumerate(delays):
            d = round(tau / h) + int(extra)
            if d not in cache:
                cache[d] = latency.closed_loop_spectral_radius(
                    A, B, C, params["c1"], h, d, kw["law"], kw.get("eps", 0.0),
                    kw.get("delta1", 0.1))
            rho[i, j] = cache[d]
    return rho


def critical_delays(params: Mapping[str, Any], omegas: Sequence[float], h: float,
                    extra_delay_steps: int = 0, max_delay: float = 2.0) -> np.ndarray:
    """Largest stable delay (s) of the theta_measured connection at each omega0 (rad/s) and
    step h (fmu_plant.sampled_loop.critical_delay less the scheme's implicit delay; NaN where the loop
    is unstable at zero delay or has no equilibrium, inf if stable up to max_delay)."""
    from fmu_plant import sampled_loop as latency
    out = np.empty(len(omegas))
    kw = theory_kwargs(params)
    for i, w in enumerate(omegas):
        try:
            A, B, C = latency.loop_model(params["bike"], params["c1"], float(w), kw["c0"],
                                         kw["wn"], kw["zeta"], kw["law"], kw["delta_star"],
                                         kw["drift"])
        except ValueError:
            out[i] = math.nan
            continue
        steps = max(1, math.ceil(max_delay / h))
        # stable with total delay extra + d for d = 0..d*: shift the critical total delay
        d = latency.critical_delay_steps(A, B, C, params["c1"], h, kw["law"],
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


def latency_plot(rows: Sequence[Mapping[str, Any]], info: Mapping[str, Any],
                 path: str | os.PathLike, title: str = "", n_fine: int = 41) -> Path:
    """PNG: the co-simulation's classification of each (delay, step) cell as markers (stable:
    green circle, unstable: red cross; a black ring where it disagrees with the prediction)
    over the predicted stable region (shaded) and its boundary rho = 1 (black contour,
    computed on a finer grid)."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    params = info["params"]
    extra = info["extra_delay_steps"]
    steps = sorted({r["step"] for r in rows})
    delays = sorted({r["delay"] for r in rows})
    d_hi = max(delays) if max(delays) > 0 else max(steps)
    fine_d = np.linspace(0.0, d_hi * 1.05, 4 * n_fine)
    fine_h = np.linspace(min(steps), max(steps), n_fine) if len(steps) > 1 else np.array(steps)
    rho = fine_prediction(params, fine_h, fine_d,
                          [extra[min(extra, key=lambda s: abs(s - h))] for h in fine_h])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax = fig.subplots()
    if len(fine_h) > 1:
        ms = 1e3 * fine_h
        ax.contourf(fine_d, ms, (rho < 1.0).astype(float), levels=[0.5, 1.5],
                    colors=["#d8f0d8"])
        ax.contour(fine_d, ms, rho, levels=[1.0], colors="k", linewidths=1.2)
    else:
        crossing = np.nonzero(np.diff((rho[0] < 1.0).astype(int)))[0]
        for c in crossing:
            ax.axvline(0.5 * (fine_d[c] + fine_d[c + 1]), color="k", lw=1.2)
    for r in rows:
        x, y = r["delay"], 1e3 * r["step"]
        if r["observed"] == "stable":
            ax.plot(x, y, "o", color="tab:green", ms=8)
        else:
            ax.plot(x, y, "x", color="tab:red", ms=9, mew=2)
        if not r["agree"]:
            ax.plot(x, y, "o", mfc="none", mec="k", ms=15, mew=1.2)
    handles = [Line2D([], [], marker="o", ls="", color="tab:green", label="co-sim stable"),
               Line2D([], [], marker="x", ls="", color="tab:red", mew=2,
                      label="co-sim unstable"),
               Line2D([], [], marker="o", ls="", mfc="none", mec="k", ms=12,
                      label="disagrees with theory"),
               Line2D([], [], color="k", label="predicted boundary rho = 1")]
    ax.legend(handles=handles, loc="best", fontsize=8)
    ax.margins(0.05)
    ax.set_xlabel("delay of theta_measured connection [s]")
    ax.set_ylabel("communication step h [ms]")
    p = params
    sub = (f"law {p['law']}, c1 = {p['c1']:g}, omega0 = {p['omega0']:g} rad/s, "
           f"wn = {p['wn']:g}, zeta = {p['zeta']:g}, drift = {p['drift']:g} rad")
    ax.set_title(f"{title}\n{sub}" if title else sub, fontsize=9)
    ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=100)
    return path


def critical_delay_plot(omegas: Sequence[float], curves: Mapping[float, np.ndarray],
                        path: str | os.PathLike, title: str = "") -> Path:
    """PNG: predicted critical delay (s) against omega0 (rad/s), one curve per step h."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    for h, tau in curves.items():
        ax.plot(omegas, np.where(np.isfinite(tau), tau, np.nan), "o-", ms=4,
                label=f"h = {1e3 * h:g} ms")
    ax.set_xlabel("rear-wheel speed omega0 [rad/s]")
    ax.set_ylabel("critical delay [s]")
    ax.set_title(title or "sampled-data prediction: largest stable delay", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=100)
    return path
