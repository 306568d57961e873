"""Both native FMUs (scenarios/modified_straight_native.toml) in third-party engines.

The SSP export of the scenario runs in the ecos CLI with no libpython in the process (no
LD_PRELOAD: nothing of Python is needed) and in libcosim, each in a subprocess
(tests/engines.py), against ``cosim.simulate`` with coupling "jacobi", 2 s at 10 ms
(the comparisons of tests/test_engines.py: LIBCOSIM_ATOL for libcosim, whose steps
t(k+1) - t(k) differ from h by an ulp, and bit for bit against a Jacobi loop in FMPy that steps
as libcosim does; the CSV's 6 decimals for ecos).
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
    libcosim_steps,
    read_ecos_csv,
    run_engine,
)
from fmu_instance import FmuInstance

from cosim import ExportWarning, load_scenario, resolve_scenario, simulate, write_ssp
from cosim.export.ssp import PARAMETER_SET

pytestmark = [pytest.mark.third_party_engine, pytest.mark.slow]

STOP, STEP = 2.0, 0.01
N = round(STOP / STEP)
COMPARED = ["plant.theta", "plant.delta", "plant.theta_measured", "controller.intercept"]


def _jacobi_stepped_as_libcosim(scenario) -> dict[str, np.ndarray]:
    """The scenario's Jacobi co-simulation in FMPy, every connection passed before the step,
    with libcosim's communication points and steps (``libcosim_steps``): COMPARED at t = 0
    and after each step."""
    fmus = {n: FmuInstance(c.fmu, n).init(c.start) for n, c in scenario.components.items()}
    samples = {v: [] for v in COMPARED}

    def record():
        for v in COMPARED:
            component, variable = v.split(".")
            samples[v].append(fmus[component].get(variable)[0])

    record()
    for t, h in libcosim_steps(STOP, STEP):
        values = [(c, fmus[c.src].get(c.src_var)[0]) for c in scenario.connections]
        for c, value in values:
            fmus[c.dst].set(**{c.dst_var: value})
        for fmu in fmus.values():
            fmu.step(t, h)
        record()
    for fmu in fmus.values():
        fmu.free()
    return {v: np.array(x) for v, x in samples.items()}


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
                           reference={v: reference[v] for v in ["time", *COMPARED]},
                           as_libcosim=_jacobi_stepped_as_libcosim(scenario))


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
            assert np.array_equal(data[v], run.as_libcosim[v]), (k, v)
    # the loop stepping as libcosim does is the Jacobi master but for the steps
    assert [h for _, h in libcosim_steps(STOP, STEP)] != [STEP] * N
    assert max(np.max(np.abs(run.as_libcosim[v] - run.reference[v])) for v in COMPARED) > 0
