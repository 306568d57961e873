"""Both native FMUs (scenarios/modified_straight_native.toml) in third-party engines.

The SSP export of the scenario runs in the ecos CLI with no libpython in the process (no
LD_PRELOAD: nothing of Python is needed) and in libcosim, each in a subprocess
(tests/engines.py), against ``cosim.simulate`` with coupling "jacobi", 2 s at 10 ms
(the comparisons of tests/test_engines.py: 1e-15 rad for libcosim, which samples the
controller's output in another rounding order (1.1e-16 measured), the CSV's 6 decimals for ecos).
"""

import os
import subprocess
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from engines import (
    CSV_ATOL,
    LIBCOSIM_ATOL,
    EngineCrashWarning,
    ecos_binary,
    read_ecos_csv,
    run_engine,
)

from cosim import ExportWarning, load_scenario, resolve_scenario, simulate, write_ssp
from cosim.export.ssp import PARAMETER_SET

STOP, STEP = 2.0, 0.01
N = round(STOP / STEP)
COMPARED = ["plant.theta", "plant.delta", "plant.theta_measured", "controller.intercept"]


@pytest.fixture(scope="module")
def run(project_fmu_cache, tmp_path_factory):
    work = tmp_path_factory.mktemp("native_engines")
    scenario = load_scenario(resolve_scenario("modified_straight_native"),
                             {"experiment.coupling": "jacobi", "experiment.stop": STOP})
    with warnings.catch_warnings():  # Jacobi without delays: nothing is lost in the export
        warnings.simplefilter("error", ExportWarning)
        ssp = write_ssp(scenario, work / "modified_straight_native.ssp")
    reference = simulate(scenario)
    assert reference.status == "ok" and len(reference) == N + 1
    assert np.max(np.abs(reference["plant.theta"])) > 0.01  # a run worth comparing
    return SimpleNamespace(ssp=ssp, work=work,
                           reference={v: reference[v] for v in ["time", *COMPARED]})


#: runs of each engine: a crash at exit (seen with Python FMUs) must show
REPEATS = 20


def test_ecos_cli_runs_the_native_fmus_without_python(run):
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    first = None
    for k in range(REPEATS):
        work = run.work / f"ecos-cli-{k}"
        work.mkdir()
        proc = subprocess.run(
            [str(ecos_binary(work)), "simulate", "--path", str(run.ssp), "--stopTime",
             repr(STOP), "--stepSize", repr(STEP), "--noParallel", "--parameterSet",
             PARAMETER_SET], capture_output=True, text=True, timeout=300, cwd=work, env=env,
            check=False)
        assert proc.returncode == 0, (k, (proc.stdout + proc.stderr)[-2000:])
        (csv_file,) = work.glob("*.csv")
        data = read_ecos_csv(csv_file, COMPARED)
        first = first or data
        assert all(np.array_equal(data[v], first[v]) for v in ["time", *COMPARED]), k
    assert np.max(np.abs(first["time"] - run.reference["time"][:N])) <= 1e-12  # none at stop
    for v in COMPARED:
        assert np.max(np.abs(first[v] - run.reference[v][:N])) <= CSV_ATOL, v


def test_libcosim_runs_the_native_fmus_like_the_jacobi_master(run):
    warnings.simplefilter("error", EngineCrashWarning)  # no crash tolerated, not even once
    for k in range(REPEATS):
        data = run_engine("libcosim", run.ssp, COMPARED, run.work / f"libcosim-{k}", stop=STOP,
                          step=STEP)
        for v in COMPARED:
            assert np.max(np.abs(data[v] - run.reference[v])) <= LIBCOSIM_ATOL, (k, v)
