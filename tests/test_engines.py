"""The exported modified-law straight run in third-party engines equals bikefmu's Jacobi run.

libcosim (libcosimpy) runs the SSP package and the OspSystemStructure.xml, ecos runs the SSP
through its Python API and its CLI; each in a subprocess (tests/engines.py).  The reference is
``cosim.simulate`` with coupling "jacobi" and the same step, 2 s (200 steps).

Both engines and the master pass connected values during initialization mode, where the
FMUs' outputs are those of the state they start from (the plant's ``theta_measured`` is
theta0 + drift, its ideal wheel turns at the commanded speed), so every run's first steer
command is c1 (theta0 + drift) + c0, as under feedthrough coupling.

One difference of observation, explained and checked here rather than tolerated: libcosim's
time-series observer samples after doStep, before the transfer, so the controller's
direct-feedthrough output ``steer_command`` at t_k is the value computed from the lean
measured at t_(k-1), i.e. the value transferred to the plant at t_k, which the master records
as ``plant.steer_command``.  ecos's ``get_real`` reads after the transfer, like the master.

Tolerances are those docs/tutorials/other-tools.md states: libcosim within LIBCOSIM_ATOL (its steps
t(k+1) - t(k) from integer nanoseconds differ from h by an ulp; see tests/engines.py), ecos's
Python API bit for bit, the ecos CLI to its 6 printed decimals.
"""

import warnings
import zipfile
from types import SimpleNamespace

import numpy as np
import pytest
from engines import CSV_ATOL, LIBCOSIM_ATOL, run_engine

from cosim import load_scenario, resolve_scenario, simulate
from cosim.export.osp import write_osp
from cosim.export.ssp import PARAMETER_SET, SSD_NAME, ExportWarning, write_ssp
from fmukit.archive import write_deterministic_zip

pytestmark = [pytest.mark.third_party_engine, pytest.mark.slow]

STOP, STEP = 2.0, 0.01
N = round(STOP / STEP)
SHORT = 0.2  # s: 20 steps (ecos crashes below 10)
COMPARED = ["plant.theta", "plant.delta", "controller.steer_command", "controller.intercept"]
READ = COMPARED + ["plant.steer_command"]


def _scenario(stop: float, **overrides):
    return load_scenario(resolve_scenario("modified_straight"),
                         {"experiment.coupling": "jacobi", "experiment.stop": stop,
                          "experiment.step": STEP, **overrides})


@pytest.fixture(scope="module")
def run(project_fmu_cache, tmp_path_factory):
    work = tmp_path_factory.mktemp("engines")
    scenario = _scenario(STOP)
    with warnings.catch_warnings():  # Jacobi without delays: nothing is lost in the export
        warnings.simplefilter("error", ExportWarning)
        ssp = write_ssp(scenario, work / "modified_straight.ssp")
        osp = write_osp(scenario, work / "osp")
    reference = simulate(scenario)
    assert reference.status == "ok" and len(reference) == N + 1
    return SimpleNamespace(scenario=scenario, ssp=ssp, osp=osp, work=work,
                           reference={v: reference[v] for v in ["time", *READ]})


def _max_error(a, b) -> float:
    assert a.shape == b.shape
    return float(np.max(np.abs(a - b)))


def _check_libcosim(run, data):
    ref = run.reference
    assert np.array_equal(data["step_number"], np.arange(N + 1))
    assert np.array_equal(np.round(data["time"] * 1e9), np.arange(N + 1) * round(STEP * 1e9))
    for v in ["plant.theta", "plant.delta", "controller.intercept"]:
        assert _max_error(data[v], ref[v]) <= LIBCOSIM_ATOL, v
    # sampled before the transfer: the value the plant steps with (module docstring)
    assert _max_error(data["controller.steer_command"], ref["plant.steer_command"]) \
        <= LIBCOSIM_ATOL
    assert _max_error(data["controller.steer_command"], ref["controller.steer_command"]) > 1e-4


def test_libcosim_runs_the_ssp_like_the_jacobi_master(run):
    data = run_engine("libcosim", run.ssp, READ, run.work / "libcosim-ssp", stop=STOP, step=STEP)
    _check_libcosim(run, data)


def test_libcosim_runs_the_osp_structure_like_the_jacobi_master(run):
    data = run_engine("libcosim", run.osp, READ, run.work / "libcosim-osp", stop=STOP, step=STEP)
    _check_libcosim(run, data)


def test_ecospy_runs_the_ssp_like_the_jacobi_master(run):
    data = run_engine("ecospy", run.ssp, READ, run.work / "ecospy", stop=STOP, step=STEP,
                      parameter_set=PARAMETER_SET)
    assert _max_error(data["time"], run.reference["time"]) <= 1e-12
    for v in READ:
        np.testing.assert_array_equal(data[v], run.reference[v], err_msg=v)


def test_ecos_cli_with_libpython_preloaded_matches_to_its_printed_digits(run):
    data = run_engine("ecos-cli", run.ssp, READ, run.work / "ecos-cli", stop=STOP, step=STEP,
                      parameter_set=PARAMETER_SET)
    assert _max_error(data["time"], run.reference["time"][:N]) <= 1e-12  # no row at stop
    for v in COMPARED:
        assert _max_error(data[v], run.reference[v][:N]) <= CSV_ATOL, v
    assert np.max(np.abs(run.reference["plant.theta"])) > 0.05  # a run worth comparing


@pytest.mark.parametrize("engine, system", [("libcosim", "ssp"), ("libcosim", "osp"),
                                            ("ecospy", "ssp")])
def test_engines_and_the_master_pass_values_during_initialization(run, engine, system):
    data = run_engine(engine, getattr(run, system), [*READ, "plant.phi_r_dot"],
                      run.work / f"init-{engine}-{system}", stop=SHORT, step=STEP,
                      parameter_set=PARAMETER_SET)
    plant, law = run.scenario.components["plant"].start, run.scenario.components["controller"].start
    first = law["c1"] * (plant["theta0"] + plant["gyro_drift"]) + law["c0"]
    assert data["plant.steer_command"][0] == pytest.approx(first, abs=1e-15)
    assert data["plant.phi_r_dot"][0] == law["omega0"]  # the ideal wheel starts at the command
    assert run.reference["plant.steer_command"][0] == data["plant.steer_command"][0]
    jacobi = simulate(_scenario(SHORT))
    assert jacobi["plant.phi_r_dot"][0] == law["omega0"]
    feedthrough = simulate(_scenario(SHORT, **{"experiment.coupling": "feedthrough"}))
    assert feedthrough["plant.steer_command"][0] == data["plant.steer_command"][0]
    n = round(SHORT / STEP) + 1
    assert _max_error(data["plant.theta"], run.reference["plant.theta"][:n]) <= LIBCOSIM_ATOL


def _renamed_sets(ssp, dest, name: str):
    with zipfile.ZipFile(ssp) as zf:
        entries = {n: zf.read(n) for n in zf.namelist()}
    old = f'name="{PARAMETER_SET}"'.encode()
    assert entries[SSD_NAME].count(old) == 2
    entries[SSD_NAME] = entries[SSD_NAME].replace(old, f'name="{name}"'.encode())
    write_deterministic_zip(entries, dest)
    return dest


def test_libcosim_applies_the_first_parameter_set_whatever_its_name(run):
    renamed = _renamed_sets(run.ssp, run.work / "renamed.ssp", "any name")
    data = run_engine("libcosim", renamed, READ, run.work / "renamed", stop=SHORT, step=STEP)
    n = round(SHORT / STEP) + 1
    assert data["plant.theta"][0] == 0.02
    for v in ["plant.theta", "controller.intercept"]:
        assert _max_error(data[v], run.reference[v][:n]) <= LIBCOSIM_ATOL


@pytest.mark.parametrize("engine", ["libcosim", "ecospy"])
def test_engines_accept_and_ignore_the_delay_annotation(run, engine):
    scenario = _scenario(SHORT, **{"connections.0.delay": 0.05})
    with pytest.warns(ExportWarning, match="delay 0.05 s"):
        ssp = write_ssp(scenario, run.work / f"delayed-{engine}.ssp")
    data = run_engine(engine, ssp, READ, run.work / f"delayed-{engine}", stop=SHORT, step=STEP,
                      parameter_set=PARAMETER_SET)
    n = round(SHORT / STEP) + 1  # as without the delay
    assert _max_error(data["plant.theta"], run.reference["plant.theta"][:n]) <= LIBCOSIM_ATOL
    assert _max_error(data["controller.intercept"], run.reference["controller.intercept"][:n]) \
        <= LIBCOSIM_ATOL
    delayed = simulate(scenario)  # what the delay would do
    command = "controller.steer_command"
    assert _max_error(delayed[command], run.reference[command][:n]) > 1e-4


def test_both_engines_step_at_the_step_size_hint(run):
    scenario = _scenario(SHORT, **{"components.controller.step_multiple": 2})
    with pytest.warns(ExportWarning, match="step_multiple = 2"):
        ssp = write_ssp(scenario, run.work / "multirate.ssp")
    controller = ["controller.intercept"]
    data = run_engine("libcosim", ssp, controller, run.work / "multirate-libcosim", stop=SHORT,
                      step=STEP)
    n = round(SHORT / (2 * STEP)) + 1  # sampled at the controller's steps of 2 h
    assert np.array_equal(np.round(data["time"] / STEP), 2 * np.arange(n))
    data = run_engine("ecospy", ssp, controller, run.work / "multirate-ecospy", stop=SHORT,
                      step=STEP, parameter_set=PARAMETER_SET)
    change = np.diff(data["controller.intercept"])  # read at every base step
    assert len(change) == round(SHORT / STEP)
    assert np.all(change[1::2] == 0) and np.all(np.abs(change[0::2]) > 1e-5)


def test_ecos_cli_silently_ignores_an_unknown_parameter_set(run):
    """The FMUs start at the main job's settings: a parameter set that moves the start
    (theta0 0.05 rad instead of 0.02) shows whether ecos applied it."""
    moved = _scenario(SHORT, **{"components.plant.start.theta0": 0.05})
    ssp = write_ssp(moved, run.work / "moved.ssp")
    data = run_engine("ecos-cli", ssp, READ, run.work / "misnamed", stop=SHORT, step=STEP,
                      parameter_set="strat")
    defaults = simulate(_scenario(SHORT, **{"components.plant.start": {},
                                            "components.controller.start": {}}))
    applied = simulate(moved)
    n = round(SHORT / STEP)  # no row at stop
    for v in COMPARED:
        assert _max_error(data[v], defaults[v][:n]) <= CSV_ATOL, v
    assert _max_error(data["plant.theta"], applied["plant.theta"][:n]) > 0.01
