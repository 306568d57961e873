"""FMU archives sent to Dask workers by content hash.

The workers need not share a file system with the client.  Every FMU a sweep uses (the
project's FMUs, built on the client, and ``fmu`` paths of the scenario or of the jobs'
overrides) travels as its archive's bytes, held by the cluster under the key
``bikefmu-archive-<SHA-256>`` (a task, :func:`hold`, which the scheduler recomputes if the
worker holding it dies) and published as a dataset for the sweep's duration
(:func:`send_archives`).  A worker first looks for ``$BIKEFMU_CACHE/archives/<SHA-256>.fmu``
and fetches the bytes only when that file is missing, then checks the hash and writes the file
atomically (:func:`materialise`), so a worker that has an archive does not receive it again.
:class:`WorkerResolver` is the FMU resolver of :func:`cosim.project.load_scenario_text` on a
worker.
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import threading
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.engine.files import write_atomic
from cosim.engine.model import ScenarioError
from cosim.engine.unpack import cache_dir
from cosim.studies.jobs import Job
from fmukit.errors import BikefmuError

#: seconds a worker waits for an archive's bytes
FETCH_TIMEOUT = 120


@dataclass(frozen=True)
class Archive:
    """An FMU archive held by the cluster: its SHA-256 (hex) and the name of the published
    dataset (``Client.publish_dataset``) of its bytes."""

    digest: str
    name: str


@dataclass(frozen=True)
class Shipment:
    """The archives of a sweep by :func:`fmu_reference` and the futures that hold them."""

    archives: dict[str, Archive]
    futures: dict[str, Any]

    def withdraw(self, client) -> None:
        """Unpublish the datasets and release the futures (errors ignored)."""
        for name in {a.name for a in self.archives.values()}:
            with contextlib.suppress(Exception):  # the cluster may be gone
                client.unpublish_dataset(name)
        for future in self.futures.values():
            future.release()


class TransportError(BikefmuError, RuntimeError):
    """An FMU archive could not be brought to the worker: the task fails (and is retried),
    the run is not a failed row of its own."""


def fmu_reference(table: Mapping[str, Any]) -> str:
    """How a component table names its FMU: ``fmu:<path as written>`` or ``type:<type>``."""
    return f"fmu:{table['fmu']}" if "fmu" in table else f"type:{table.get('type')}"


def archive_path(digest: str) -> Path:
    """The worker-local copy of the archive with SHA-256 ``digest``."""
    return cache_dir() / "archives" / f"{digest}.fmu"


def _fetch(archive: Archive) -> bytes:
    from distributed import worker_client
    with worker_client() as client:  # secedes: the thread is free while it waits
        return client.get_dataset(archive.name).result(timeout=FETCH_TIMEOUT)


#: SHA-256 -> the lock a process's threads take to fetch that archive (one fetch at a time)
_FETCHING: collections.defaultdict[str, threading.Lock] = collections.defaultdict(
    threading.Lock)


@contextlib.contextmanager
def _fetching(digest: str):
    """Hold the process's lock of the archive ``digest``.  In a Dask task the thread secedes
    from the worker's thread pool while it waits and fetches, and rejoins after the lock is
    released: a waiting task then holds no thread that the fetching one needs to rejoin."""
    import distributed

    try:
        distributed.get_worker()
    except ValueError:  # not in a Dask task
        seceded = False
    else:
        distributed.secede()
        seceded = True
    try:
        with _FETCHING[digest]:
            yield
    finally:
        if seceded:
            distributed.rejoin()


def materialise(archive: Archive,
                fetch: Callable[[Archive], bytes] = _fetch) -> tuple[Path, bool]:
    """(local path, fetched?) of the archive: the cached copy, else ``fetch``ed, checked
    against its digest and written atomically; the threads of a process fetch an archive
    once (the others wait for it).  TransportError if that fails."""
    path = archive_path(archive.digest)
    if path.is_file():
        return path, False
    with _fetching(archive.digest):
        if path.is_file():  # fetched by another thread meanwhile
            return path, False
        try:
            data = fetch(archive)
        except Exception as exc:
            raise TransportError(f"archive {archive.name}: {type(exc).__name__}: {exc}") \
                from exc
        if hashlib.sha256(data).hexdigest() != archive.digest:
            raise TransportError(f"archive {archive.name}: the bytes received do not match "
                                 "the hash")
        write_atomic(path, [data])
    return path, True


class WorkerResolver:
    """The FMU resolver of a worker's runs: each component's archive, materialised; counts
    the fetches.  ``scenario_path`` is the scenario's path on the client."""

    def __init__(self, archives: Mapping[str, Archive], scenario_path: str):
        self.archives, self.scenario_path, self.fetched = archives, scenario_path, 0

    def __call__(self, name: str, table: dict) -> Path:
        archive = self.archives.get(fmu_reference(table))
        if archive is None:
            if "fmu" in table:  # not on the client either: the loader reports the file
                return (Path(self.scenario_path).parent / table["fmu"]).resolve()
            raise ScenarioError(f"{self.scenario_path}: components.{name}: no FMU was sent "
                                f"for {fmu_reference(table)}")
        path, fetched = materialise(archive)
        self.fetched += fetched
        return path


def identity(value):
    """The task of :func:`hold`."""
    return value


def hold(client, value, key: str):
    """A future of ``value`` under ``key``: a task, recomputed if its worker dies."""
    return client.submit(identity, value, key=key)


def _override_references(overrides: Mapping[str, Any]) -> set[str]:
    """FMU references named by overrides of components' ``fmu``, ``type`` or whole table."""
    refs = set()
    for key, value in overrides.items():
        parts = key.split(".")
        if parts[0] != "components" or len(parts) > 3:
            continue
        if len(parts) == 2 and isinstance(value, Mapping):
            refs.add(fmu_reference(value))
        elif len(parts) == 3 and parts[2] in ("fmu", "type"):
            refs.add(f"{parts[2]}:{value}")
    return refs


def _local_fmu(ref: str, scenario_dir: Path) -> Path | None:
    """The client's FMU file of a reference (a project FMU is built if needed), or None."""
    from cosim.project import COMPONENT_TYPES

    kind, _, name = ref.partition(":")
    if kind == "type":
        return COMPONENT_TYPES[name]() if name in COMPONENT_TYPES else None
    path = (scenario_dir / name).resolve()
    return path if path.is_file() else None


def _references(text: str, jobs: Sequence[Job]) -> set[str]:
    """Every FMU reference of the scenario text and the jobs' overrides."""
    try:
        components = tomllib.loads(text).get("components", {})
    except tomllib.TOMLDecodeError:
        components = {}  # the runs report it
    refs = {fmu_reference(c) for c in (components.values() if isinstance(components, dict)
                                       else ()) if isinstance(c, Mapping)}
    for job in jobs:
        refs |= _override_references(job.overrides)
    return refs


def send_archives(client, text: str, path: Path, jobs: Sequence[Job], tag: str) -> Shipment:
    """Hold every FMU the jobs use and publish it as the dataset ``<key>-<tag>``."""
    archives, futures = {}, {}
    for ref in sorted(_references(text, jobs)):
        local = _local_fmu(ref, path.parent)
        if local is None:
            continue
        data = local.read_bytes()
        digest = hashlib.sha256(data).hexdigest()
        key = f"bikefmu-archive-{digest}"
        if key not in futures:
            futures[key] = hold(client, data, key)
            client.publish_dataset(**{f"{key}-{tag}": futures[key]})
        archives[ref] = Archive(digest, f"{key}-{tag}")
    return Shipment(archives, futures)
