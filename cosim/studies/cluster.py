"""Dask clusters for sweeps: an existing one by its scheduler's address, or an embedded one.

:func:`connect` gives a ``distributed.Client`` of the scheduler at an address (default:
``$BIKEFMU_SCHEDULER``), else of an embedded ``distributed.LocalCluster``
(:func:`local_client`).  A scheduler counts a worker's death against every task the worker
held, queued ones too: the embedded cluster allows ALLOWED_FAILURES deaths per task and hands a
worker a task only when its thread is free (``worker-saturation`` 1), so that a death counts
only against the task that was running.  Give an existing scheduler the same settings
(``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=1``,
``DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION=1.0``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from collections.abc import Iterator
from typing import Any

#: worker deaths a task survives on the embedded cluster
ALLOWED_FAILURES = 1
#: environment variable with the scheduler address of an existing cluster
SCHEDULER_ENV = "BIKEFMU_SCHEDULER"
#: the most worker processes of the embedded cluster per CPU
MAX_WORKERS_PER_CPU = 8


def cpus() -> int:
    """The CPUs of this machine (at least 1)."""
    return os.cpu_count() or 1


def embedded_workers(workers: int | None, runs: int | None = None) -> int:
    """The worker processes of an embedded cluster for ``workers`` (default: the CPUs) and
    ``runs`` runs: never more than the runs (at least 1)."""
    n = max(1, int(workers or cpus()))
    return max(1, min(n, runs)) if runs is not None else n


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored meanwhile (in the main thread; processes started now inherit it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def local_client(workers: int | None = None, runs: int | None = None) -> Iterator[Any]:
    """A Client of a new LocalCluster: :func:`embedded_workers` processes (``workers``,
    default the number of CPUs, at most ``runs``), one thread each, the scheduler's HTTP
    server on a free port; closed on exit.  The worker processes are started with SIGINT
    ignored (inherited), so that a Ctrl-C in the terminal reaches this process only."""
    import dask
    import distributed

    n = embedded_workers(workers, runs)
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                          "distributed.scheduler.worker-saturation": 1.0}), _sigint_ignored():
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=":0",
                                           silence_logs=logging.CRITICAL)
    try:
        with distributed.Client(cluster) as client:
            yield client
    finally:
        with contextlib.suppress(Exception):
            cluster.close(timeout=10)


@contextlib.contextmanager
def connect(address: str | None = None, workers: int | None = None,
            runs: int | None = None) -> Iterator[Any]:
    """A Client of the scheduler at ``address`` (default: $BIKEFMU_SCHEDULER); without
    either, of an embedded LocalCluster of ``workers`` processes, at most ``runs``
    (:func:`local_client`)."""
    address = address or os.environ.get(SCHEDULER_ENV) or None
    if address is None:
        with local_client(workers, runs) as client:
            yield client
        return
    import distributed
    with _client_logs_silenced(), distributed.Client(address, timeout=30) as client:
        yield client


@contextlib.contextmanager
def _client_logs_silenced() -> Iterator[None]:
    """The Dask client's own log lines (a lost scheduler's tracebacks) stay off stderr
    meanwhile: what went wrong is reported in one line by the caller."""
    loggers = [logging.getLogger(name) for name in
               ("distributed", *(n for n in logging.root.manager.loggerDict
                                 if n.startswith("distributed.")))]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def threads(client) -> int:
    """The worker threads of the client's cluster (at least 1)."""
    workers = client.scheduler_info().get("workers", {})
    return max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))
