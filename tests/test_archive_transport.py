"""The worker side of the FMU transport (cosim.studies.transport.materialise), in-process: an
archive is fetched once per process however many threads need it, checked against its hash,
and a failed fetch leaves nothing behind."""

from __future__ import annotations

import hashlib
import threading
import time

import pytest

from cosim.studies.transport import Archive, TransportError, archive_path, materialise

DATA = b"an FMU archive's bytes"
ARCHIVE = Archive(hashlib.sha256(DATA).hexdigest(), "bikefmu-archive-test")


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BIKEFMU_CACHE", str(tmp_path / "cache"))


def test_threads_that_need_the_same_archive_fetch_it_once():
    calls = []

    def slow_fetch(archive):
        calls.append(archive.name)
        time.sleep(0.2)  # the others arrive while it is on its way
        return DATA

    results = []
    barrier = threading.Barrier(4)

    def task():
        barrier.wait()
        results.append(materialise(ARCHIVE, slow_fetch))

    threads = [threading.Thread(target=task) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=10)
    assert calls == [ARCHIVE.name]
    assert sorted(fetched for _, fetched in results) == [False, False, False, True]
    assert {path for path, _ in results} == {archive_path(ARCHIVE.digest)}
    assert archive_path(ARCHIVE.digest).read_bytes() == DATA
    assert materialise(ARCHIVE, slow_fetch) == (archive_path(ARCHIVE.digest), False)
    assert len(calls) == 1


def test_bytes_that_do_not_match_the_hash_are_refused_and_not_kept():
    with pytest.raises(TransportError, match="do not match the hash"):
        materialise(ARCHIVE, lambda archive: DATA + b"!")
    assert not archive_path(ARCHIVE.digest).exists()
    assert materialise(ARCHIVE, lambda archive: DATA) == (archive_path(ARCHIVE.digest), True)


def test_a_failed_fetch_is_a_transport_error_naming_the_archive():
    def failing(archive):
        raise TimeoutError("no answer")

    with pytest.raises(TransportError, match="archive bikefmu-archive-test: TimeoutError: "
                       "no answer"):
        materialise(ARCHIVE, failing)
    assert not archive_path(ARCHIVE.digest).exists()
