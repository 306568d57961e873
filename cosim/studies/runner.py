"""Runs of a scenario over grids of overrides, on the engine of :mod:`cosim.studies.distributed`.

An executor (:class:`Executor`) runs a list of jobs (:class:`~cosim.studies.jobs.Job`) of one
scenario and returns their rows in the jobs' order; the default is
:class:`~cosim.studies.distributed.DaskEngine`, on a Dask cluster.

``run_grid(scenario_path, grid)`` runs every combination of the override values in ``grid``
({dotted scenario key: [values]}, see :func:`cosim.engine.loading.load_scenario`) and returns
one row per combination (the override values, then the metrics), in the order of
``itertools.product`` over the keys.  A combination that cannot be loaded, raises, fails or
falls is a row with status "failed" and its reason; the sweep carries on.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

from cosim.studies.distributed import DaskEngine
from cosim.studies.jobs import Job


class Executor(Protocol):
    """Runs jobs: ``run(scenario_path, jobs)`` is the row of each job of the scenario (its
    cells, then the metrics), run in any order or place, returned in the order of ``jobs``."""

    def run(self, scenario_path: str | os.PathLike,
            jobs: Sequence[Job]) -> list[dict[str, Any]]: ...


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
             executor: Executor | None = None, client=None, batch_size: int | None = None,
             csv: str | os.PathLike | None = None) -> list[dict[str, Any]]:
    """Run every combination of ``grid`` and return the rows (module docstring).

    fixed: overrides applied to every run (the grid's values win).  reference: the lean the
    envelope is measured about, a number or a function of the combination.  workers (of the
    embedded cluster, default ``os.cpu_count()``), client (a ``distributed.Client``),
    batch_size, simulate (a picklable replacement of :func:`cosim.engine.master.simulate`),
    progress (False hides the tqdm bar), csv: those of :func:`~cosim.studies.distributed.run_jobs`
    (raises its SweepInterrupted on Ctrl-C); ignored with an ``executor``.
    """
    jobs = [Job(i, {**(fixed or {}), **combo},
                reference(combo) if callable(reference) else float(reference), combo)
            for i, combo in enumerate(combinations(grid))]
    executor = executor or DaskEngine(client, workers, batch_size, simulate, None, progress,
                                      f"sweep {Path(scenario_path).name}", csv)
    return executor.run(scenario_path, jobs)
