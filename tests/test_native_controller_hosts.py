"""SteeringControllerNative.fmu in co-simulation hosts: this project's master, libcosim, ecos.

* Closed loop (cosim.simulate, the shipped modified-law straight-running scenario):
  plant + native controller equals plant + Python controller to 1e-12.
* libcosimpy and the ecos CLI load the FMU with no libpython in the process (no LD_PRELOAD),
  each in a child process (an engine crash fails one test only); their outputs are checked
  against fmu_controller.laws.  The engine steps the controller with theta_measured held at a
  constant start value, so the reference is the exact held-input solution step after step.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmu_instance import fmi_start_values

from cosim import load_scenario, simulate
from cosim.project import NATIVE_CONTROLLER, project_fmu
from fmu_controller.laws import ControlLaw, advance_intercept, steer_command
from fmu_controller.variables import LAW

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT = 120  # s per engine run

#: the held input and parameters of the engine runs: crosses from |u| < 1 into saturation
THETA = 0.01
PARAMS = {"law": "modified", "c1": -2.0, "c0": 0.05, "omega0": 12.0, "eps": 0.3,
          "delta1": 0.05, "delta_star": 0.02, "steer_limit": 0.12}
STEP, STOP = 0.01, 1.0


def reference(n_steps: int) -> dict[str, np.ndarray]:
    """intercept and steer_command after 0..n_steps steps of STEP with theta held at THETA."""
    law = ControlLaw(**PARAMS)
    c0 = [law.c0]
    for _ in range(n_steps):
        c0.append(advance_intercept(law, c0[-1], THETA, STEP))
    c0 = np.array(c0)
    return {"intercept": c0,
            "steer_command": np.array([steer_command(law, THETA, c) for c in c0])}


def check_reference_covers_the_law():
    ref = reference(round(STOP / STEP))
    u = (PARAMS["c1"] * THETA + ref["intercept"] - PARAMS["delta_star"]) / PARAMS["delta1"]
    assert np.any(np.abs(u) < 1) and np.any(np.abs(u) > 1)
    assert np.max(ref["steer_command"]) == PARAMS["steer_limit"]  # the clip is active


@pytest.fixture(scope="module")
def native_fmu(project_fmu_cache) -> Path:
    return project_fmu(NATIVE_CONTROLLER)


def no_preload_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}


# --- closed loop ---------------------------------------------------------------------------

@pytest.mark.parametrize("coupling", ["feedthrough", "jacobi"])
def test_closed_loop_equals_the_python_controller(project_fmu_cache, coupling):
    results = {}
    for ctype in ("controller", "native_controller"):
        scenario = load_scenario(ROOT / "scenarios" / "modified_straight.toml", {
            "experiment.stop": 5.0, "experiment.coupling": coupling,
            "components.controller.type": ctype})
        results[ctype] = simulate(scenario).data
    python, native = results["controller"], results["native_controller"]
    assert python.dtype.names == native.dtype.names and len(python) == 501
    for name in python.dtype.names:
        np.testing.assert_allclose(native[name], python[name], rtol=0, atol=1e-12, err_msg=name)
    assert np.ptp(python["controller.intercept"]) > 1e-3  # the modified law really adapts
    assert np.ptp(python["plant.theta"]) > 1e-3


# --- libcosim -------------------------------------------------------------------------------

LIBCOSIM_SCRIPT = r"""
import json, sys
import numpy as np
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

fmu, out, params, theta, step, n = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]), int(sys.argv[6])
log_output_level(CosimLogLevel.WARNING)
execution = CosimExecution.from_step_size(step_size=round(step * 1e9))
index = execution.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name="controller"))
vr = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
for name, value in params.items():  # the Enumeration law as its item's value
    if isinstance(value, int):
        execution.integer_initial_value(index, vr[name], value)
    else:
        execution.real_initial_value(index, vr[name], value)
execution.real_initial_value(index, vr["theta_measured"], theta)
outputs = [vr["intercept"], vr["steer_command"], vr["wheel_speed_command"]]
rows = []
for k in range(n):
    assert execution.step(), k
    rows.append(observer.last_real_values(index, outputs))
np.save(out, np.array(rows))
print("modules", sorted(m for m in sys.modules if m.startswith("bikefmu")))
"""


@pytest.mark.third_party_engine
def test_runs_in_libcosim(native_fmu, tmp_path):
    check_reference_covers_the_law()
    n = round(STOP / STEP)
    out = tmp_path / "libcosim.npy"
    # libcosim ignores FMI 2.0 Enumerations: law stays at the FMU's start value, the law given
    assert PARAMS["law"] == ControlLaw().law
    settable = {k: v for k, v in PARAMS.items() if k != "law"}
    proc = subprocess.run(
        [sys.executable, "-c", LIBCOSIM_SCRIPT, str(native_fmu), str(out),
         json.dumps(fmi_start_values(native_fmu, settable)),
         repr(THETA), repr(STEP), str(n)],
        capture_output=True, text=True, timeout=TIMEOUT, cwd=tmp_path, env=no_preload_env(),
        check=False)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    assert "modules []" in proc.stdout  # no Python module of the project ran in the host
    rows = np.load(out)
    ref = reference(n)
    assert rows.shape == (n, 3)
    # libcosim's step is an integer number of nanoseconds: h = 0.01 exactly representable
    np.testing.assert_allclose(rows[:, 0], ref["intercept"][1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[:, 1], ref["steer_command"][1:], rtol=0, atol=1e-12)
    assert np.all(rows[:, 2] == PARAMS["omega0"])


# --- the ecos CLI (a native host) -------------------------------------------------------------

def ssd(fmu_name: str) -> str:
    """A one-component SSD with the parameter set "native" (PARAMS and the held input)."""
    values = dict(PARAMS, law=LAW.value(PARAMS["law"]), theta_measured=THETA)
    parameters = "\n".join(  # the Enumeration law as ssv:Integer of its item's value
        f'          <ssv:Parameter name="{name}"><ssv:{"Integer" if isinstance(v, int) else "Real"}'
        f' value="{v}"/></ssv:Parameter>' for name, v in values.items())
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" name="native" version="1.0">
  <ssd:System name="native">
    <ssd:Elements>
      <ssd:Component name="controller" source="resources/{fmu_name}">
        <ssd:Connectors>
          <ssd:Connector name="theta_measured" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="steer_command" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="intercept" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
      <ssv:ParameterSet version="1.0" name="native"><ssv:Parameters>
{parameters}
      </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
  </ssd:System>
</ssd:SystemStructureDescription>
"""


def ecos_cli(work: Path) -> Path:
    """The ecos binary of the ecospy wheel with its run bit (a copy beside its libraries)."""
    ecospy = pytest.importorskip("ecospy", reason="ecospy (the interop extra) runs the SSP")
    binaries = Path(ecospy.__file__).parent / "binaries"
    if os.access(binaries / "ecos", os.X_OK):
        return binaries / "ecos"
    copy = shutil.copytree(binaries, work / "ecos-binaries")
    for name in ("ecos", "proxyfmu"):
        (copy / name).chmod((copy / name).stat().st_mode | stat.S_IXUSR)
    return copy / "ecos"


@pytest.mark.third_party_engine
def test_runs_in_the_ecos_cli_without_preload(native_fmu, tmp_path):
    check_reference_covers_the_law()
    system = tmp_path / "system"
    (system / "resources").mkdir(parents=True)
    shutil.copy(native_fmu, system / "resources" / native_fmu.name)
    (system / "SystemStructure.ssd").write_text(ssd(native_fmu.name), encoding="utf-8")
    work = tmp_path / "run"
    work.mkdir()
    proc = subprocess.run(
        [str(ecos_cli(tmp_path)), "simulate", "--path", str(system), "--stopTime", repr(STOP),
         "--stepSize", repr(STEP), "--parameterSet", "native", "--noParallel"],
        capture_output=True, text=True, timeout=TIMEOUT, cwd=work, env=no_preload_env(),
        check=False)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    (csv_file,) = work.glob("*.csv")
    with csv_file.open(newline="") as f:
        rows = list(csv.DictReader(f, skipinitialspace=True))
    n = len(rows)
    assert n >= round(STOP / STEP)  # one row per step (the last one may be missing)
    ref = reference(n - 1)
    assert [int(r["iterations"]) for r in rows] == list(range(n))
    for name in ("intercept", "steer_command"):
        got = np.array([float(r[f"controller::{name}[REAL]"]) for r in rows])
        np.testing.assert_allclose(got, ref[name], rtol=0, atol=1e-6)  # the CSV keeps 6 decimals
    assert np.ptp(ref["intercept"][:n]) > 0.05
