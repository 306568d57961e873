"""``fmpy compile NATIVE.fmu``, as docs/tutorials/other-tools.md says, rebuilds each native
FMU's binary from its ``sources/`` (FMPy's CMake project): checked on a copy whose shipped
binary was replaced by bytes that cannot load, so only a rebuilt library passes; the rebuilt
FMU gives the shipped FMU's results bit for bit."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import require_tool
from fmpy import simulate_fmu

from cosim import project_fmu
from fmu_controller.variables import LAW
from fmu_plant.fmu.variables import INTEGRATOR

pytestmark = [pytest.mark.usefixtures("project_fmu_cache"), pytest.mark.compiler, pytest.mark.slow]

RUNS = {
    "SteeringControllerNative": {
        "start_values": {"law": LAW.value("modified"), "c1": -2.0, "c0": 0.05, "omega0": 12.0,
                         "eps": 0.3, "theta_measured": 0.02},
        "output": ["steer_command", "intercept"]},
    "BicyclePlantNative": {
        "start_values": {"integrator": INTEGRATOR.value("rk4"), "theta0": 0.05, "steer_command": 0.05,
                         "wheel_speed_command": 15.0, "noise_std": 0.002, "seed": 4711},
        "output": ["theta", "delta", "theta_measured"]},
}


def _with_unloadable_binary(fmu: Path, out: Path) -> Path:
    """A copy of ``fmu`` whose linux64 library is text, not a shared object."""
    binary = f"binaries/linux64/{fmu.stem}.so"
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        assert binary in zin.namelist()
        for item in zin.infolist():
            zout.writestr(item, b"not a library" if item.filename == binary else zin.read(item))
    return out


@pytest.mark.parametrize("name", sorted(RUNS))
def test_fmpy_compile_rebuilds_the_binary_from_the_sources(tmp_path, name):
    require_tool("cmake", "pip install cmake: FMPy's build needs it")
    shipped = project_fmu(name)
    fmu = _with_unloadable_binary(shipped, tmp_path / shipped.name)
    run = {"stop_time": 1.0, "output_interval": 0.01, **RUNS[name]}
    with pytest.raises(Exception, match="Failed to load shared library"):  # as it is, it cannot run
        simulate_fmu(str(fmu), **run)
    proc = subprocess.run([sys.executable, "-m", "fmpy.cli", "compile", str(fmu)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    rebuilt, reference = simulate_fmu(str(fmu), **run), simulate_fmu(str(shipped), **run)
    for variable in RUNS[name]["output"]:
        np.testing.assert_array_equal(rebuilt[variable], reference[variable], err_msg=variable)
    assert np.ptp(reference[RUNS[name]["output"][0]]) > 1e-3
