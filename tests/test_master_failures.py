"""The master's runtime failure rules, with the real FMUs, in both stepping loops.

* an inf in a recorded value fails the run as a NaN does (the rows before it kept);
* result files are written atomically: a full disk (RLIMIT_FSIZE) or a kill during the write
  keeps the previous files (the CSV and its sidecar);
* a run's rows are estimated up front (refused if they cannot fit, warned about above a
  threshold) and streamed to disk as the run goes: a killed run leaves a readable
  ``NAME.csv.PID-TOKEN.part`` and its sidecar, a finished one a CSV and a sidecar with the
  same bytes as ``write_csv``'s;
* the plant FMUs refuse a doStep of more than 10^6 RK4 substeps, and ``bikefmu run`` refuses
  such a scenario up front;
* Ctrl-C ends a run at the next communication point, files complete;
* an FMU that cannot be instantiated or refuses its start values is a one-line ScenarioError
  with the FMU's own message.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import FALLING_BICYCLE, probe_loop, read_sidecar

from cosim import load_scenario, project_fmu, resolve_scenario, simulate, write_csv
from cosim.cli import main
from cosim.engine import storage
from cosim.engine.model import ScenarioError

pytestmark = pytest.mark.usefixtures("project_fmu_cache")

ROOT = Path(__file__).resolve().parents[1]
LOOPS = ("python", "compiled")
H = 0.01


def _python(code: str, *, timeout: float = 120, fsize: int | None = None,
            killed_at_limit: bool = False) -> subprocess.CompletedProcess:
    """Run ``code`` in a child interpreter with this tree on its path; with ``fsize``, every
    file it writes is limited to that many bytes (a full disk: the write fails with EFBIG, or
    with ``killed_at_limit`` SIGXFSZ kills the process in the write)."""
    prelude = "import resource, signal\n"
    if fsize is not None:
        prelude += f"resource.setrlimit(resource.RLIMIT_FSIZE, ({fsize}, {fsize}))\n"
        if killed_at_limit:  # Python ignores SIGXFSZ
            prelude += "signal.signal(signal.SIGXFSZ, signal.SIG_DFL)\n"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code)], env=env,
                          capture_output=True, text=True, timeout=timeout, check=False)


def _rows(path: Path) -> np.ndarray:
    """The complete rows of a CSV of the master (a cut last line dropped)."""
    text = path.read_text()
    return np.genfromtxt(text[:text.rfind("\n") + 1].splitlines(), delimiter=",", names=True,
                         ndmin=1)


# --- inf ---------------------------------------------------------------------------------

@pytest.fixture
def inf_scenario(tmp_path, probe_fmu):
    """The probe only watches the lean and turns inf at 0.25 s: no FMU refuses the value."""
    path = tmp_path / "inf_sensor.toml"
    path.write_text(probe_loop(probe_fmu, {"fault_time": 0.25, "fault": 2}, in_loop=False,
                               outputs=["plant.theta", "probe.y", "controller.steer_command"]))
    return path


@pytest.mark.parametrize("loop", LOOPS)
def test_inf_in_a_recorded_value_fails_the_run_like_nan(inf_scenario, loop):
    res = simulate(load_scenario(inf_scenario), loop=loop)
    assert res.status == "failed" and res.fail_time == pytest.approx(0.25, abs=1e-12)
    assert res.reason == f"inf in probe.y at t = {res.fail_time!r} s"
    assert len(res) == 26 and res["time"][-1] == res.fail_time
    assert np.all(np.isfinite(res["probe.y"][:-1])) and res["probe.y"][-1] == np.inf


def test_inf_run_exits_1_with_the_rows_in_the_csv(inf_scenario, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(inf_scenario), "--output-dir", str(out)]) == 1
    assert "failed at t = 0.25 s: inf in probe.y" in capsys.readouterr().err
    header = read_sidecar(out / "inf_sensor.csv")
    assert header["status"] == "failed" and header["reason"].startswith("inf in probe.y")
    assert header["rows"] == len(_rows(out / "inf_sensor.csv")) == 26


# --- atomic result files -----------------------------------------------------------------

WRITE_BIG_CSV = """
from cosim.engine.results import Result, make_data
from cosim.engine.resultfile import write_csv
import numpy as np
rows = np.column_stack([np.arange(20000) * 0.01, np.random.default_rng(0).random((20000, 3))])
result = Result(data=make_data(["a", "b", "c"], rows), scenario="s", overrides={},
                coupling="jacobi", step=0.01, delays={}, loops={})
try:
    write_csv(result, PATH)
except OSError as exc:
    print(type(exc).__name__, exc)
"""


@pytest.mark.fault_injection
def test_a_full_disk_keeps_the_previous_csv(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("the previous result\n")
    path.with_suffix(".json").write_text("its previous sidecar\n")
    proc = _python(WRITE_BIG_CSV.replace("PATH", repr(str(path))), fsize=100_000)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"WriteError cannot write {path}: File too large; the "
                                  "previous file is kept")
    assert path.read_text() == "the previous result\n"
    assert path.with_suffix(".json").read_text() == "its previous sidecar\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.json"]


@pytest.mark.fault_injection
def test_a_kill_during_the_write_keeps_the_previous_csv(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("the previous result\n")
    proc = _python(WRITE_BIG_CSV.replace("PATH", repr(str(path))), fsize=100_000,
                   killed_at_limit=True)
    assert proc.returncode == -signal.SIGXFSZ  # killed in the middle of the write
    assert path.read_text() == "the previous result\n"


@pytest.mark.fault_injection
@pytest.mark.slow
def test_run_on_a_full_disk_exits_1_and_keeps_the_previous_files(tmp_path):
    simulate(load_scenario(resolve_scenario("straight"), {"experiment.stop": 0.1}))  # unpack
    out = tmp_path / "out"
    out.mkdir()
    for name in ("straight.csv", "straight.json", "straight.png"):
        (out / name).write_text(f"previous {name}\n")
    run = f"""
    from cosim.cli import main
    raise SystemExit(main(["run", "straight", "--set", "experiment.stop={{stop}}",
                           "--output-dir", {str(out)!r}]))
    """
    proc = _python(run.replace("{stop}", "5"), fsize=30_000)  # the CSV does not fit
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.count("\n") == 1 and "cannot write" in proc.stderr
    assert re.search(r"straight\.csv\.\d+-[0-9a-f]{8}\.part: File too large; the previous file "
                     "is kept", proc.stderr), proc.stderr
    assert [(out / n).read_text() for n in ("straight.csv", "straight.json")] == [
        "previous straight.csv\n", "previous straight.json\n"]
    proc = _python(run.replace("{stop}", "0.02").replace(
        '"--output-dir"', '"--set", "outputs.variables=[\\"plant.theta\\"]", "--output-dir"'),
        fsize=30_000)  # the CSV fits, the PNG does not
    assert proc.returncode == 1, proc.stderr
    assert f"cannot write {out / 'straight.png'}: File too large; the previous file is kept" \
        in proc.stderr
    assert (out / "straight.png").read_text() == "previous straight.png\n"
    assert read_sidecar(out / "straight.csv")["status"] == "ok"
    assert sorted(p.name for p in out.iterdir()) == ["straight.csv", "straight.json",
                                                     "straight.png"]


# --- sizes and streaming -----------------------------------------------------------------

def test_a_run_too_large_for_the_disk_is_refused_up_front(tmp_path):
    proc = _python(f"""
    from cosim.cli import main
    raise SystemExit(main(["run", "modified_straight", "--set", "experiment.stop=1e5",
                           "--set", "experiment.step=1e-4", "--output-dir", {str(tmp_path)!r}]))
    """, timeout=60)
    assert proc.returncode == 2  # 10^9 steps: the most a run may have, too many for the disk
    err = proc.stderr
    assert err.count("\n") == 1 and err.startswith("bikefmu run: error: ")
    assert "the run's 1000000001 rows of 22 values need up to 1.1 TB on disk" in err
    assert f"{tmp_path} has " in err and " free;" in err
    assert list(tmp_path.iterdir()) == []


def test_a_run_too_large_for_memory_is_refused_up_front():
    proc = _python("""
    from cosim import load_scenario, resolve_scenario, simulate
    from cosim.engine.model import ScenarioError
    scenario = load_scenario(resolve_scenario("modified_straight"),
                             {"experiment.stop": 1e5, "experiment.step": 1e-4})
    try:
        simulate(scenario)
    except ScenarioError as err:
        print(err)
    """, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "the run's 1000000001 rows of 22 values need 176.0 GB of memory" in proc.stdout
    assert "stream them to a CSV file" in proc.stdout


def test_a_large_run_is_warned_about(tmp_path):
    scenario = load_scenario(resolve_scenario("modified_straight"),
                             {"experiment.stop": 2e4, "experiment.step": 1e-3})
    with pytest.warns(storage.LargeRunWarning, match="20000001 rows of 22 values take 3.5 GB"):
        assert storage.data_stride(scenario, None) == 1
    with pytest.warns(storage.LargeRunWarning, match="take up to 11.0 GB of CSV"):
        stride = storage.data_stride(scenario, tmp_path / "run.csv")
    assert stride == -(-20000001 * 22 * 8 // storage.MEMORY_LIMIT) == 14
    small = load_scenario(resolve_scenario("modified_straight"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert storage.data_stride(small, tmp_path / "run.csv") == 1


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("case", ["ok", "fall"])
def test_the_streamed_csv_is_the_written_csv(tmp_path, loop, case):
    if case == "fall":
        path = tmp_path / "fall.toml"
        path.write_text(FALLING_BICYCLE)
        scenario = load_scenario(path)
    else:
        scenario = load_scenario(resolve_scenario("modified_straight"),
                                 {"experiment.stop": 100.0})  # several chunks
    streamed = tmp_path / "streamed.csv"
    res = simulate(scenario, loop=loop, csv=streamed)
    assert res.status == ("ok" if case == "ok" else "failed")
    written = write_csv(res, tmp_path / "written.csv")
    assert streamed.read_bytes() == written.read_bytes()
    sidecars = [read_sidecar(streamed), read_sidecar(written)]
    assert sidecars[0].pop("csv") == "streamed.csv" and sidecars[1].pop("csv") == "written.csv"
    assert sidecars[0] == sidecars[1]
    assert len(_rows(streamed)) == len(res)
    assert sorted(p.name for p in tmp_path.glob("streamed.*")) == ["streamed.csv",
                                                                   "streamed.json"]


@pytest.mark.slow
def test_a_streamed_run_too_large_for_memory_keeps_every_stride_th_row(tmp_path, monkeypatch):
    monkeypatch.setattr(storage, "MEMORY_LIMIT", 40_000)
    scenario = load_scenario(resolve_scenario("modified_straight_native"),
                             {"experiment.stop": 10.0, "experiment.step": 1e-3})
    res = simulate(scenario, csv=tmp_path / "run.csv")
    assert res.stride == -(-10001 * 22 * 8 // 40_000) == 45 and len(res) == 10001
    full = _rows(tmp_path / "run.csv")
    assert len(full) == 10001 and len(res.data) == -(-10001 // 45)
    np.testing.assert_array_equal(res["plant.theta"], full["planttheta"][::45])
    with pytest.raises(ValueError, match="every 45-th row"):
        write_csv(res, tmp_path / "again.csv")


def test_row_store_chunks_and_strides():
    for stride in (1, 3):
        store = storage.RowStore(["a"], 10, stride)
        for n in (4, 1, 5):
            space = store.space()
            start = store.rows
            space[:n] = np.column_stack([np.arange(start, start + n)] * 2)
            store.commit(n)
        assert store.rows == 10 and len(store.space()) == 0
        np.testing.assert_array_equal(store.data()["time"], np.arange(0, 10, stride))


@pytest.mark.fault_injection
def test_a_killed_run_leaves_a_readable_partial_csv(tmp_path):
    simulate(load_scenario(resolve_scenario("straight"), {"experiment.stop": 0.1}))  # unpack
    (tmp_path / "straight.csv").write_text("the previous result\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", "straight", "--set",
                             "experiment.stop=20000", "--output-dir", str(tmp_path)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            parts = list(tmp_path.glob(f"straight.csv.{proc.pid}-*.part"))
            if parts and parts[0].read_text().count("\n") > 2 * storage.CHUNK_ROWS:
                break
            time.sleep(0.2)
    finally:
        proc.kill()
        proc.wait()
    assert (tmp_path / "straight.csv").read_text() == "the previous result\n"
    (part,) = tmp_path.glob(f"straight.csv.{proc.pid}-*.part")
    header, rows = read_sidecar(part), _rows(part)  # its sidecar: straight.csv.PID-TOKEN.json
    assert header["status"] == "running" and header["rows"] is None
    assert header["csv_sha256"] is None and header["columns"][0] == {
        "name": "time", "type": "Real", "unit": "s"}
    assert len(rows) >= 2 * storage.CHUNK_ROWS
    np.testing.assert_allclose(rows["time"], np.arange(len(rows)) * H, atol=1e-9)


# --- substeps ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["BicyclePlant", "BicyclePlantNative"])
@pytest.mark.slow
def test_the_plant_refuses_a_step_of_more_than_a_million_substeps(fmu_instance, name):
    inst = fmu_instance(project_fmu(name), name="plant")
    inst.init({"integrator": "rk4", "max_substep": H / 1.5e6, "theta0": 0.02})
    from fmpy.fmi1 import FMICallException
    with pytest.raises(FMICallException) as failed:
        inst.step(0.0, H)
    assert failed.value.status == 2  # fmi2Discard
    text = " ".join(message for _, message in inst.messages)
    assert (f"doStep refused at t = 0.0, h = 0.01: integration failed (h = 0.01 s with "
            f"max_substep = {H / 1.5e6!r} s needs more than 1000000 RK4 substeps, the limit "
            f"per communication step (max_substep >= h / 1000000)); state unchanged") in text
    assert inst.get("theta") == [0.02]
    inst.step(0.0, 1e-7)  # 15 substeps: allowed
    assert inst.get("theta") != [0.02]


@pytest.mark.slow
def test_run_refuses_a_plant_of_too_many_substeps_up_front(tmp_path):
    proc = _python(f"""
    from cosim.cli import main
    raise SystemExit(main(["run", "modified_straight", "--set",
                           "components.plant.start.max_substep=1e-12",
                           "--output-dir", {str(tmp_path)!r}]))
    """, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1
    assert ("components.plant.start.max_substep: the plant would refuse every step: h = 0.01 s "
            "with max_substep = 1e-12 s needs more than 1000000 RK4 substeps") in proc.stderr
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ScenarioError, match="1000000 RK4 substeps"):
        load_scenario(resolve_scenario("modified_straight_native"),
                      {"components.plant.start.max_substep": 1e-9})
    load_scenario(resolve_scenario("modified_straight_native"),  # the limit itself: allowed
                  {"components.plant.start.max_substep": 1e-8})


# --- Ctrl-C ------------------------------------------------------------------------------

@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.fault_injection
def test_ctrl_c_ends_the_run_with_complete_files(tmp_path, capsys, sigint_after, loop):
    sigint_after(0.5)
    code = main(["run", "modified_straight_native", "--set", "experiment.stop=20000",
                 "--loop", loop, "--output-dir", str(tmp_path)])
    assert code == 130 and "interrupted" in capsys.readouterr().err
    csv = tmp_path / "modified_straight_native.csv"
    header, rows = read_sidecar(csv), _rows(csv)
    assert header["status"] == "interrupted" and header["loop"] == loop
    assert header["rows"] == len(rows) == round(header["fail_time"] / H) + 1
    assert (tmp_path / "modified_straight_native.png").exists()
    assert not list(tmp_path.glob("modified_straight_native.csv.*part"))


def _with_failing_import(fmu: Path, out: Path) -> Path:
    """A copy of the probe FMU whose slave module imports a module that is not installed
    (an FMU built where a package is installed, run where it is not)."""
    import zipfile

    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "resources/bikefmu_probe.py":
                data = b"import bikefmu_missing_dependency\n" + data
            zout.writestr(item, data)
    return out


@pytest.mark.parametrize("loop", LOOPS)
def test_an_fmu_that_cannot_be_instantiated_is_named_with_its_own_message(
        tmp_path, probe_fmu, loop, capsys):
    broken = _with_failing_import(probe_fmu, tmp_path / "Broken.fmu")
    path = tmp_path / "broken.toml"
    path.write_text(probe_loop(broken, {}))
    path_before = list(sys.path)
    with pytest.raises(ScenarioError) as err:
        simulate(load_scenario(path), loop=loop)
    assert str(err.value) == (
        f"{path}: components.probe.fmu: probe failed to instantiate: Fatal py exception "
        "encountered: [ctor] findClass ModuleNotFoundError(\"No module named "
        "'bikefmu_missing_dependency'\")")
    assert sys.path == path_before  # the FMU's resources/ is not left on the path
    assert main(["run", str(path), "--output-dir", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"bikefmu run: error: {err.value}"]


def test_an_fmu_that_refuses_its_start_values_is_named_with_its_own_message(tmp_path):
    path = tmp_path / "refused.toml"
    path.write_text(f"""
[components.plant]
fmu = "{project_fmu('BicyclePlantNative').as_posix()}"
start = {{ theta0 = 2.0 }}
[experiment]
stop = 1.0
step = 0.01
""")
    with pytest.raises(ScenarioError) as err:
        simulate(load_scenario(path))
    assert str(err.value) == (
        f"{path}: components.plant.start: plant failed to initialize: BicyclePlantNative: "
        "invalid parameter: theta0 = 2.0 rad is out of range: must be finite and |theta0| < "
        "fall_angle (<= pi/2)")


def _fmi_calls(monkeypatch, overrides: dict) -> int:
    """The batched FMI get/set calls and doSteps of a Python-loop run of ``straight`` over 0.5 s
    (50 steps, 51 communication points), its first reads included."""
    from cosim.engine import instance

    calls = {"n": 0}
    for cls, name in ((instance.Batch, "read"), (instance.Batch, "write"),
                      (instance.Instance, "do_step")):
        original = getattr(cls, name)

        def counted(self, *args, _original=original):
            calls["n"] += 1
            return _original(self, *args)
        monkeypatch.setattr(cls, name, counted)
    res = simulate(load_scenario(resolve_scenario("straight"),
                                 {"experiment.stop": 0.5, **overrides}), loop="python")
    monkeypatch.undo()
    assert res.status == "ok" and len(res) == 51
    return calls["n"]


PLANT_AND_LAW = ["plant.theta", "controller.steer_command"]


@pytest.mark.parametrize("recorded, asked, exchange, step, first", [
    # fallen recorded and asked: the stop check after the plant's step fills its slot
    (None, ["plant.fallen"], 4, 3, 3),
    # recorded, not asked: the plant's Boolean values are read with its others
    (None, [], 5, 2, 3),
    (PLANT_AND_LAW, ["plant.fallen"], 4, 3, 3),
    # neither recorded nor asked for: one call per step less
    (PLANT_AND_LAW, [], 4, 2, 2),
])
def test_a_step_pays_for_the_stop_check_only_where_it_is_asked(monkeypatch, recorded, asked,
                                                               exchange, step, first):
    """Calls at each of the 51 points (reads and writes), at each of the 50 steps (2 doSteps,
    the stop check) and the first reads after initialization (one per read batch and check)."""
    overrides = {"experiment.stop_when": asked}
    if recorded:
        overrides["outputs.variables"] = recorded
    assert _fmi_calls(monkeypatch, overrides) == 51 * exchange + 50 * step + first
