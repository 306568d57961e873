"""Runs of a scenario over grids of overrides, in parallel, and their rows as CSV.

A job (:class:`Job`) is one run: a scenario file, overrides ({dotted scenario key: value},
see :func:`cosim.engine.loading.load_scenario`) and the reference lean of its metrics.
:func:`run_one` runs a job and returns its row (:func:`cosim.studies.metrics.metrics`); it
never raises: a job that cannot be loaded, raises, fails or falls is a row with status
"failed" and its reason.  An executor (:class:`Executor`) runs a list of jobs and returns
their rows in the jobs' order; :class:`ProcessPool` (the default) runs them in spawned worker
processes.

``run_grid(scenario_path, grid)`` runs every combination of the override values in ``grid``
({dotted scenario key: [values]}) and returns one row per combination (the override values,
then the metrics), in the order of ``itertools.product`` over the keys.
"""

from __future__ import annotations

import concurrent.futures
import functools
import itertools
import logging
import multiprocessing
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from cosim.studies.metrics import failed_row, metrics


@dataclass(frozen=True)
class Job:
    """One run: ``scenario`` (a path) with ``overrides``; ``reference`` (rad) for metrics."""

    scenario: str
    overrides: dict[str, Any]
    reference: float = 0.0


def run_one(scenario_path: str, overrides: dict[str, Any], reference: float = 0.0,
            simulate: Callable | None = None) -> dict[str, Any]:
    """Load ``scenario_path`` with ``overrides``, simulate it and return its metrics.

    Never raises (except KeyboardInterrupt): an exception becomes a failed row naming it.
    ``simulate`` (default :func:`cosim.engine.master.simulate`) takes the Scenario and returns
    a Result; ``reference`` is passed to :func:`~cosim.studies.metrics.metrics`.
    """
    try:
        from cosim.project import load_scenario
        if simulate is None:
            from cosim.engine.master import simulate
        scenario = load_scenario(scenario_path, overrides)
        result = simulate(scenario)
        return metrics(result, reference)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - every failure becomes a row
        return failed_row(f"{type(exc).__name__}: {exc}")


def _run_job(job: Job, simulate: Callable | None = None) -> dict[str, Any]:
    return run_one(job.scenario, job.overrides, job.reference, simulate)


class Executor(Protocol):
    """Runs jobs: ``run(jobs)`` is ``[run_one(job...) for job in jobs]``, in any order or
    place, returned in the order of ``jobs``."""

    def run(self, jobs: Sequence[Job]) -> list[dict[str, Any]]: ...


def _quiet_worker() -> None:
    """Worker initializer: the master's log messages stay out of the progress bar (the failure
    reason is in the row)."""
    logger = logging.getLogger("cosim")
    logger.addHandler(logging.NullHandler())
    logger.propagate = False


class ProcessPool:
    """The default executor: ``workers`` spawned processes (default ``os.cpu_count()``; with 1
    worker or 1 job, this process), a tqdm bar named ``desc`` unless ``progress`` is False.

    ``simulate`` replaces :func:`cosim.engine.master.simulate` (picklable; tests).  A worker
    that dies makes its job a failed row.
    """

    def __init__(self, workers: int | None = None, progress: bool | None = None,
                 desc: str = "sweep", simulate: Callable | None = None):
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.progress, self.desc = progress, desc
        self._run = functools.partial(_run_job, simulate=simulate)

    def run(self, jobs: Sequence[Job]) -> list[dict[str, Any]]:
        from tqdm import tqdm

        results: list[dict[str, Any]] = [{}] * len(jobs)
        with tqdm(total=len(jobs), desc=self.desc, unit="run", disable=self.progress is False,
                  leave=False) as bar:
            if self.workers == 1 or len(jobs) <= 1:
                for i, job in enumerate(jobs):
                    results[i] = self._run(job)
                    bar.update(1)
                return results
            ctx = multiprocessing.get_context("spawn")
            with concurrent.futures.ProcessPoolExecutor(
                    min(self.workers, len(jobs)), mp_context=ctx,
                    initializer=_quiet_worker) as pool:
                futures = {pool.submit(self._run, job): i for i, job in enumerate(jobs)}
                for fut in concurrent.futures.as_completed(futures):
                    i = futures[fut]
                    try:
                        results[i] = fut.result()
                    except Exception as exc:  # noqa: BLE001 - a dead worker
                        results[i] = failed_row(f"worker failed: {type(exc).__name__}: {exc}")
                    bar.update(1)
        return results


def combinations(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, {key: value}, in itertools.product order."""
    keys = list(grid)
    for key in keys:
        if len(grid[key]) == 0:
            raise ValueError(f"grid key {key!r} has no values")
    return [dict(zip(keys, values)) for values in itertools.product(*(grid[k] for k in keys))]


def run_grid(scenario_path: str | os.PathLike, grid: Mapping[str, Sequence[Any]],
             workers: int | None = None, *, fixed: Mapping[str, Any] | None = None,
             reference: float | Callable[[dict], float] = 0.0,
             simulate: Callable | None = None, progress: bool | None = None,
             executor: Executor | None = None) -> list[dict[str, Any]]:
    """Run every combination of ``grid`` and return the rows (module docstring).

    workers, progress, simulate: those of the default :class:`ProcessPool` (ignored with an
    ``executor``).  fixed: overrides applied to every run (the grid's values win).
    reference: the lean the envelope is measured about, a number or a function of the
    combination.
    """
    path = str(Path(scenario_path))
    combos = combinations(grid)
    jobs = [Job(path, {**(fixed or {}), **combo},
                reference(combo) if callable(reference) else float(reference))
            for combo in combos]
    executor = executor or ProcessPool(workers, progress, f"sweep {Path(path).name}", simulate)
    return [{**combo, **res} for combo, res in zip(combos, executor.run(jobs))]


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
