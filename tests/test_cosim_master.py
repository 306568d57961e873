"""The co-simulation master with the real FMUs: coupling schemes, delays, multi-rate, failures."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import FALLING_BICYCLE, probe_loop, read_sidecar, toml_connections
from fmpy import extract, instantiate_fmu, read_model_description

from cosim import load_scenario, loop_latencies, project_fmu, simulate, write_csv
from cosim.engine.master import _forget_imports

LOOP = """
description = "test loop"

[components.plant]
type = "plant"
start = { theta0 = 0.02, gyro_drift = 0.02 }

[components.controller]
type = "controller"
start = { law = "modified", c1 = -4.0, c0 = -0.1, omega0 = 7.0, eps = 0.01, delta1 = 0.05, delta_star = 0.0, steer_limit = 1.0 }

""" + toml_connections(
    ("plant.theta_measured", "controller.theta_measured"),
    ("plant.delta_measured", "controller.delta_measured"),
    ("controller.steer_command", "plant.steer_command"),
    ("controller.wheel_speed_command", "plant.wheel_speed_command")) + """
[experiment]
stop = 1.0
step = 0.01
"""


pytestmark = pytest.mark.usefixtures("project_fmu_cache")


@pytest.fixture
def loop(tmp_path):
    path = tmp_path / "loop.toml"
    path.write_text(LOOP)
    return lambda **overrides: load_scenario(path, {k.replace("__", "."): v
                                                    for k, v in overrides.items()})


def _hand_loop(n, h):
    """The closed loop of tests/test_plant_fmu.py, written out with FMPy."""
    insts, unzipdirs = {}, []
    for name, fmu, params in [
        ("plant", project_fmu("BicyclePlant"), {"theta0": 0.02, "gyro_drift": 0.02}),
        ("ctl", project_fmu("SteeringController"),
         {"law": "modified", "c1": -4.0, "omega0": 7.0, "eps": 0.01, "delta1": 0.05,
          "delta_star": 0.0, "c0": -0.1, "steer_limit": 1.0}),
    ]:
        md = read_model_description(str(fmu))
        vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        unzipdir = extract(str(fmu))
        unzipdirs.append(unzipdir)
        f = instantiate_fmu(unzipdir, md, fmi_type="CoSimulation")
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        items = {v.name: {i.name: int(i.value) for i in v.declaredType.items}
                 for v in md.modelVariables if v.type == "Enumeration"}
        for k, v in params.items():
            ref, kind = vr[k]
            # an Enumeration is set as its item's value
            f.setInteger([ref], [items[k][v]]) if kind == "Enumeration" else f.setReal([ref], [v])
        f.exitInitializationMode()
        insts[name] = (f, vr)
    (plant, pv), (ctl, cv) = insts["plant"], insts["ctl"]
    get = lambda f, vr, *names: f.getReal([vr[n][0] for n in names])
    rows = []
    for k in range(n):
        ctl.setReal([cv["theta_measured"][0], cv["delta_measured"][0]],
                    get(plant, pv, "theta_measured", "delta_measured"))
        steer, wheel = get(ctl, cv, "steer_command", "wheel_speed_command")
        plant.setReal([pv["steer_command"][0], pv["wheel_speed_command"][0]], [steer, wheel])
        plant.doStep(k * h, h)
        ctl.doStep(k * h, h)
        rows.append(get(plant, pv, "theta", "delta", "x") + get(ctl, cv, "intercept"))
    for f, _ in insts.values():
        f.terminate()
        f.freeInstance()
    for d in unzipdirs:
        shutil.rmtree(d, ignore_errors=True)
    _forget_imports(unzipdirs)  # what pythonfmu imported from the unzip dirs
    return np.array(rows)


def test_feedthrough_equals_hand_written_loop(loop):
    res = simulate(loop())
    assert res.status == "ok" and len(res) == 101
    assert res["time"][-1] == 1.0
    ref = _hand_loop(100, 0.01)
    got = np.column_stack([res[c][1:] for c in ("plant.theta", "plant.delta", "plant.x",
                                                "controller.intercept")])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    # the controller acts on the plant's current output: no computational delay
    np.testing.assert_array_equal(res["controller.theta_measured"], res["plant.theta_measured"])
    np.testing.assert_array_equal(res["controller.steer_command"], res["plant.steer_command"])


def test_jacobi_adds_one_step_of_loop_latency(loop):
    ft, jac = simulate(loop()), simulate(loop(experiment__coupling="jacobi"))
    assert ft.loops == {"plant -> controller -> plant": 0.0}
    assert ft.loop_latency == 0.0
    assert jac.loop_latency == pytest.approx(0.01)
    assert jac.status == "ok" and len(jac) == len(ft)
    assert np.max(np.abs(jac["plant.theta"] - ft["plant.theta"])) > 1e-5
    # the plant steps with the steer computed from the previous step's lean (and the
    # controller's current intercept)
    s = jac["plant.steer_command"]
    expect = -4.0 * jac["plant.theta_measured"][:-1] + jac["controller.intercept"][1:]
    np.testing.assert_allclose(s[1:], expect, rtol=0, atol=1e-15)


def test_gauss_seidel_controller_first_has_no_extra_latency(loop):
    lin = {"components__controller__start__law": "linear",
           "components__controller__start__c0": 0.0}
    ft = simulate(loop(**lin))
    gs = simulate(loop(**lin, experiment__coupling="gauss-seidel",
                       experiment__order=["controller", "plant"]))
    assert gs.loop_latency == 0.0
    np.testing.assert_array_equal(gs["plant.theta"], ft["plant.theta"])
    other = simulate(loop(**lin, experiment__coupling="gauss-seidel",
                          experiment__order=["plant", "controller"]))
    assert other.status == "ok"
    # a slow plant visited first: the controller gets its output at the end of the plant's step
    slow = simulate(loop(**lin, experiment__coupling="gauss-seidel",
                         experiment__order=["plant", "controller"],
                         components__plant__step_multiple=2))
    u, y = slow["controller.theta_measured"], slow["plant.theta_measured"]
    np.testing.assert_array_equal(u[0:100:2], u[1:100:2])
    np.testing.assert_array_equal(u[0:100:2], y[2::2])


@pytest.mark.parametrize("engine_loop", ["python", "compiled"])
@pytest.mark.parametrize("coupling", ["feedthrough", "jacobi", "gauss-seidel"])
@pytest.mark.parametrize("delay", [0.0, 0.03])
def test_every_coupling_starts_from_the_values_passed_during_initialization(
        tmp_path, probe_fmu, engine_loop, coupling, delay):
    # plant -> probe (y = u) -> controller -> plant: two hops of direct feedthrough, visited
    # in that order whatever the scenario's order; with a delay on the second hop too
    path = tmp_path / "chain.toml"
    path.write_text(probe_loop(probe_fmu, {}, coupling=coupling,
                               order=("controller", "probe", "plant")))
    res = simulate(load_scenario(path, {"connections.1.delay": delay}), loop=engine_loop)
    lean = 0.02 + 0.02  # theta0 + gyro drift: the measured lean the plant starts from
    assert res["plant.theta_measured"][0] == lean
    assert res["probe.y"][0] == lean
    assert res["controller.theta_measured"][0] == lean
    assert res["plant.steer_command"][0] == -4.0 * lean  # c1 theta_measured + c0 (c0 = 0)
    assert res["plant.phi_r_dot"][0] == 7.0  # the ideal wheel at the commanded speed


@pytest.mark.parametrize("spec", [{"connections__0__delay_steps": 3},
                                  {"connections__0__delay": 0.03}])
def test_delay_shifts_the_input_by_k_samples(loop, spec):
    res = simulate(loop(**spec))
    src, dst = res["plant.theta_measured"], res["controller.theta_measured"]
    np.testing.assert_array_equal(dst[3:], src[:-3])
    np.testing.assert_array_equal(dst[:3], np.full(3, src[0]))  # initial output
    assert not np.array_equal(dst[3:], src[3:])
    assert res.loop_latency == pytest.approx(0.03)
    assert res.delays["plant.theta_measured -> controller.theta_measured"] == pytest.approx(0.03)
    jac = simulate(loop(**spec, experiment__coupling="jacobi"))
    assert jac.loop_latency == pytest.approx(0.04)
    np.testing.assert_array_equal(jac["controller.theta_measured"][3:],
                                  jac["plant.theta_measured"][:-3])


def test_multi_rate_controller_output_is_piecewise_constant(loop):
    res = simulate(loop(components__controller__step_multiple=5))
    assert res.status == "ok" and len(res) == 101
    for name in ("controller.steer_command", "controller.intercept",
                 "controller.theta_measured", "plant.steer_command"):
        blocks = res[name][:100].reshape(20, 5)
        np.testing.assert_array_equal(blocks, blocks[:, :1].repeat(5, axis=1), err_msg=name)
        assert len(np.unique(blocks[:, 0])) > 10, name
    # sampled at its own steps: the controller input is the plant output at the block start
    np.testing.assert_array_equal(res["controller.theta_measured"][::5],
                                  res["plant.theta_measured"][::5])
    assert len(np.unique(res["plant.theta"][:5])) == 5


def test_falling_bicycle_keeps_rows_up_to_the_fall(tmp_path):
    path = tmp_path / "fall.toml"
    path.write_text(FALLING_BICYCLE + """[outputs]
variables = ["plant.theta", "plant.fallen"]
""")
    res = simulate(load_scenario(path))
    assert res.status == "failed"
    assert "fell" in res.reason and "plant" in res.reason
    assert 0.1 < res.fail_time < 10.0
    assert res["time"][-1] == pytest.approx(res.fail_time - 0.02)
    np.testing.assert_allclose(np.diff(res["time"]), 0.02, rtol=1e-9)
    assert np.all(res["plant.fallen"] == 0.0)
    assert 0.5 < abs(res["plant.theta"][-1]) <= 1.0
    assert res.loops == {} and res.loop_latency is None


def test_csv_identical_bytes_for_identical_runs(loop, tmp_path):
    a = write_csv(simulate(loop(experiment__stop=0.2)), tmp_path / "a.csv")
    b = write_csv(simulate(loop(experiment__stop=0.2)), tmp_path / "b.csv")
    assert a.read_bytes() == b.read_bytes()
    assert a.with_suffix(".json").read_bytes() == b.with_suffix(".json").read_bytes().replace(
        b'"csv": "b.csv"', b'"csv": "a.csv"')  # the sidecars differ in the CSV's name alone
    header = read_sidecar(a)
    assert list(header)[:4] == ["format", "csv", "csv_bytes", "csv_sha256"]
    for key in ("scenario", "overrides", "versions", "coupling", "step", "status",
                "loop_latency", "fail_time", "rows", "columns"):
        assert key in header, key
    assert set(header["versions"]) == {"bikefmu", "fmpy", "pythonfmu", "numpy"}
    assert header["overrides"] == {"experiment.stop": 0.2} and header["rows"] == 21
    data = a.read_text().splitlines()
    assert data[0].split(",")[0] == '"time"' and len(data) == 1 + 21
    row = data[-1].split(",")
    assert float(row[0]) == 0.2 and len(row) == len(header["columns"])
    for column, v in zip(header["columns"], row):  # Booleans 0/1, Reals their repr
        assert v in ("0", "1") if column["type"] == "Boolean" else repr(float(v)) == v, column


def test_loop_latencies_name_the_loop(loop):
    s = loop(experiment__coupling="jacobi", connections__2__delay=0.02)
    assert loop_latencies(s) == {"plant -> controller -> plant": pytest.approx(0.03)}


def test_failure_reason_is_the_failing_fmus_own_message():
    # two FMUs: the plant's log message must reach the plant, not the last instantiated FMU
    from cosim import resolve_scenario

    scenario = load_scenario(resolve_scenario("straight"),
                             {"components.controller.start.omega0": 2.0, "experiment.stop": 5.0})
    res = simulate(scenario)
    assert res.status == "failed"
    assert "BicyclePlant: the bicycle fell: |theta| =" in res.reason
