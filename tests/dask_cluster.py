"""A real Dask cluster on 127.0.0.1 for the tests: ``dask scheduler`` and ``dask worker``
processes on random free ports, each in its own process group, with a bounded lifetime (the
scheduler's idle timeout, the workers' ``--lifetime``) and always torn down (``close``).

The workers start in an empty directory with their own ``BIKEFMU_CACHE`` (no project FMUs,
nothing shared with the client) and import this worktree's packages (``PYTHONPATH``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
#: seconds a test cluster's processes live at most
LIFETIME = 900
START_TIMEOUT = 60.0


def _pythonpath() -> str:
    return os.pathsep.join([str(ROOT), str(TESTS), os.environ.get("PYTHONPATH", "")])


class DaskCluster:
    """Scheduler + workers under ``base`` (a temporary directory); ``address`` once started."""

    def __init__(self, base: Path):
        self.base = base
        self.address: str | None = None
        self.scheduler: subprocess.Popen | None = None
        self.workers: dict[str, subprocess.Popen] = {}

    def _env(self, **extra) -> dict[str, str]:
        env = {**os.environ, "PYTHONPATH": _pythonpath(),
               "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1",
               "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0", **extra}
        env.pop("BIKEFMU_SCHEDULER", None)
        return env

    def start(self, workers: int = 2) -> DaskCluster:
        file = self.base / "scheduler.json"
        log = (self.base / "scheduler.log").open("wb")
        self.scheduler = subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--scheduler-file", str(file), "--idle-timeout",
             f"{LIFETIME}s"], cwd=self.base, env=self._env(), stdout=log,
            stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + START_TIMEOUT
        while not file.is_file() or not file.read_text().strip():
            if time.monotonic() > deadline or self.scheduler.poll() is not None:
                raise RuntimeError("dask scheduler did not start: "
                                   + (self.base / "scheduler.log").read_text()[-2000:])
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written at once; give the reader a complete one
        self.address = json.loads(file.read_text())["address"]
        for i in range(workers):
            self.start_worker(f"w{i}")
        self.wait_for_workers(workers)
        return self

    def worker_cache(self, name: str) -> Path:
        return self.base / name / "cache"

    def start_worker(self, name: str) -> None:
        """A ``dask worker`` (one process, one thread) in an empty directory of its own."""
        home = self.base / name
        (home / "cwd").mkdir(parents=True, exist_ok=True)
        log = (home / "worker.log").open("wb")
        self.workers[name] = subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", self.address, "--name", name,
             "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1",
             "--local-directory", str(home / "dask"), "--lifetime", f"{LIFETIME}s"],
            cwd=home / "cwd", env=self._env(BIKEFMU_CACHE=str(self.worker_cache(name))),
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def wait_for_workers(self, n: int) -> None:
        import distributed
        with distributed.Client(self.address, timeout=30) as client:
            client.wait_for_workers(n, timeout=START_TIMEOUT)

    def kill_worker(self, name: str) -> None:
        """SIGKILL to the worker's process group (the nanny and its worker process)."""
        proc = self.workers.pop(name)
        _signal_group(proc, signal.SIGKILL)
        proc.wait(timeout=30)

    def close(self) -> None:
        """SIGTERM to every process group, SIGKILL to what is left after 10 s."""
        procs = [*self.workers.values(), *([self.scheduler] if self.scheduler else [])]
        for proc in procs:
            _signal_group(proc, signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
            _signal_group(proc, signal.SIGKILL)
            proc.wait(timeout=10)
        self.workers.clear()


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass


def client_env(**extra) -> dict[str, str]:
    """The environment of a ``python -m cosim.cli`` subprocess of these tests."""
    env = {**os.environ, "PYTHONPATH": _pythonpath(), **extra}
    env.pop("BIKEFMU_SCHEDULER", None)
    return env
