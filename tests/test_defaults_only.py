"""Every FMU on the start values it declares: no start value set by the host.

The start values are the main job's settings (``scenarios/modified_straight.toml``), so

* ``fmpy simulate`` of each FMU exits 0: the plant alone (its steer held at 0) falls after
  about 1 s and the run ends there (fmi2Discard with fmi2Terminated), the controllers run the
  whole default experiment;
* fmusim (the Reference FMUs' simulator) with no ``--start-value`` exits 0, run after run, with
  FMPy's rows digit for digit (the native FMUs with nothing of Python in the process);
* the ecos CLI on the SSP of ``modified_straight_native`` gives the same CSV without
  ``--parameterSet`` as with it, and the Jacobi master's numbers.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from engines import CSV_ATOL, run_engine
from fmpy import read_model_description, simulate_fmu
from hosts import fmpy_rows, read_csv, run_fmusim

from cosim import load_scenario, resolve_scenario, simulate, write_ssp
from cosim.export.ssp import PARAMETER_SET
from cosim.project import CONTROLLER, NATIVE_CONTROLLER, NATIVE_PLANT, PLANT, project_fmu

pytestmark = [pytest.mark.usefixtures("project_fmu_cache"), pytest.mark.slow]

FMUS = (PLANT, CONTROLLER, NATIVE_PLANT, NATIVE_CONTROLLER)
PYTHON = {PLANT: True, CONTROLLER: True, NATIVE_PLANT: False, NATIVE_CONTROLLER: False}
#: the default experiment every FMU declares (fmukit.model_description.DEFAULT_EXPERIMENT), s
STOP, STEP = 10.0, 0.01
#: fmusim runs of each FMU: a crash at exit must show
RUNS = 5


def _starts(name: str) -> dict[str, str]:
    """{variable: start value as written in the model description} of an FMU, an
    Enumeration's as its item's name."""
    md = read_model_description(str(project_fmu(name)))

    def text(v) -> str:
        if v.type != "Enumeration":
            return v.start
        return next(item.name for item in v.declaredType.items if item.value == v.start)
    return {v.name: text(v) for v in md.modelVariables if v.start is not None}


def _same(text: str, value) -> bool:
    if isinstance(value, str):
        return text == value
    return float(text) == float(value)


@pytest.mark.parametrize("native", [False, True])
def test_the_start_values_are_the_main_jobs_settings(native):
    scenario = load_scenario(resolve_scenario("modified_straight"))
    plant, controller = (NATIVE_PLANT, NATIVE_CONTROLLER) if native else (PLANT, CONTROLLER)
    for component, name in (("plant", plant), ("controller", controller)):
        starts = _starts(name)
        start = scenario.components[component].start
        assert start, component
        for variable, value in start.items():
            assert _same(starts[variable], value), (component, variable, starts[variable], value)
    plant_starts, controller_starts = _starts(plant), _starts(controller)
    assert float(plant_starts["wheel_speed_command"]) == float(controller_starts["omega0"])
    assert float(plant_starts["steer_command"]) == 0.0
    assert _starts(NATIVE_PLANT) == _starts(PLANT)  # the twins declare the same starts
    assert _starts(NATIVE_CONTROLLER) == _starts(CONTROLLER)


def _fmpy_cli(name: str, out) -> subprocess.CompletedProcess:
    code = "import sys; from fmpy.cli import main; sys.argv[0] = 'fmpy'; main()"
    return subprocess.run([sys.executable, "-c", code, "simulate", str(project_fmu(name)),
                           "--output-file", str(out)], capture_output=True, text=True,
                          timeout=600, check=False)


@pytest.mark.parametrize("name", FMUS)
def test_fmpy_simulate_runs_each_fmu_on_its_defaults(tmp_path, name):
    out = tmp_path / "out.csv"
    proc = _fmpy_cli(name, out)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    rows = read_csv(out)
    header, last = rows[0], dict(zip(rows[0], rows[-1]))
    t_end = float(last["time"])
    if name in (PLANT, NATIVE_PLANT):
        assert 0.5 < t_end < 2.0, t_end  # it fell: the run ends at the refused step
        assert float(last["theta"]) > 0.9 and last["fallen"] in ("True", "1")
        assert float(rows[1][header.index("theta")]) == 0.02
    else:
        assert t_end == pytest.approx(STOP)  # the default experiment, to its end
        intercept = [float(row[header.index("intercept")]) for row in rows[1:]]
        assert intercept[0] == -0.1 and intercept[-1] != intercept[0]  # it adapts


@pytest.mark.native_host
@pytest.mark.compiler
@pytest.mark.parametrize("name", FMUS)
def test_fmusim_runs_each_fmu_on_its_defaults_with_fmpys_rows(fmusim, tmp_path, name):
    expected = fmpy_rows(simulate_fmu(str(project_fmu(name)), stop_time=STOP,
                                      output_interval=STEP))
    outputs = set()
    for k in range(RUNS):
        out = tmp_path / f"run{k}.csv"
        proc = run_fmusim(fmusim, project_fmu(name), out, stop=STOP, interval=STEP,
                          python=PYTHON[name])
        assert proc.returncode == 0, (k, proc.stderr[-2000:])
        outputs.add(out.read_bytes())
    assert len(outputs) == 1
    got = read_csv(tmp_path / "run0.csv")
    assert got[0] == expected[0] and got[1] == expected[1] and got[-1] == expected[-1]
    assert got == expected and len(got) > 100


@pytest.mark.third_party_engine
def test_the_ecos_cli_needs_no_parameter_set(tmp_path):
    stop = 5.0
    scenario = load_scenario(resolve_scenario("modified_straight_native"),
                             {"experiment.coupling": "jacobi", "experiment.stop": stop})
    ssp = write_ssp(scenario, tmp_path / "system.ssp")
    compared = ["plant.theta", "plant.delta", "plant.theta_measured", "controller.intercept"]
    runs = {pset: run_engine("ecos-cli", ssp, compared, tmp_path / (pset or "none"), stop=stop,
                             step=scenario.experiment.step, parameter_set=pset)
            for pset in (None, PARAMETER_SET)}
    csvs = {pset: max((tmp_path / (pset or "none")).glob("*.csv")).read_text()
            for pset in runs}
    assert csvs[None] == csvs[PARAMETER_SET]
    with_defaults = runs[None]
    assert np.max(np.abs(with_defaults["plant.theta"])) > 0.01  # not the all-zero CSV
    reference = simulate(scenario)
    n = len(with_defaults["time"])  # one row per step start, none at the stop time
    for v in compared:
        assert np.max(np.abs(with_defaults[v] - reference[v][:n])) <= CSV_ATOL, v
