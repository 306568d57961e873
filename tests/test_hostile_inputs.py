"""Hostile use of the command line, the engine and the studies: results never lost, mixed or
misreported, inputs that size an allocation bounded up front, one line for every refusal.

* two ``bikefmu run`` into one directory at once: each streams to a file of its own, the
  later rename wins, both report truthfully;
* SIGTERM and SIGHUP to a real ``bikefmu run`` end it as Ctrl-C does: files complete, exit
  status 128 + the signal;
* a sweep rerun never touches the journal of a sweep that did not finish;
* a sweep whose scheduler is killed writes the runs that never ran as "not run" and exits 1;
  a Monte-Carlo summary does not count them;
* connection delays, archive members, samples and workers are bounded before anything runs;
* study files: outcome thresholds range-checked, overlapping tables refused, one line for
  every error.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import read_sidecar

from cosim.project import load_scenario, resolve_scenario

pytestmark = [pytest.mark.slow, pytest.mark.fault_injection]

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
#: seconds any child process of these tests may take
TIMEOUT = 180


def _env(**extra) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(TESTS),
                                                        os.environ.get("PYTHONPATH", "")]),
           **extra}
    env.pop("BIKEFMU_SCHEDULER", None)
    return env


def _cli(*args: str, timeout: float = TIMEOUT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], env=_env(),
                          capture_output=True, text=True, timeout=timeout, check=False)


def _popen(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cosim.cli", *args], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True, ndmin=1)


def _one_line(proc: subprocess.CompletedProcess, code: int, *texts: str) -> str:
    """stderr of ``proc``, which must have exited ``code`` with one line holding ``texts``."""
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for text in texts:
        assert text in proc.stderr, proc.stderr
    return proc.stderr


@pytest.fixture(scope="module")
def unpacked():
    """The shipped native scenario's FMUs built and unpacked once (the children reuse them)."""
    from cosim.engine.master import simulate
    simulate(load_scenario(resolve_scenario("modified_straight_native"),
                           {"experiment.stop": 0.1}))


# -- result files -----------------------------------------------------------------------------

def _streamed_rows(part: Path) -> int:
    """The data rows in a run's .part file (its header row aside)."""
    return max(0, len(part.read_text().splitlines()) - 1)


def _wait_for_part(directory: Path, pid: int, rows: int = 2) -> None:
    """Wait until the run ``pid`` has streamed more than ``rows`` rows: it is stepping, with
    its signal handlers installed (the header is written before)."""
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        parts = list(directory.glob(f"*.csv.{pid}-*.part"))
        if parts and _streamed_rows(parts[0]) > rows:
            return
        time.sleep(0.05)
    raise AssertionError("the run never streamed rows")


def test_two_runs_into_one_directory_never_mix_rows(tmp_path, unpacked):
    """Two runs of different lengths into one CSV at the same time: both exit 0 and report
    their own rows; the CSV is the complete file of one of them (its header and rows)."""
    base = ["run", "modified_straight_native", "--quiet", "--output-dir", str(tmp_path),
            "--set", 'outputs.variables=["plant.theta"]']
    long_run = _popen(*base, "--set", "experiment.stop=4000")
    try:
        _wait_for_part(tmp_path, long_run.pid)  # the long run is streaming: now the short one
        short = _cli(*base, "--set", "experiment.stop=3")
        stdout, stderr = long_run.communicate(timeout=TIMEOUT)
    finally:
        if long_run.poll() is None:
            long_run.kill()
    assert short.returncode == 0, short.stderr
    assert long_run.returncode == 0, stderr
    assert "ok, 301 rows" in short.stdout
    assert "ok, 400001 rows" in stdout
    # the CSV is the complete file of the run renamed last: which one that is depends on how
    # far the long run got while the short one started (the machine's load)
    csv = tmp_path / "modified_straight_native.csv"
    header, rows = read_sidecar(csv), _rows(csv)
    assert header["status"] == "ok" and header["rows"] == len(rows) in (301, 400001)
    np.testing.assert_allclose(rows["time"], np.arange(len(rows)) * 0.01, atol=1e-9)
    assert not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_end_a_run_as_ctrl_c_does(tmp_path, unpacked, signum):
    proc = _popen("run", "modified_straight_native", "--quiet", "--set",
                  "experiment.stop=5000", "--output-dir", str(tmp_path))
    try:
        _wait_for_part(tmp_path, proc.pid)
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    name = signal.Signals(signum).name
    assert proc.returncode == 128 + signum, stderr
    assert stderr.count("\n") == 1 and f"interrupted ({name}) at t = " in stderr
    csv = tmp_path / "modified_straight_native.csv"
    header, rows = read_sidecar(csv), _rows(csv)
    assert header["status"] == "interrupted" and name in header["reason"]
    assert header["rows"] == len(rows) == round(header["fail_time"] / 0.01) + 1
    assert len(rows) > 2
    assert (tmp_path / "modified_straight_native.png").is_file()
    assert not list(tmp_path.glob("*.part"))


def test_a_sweep_rerun_never_deletes_an_unfinished_journal(tmp_path):
    journal = tmp_path / "modified_straight_native_sweep.csv.partial"
    text = "components.controller.start.c1,status\n-4.0,ok\n"
    journal.write_text(text)
    proc = _cli("sweep", "modified_straight_native", "--set",
                "components.controller.start.c1=-4,-3", "--workers", "1", "--quiet",
                "--output-dir", str(tmp_path))
    _one_line(proc, 2, f"{journal} holds the rows of a sweep", "did not finish",
              "delete it to discard them")
    assert journal.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == [journal.name]


def test_a_journal_of_no_row_is_removed_and_one_with_rows_kept(tmp_path):
    from cosim.studies.rows import Journal, UnfinishedJournal

    csv = tmp_path / "s.csv"
    Journal(csv, ["a"]).close()
    assert not list(tmp_path.iterdir())
    journal = Journal(csv, ["a"])
    journal.append({"a": 1})
    journal.close()
    assert (tmp_path / "s.csv.partial").read_text() == '"a"\n1\n'
    with pytest.raises(UnfinishedJournal):
        Journal(csv, ["a"])
    assert (tmp_path / "s.csv.partial").read_text() == '"a"\n1\n'


def test_one_write_atomic_for_every_result_file():
    """The studies' CSVs and the workers' archives use the engine's write_atomic (fsync,
    size check, WriteError): there is no second one."""
    from cosim.engine import files
    from cosim.studies import rows, transport

    assert not hasattr(rows, "write_atomic") or rows.write_atomic is files.write_atomic
    assert transport.write_atomic is files.write_atomic


def test_a_study_csv_on_a_full_disk_is_a_write_error(tmp_path):
    code = f"""
    import resource
    resource.setrlimit(resource.RLIMIT_FSIZE, (20, 20))
    from cosim.engine.files import WriteError
    from cosim.studies.rows import write_rows_csv
    try:
        write_rows_csv([{{"a": 1.0, "b": 2.0}}] * 10, {str(tmp_path / 'r.csv')!r})
    except WriteError as err:
        print(err)
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=_env(),
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"cannot write {tmp_path / 'r.csv'}: File too large")
    assert list(tmp_path.iterdir()) == []


def test_a_monte_carlo_summary_never_counts_runs_that_did_not_run():
    from cosim.studies.jobs import not_run
    from cosim.studies.montecarlo import summarise
    from cosim.studies.outcomes import Outcomes

    ran = [{"g": 1, "status": "ok", "outcome": "straight", "final_intercept_error": 0.0,
            "settling_time": 1.0}] * 3 + [
           {"g": 1, "status": "failed", "outcome": "failed", "final_intercept_error": 0.0,
            "settling_time": 1.0}]
    lost = {"g": 1, **not_run("not run: the scheduler was lost", Outcomes())}
    assert lost["status"] == lost["outcome"] == "not run"
    (row,) = summarise(ran + [lost] * 6, ["g"])
    assert row["runs"] == 4 and row["p_failed"] == 0.25 and row["p_straight"] == 0.75


# -- inputs that size an allocation -----------------------------------------------------------

@pytest.mark.parametrize(("setting", "allowed"), [
    ("connections.0.delay=1e7", "allowed: from 0 to the run's length 3.0 s"),
    ("connections.0.delay=3.01", "allowed: from 0 to the run's length 3.0 s"),
    ("connections.0.delay_steps=1000000000000", "allowed: an integer from 0 to 300"),
])
def test_a_delay_longer_than_the_run_is_refused_up_front(tmp_path, setting, allowed):
    proc = _cli("run", "modified_straight_native", "--set", "experiment.stop=3", "--set",
                setting, "--output-dir", str(tmp_path), timeout=60)
    _one_line(proc, 2, "connections[0].delay", allowed)
    assert list(tmp_path.iterdir()) == []


def test_a_delay_as_long_as_the_run_is_allowed():
    scenario = load_scenario(resolve_scenario("modified_straight_native"),
                             {"experiment.stop": 3.0, "connections.0.delay": 3.0})
    assert scenario.connections[0].delay_steps == 300


def test_the_size_check_counts_the_delay_lines(tmp_path, monkeypatch):
    from cosim.engine import storage
    from cosim.engine.model import ScenarioError

    scenario = load_scenario(resolve_scenario("modified_straight_native"),
                             {"experiment.stop": 1000.0, "connections.0.delay": 1000.0})
    size = storage.run_size(scenario)
    assert size.line_values == 100_000
    assert size.line_bytes == 100_000 * storage.LINE_VALUE_BYTES
    rows = size.memory_bytes
    monkeypatch.setattr(storage, "_physical_memory", lambda: rows + size.line_bytes - 1)
    for csv in (None, tmp_path / "run.csv"):
        if csv is not None:
            monkeypatch.setattr(storage, "MEMORY_LIMIT", rows)
        with pytest.raises(ScenarioError, match="and 100000 values of delay lines need"):
            storage.data_stride(scenario, csv)
    monkeypatch.setattr(storage, "_physical_memory", lambda: rows + size.line_bytes)
    assert storage.data_stride(scenario, None) == 1


def test_absurd_workers_are_refused_in_one_line(tmp_path):
    most = 8 * (os.cpu_count() or 1)
    proc = _cli("sweep", "modified_straight_native", "--set",
                "components.controller.start.c1=-4,-3", "--workers", str(10 * most),
                "--output-dir", str(tmp_path), timeout=60)
    _one_line(proc, 2, f"--workers {10 * most}: allowed: 1 to {most}")
    assert list(tmp_path.iterdir()) == []


def test_workers_are_capped_at_the_runs_with_a_note_above_the_cpus(tmp_path, capsys,
                                                                     unpacked):
    from cosim.cli.common import check_engine_options
    from cosim.studies import Job, run_jobs
    from cosim.studies.cluster import embedded_workers

    cpus = os.cpu_count() or 1
    args = type("Args", (), {"workers": cpus + 1, "batch_size": None, "scheduler": None})()
    check_engine_options(args)
    assert f"note: --workers {cpus + 1} is more than the {cpus} CPUs" in capsys.readouterr().err
    assert embedded_workers(64, 4) == 4 and embedded_workers(64, None) == 64
    assert embedded_workers(None, 1) == 1
    jobs = [Job(i, {"experiment.stop": 0.5, "components.controller.start.c1": -4.0 + i})
            for i in range(2)]
    run = run_jobs(resolve_scenario("modified_straight_native"), jobs, workers=6,
                   progress=False)
    assert run.stats.threads == 2
    assert [r["status"] for r in run.rows] == ["ok", "ok"]


@pytest.mark.parametrize("samples", [40, 4])
def test_a_full_disk_during_a_monte_carlo_study_is_one_line(tmp_path, unpacked, samples):
    """RLIMIT_FSIZE on the client (the workers of a real cluster on 127.0.0.1 unlimited):
    40 runs: the journal of the runs cannot grow; exit 1 with one line naming it, the rows
    written before it kept in it; 4 runs: the CSVs fit, the histogram's PNG does not."""
    from dask_cluster import DaskCluster

    (tmp_path / "study.toml").write_text(textwrap.dedent(f"""\
        scenario = "modified_straight_native"
        samples = {samples}
        [set]
        "experiment.stop" = 0.5
        [random]
        "components.plant.start.gyro_drift" = "uniform(-0.03, 0.03)"
        [outcomes]
        tail = 0.2
        """))
    (tmp_path / "dask").mkdir()
    cluster = DaskCluster(tmp_path / "dask")
    out = tmp_path / "out"
    code = textwrap.dedent(f"""\
        import resource
        resource.setrlimit(resource.RLIMIT_FSIZE, (3000, 3000))
        from cosim.cli import main
        raise SystemExit(main(["montecarlo", {str(tmp_path / 'study.toml')!r}, "--quiet",
                               "--batch-size", "1", "--scheduler", ADDRESS,
                               "--output-dir", {str(out)!r}]))
        """)
    try:
        cluster.start(workers=1)
        proc = subprocess.run([sys.executable, "-c",
                               code.replace("ADDRESS", repr(cluster.address))], env=_env(),
                              capture_output=True, text=True, timeout=TIMEOUT, check=False)
    finally:
        cluster.close()
    journal = out / "study_runs.csv.partial"
    if samples == 4:
        _one_line(proc, 1, f"bikefmu montecarlo: error: cannot write {out}/study_final_"
                           "intercept_error.png: File too large; nothing written")
        assert len((out / "study_runs.csv").read_text().splitlines()) == 5
        assert not journal.exists()
        return
    _one_line(proc, 1, f"bikefmu montecarlo: error: cannot write {journal}: File too large; "
                       "the rows written so far are kept in it")
    lines = journal.read_text().splitlines()
    assert 1 <= len(lines) < 41 and lines[0].startswith('"sample",')
    assert not (out / "study_runs.csv").exists()
