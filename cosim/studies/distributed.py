"""The execution engine of sweeps and Monte-Carlo studies: runs on a Dask cluster.

``run_jobs(scenario_path, jobs, client=...)`` co-simulates every :class:`~cosim.studies.jobs.Job`
on the workers of a ``distributed.Client``; without one, on an embedded LocalCluster of
``workers`` processes with one thread each (:func:`cosim.studies.cluster.local_client`).  It
returns one row per job, in job order: the job's cells, the metrics of
:func:`cosim.studies.metrics.metrics` and the cells of an optional
:class:`~cosim.studies.jobs.Evaluation`.  :class:`DaskEngine` is it as an
:class:`~cosim.studies.runner.Executor`.

**Transport** (:mod:`cosim.studies.transport`): the scenario travels as its TOML text, every
FMU as its archive's bytes by content hash; runs load the scenario with
:func:`cosim.project.load_scenario_text` and the worker's local copies (unpacked once into
the worker's cache, :func:`cosim.engine.unpack.unpacked`); rows come back, not files.

**Batches**: ``batch_size`` runs per task, or by default decreasing batches
(:func:`batch_sizes`: each the remaining runs over TASKS_PER_THREAD tasks per worker thread, at
most MAX_BATCH, down to single runs at the end), so that the scheduler's cost per task is small
against the runs' work and the workers finish together (:class:`SweepStats`).

**Fault tolerance**: a worker that dies takes its task with it and the scheduler runs the task
again on another worker, as often as its ``distributed.scheduler.allowed-failures`` setting
allows (:mod:`cosim.studies.cluster`).  A task that fails (an exception after one retry, a
worker death too many, an archive that did not arrive) is split into one task per run; a run
whose own task fails is a failed row naming the error.  A run itself never raises.  A lost
scheduler (the client's futures cancelled for "scheduler-connection-lost") ends the sweep:
every run that had not finished is a row with status "not run" (never "failed"; a
Monte-Carlo summary does not count it), the rows are written as on Ctrl-C and
:class:`SchedulerLost` carries them.

**Order**: the tasks are submitted in job order with decreasing Dask priorities, so that a
scheduler starts them in that order (the earlier, often shorter runs first).

**Output** (``csv``): a :class:`~cosim.studies.rows.Journal`: each row is appended to
``<csv>.partial`` as it arrives; at the end the rows in job order are written to ``csv``
atomically and the journal is removed.  On Ctrl-C (KeyboardInterrupt) the pending tasks are
cancelled, the finished rows are written the same way and :class:`SweepInterrupted` carries
them.

A run depends on its job only, so the rows do not depend on the number of workers, their
order or retries.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.engine.model import ScenarioError
from cosim.studies.cluster import local_client, threads
from cosim.studies.jobs import Evaluation, Job, failure, not_run, run_row
from cosim.studies.metrics import METRICS
from cosim.studies.rows import Journal
from cosim.studies.transport import (
    Archive,
    TransportError,
    WorkerResolver,
    hold,
    send_archives,
)
from fmukit.errors import BikefmuError, BikefmuInterrupt

#: tasks per worker thread that the default batch size aims at
TASKS_PER_THREAD = 8
#: largest default batch (runs per task)
MAX_BATCH = 16


@dataclass(frozen=True)
class RunSpec:
    """What every run of a sweep shares: the scenario's TOML text and path (as on the client:
    messages, relative ``fmu`` paths), the archives by
    :func:`~cosim.studies.transport.fmu_reference`, a replacement of
    :func:`cosim.engine.master.simulate` and the Evaluation (both picklable, or None)."""

    text: str
    path: str
    archives: Mapping[str, Archive]
    simulate: Callable | None = None
    evaluate: Evaluation | None = None


@dataclass(frozen=True)
class BatchResult:
    """A task's rows ({job index: row}), its worker, its time on the worker (s) and the
    number of archives it had to fetch."""

    rows: dict[int, dict[str, Any]]
    worker: str
    seconds: float
    fetched: int


@dataclass
class SweepStats:
    """Counts and times of one run_jobs call (times in s, from the first submission)."""

    runs: int = 0
    tasks: int = 0
    batch_size: int = 0  # the largest
    threads: int = 0
    wall_time: float = 0.0
    compute_time: float = 0.0
    archive_fetches: int = 0
    split_tasks: int = 0
    workers_used: set[str] = field(default_factory=set)

    @property
    def overhead_fraction(self) -> float:
        """1 - (time in tasks) / (wall time x threads): the share of the cluster's capacity
        not spent in the runs (scheduling, transfers, idle threads at the end)."""
        capacity = self.wall_time * max(self.threads, 1)
        return max(0.0, 1.0 - self.compute_time / capacity) if capacity > 0 else math.nan

    @property
    def overhead_per_run(self) -> float:
        """(wall time x threads - time in tasks) / runs (s)."""
        return (self.wall_time * max(self.threads, 1) - self.compute_time) / max(self.runs, 1)


@dataclass(frozen=True)
class SweepRun:
    """The rows of run_jobs (job order) and its stats."""

    rows: list[dict[str, Any]]
    stats: SweepStats


class SchedulerLost(BikefmuError, RuntimeError):
    """The scheduler went away during run_jobs: ``rows`` holds every row (job order) of
    ``total``, the ``not_run`` unfinished ones with status "not run"; ``csv`` is the file
    they were written to (or None)."""

    def __init__(self, rows: list[dict[str, Any]], not_run: int, csv: Path | None):
        super().__init__(f"the scheduler was lost: {not_run} of {len(rows)} runs not run")
        self.rows, self.not_run, self.total, self.csv = rows, not_run, len(rows), csv


class SweepInterrupted(BikefmuInterrupt):
    """Ctrl-C during run_jobs: ``rows`` holds every finished row (job order) of ``total``;
    ``csv`` is the file they were written to (or None)."""

    def __init__(self, rows: list[dict[str, Any]], total: int, csv: Path | None):
        super().__init__(f"interrupted after {len(rows)} of {total} runs")
        self.rows, self.total, self.csv = rows, total, csv


# -- the worker side --------------------------------------------------------------------------

def _quiet() -> None:
    """The master's log messages stay out of the worker's log (the reason is in the row)."""
    log = logging.getLogger("cosim")
    if log.propagate:
        log.addHandler(logging.NullHandler())
        log.propagate = False


def run_job(spec: RunSpec, job: Job, resolver: Callable[[str, dict], Path]) -> dict[str, Any]:
    """The row of one job (raises only KeyboardInterrupt and TransportError)."""
    from cosim.project import load_scenario_text

    def load():
        return load_scenario_text(spec.text, spec.path, dict(job.overrides), resolver)

    row = run_row(load, job.reference, spec.simulate, spec.evaluate, (TransportError,))
    return {**job.columns, **row}


def run_batch(spec: RunSpec, jobs: Sequence[Job]) -> BatchResult:
    """The task: every job of the batch on this worker."""
    from distributed import get_worker

    start = time.perf_counter()
    _quiet()
    resolver = WorkerResolver(spec.archives, spec.path)
    rows = {job.index: run_job(spec, job, resolver) for job in jobs}
    return BatchResult(rows, get_worker().address, time.perf_counter() - start,
                       resolver.fetched)


# -- the client side --------------------------------------------------------------------------

def batch_sizes(runs: int, threads: int, batch_size: int | None = None) -> list[int]:
    """Runs per task, in submission order: ``batch_size`` each (the last one the rest), or
    by default ceil(remaining / (TASKS_PER_THREAD x threads)) clipped to 1..MAX_BATCH."""
    sizes, left = [], runs
    while left > 0:
        size = batch_size or math.ceil(left / (TASKS_PER_THREAD * max(threads, 1)))
        sizes.append(max(1, min(left, size if batch_size else min(MAX_BATCH, size))))
        left -= sizes[-1]
    return sizes


def _progress(total: int, desc: str, enabled: bool | None):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="run", disable=enabled is False, leave=False)


#: the reason of the futures a client cancels when it loses its scheduler
LOST = "scheduler-connection-lost"


class _Lost(BikefmuError):
    """The scheduler of a sweep is gone."""


class _Sweep:
    """The client side of one run_jobs call: the tasks in flight, the rows that came back."""

    def __init__(self, client, spec_future, evaluate: Evaluation | None, journal: Journal,
                 stats: SweepStats):
        from distributed import as_completed

        self.client, self.spec_future, self.evaluate = client, spec_future, evaluate
        self.journal, self.stats = journal, stats
        self.rows: dict[int, dict[str, Any]] = {}
        self.pending: dict[Any, list[Job]] = {}
        self.tasks = as_completed()

    def submit(self, batch: list[Job]) -> None:
        future = self.client.submit(run_batch, self.spec_future, batch, retries=1, pure=False,
                                    priority=-self.stats.tasks)
        self.pending[future] = batch
        self.tasks.add(future)
        self.stats.tasks += 1

    def _finished(self, index: int, row: dict[str, Any]) -> None:
        self.rows[index] = row
        self.journal.append(row)

    def _failed(self, batch: list[Job], exc: BaseException) -> int:
        """Split a failed batch into single runs, or make its run a failed row (returns the
        rows finished)."""
        if len(batch) > 1:
            self.stats.split_tasks += 1
            for job in batch:
                self.submit([job])
            return 0
        job = batch[0]
        reason = f"worker failed: {type(exc).__name__}: {exc}"
        self._finished(job.index, {**job.columns, **failure(reason, self.evaluate)})
        return 1

    def collect(self, bar) -> None:
        """Every task's rows, as they complete (failed tasks split and resubmitted)."""
        for future in self.tasks:
            batch = self.pending.pop(future)
            try:
                result: BatchResult = future.result()
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # noqa: BLE001 - a dead worker, a lost task
                if getattr(exc, "reason", None) == LOST or self.client.status != "running":
                    raise _Lost() from None
                bar.update(self._failed(batch, exc))
                continue
            finally:
                future.release()
            self.stats.compute_time += result.seconds
            self.stats.archive_fetches += result.fetched
            self.stats.workers_used.add(result.worker)
            for index, row in result.rows.items():
                self._finished(index, row)
            bar.update(len(result.rows))

    def lost(self, jobs: Sequence[Job]) -> SchedulerLost:
        """The rows of every job, those not finished "not run", written; the exception to
        raise."""
        reason = "not run: the scheduler was lost"
        rows = [self.rows.get(job.index) or {**job.columns, **not_run(reason, self.evaluate)}
                for job in jobs]
        self.journal.finish(rows)
        return SchedulerLost(rows, len(jobs) - len(self.rows), self.journal.csv)

    def interrupted(self, total: int) -> SweepInterrupted:
        """Cancel the pending tasks, write the finished rows; the exception to raise."""
        with contextlib.suppress(Exception):
            self.client.cancel(list(self.pending), force=True)
        done = [self.rows[i] for i in sorted(self.rows)]
        self.journal.finish(done)
        return SweepInterrupted(done, total, self.journal.csv)


def run_jobs(scenario_path: str | os.PathLike, jobs: Sequence[Job], *, client=None,
             workers: int | None = None, batch_size: int | None = None,
             simulate: Callable | None = None, evaluate: Evaluation | None = None,
             progress: bool | None = None, desc: str = "",
             csv: str | os.PathLike | None = None) -> SweepRun:
    """Run the jobs (module docstring) and return their rows in job order and the stats.

    client: a ``distributed.Client`` (default: an embedded LocalCluster of ``workers``
    processes for this call, at most one per job).  batch_size: runs per task (default
    :func:`batch_sizes`).  simulate, evaluate: see :class:`RunSpec`.  csv: the output file
    (rows written as they arrive, atomically at the end).  Raises SweepInterrupted on Ctrl-C,
    SchedulerLost (module docstring), UnfinishedJournal if ``<csv>.partial`` exists.
    """
    path = Path(scenario_path)
    if not path.is_file():
        raise ScenarioError(f"{path}: scenario file does not exist")
    text = path.read_text(encoding="utf-8")
    columns = list(dict.fromkeys([*(jobs[0].columns if jobs else {}), *METRICS,
                                  *(evaluate.columns if evaluate is not None else ())]))
    journal = Journal(Path(csv) if csv is not None else None, columns)  # before any cluster
    try:
        if client is None:
            with local_client(workers, len(jobs)) as own:
                return _run_on(own, path, text, jobs, journal, batch_size, simulate,
                               evaluate, progress, desc)
        return _run_on(client, path, text, jobs, journal, batch_size, simulate, evaluate,
                       progress, desc)
    finally:
        journal.close()


def _run_on(client, path: Path, text: str, jobs: Sequence[Job], journal: Journal,
            batch_size: int | None, simulate: Callable | None, evaluate: Evaluation | None,
            progress: bool | None, desc: str) -> SweepRun:
    """:func:`run_jobs` on ``client``, the rows into ``journal``."""
    stats = SweepStats(runs=len(jobs), threads=threads(client))
    sizes = batch_sizes(len(jobs), stats.threads, batch_size)
    stats.batch_size = max(sizes, default=0)
    start = time.perf_counter()
    tag = uuid.uuid4().hex
    shipment = send_archives(client, text, path, jobs, tag)
    spec_future = hold(client, RunSpec(text, str(path), shipment.archives, simulate, evaluate),
                       f"bikefmu-spec-{tag}")
    sweep = _Sweep(client, spec_future, evaluate, journal, stats)
    try:
        with _progress(len(jobs), desc, progress) as bar:
            lo = 0
            for size in sizes:
                sweep.submit(list(jobs[lo:lo + size]))
                lo += size
            sweep.collect(bar)
    except KeyboardInterrupt:
        raise sweep.interrupted(len(jobs)) from None
    except _Lost:
        raise sweep.lost(jobs) from None
    finally:
        stats.wall_time = time.perf_counter() - start
        if client.status == "running":
            shipment.withdraw(client)
        spec_future.release()
    ordered = [sweep.rows[job.index] for job in jobs if job.index in sweep.rows]
    if len(ordered) != len(jobs):  # pragma: no cover - every job ends as a row
        raise RuntimeError(f"{len(jobs) - len(ordered)} of {len(jobs)} rows missing")
    journal.finish(ordered)
    return SweepRun(ordered, stats)


@dataclass
class DaskEngine:
    """The default :class:`~cosim.studies.runner.Executor`: :func:`run_jobs` with these
    settings."""

    client: Any = None
    workers: int | None = None
    batch_size: int | None = None
    simulate: Callable | None = None
    evaluate: Evaluation | None = None
    progress: bool | None = None
    desc: str = ""
    csv: str | os.PathLike | None = None

    def run(self, scenario_path: str | os.PathLike, jobs: Sequence[Job]) -> list[dict[str, Any]]:
        """The rows of the jobs, in job order."""
        return run_jobs(scenario_path, jobs, **vars(self)).rows
