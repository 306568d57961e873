"""Shared test helpers: the published reference data (tests/data), the third-party hosts built
from the sources in tests/hosts, scenario snippets, fixtures."""

import json
import os
import shutil
import signal
import threading
import uuid
from pathlib import Path

import numpy as np
import pytest

#: published reference data, in this project's sign convention (each file names its source)
REFERENCE = Path(__file__).resolve().parent / "data"



def require_tool(name: str, install: str) -> str:
    """The path of the program ``name``; skips, saying how to ``install`` it, without it."""
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} is not installed ({install})")
    return path


def require_built(extension, what: str) -> None:
    """Skip when ``extension`` (a C extension module or None) is missing for want of a C
    compiler, the one reason it may be; fail when a compiler is there and it is not built."""
    if extension is not None:
        return
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip(f"no C compiler: {what} is not built")
    pytest.fail(f"{what} is not built although a C compiler is installed")


def toml_connections(*links: tuple[str, str]) -> str:
    """The [[connections]] tables of a scenario file (TOML) for (from, to) pairs."""
    return "".join(f'[[connections]]\nfrom = "{a}"\nto = "{b}"\n\n' for a, b in links)


#: the closed loop plant -> controller -> plant of a scenario file (TOML)
CLOSED_LOOP_CONNECTIONS = toml_connections(
    ("plant.theta_measured", "controller.theta_measured"),
    ("controller.steer_command", "plant.steer_command"),
    ("controller.wheel_speed_command", "plant.wheel_speed_command"))

#: the closed loop with a sensor FMU (component ``sensor``) in the lean connection (TOML)
SENSOR_LOOP_CONNECTIONS = toml_connections(
    ("plant.theta_measured", "sensor.u"), ("sensor.y", "controller.theta_measured"),
    ("controller.steer_command", "plant.steer_command"),
    ("controller.wheel_speed_command", "plant.wheel_speed_command"))

#: the source of the faulty sensor FMU: y = u, NaN from nan_time on
SENSOR_SOURCE = Path(__file__).with_name("fmus") / "bikefmu_faulty_sensor.py"


def build_faulty_sensor(out_dir: Path) -> Path:
    """``out_dir/FaultySensor.fmu`` built from :data:`SENSOR_SOURCE`."""
    import uuid

    from slave_fmus import build_fmu

    return build_fmu(
        slave_module=SENSOR_SOURCE.stem, slave_source=SENSOR_SOURCE.read_bytes(), sources={},
        fmu_name="FaultySensor.fmu", out_dir=out_dir,
        guid_namespace=uuid.uuid5(uuid.NAMESPACE_URL, "bikefmu:tests:FaultySensor"),
        units={"u": "rad", "y": "rad", "nan_time": "s"}, dependencies={"y": ("u",)})


#: an uncontrolled slow bicycle that falls within 10 s (scenario file, TOML)
FALLING_BICYCLE = """\
description = "uncontrolled slow bicycle"
[components.plant]
type = "plant"
start = { theta0 = 0.05, wheel_speed_command = 5.0 }
[experiment]
stop = 10.0
step = 0.02
"""


def load_reference(name: str) -> dict:
    """The JSON reference file ``tests/data/name``."""
    return json.loads((REFERENCE / name).read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def meijaard_reference() -> dict:
    """Meijaard et al. (2007) benchmark: parameters, linear matrices, eigenvalues, speeds."""
    return load_reference("meijaard_2007_benchmark.json")


@pytest.fixture(scope="session")
def basu_mandal_reference() -> dict:
    """Basu-Mandal et al. (2007) Table 1 state, converted to this project's convention."""
    return load_reference("basu_mandal_2007_table1.json")


def read_sidecar(csv: Path) -> dict:
    """The JSON sidecar ``NAME.json`` of a result CSV ``NAME.csv`` (of a ``.part`` file: its
    ``NAME.csv.PID-TOKEN.json``), as it is on disk."""
    return json.loads(Path(csv).with_suffix(".json").read_text(encoding="utf-8"))


def read_by_every_reader(csv: Path, *, numeric: bool = False) -> np.ndarray:
    """Read a CSV file of the project with ``numpy.genfromtxt(names=True, delimiter=",")``,
    the csv module, pandas (when installed) and, for a file of numbers only (``numeric``: a
    run's CSV), ``fmpy.util.read_csv``; assert that they agree on the column names, the
    number of rows and (fmpy) every number; return genfromtxt's array (``dtype=None``: integer
    columns, Booleans 0/1 among them, as int64, text as str)."""
    import csv as csv_module

    data = np.genfromtxt(csv, names=True, delimiter=",", dtype=None, encoding="utf-8",
                         deletechars="", ndmin=1)
    names = list(data.dtype.names)
    with open(csv, newline="", encoding="utf-8") as fh:
        rows = list(csv_module.reader(fh))
    assert rows[0] == names and all(len(r) == len(names) for r in rows[1:])
    assert len(rows) - 1 == len(data)
    try:
        import pandas
    except ImportError:
        pass
    else:
        frame = pandas.read_csv(csv)
        assert list(frame.columns) == names and len(frame) == len(data)
    if numeric:
        from fmpy.util import read_csv
        traj = read_csv(csv)
        assert list(traj.dtype.names) == names and len(traj) == len(data)
        for name in names:
            np.testing.assert_array_equal(traj[name], data[name].astype(float))
    return data


@pytest.fixture(scope="session")
def project_fmu_cache(tmp_path_factory):
    """Build the project FMUs once per session into a fresh cache (BIKEFMU_CACHE), or into
    ``$BIKEFMU_TEST_CACHE`` if set: a cache kept across sessions (the mutation runs,
    tests/mutation.py, start one session per mutant)."""
    kept = os.environ.get("BIKEFMU_TEST_CACHE")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BIKEFMU_CACHE", kept or str(tmp_path_factory.getbasetemp() / "bikefmu-cache"))
        yield


@pytest.fixture
def fmu_instance():
    """factory(path, name=..., unzipdir=...) -> a FmuInstance (tests/fmu_instance.py) of the FMU
    at path; every instance made is freed at teardown."""
    from fmu_instance import FmuInstance

    made = []

    def factory(path, **kwargs):
        inst = FmuInstance(path, **kwargs)
        made.append(inst)
        return inst

    yield factory
    for inst in made:
        inst.free()


@pytest.fixture(scope="session")
def fmusim(tmp_path_factory) -> Path:
    """fmusim (the Reference FMUs' simulator, tests/hosts/fmusim), built once per session."""
    from hosts import HOSTS, build_fmusim

    return build_fmusim(HOSTS / "fmusim" / "build.sh", tmp_path_factory.mktemp("fmusim"))


@pytest.fixture(scope="session")
def fmi_edge(tmp_path_factory) -> Path:
    """The driver of hostile FMI calls (tests/hosts/fmi_edge.c), compiled once per session."""
    from hosts import build_edge_driver

    from fmukit.source_fmu import fmi2_headers
    return build_edge_driver(tmp_path_factory.mktemp("fmi_edge"), fmi2_headers())


@pytest.fixture(scope="session")
def probe_fmu(tmp_path_factory):
    """Probe.fmu (tests/fmus/bikefmu_probe.py): Real, Integer and Boolean variables, faults
    on demand."""
    from slave_fmus import build_fmu

    source = Path(__file__).with_name("fmus") / "bikefmu_probe.py"
    return build_fmu(
        slave_module=source.stem, slave_source=source.read_bytes(), sources={},
        fmu_name="Probe.fmu", out_dir=tmp_path_factory.mktemp("probe"),
        guid_namespace=uuid.uuid5(uuid.NAMESPACE_URL, "bikefmu:tests:Probe"),
        units={name: "s" for name in ("fault_time", "error_time", "step_error_time")}
        | {"u": "rad", "y": "rad", "fault_value": "rad", "echo": "1"},
        dependencies={"y": ("u",), "steps": (), "broken": (), "echo": ("ticks", "flag")})


@pytest.fixture
def sigint_after(monkeypatch):
    """arm(seconds): SIGINT to this process that long after the next stepping loop of the
    master set up its SIGINT flag (the FMUs may have needed a build before); later runs are
    not interrupted; the timer is cancelled at teardown."""
    from cosim.engine import master

    timers = []

    def arm(seconds: float) -> None:
        class Flag(master._SigintFlag):
            def __enter__(self):
                flag = super().__enter__()
                if not timers:
                    timers.append(threading.Timer(seconds, os.kill,
                                                  (os.getpid(), signal.SIGINT)))
                    timers[-1].start()
                return flag
        monkeypatch.setattr(master, "_SigintFlag", Flag)

    yield arm
    for timer in timers:
        timer.cancel()


def probe_loop(probe_fmu: Path, start: dict, *, in_loop: bool = True,
               coupling: str = "feedthrough", outputs: list[str] | None = None,
               stop: float = 1.0, extra: str = "",
               order: tuple[str, ...] = ("probe", "controller", "plant")) -> str:
    """A scenario (TOML) of the plant under the linear law with the probe FMU reading the
    lean: between the plant and the controller (``in_loop``) or only watching it, stopped by
    the plant's fall as the shipped scenarios are.  ``start``:
    the probe's start values; ``outputs``: the recorded variables (default: every one);
    ``extra``: more components and connections (TOML); ``order``: the gauss-seidel order."""
    values = ", ".join(f"{k} = {v!r}" for k, v in start.items())
    lean = ("probe.y" if in_loop else "plant.theta_measured", "controller.theta_measured")
    visits = f"\norder = {json.dumps(list(order))}" if coupling == "gauss-seidel" else ""
    recorded = f"\n[outputs]\nvariables = {json.dumps(outputs)}" if outputs else ""
    return (f"""
[components.plant]
type = "plant"
start = {{ theta0 = 0.02, gyro_drift = 0.02, integrator = "rk4" }}
[components.probe]
fmu = "{probe_fmu.as_posix()}"
start = {{ {values} }}
[components.controller]
type = "controller"
start = {{ law = "linear", c1 = -4.0, c0 = 0.0, omega0 = 7.0 }}
""" + toml_connections(("plant.theta_measured", "probe.u"), lean,
                       ("controller.steer_command", "plant.steer_command"),
                       ("controller.wheel_speed_command", "plant.wheel_speed_command")) + f"""
{extra}
[experiment]
stop = {stop!r}
step = 0.01
coupling = "{coupling}"
stop_when = ["plant.fallen"]{visits}{recorded}
""")
