"""Monte-Carlo studies: TOML study files, their runs on the sweep engine and their summaries.

A co-simulation study file::

    description = "one line"
    scenario = "modified_straight"   # a shipped scenario, or a path relative to this file
    samples = 200                    # runs per grid point
    seed = 1                         # the study seed (cosim.studies.sampling)
    invalid = "redraw"               # "keep" | "redraw": samples whose plant parameters are
                                     # not a valid bicycle are redrawn, or kept (failed rows)
    seed_keys = ["components.plant.start.seed"]  # default: the seed of every BicyclePlant

    [set]                            # overrides of every run
    "experiment.stop" = 60.0
    [grid]                           # optional: every combination of these values
    "components.controller.start.omega0" = [6.0, 6.5, 7.0]
    [random]                         # random variables on dotted scenario keys
    "components.plant.start.w" = "relative_uniform(0.01)"
    "components.plant.start.gyro_drift" = "uniform(-0.03, 0.03)"
    [outcomes]                       # cosim.studies.outcomes.Outcomes thresholds
    tail = 20.0
    [plots]
    x = "components.controller.start.omega0"   # default: the last grid key
    histogram = "final_intercept_error"        # a numeric column of the runs
    histogram_at = 7.0                         # only the runs at this value of x (default: all)

Sample j (0 <= j < samples) is drawn at run index j from the study seed and is the same at
every grid point (common random numbers: differences between grid points are not sampling
noise); relative_uniform is about the nominal value: the scenario's value of the key, else the
FMU's start value.  The noise seed of sample j goes to every ``seed_keys`` key.  Rows are in
grid order, then sample order: ``sample``, the grid values, the sampled values,
``noise_seed``, the metrics (:func:`cosim.studies.metrics.metrics`) and the outcomes
(:mod:`cosim.studies.outcomes`).  The runs record only the columns the outcomes need
(``outputs.variables``) unless ``[set]`` gives them.

A critical-speed study (``kind = "critical-speed"``: no co-simulation) has ``params`` (a
parameter set, default "paper"), ``c1`` (the gain of the histogram), ``c1_scan`` (gains of
the comparison against |c1|), ``samples``, ``seed``, ``invalid`` (default "keep") and
``[random]`` on parameter file keys; :func:`cosim.studies.critical_speed.critical_speed_study`.

The summary has one row per grid point: the number of runs and, for each outcome class, its
probability estimate k / n with the Wilson 95 % score interval; a run that never ran (status
"not run": its scheduler was lost) is not counted.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.project import SCENARIO_DIR, load_scenario, resolve_scenario, start_values
from cosim.studies.distributed import run_jobs
from cosim.studies.jobs import Job
from cosim.studies.outcomes import CLASSES, NEEDED, Outcomes
from cosim.studies.runner import combinations
from cosim.studies.sampling import RandomVariable, draw, parse_variable
from fmukit.errors import BikefmuError

KINDS = ("cosimulation", "critical-speed")
#: the shipped studies: scenarios/studies/ (package data cosim/scenarios/studies of a wheel)
STUDY_DIR = SCENARIO_DIR / "studies"
#: normal quantile of the two-sided 95 % interval
Z95 = 1.959963984540054

_KEYS = {"cosimulation": ("description", "kind", "scenario", "samples", "seed", "invalid",
                          "seed_keys", "set", "grid", "random", "outcomes", "plots"),
         "critical-speed": ("description", "kind", "params", "samples", "seed", "invalid",
                            "c1", "c1_scan", "random")}


#: the most samples of a study
MAX_SAMPLES = 10**6
#: the most co-simulation runs of a study (samples x grid points)
MAX_RUNS = 10**6


class StudyError(BikefmuError, ValueError):
    """An invalid study file (the message names the file and the key)."""


@dataclass(frozen=True)
class Study:
    """A loaded study file (module docstring); the co-simulation fields are empty for a
    critical-speed study and vice versa."""

    path: Path
    name: str
    kind: str
    description: str
    samples: int
    seed: int
    invalid: str
    random: dict[str, RandomVariable]
    scenario: Path | None = None
    fixed: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list] = field(default_factory=dict)
    seed_keys: tuple[str, ...] | None = None
    outcomes: Outcomes = field(default_factory=Outcomes)
    plot_x: str | None = None
    histogram: str = "final_intercept_error"
    histogram_at: Any = None
    params: str = "paper"
    c1: float = -4.0
    c1_scan: tuple[float, ...] = ()


def resolve_study(name: str) -> Path:
    """A study file path, or the shipped study ``scenarios/studies/NAME.toml``."""
    return resolve_scenario(name, STUDY_DIR)


def shipped_studies() -> dict[str, str]:
    """{name: description} of the shipped studies."""
    out = {}
    for path in sorted(STUDY_DIR.glob("*.toml")):
        with path.open("rb") as fh:
            out[path.stem] = str(tomllib.load(fh).get("description", ""))
    return out


def _integer(path: Path, raw: dict, key: str, default: int | None, minimum: int,
             maximum: int | None = None) -> int:
    value = raw.get(key, default)
    allowed = (f"an integer >= {minimum}" if maximum is None
               else f"an integer from {minimum} to {maximum}")
    if value is None:
        raise StudyError(f"{path}: {key}: missing; allowed: {allowed}")
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum or \
            (maximum is not None and value > maximum):
        raise StudyError(f"{path}: {key}: {value!r} is not allowed; allowed: {allowed}")
    return value


def _read_study(path: Path) -> dict:
    """The table of the study file ``path``; StudyError if it cannot be read or is empty."""
    try:
        with path.open("rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise StudyError(f"{path}: study file does not exist") from None
    except IsADirectoryError:
        raise StudyError(f"{path}: is a directory; allowed: a study file (TOML)") from None
    except OSError as exc:
        raise StudyError(f"{path}: cannot read the study file: {exc.strerror or exc}") \
            from None
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise StudyError(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    if not raw:
        raise StudyError(f"{path}: empty study file; a co-simulation study needs scenario and "
                         "samples, a critical-speed study kind and samples")
    return raw


def _outcomes(path: Path, raw: dict) -> Outcomes:
    """The [outcomes] table: each threshold a finite number > 0."""
    table = _table(path, raw, "outcomes")
    allowed = [f.name for f in dataclasses.fields(Outcomes)]
    for key, value in table.items():
        if key not in allowed:
            raise StudyError(f"{path}: outcomes.{key}: unknown key; allowed: "
                             f"{', '.join(allowed)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value) or value <= 0:
            raise StudyError(f"{path}: outcomes.{key}: {value!r} is not allowed; allowed: a "
                             "finite number > 0")
    return Outcomes(**{k: float(v) for k, v in table.items()})


def _table(path: Path, raw: dict, key: str) -> dict:
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise StudyError(f"{path}: {key}: expected a table, got {value!r}")
    return value


def _gains(path: Path, value, key: str) -> tuple[float, ...]:
    values = value if isinstance(value, list) else [value]
    if not values or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not v < 0
                         for v in values):
        raise StudyError(f"{path}: {key}: {value!r} is not allowed; allowed: gains c1 < 0")
    return tuple(float(v) for v in values)


def load_study(path: str | Path, samples: int | None = None, seed: int | None = None) -> Study:
    """Read and check a study file; ``samples`` and ``seed`` override the file's."""
    path = Path(path)
    raw = _read_study(path)
    kind = raw.get("kind", "cosimulation")
    if kind not in KINDS:
        raise StudyError(f"{path}: kind: {kind!r} is not allowed; allowed: "
                         f"{', '.join(repr(k) for k in KINDS)}")
    unknown = [k for k in raw if k not in _KEYS[kind]]
    if unknown:
        raise StudyError(f"{path}: {unknown[0]}: unknown key; allowed: "
                         f"{', '.join(_KEYS[kind])}")
    invalid = raw.get("invalid", "redraw" if kind == "cosimulation" else "keep")
    if invalid not in ("keep", "redraw"):
        raise StudyError(f"{path}: invalid: {invalid!r} is not allowed; allowed: 'keep', "
                         "'redraw'")
    random = {}
    for key, text in _table(path, raw, "random").items():
        try:
            random[key] = parse_variable(str(text))
        except ValueError as err:
            raise StudyError(f"{path}: random.{key}: {err}") from None
    n = _integer(path, {"samples": samples} if samples is not None else raw, "samples", None,
                 1, MAX_SAMPLES)
    common = {"path": path, "name": path.stem, "kind": kind,
              "description": str(raw.get("description", "")), "samples": n,
              "seed": seed if seed is not None else _integer(path, raw, "seed", 0, 0),
              "invalid": invalid, "random": random}
    if kind == "critical-speed":
        return Study(**common, params=str(raw.get("params", "paper")),
                     c1=_gains(path, raw.get("c1", -4.0), "c1")[0],
                     c1_scan=_gains(path, raw.get("c1_scan", [raw.get("c1", -4.0)]),
                                    "c1_scan"))
    return _cosimulation_study(path, raw, common)


def _cosimulation_study(path: Path, raw: dict, common: dict[str, Any]) -> Study:
    """The Study of a co-simulation study file's table ``raw`` (``common``: the fields every
    kind has)."""
    if "scenario" not in raw or not isinstance(raw["scenario"], str):
        raise StudyError(f"{path}: scenario: missing (a shipped scenario name or a path)")
    scenario = (path.parent / raw["scenario"] if Path(raw["scenario"]).suffix
                else resolve_scenario(raw["scenario"]))
    grid = _table(path, raw, "grid")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise StudyError(f"{path}: grid.{key}: expected a non-empty list of values")
    fixed = _table(path, raw, "set")
    tables = {"set": fixed, "grid": grid, "random": common["random"]}
    for (a, ta), (b, tb) in itertools.combinations(tables.items(), 2):
        overlap = set(ta) & set(tb)
        if overlap:
            raise StudyError(f"{path}: {b}.{min(overlap)}: also in [{a}]; allowed: a key in "
                             "one of [set], [grid] and [random]")
    points = math.prod(len(v) for v in grid.values())
    if points * common["samples"] > MAX_RUNS:
        raise StudyError(f"{path}: samples: {common['samples']} samples at {points} grid "
                         f"points are {points * common['samples']} runs; allowed: at most "
                         f"{MAX_RUNS} runs")
    outcomes = _outcomes(path, raw)
    plots = _table(path, raw, "plots")
    plot_x = plots.get("x", list(grid)[-1] if grid else None)
    if plot_x is not None and plot_x not in grid:
        raise StudyError(f"{path}: plots.x: {plot_x!r} is not a grid key")
    at = plots.get("histogram_at")
    if at is not None and (plot_x is None or at not in grid[plot_x]):
        raise StudyError(f"{path}: plots.histogram_at: {at!r} is not a value of plots.x")
    seed_keys = raw.get("seed_keys")
    return Study(**common, scenario=scenario, fixed=fixed, grid=grid,
                 seed_keys=tuple(seed_keys) if seed_keys is not None else None,
                 outcomes=outcomes, plot_x=plot_x,
                 histogram=str(plots.get("histogram", "final_intercept_error")),
                 histogram_at=at)


# -- co-simulation studies --------------------------------------------------------------------

def _lookup(table: Mapping, dotted: str):
    node: Any = table
    for part in dotted.split("."):
        if isinstance(node, list):
            node = node[int(part)]
        elif isinstance(node, Mapping) and part in node:
            node = node[part]
        else:
            return None
    return node


def nominal_values(study: Study, base) -> dict[str, Any]:
    """{random key: nominal value}: the scenario's (with ``[set]``), else the component's
    start value (``components.NAME.start.VAR``)."""
    with open(study.scenario, "rb") as fh:
        raw = tomllib.load(fh)
    out = {}
    for key in study.random:
        value = study.fixed.get(key, _lookup(raw, key))
        parts = key.split(".")
        if value is None and len(parts) == 4 and parts[0] == "components" and \
                parts[2] == "start" and parts[1] in base.components:
            value = start_values(base.components[parts[1]]).get(parts[3])
        out[key] = value
    return out


def _plant_validity(study: Study, base):
    """valid(samples) -> mask: the sampled physical parameters of each BicyclePlant (the
    others at their nominal values) form valid parameter sets; None if none is sampled."""
    from fmu_plant.analysis.uncertainty import (  # on use: its import slices the generated code
        KEYS,
        valid_mask,
    )


    groups = {}
    for comp in base.components.values():
        prefix = f"components.{comp.name}.start."
        keys = {k: k[len(prefix):] for k in study.random if k.startswith(prefix)
                and k[len(prefix):] in KEYS}
        if comp.model_name == "BicyclePlant" and keys:
            groups[comp.name] = (keys, start_values(comp))
    if not groups:
        return None

    def valid(samples: Mapping[str, np.ndarray]) -> np.ndarray:
        n = len(next(iter(samples.values())))
        ok = np.ones(n, dtype=bool)
        for keys, start in groups.values():
            values = {p: np.full(n, float(start[p])) for p in KEYS}
            for dotted, p in keys.items():
                values[p] = np.asarray(samples[dotted], dtype=float)
            ok &= valid_mask(values)
        return ok
    return valid


def _python(value):
    """A numpy scalar as the Python number a scenario value must be."""
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def study_jobs(study: Study):
    """(jobs, base scenario) of a co-simulation study: every grid point x every sample
    (module docstring); ScenarioError/StudyError if an override or value is invalid."""
    base = load_scenario(study.scenario, study.fixed)
    if study.outcomes.tail < base.experiment.step:
        raise StudyError(f"{study.path}: outcomes.tail: {study.outcomes.tail!r} s holds one "
                         f"sample of the runs' step {base.experiment.step!r} s; allowed: at "
                         "least one step")
    combos = combinations(study.grid) if study.grid else [{}]
    for key, values in study.grid.items():  # every grid value once
        for v in values:
            load_scenario(study.scenario, {**study.fixed, key: v})
    fixed = dict(study.fixed)
    if "outputs.variables" not in fixed:
        fixed["outputs.variables"] = [f"{c.name}.{v}" for c in base.components.values()
                                      for v in NEEDED.get(c.model_name, ())
                                      if v in c.variables]
    seed_keys = study.seed_keys
    if seed_keys is None:
        seed_keys = tuple(f"components.{c.name}.start.seed" for c in base.components.values()
                          if c.model_name == "BicyclePlant" and "seed" in c.variables)
    nominal = nominal_values(study, base)
    valid = _plant_validity(study, base) if study.invalid == "redraw" else None
    try:
        d = draw(study.seed, range(study.samples), study.random, nominal, valid)
    except ValueError as err:
        raise StudyError(f"{study.path}: random: {err}") from None
    sampled = [{k: _python(v[j]) for k, v in d.values.items()} for j in range(study.samples)]
    load_scenario(study.scenario, {**fixed, **sampled[0]})  # the random keys exist
    jobs = []
    for combo in combos:
        for j, values in enumerate(sampled):
            seeds = {k: int(d.seeds[j]) for k in seed_keys}
            columns = {"sample": j, **combo, **values}
            if seed_keys:
                columns["noise_seed"] = int(d.seeds[j])
            jobs.append(Job(len(jobs), {**fixed, **combo, **values, **seeds}, 0.0, columns))
    return jobs, base


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (low, high) of a binomial proportion k / n (NaN for n = 0)."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def summarise(rows: Sequence[Mapping[str, Any]], grid_keys: Sequence[str]
              ) -> list[dict[str, Any]]:
    """One row per grid point (first-appearance order): the grid values, ``runs`` and for
    each outcome class c ``p_c`` with ``p_c_low`` / ``p_c_high`` (Wilson 95 %), then the
    mean and standard deviation of final_intercept_error and the median settling time."""
    groups: dict[tuple, list] = {}
    for r in rows:
        if r.get("status") == "not run":
            continue
        groups.setdefault(tuple(r[k] for k in grid_keys), []).append(r)
    out = []
    for values, members in groups.items():
        n = len(members)
        row: dict[str, Any] = {**dict(zip(grid_keys, values)), "runs": n}
        for c in CLASSES:
            k = sum(m["outcome"] == c for m in members)
            row[f"p_{c}"] = k / n
            row[f"p_{c}_low"], row[f"p_{c}_high"] = wilson(k, n)
        err = np.array([m["final_intercept_error"] for m in members], dtype=float)
        settle = np.array([m["settling_time"] for m in members], dtype=float)
        finite = err[np.isfinite(err)]
        row["final_intercept_error_mean"] = float(finite.mean()) if len(finite) else math.nan
        row["final_intercept_error_std"] = float(finite.std(ddof=1)) if len(finite) > 1 \
            else math.nan
        row["settling_time_median"] = float(np.nanmedian(settle)) \
            if np.isfinite(settle).any() else math.nan
        out.append(row)
    return out


@dataclass(frozen=True)
class StudyRun:
    """The runs (job order), the summary rows and the engine's stats of a study."""

    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    stats: Any


def run_study(study: Study, *, client=None, workers: int | None = None,
              batch_size: int | None = None, csv: str | Path | None = None,
              progress: bool | None = None, simulate=None) -> StudyRun:
    """Run a co-simulation study on the sweep engine
    (:func:`cosim.studies.distributed.run_jobs`; ``csv``: the per-run file, written as the
    runs arrive; SweepInterrupted on Ctrl-C)."""
    if study.kind != "cosimulation":
        raise StudyError(f"{study.path}: kind {study.kind!r} has no co-simulation runs")
    jobs, _ = study_jobs(study)
    run = run_jobs(study.scenario, jobs, client=client, workers=workers,
                   batch_size=batch_size, simulate=simulate, evaluate=study.outcomes,
                   progress=progress, desc=f"montecarlo {study.name}", csv=csv)
    return StudyRun(run.rows, summarise(run.rows, list(study.grid)), run.stats)
