"""The NaN failure path of a run, with real FMUs: a faulty sensor FMU (tests/fmus) between the
plant and the controller turns NaN mid-run.

The run stops at the first communication point with a NaN, keeps every row up to it (the same
rows as a run whose sensor never fails), records the reason and time in the metadata and the
CSV header; ``bikefmu run`` exits 1; a sweep records the run as a failed row and carries on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SENSOR_LOOP_CONNECTIONS as CONNECTIONS
from conftest import build_faulty_sensor, read_sidecar

from cosim import load_scenario, simulate, studies
from cosim.cli import main

NAN_TIME = 0.245  # s: the sensor's output is NaN from the step ending at t = 0.25 s on
FAIL_TIME = 0.25
H = 0.01

SCENARIO = """\
description = "linear law with a lean sensor that fails (NaN) at nan_time"

[components.plant]
type = "plant"
start = {{ theta0 = 0.02, gyro_drift = 0.02, integrator = "rk4" }}

[components.sensor]
fmu = "{fmu}"
start = {{ nan_time = {nan_time} }}

[components.controller]
type = "controller"
start = {{ law = "linear", c1 = -4.0, c0 = 0.0, omega0 = 7.0 }}

{connections}
[experiment]
stop = 1.0
step = {h}

[outputs]
variables = ["plant.theta", "plant.delta", "sensor.y", "controller.steer_command"]
"""

pytestmark = pytest.mark.usefixtures("project_fmu_cache")


@pytest.fixture(scope="module")
def sensor_fmu(tmp_path_factory):
    return build_faulty_sensor(tmp_path_factory.mktemp("sensor"))


@pytest.fixture
def scenario(tmp_path, sensor_fmu):
    def write(nan_time=NAN_TIME, name="faulty_sensor"):
        path = tmp_path / f"{name}.toml"
        path.write_text(SCENARIO.format(fmu=sensor_fmu.as_posix(), nan_time=nan_time, h=H,
                                       connections=CONNECTIONS))
        return path
    return write


def test_nan_mid_run_stops_and_keeps_the_rows_before_it(scenario):
    res = simulate(load_scenario(scenario()))
    ref = simulate(load_scenario(scenario(nan_time=100.0, name="sound_sensor")))
    assert ref.status == "ok" and len(ref) == 101
    assert res.status == "failed"
    assert res.fail_time == pytest.approx(FAIL_TIME, abs=1e-12)
    assert res.reason == f"NaN in sensor.y, controller.steer_command at t = {FAIL_TIME!r} s"
    n = round(FAIL_TIME / H) + 1  # rows at t = 0, h, ..., fail time
    assert len(res) == n and res["time"][-1] == pytest.approx(FAIL_TIME, abs=1e-12)
    for col in ("plant.theta", "plant.delta", "sensor.y", "controller.steer_command"):
        assert np.all(np.isfinite(res[col][:-1])), col
        # up to the failure the run is the run with a sound sensor
        np.testing.assert_array_equal(res[col][:-1], ref[col][:n - 1])
    assert math.isnan(res["sensor.y"][-1]) and math.isnan(res["controller.steer_command"][-1])
    assert res["plant.theta"][-1] == ref["plant.theta"][n - 1]  # the plant stepped normally


def test_nan_run_exits_1_with_every_row_in_the_csv(scenario, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(scenario()), "--output-dir", str(out)]) == 1
    err = capsys.readouterr().err
    assert "failed at t =" in err and "NaN in sensor.y" in err
    header = read_sidecar(out / "faulty_sensor.csv")
    assert header["status"] == "failed" and header["reason"].startswith("NaN in sensor.y")
    assert header["fail_time"] == pytest.approx(FAIL_TIME, abs=1e-12)
    data = np.genfromtxt(out / "faulty_sensor.csv", delimiter=",", names=True, ndmin=1)
    assert header["rows"] == len(data) == round(FAIL_TIME / H) + 1
    assert data["time"][-1] == pytest.approx(FAIL_TIME, abs=1e-12)
    assert np.isnan(data["sensory"][-1]) and np.all(np.isfinite(data["sensory"][:-1]))
    assert (out / "faulty_sensor.png").exists()


@pytest.mark.slow
def test_sweep_records_the_nan_run_as_a_failed_row_and_carries_on(scenario):
    key = "components.sensor.start.nan_time"
    rows = studies.run_grid(scenario(), {key: [NAN_TIME, 100.0]}, workers=1, progress=False)
    assert [r[key] for r in rows] == [NAN_TIME, 100.0]
    failed, ok = rows
    assert failed["status"] == "failed" and "NaN in sensor.y" in failed["reason"]
    assert failed["fail_time"] == pytest.approx(FAIL_TIME, abs=1e-12)
    assert ok["status"] == "ok" and ok["max_abs_theta"] < 0.1
