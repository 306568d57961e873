"""Every FMU in native (non-Python) hosts: a clean exit, FMPy's numbers, hostile calls.

* fmusim (the Reference FMUs' simulator, tests/hosts/fmusim) runs each FMU 20 times: every
  run exits 0 and writes FMPy's result digit for digit (fmusim prints 16 significant digits).
  The Python FMUs run with libpython preloaded; the native FMUs with nothing of Python in the
  process, also driven by an input file (``--input-file``).
* ``tests/hosts/fmi_edge.c`` makes the calls that crashed pythonfmu's own export library:
  fmi2DeSerializeFMUstate with bytes that are not a state (then fmi2FreeInstance alone),
  fmi2Instantiate with a NULL, empty, non-file or missing resource location,
  fmi2FreeFMUstate (the caller's pointer cleared, NULL accepted); then a valid instance of the
  same FMU runs in the same process.
"""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmu_instance import fmi_start_values
from hosts import fmpy_input, fmpy_rows, read_csv, run_edge, run_fmusim, write_input

from cosim.project import CONTROLLER, NATIVE_CONTROLLER, NATIVE_PLANT, PLANT, project_fmu

pytestmark = [
    pytest.mark.usefixtures("project_fmu_cache"),
    pytest.mark.native_host,
    pytest.mark.compiler,
    pytest.mark.slow,
]

RUNS = 20
STOP, INTERVAL = 2.0, 0.01
#: start values of each FMU's runs: a lean that falls (plant), an adapting intercept
START = {
    PLANT: {"integrator": "rk4", "theta0": 0.02},
    NATIVE_PLANT: {"integrator": "rk4", "theta0": 0.02},
    CONTROLLER: {"law": "modified", "theta_measured": 0.03},
    NATIVE_CONTROLLER: {"law": "modified", "theta_measured": 0.03},
}
PYTHON = {PLANT: True, CONTROLLER: True, NATIVE_PLANT: False, NATIVE_CONTROLLER: False}


def _fmpy(name: str, **kwargs) -> list[list[str]]:
    result = simulate_fmu(str(project_fmu(name)), stop_time=STOP, output_interval=INTERVAL,
                          start_values=fmi_start_values(project_fmu(name), START[name]),
                          **kwargs)
    return fmpy_rows(result)


@pytest.mark.parametrize("name", [PLANT, CONTROLLER, NATIVE_PLANT])
def test_fmusim_runs_exit_cleanly_with_fmpys_result(fmusim, tmp_path, name):
    """20 runs: exit status 0 every time (pythonfmu's own library: 139 or 134 in about half
    of the plant's runs) and FMPy's result; the plant falls at about 1 s (the last step is
    refused), the native plant runs with no libpython in the process."""
    fmu, expected = project_fmu(name), _fmpy(name)
    statuses, outputs = [], set()
    for k in range(RUNS):
        out = tmp_path / f"run{k}.csv"
        proc = run_fmusim(fmusim, fmu, out, stop=STOP, interval=INTERVAL, start=START[name],
                          python=PYTHON[name])
        statuses.append(proc.returncode)
        outputs.add(out.read_bytes() if out.exists() else b"")
        assert proc.returncode == 0, (k, statuses, proc.stderr[-2000:])
    assert len(outputs) == 1
    assert read_csv(tmp_path / "run0.csv") == expected
    assert len(expected) > 100


@pytest.mark.parametrize("name, signals, start", [
    (NATIVE_CONTROLLER, lambda t: {"theta_measured": 0.05 * np.sin(2.0 * t),
                                   "delta_measured": 0.01 * np.cos(3.0 * t)},
     {"law": "modified", "eps": 0.05}),
    (NATIVE_PLANT, lambda t: {"steer_torque_input": 0.2 * np.sin(4.0 * t),
                              "drive_torque": 0.5 * np.cos(t)},
     {"integrator": "rk4", "mode": "torque", "theta0": 0.01, "phi_r_dot0": 15.0}),  # self-stable
])
def test_native_fmus_in_fmusim_with_an_input_file(fmusim, tmp_path, name, signals, start):
    """The inputs at every communication point, from a file: FMPy's result with the same
    input (no libpython in fmusim's process)."""
    t = np.arange(0.0, STOP + INTERVAL / 2, INTERVAL)
    inputs = signals(t)
    out = tmp_path / "out.csv"
    proc = run_fmusim(fmusim, project_fmu(name), out, stop=STOP, interval=INTERVAL, start=start,
                      input_file=write_input(tmp_path / "input.csv", t, inputs))
    assert proc.returncode == 0, proc.stderr[-2000:]
    expected = fmpy_rows(simulate_fmu(str(project_fmu(name)), stop_time=STOP,
                                      output_interval=INTERVAL,
                                      start_values=fmi_start_values(project_fmu(name), start),
                                      input=fmpy_input(t, inputs)))
    got = read_csv(out)
    assert got == expected and len(got) == len(t) + 1
    column = np.array([float(row[1]) for row in got[1:]])
    assert np.ptp(column) > 1e-3  # the input moves the output


# --- hostile calls ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def unpacked(tmp_path_factory):
    """name -> the FMU's directory (unzipped)."""
    dirs = {}
    for name in (PLANT, CONTROLLER, NATIVE_PLANT, NATIVE_CONTROLLER):
        dirs[name] = tmp_path_factory.mktemp(name)
        with zipfile.ZipFile(project_fmu(name)) as zf:
            zf.extractall(dirs[name])
    return dirs


def _edge(fmi_edge, unpacked, name, case):
    status, values, stderr = run_edge(fmi_edge, case, unpacked[name], name,
                                      python=PYTHON[name])
    assert status == 0, (case, status, stderr[-2000:])
    assert values["done"] == 1  # a valid instance ran afterwards in the same process
    return values


ALL = [PLANT, CONTROLLER, NATIVE_PLANT, NATIVE_CONTROLLER]


@pytest.mark.parametrize("name", ALL)
def test_deserializing_bytes_that_are_not_a_state_is_an_error(fmi_edge, unpacked, name):
    values = _edge(fmi_edge, unpacked, name, "deserialize")
    assert values["deserialize_junk"] == values["deserialize_empty"] == 3  # fmi2Error
    assert values["junk_state_null"] == 1
    assert values["step_after"] == 0  # the instance steps on


@pytest.mark.parametrize("name", ALL)
def test_free_instance_after_a_failed_deserialization(fmi_edge, unpacked, name):
    values = _edge(fmi_edge, unpacked, name, "deserialize_free")
    assert values["deserialize_junk"] == 3


@pytest.mark.parametrize("name", ALL)
def test_free_fmu_state_clears_the_pointer_and_accepts_null(fmi_edge, unpacked, name):
    values = _edge(fmi_edge, unpacked, name, "freestate")
    assert values["get_state"] == 0 and values["state_null"] == 0
    assert values["free_state"] == 0 and values["freed_null"] == 1
    assert values["free_null_state"] == values["free_null_argument"] == 0


@pytest.mark.parametrize("name", [PLANT, CONTROLLER])
def test_bad_resource_locations_give_no_instance(fmi_edge, unpacked, name):
    values = _edge(fmi_edge, unpacked, name, "location")
    for key in ("null", "empty", "http", "missing"):
        assert values[f"location_{key}_null"] == 1, key


@pytest.mark.parametrize("name", [NATIVE_PLANT, NATIVE_CONTROLLER])
def test_native_fmus_need_no_resources(fmi_edge, unpacked, name):
    """They read nothing from resources/: any location, even none, gives a working instance."""
    values = _edge(fmi_edge, unpacked, name, "location")
    for key in ("null", "empty", "http", "missing"):
        assert values[f"location_{key}_null"] == 0, key
