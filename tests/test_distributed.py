"""The sweep engine on real Dask clusters (cosim.studies.distributed): a ``dask scheduler`` and two
``dask worker`` processes on 127.0.0.1 (tests/dask_cluster.py) against the embedded
LocalCluster, a worker killed mid-sweep, Ctrl-C, the FMU transport to workers without the
project's files, and the retry rules (a run that kills its worker once, or every time)."""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import distributed
import pytest
from conftest import SENSOR_LOOP_CONNECTIONS, build_faulty_sensor
from dask_cluster import DaskCluster, client_env
from fault_injection import KillWorker

from cosim import project, studies
from cosim.studies import Job, run_jobs

pytestmark = [pytest.mark.usefixtures("project_fmu_cache"), pytest.mark.dask, pytest.mark.slow]

C1 = "components.controller.start.c1"
OMEGA0 = "components.controller.start.omega0"
#: seconds any one CLI run of these tests may take
CLI_TIMEOUT = 240

SCENARIO = """\
description = "linear law through a user's sensor FMU (a pass-through here)"

[components.plant]
type = "plant"
start = {{ theta0 = 0.02, gyro_drift = 0.02, integrator = "rk4", max_substep = 0.0025 }}

[components.sensor]
fmu = "user/FaultySensor.fmu"
start = {{ nan_time = 1e9 }}

[components.controller]
type = "controller"
start = {{ law = "linear", c1 = -4.0, c0 = 0.0, omega0 = 7.0 }}

{connections}
[experiment]
stop = {stop}
step = 0.01

[outputs]
variables = ["plant.theta", "plant.delta", "sensor.y", "plant.fallen"]
"""

@pytest.fixture(scope="module")
def scenario_dir(tmp_path_factory):
    """A directory with the scenario (stop = 2 s), longer ones and the user's FMU."""
    base = tmp_path_factory.mktemp("scenario")
    build_faulty_sensor(base / "user")
    for name, stop in (("short", 2.0), ("long", 20.0), ("longer", 100.0)):
        (base / f"{name}.toml").write_text(SCENARIO.format(connections=SENSOR_LOOP_CONNECTIONS,
                                                           stop=stop))
    return base


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = DaskCluster(tmp_path_factory.mktemp("dask"))
    try:
        yield c.start(workers=2)
    finally:
        c.close()


def cli(*args: str, timeout: float = CLI_TIMEOUT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], env=client_env(),
                          capture_output=True, text=True, timeout=timeout, check=False)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def same(a, b) -> bool:
    """Rows equal value for value (NaN equal to NaN)."""
    return repr(a) == repr(b)


def test_sweep_on_a_cluster_without_the_project_files_matches_the_local_cluster(
        cluster, scenario_dir, tmp_path):
    grid = ["--set", f"{C1}=-4,-3", "--set", f"{OMEGA0}=6.5,7", "--quiet"]
    remote = cli("sweep", str(scenario_dir / "short.toml"), *grid, "--scheduler",
                 cluster.address, "--output-dir", str(tmp_path / "remote"))
    local = cli("sweep", str(scenario_dir / "short.toml"), *grid, "--workers", "2",
                "--output-dir", str(tmp_path / "local"))
    assert remote.returncode == 0, remote.stderr
    assert local.returncode == 0, local.stderr
    assert "4 runs, 0 failed" in remote.stdout
    text = (tmp_path / "remote" / "short_sweep.csv").read_bytes()
    assert text == (tmp_path / "local" / "short_sweep.csv").read_bytes()
    assert len(text.decode().splitlines()) == 5
    assert not list((tmp_path / "remote").glob("*.partial"))
    # the workers got the archives by hash: the project's FMUs (built on the client only)
    # and the user's
    digests = {sha256(project.project_fmu(project.PLANT)),
               sha256(project.project_fmu(project.CONTROLLER)),
               sha256(scenario_dir / "user" / "FaultySensor.fmu")}
    held = [{p.stem for p in (cluster.worker_cache(w) / "archives").glob("*.fmu")}
            for w in ("w0", "w1")]
    assert any(h == digests for h in held) and all(h <= digests for h in held)
    for w in ("w0", "w1"):
        assert not list(cluster.worker_cache(w).glob("BicyclePlant-*"))  # nothing built there


def test_a_worker_that_has_the_archives_does_not_receive_them_again(cluster, scenario_dir):
    jobs = [Job(i, {C1: c1, "experiment.stop": 0.5}, 0.0, {C1: c1})
            for i, c1 in enumerate([-4.0, -3.5, -3.0, -2.5])]
    digests = {sha256(project.project_fmu(project.PLANT)),
               sha256(project.project_fmu(project.CONTROLLER)),
               sha256(scenario_dir / "user" / "FaultySensor.fmu")}

    def held(worker: str) -> set[str]:
        return digests & {p.stem for p in (cluster.worker_cache(worker) / "archives").glob("*")}

    with distributed.Client(cluster.address, timeout=30) as client:
        names = {a: w["name"] for a, w in client.scheduler_info()["workers"].items()}
        runs = []
        # the scheduler may give a run to a worker that lacks archives (then it fetches
        # each one once) until a run lands on workers that hold them all (it fetches none)
        for _ in range(5):
            before = {w: held(w) for w in names.values()}
            runs.append(run_jobs(scenario_dir / "short.toml", jobs, client=client,
                                 batch_size=1, progress=False))
            used = {names[a] for a in runs[-1].stats.workers_used}
            assert runs[-1].stats.archive_fetches == sum(len(digests - before[w]) for w in used)
            assert all(held(w) == digests for w in used)
            if all(before[w] == digests for w in used):
                break
    first, second = runs[0], runs[-1]
    assert second.stats.archive_fetches == 0
    assert same(first.rows, second.rows) and all(r["status"] == "ok" for r in first.rows)
    assert second.stats.tasks == 4 and 0.0 <= second.stats.overhead_fraction <= 1.0


STUDY = """\
description = "small study for the tests"
scenario = "short.toml"
samples = 2
seed = 7
[set]
"components.plant.start.noise_std" = 0.002
[grid]
"components.controller.start.omega0" = [6.5, 7.0]
[random]
"components.plant.start.gyro_drift" = "uniform(-0.03, 0.03)"
"components.plant.start.I_r_yy" = "relative_uniform(0.2)"
[outcomes]
tail = 1.0
"""


def test_montecarlo_on_a_cluster_matches_the_local_cluster(cluster, scenario_dir, tmp_path):
    study = scenario_dir / "small_study.toml"
    study.write_text(STUDY)
    remote = cli("montecarlo", str(study), "--scheduler", cluster.address, "--quiet",
                 "--output-dir", str(tmp_path / "remote"))
    local = cli("montecarlo", str(study), "--workers", "2", "--quiet", "--output-dir",
                str(tmp_path / "local"))
    assert remote.returncode == 0, remote.stderr
    assert local.returncode == 0, local.stderr
    for name in ("small_study_runs.csv", "small_study_summary.csv"):
        assert (tmp_path / "remote" / name).read_bytes() == \
            (tmp_path / "local" / name).read_bytes(), name
    lines = (tmp_path / "remote" / "small_study_runs.csv").read_text().splitlines()
    assert len(lines) == 1 + 4 and '"noise_seed"' in lines[0].split(",")
    assert (tmp_path / "remote" / "small_study_probabilities.png").is_file()


@contextlib.contextmanager
def _sigint_handled():
    """SIGINT handled (not ignored) in this process meanwhile, so that a child started now
    gets SIGINT's default action: an ignored SIGINT is inherited, and Python then installs no
    KeyboardInterrupt handler."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _journal_rows(path: Path) -> int:
    return max(0, len(path.read_text().splitlines()) - 1) if path.is_file() else 0


def _long_sweep(scenario_dir: Path, values: str, address: str, out: Path) -> subprocess.Popen:
    """``bikefmu sweep long.toml --set c1=values`` in a subprocess, one run per batch, on the
    scheduler at ``address``, into ``out``."""
    return subprocess.Popen([sys.executable, "-m", "cosim.cli", "sweep",
                             str(scenario_dir / "long.toml"), "--set", f"{C1}={values}",
                             "--batch-size", "1", "--quiet", "--scheduler", address,
                             "--output-dir", str(out)], env=client_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_rows(proc: subprocess.Popen, journal: Path, rows: int) -> None:
    """Wait until ``journal`` holds ``rows`` rows, ``proc`` still running (CLI_TIMEOUT)."""
    deadline = time.monotonic() + CLI_TIMEOUT
    while _journal_rows(journal) < rows:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)


def _busy_worker(client) -> str | None:
    """The name of a worker running a task, or None."""
    workers = client.scheduler_info()["workers"]
    busy = [info.get("name") for addr, info in workers.items() if client.processing(addr).get(addr)]
    return busy[0] if busy else None


@pytest.mark.fault_injection
def test_killed_worker_loses_no_run(cluster, scenario_dir, tmp_path):
    """Killing a worker while it runs a task loses no run and changes no byte of the result.
    Runs of 100 s (about 0.5 s each), and the worker killed is one seen busy after the first
    row (the scheduler may give one worker every task: its data is there)."""
    cluster.wait_for_workers(2)
    grid = ["--set", f"{C1}=-4,-3.9,-3.8,-3.7,-3.6,-3.5,-3.4,-3.3,-3.2,-3.1,-3,-2.9",
            "--batch-size", "1", "--quiet"]
    ref = cli("sweep", str(scenario_dir / "longer.toml"), *grid, "--workers", "2",
              "--output-dir", str(tmp_path / "ref"))
    assert ref.returncode == 0, ref.stderr
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "sweep",
                             str(scenario_dir / "longer.toml"), *grid, "--scheduler",
                             cluster.address, "--output-dir", str(out)], env=client_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with distributed.Client(cluster.address, timeout=30) as client:
            deadline = time.monotonic() + CLI_TIMEOUT
            # warm: a first row is in; then kill a worker while it runs a task
            victim = None
            while victim is None:
                if _journal_rows(out / "longer_sweep.csv.partial") >= 1:
                    victim = _busy_worker(client)
                assert proc.poll() is None and time.monotonic() < deadline, "no chance to kill"
                time.sleep(0.01)
            cluster.kill_worker(victim)
        stdout, stderr = proc.communicate(timeout=CLI_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
        for name in {"w0", "w1"} - set(cluster.workers):  # for the other tests
            cluster.start_worker(name)
    assert proc.returncode == 0, stderr
    assert "12 runs, 0 failed" in stdout
    assert (out / "longer_sweep.csv").read_bytes() == \
        (tmp_path / "ref" / "longer_sweep.csv").read_bytes()
    cluster.wait_for_workers(2)


@pytest.mark.fault_injection
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_ctrl_c_sigterm_and_sighup_exit_128_plus_the_signal_with_every_finished_row(
        cluster, scenario_dir, tmp_path, signum):
    values = ",".join(f"{-4 + 0.05 * i:.2f}" for i in range(40))
    out = tmp_path / "out"
    with _sigint_handled():
        proc = _long_sweep(scenario_dir, values, cluster.address, out)
    try:
        _wait_for_rows(proc, out / "long_sweep.csv.partial", 3)
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signum, (stdout, stderr)
    assert f"interrupted ({signal.Signals(signum).name})" in stderr
    lines = (out / "long_sweep.csv").read_text().splitlines()
    n = len(lines) - 1
    assert f"wrote the {n} finished of 40 rows" in stderr
    assert 3 <= n < 40
    assert not (out / "long_sweep.csv.partial").exists()
    c1s = [float(line.split(",")[0]) for line in lines[1:]]
    assert c1s == sorted(c1s)  # job order
    assert all(line.split(",")[1] == "ok" for line in lines[1:])


# -- retries on the embedded cluster (ALLOWED_FAILURES = 1) -------------------------------------

@pytest.mark.fault_injection
def test_a_run_that_kills_its_worker_once_is_retried_and_one_that_always_does_is_a_failed_row(
        scenario_dir, tmp_path):
    values = [-4.0, -3.0, -2.0, -1.5]
    grid = {C1: values}
    fixed = {"experiment.stop": 0.5}
    ref = studies.run_grid(scenario_dir / "short.toml", grid, workers=2, fixed=fixed,
                         progress=False)
    once = studies.run_grid(scenario_dir / "short.toml", grid, workers=2, fixed=fixed,
                          progress=False, batch_size=2,
                          simulate=KillWorker(C1, -3.0, str(tmp_path / "killed")))
    assert (tmp_path / "killed").is_file()
    assert same(once, ref)
    always = studies.run_grid(scenario_dir / "short.toml", grid, workers=2, fixed=fixed,
                            progress=False, batch_size=2, simulate=KillWorker(C1, -3.0))
    by = {r[C1]: r for r in always}
    assert by[-3.0]["status"] == "failed"
    assert by[-3.0]["reason"].startswith("worker failed: KilledWorker")
    assert math.isnan(by[-3.0]["max_abs_theta"])
    for c1 in (-4.0, -2.0, -1.5):  # its batch partner too, rerun on its own
        assert same(by[c1], next(r for r in ref if r[C1] == c1))


def test_a_lost_scheduler_exits_1_with_the_unfinished_runs_not_run(scenario_dir, tmp_path):
    """The scheduler killed (SIGKILL) mid-sweep: exit 1 in one line; the CSV has every run in
    job order, the finished ones ok, the others "not run", none "failed"."""
    own = DaskCluster(tmp_path / "dask")
    (tmp_path / "dask").mkdir()
    values = ",".join(f"{-4 + 0.05 * i:.2f}" for i in range(20))
    out = tmp_path / "out"
    try:
        own.start(workers=1)
        proc = _long_sweep(scenario_dir, values, own.address, out)
        try:
            _wait_for_rows(proc, out / "long_sweep.csv.partial", 2)
            os.killpg(own.scheduler.pid, signal.SIGKILL)
            stdout, stderr = proc.communicate(timeout=CLI_TIMEOUT)
        finally:
            if proc.poll() is None:
                proc.kill()
    finally:
        own.close()
    assert proc.returncode == 1, (stdout, stderr)
    assert stderr.count("\n") == 1 and "the scheduler was lost" in stderr, stderr
    lines = (out / "long_sweep.csv").read_text().splitlines()[1:]
    status = [line.split(",")[1] for line in lines]
    assert [float(line.split(",")[0]) for line in lines] == \
        [round(-4 + 0.05 * i, 2) for i in range(20)]
    assert status.count("ok") >= 2 and status.count("ok") + status.count("not run") == 20
    assert f"{status.count('not run')} 'not run' rows" in stderr
    assert not (out / "long_sweep.csv.partial").exists()


def test_tasks_are_submitted_with_decreasing_priorities(monkeypatch):
    """Dask starts the higher priority first: job order is the order of the priorities."""
    from cosim.studies.distributed import SweepStats, _Sweep

    class Client:
        def __init__(self):
            self.priorities = []

        def submit(self, *args, priority=0, **kwargs):
            self.priorities.append(priority)
            return object()

    monkeypatch.setattr(distributed, "as_completed", lambda: set())
    client = Client()
    sweep = _Sweep(client, None, None, None, SweepStats())
    for i in range(5):
        sweep.submit([Job(i, {})])
    assert client.priorities == sorted(client.priorities, reverse=True)
    assert len(set(client.priorities)) == 5
