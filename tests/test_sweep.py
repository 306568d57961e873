"""Tests of cosim.studies (run metrics, grids, CSV, heat maps) and 'bikefmu sweep'."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import CLOSED_LOOP_CONNECTIONS, read_by_every_reader

from cosim import studies
from cosim.cli import main
from cosim.cli.common import parse_set, split_values

SCENARIO = """\
description = "sweep test: linear law, omega0 = 7, drift"

[components.plant]
type = "plant"
start = {{ theta0 = 0.02, gyro_drift = 0.03, steer_rate_limit = 1e6 }}

[components.controller]
type = "controller"
start = {{ law = "linear", c1 = -4.0, c0 = 0.0, omega0 = 7.0 }}

""" + CLOSED_LOOP_CONNECTIONS + """
[experiment]
stop = {stop}
step = 0.01

[outputs]
variables = ["plant.theta", "plant.delta", "controller.intercept", "plant.fallen"]
"""


@pytest.fixture()
def scenario(tmp_path):
    path = tmp_path / "sweep_test.toml"
    path.write_text(SCENARIO.format(stop=1.0))
    return path


def fake_result(t, theta, status="ok", reason="", fail_time=None, fallen=None):
    cols = [("time", "f8"), ("plant.theta", "f8"), ("plant.fallen", "f8")]
    data = np.zeros(len(t), dtype=cols)
    data["time"] = t
    data["plant.theta"] = theta
    if fallen is not None:
        data["plant.fallen"] = fallen
    return SimpleNamespace(data=data, status=status, reason=reason, fail_time=fail_time)


# -- metrics ----------------------------------------------------------------------------------

@pytest.mark.parametrize("sigma", [-0.8, -0.2, 0.15, 0.5])
@pytest.mark.parametrize("dt", [0.001, 0.01])
def test_envelope_rate_of_synthetic_oscillations(sigma, dt):
    t = np.arange(0.0, 12.0 + dt / 2, dt)
    omega = 2 * np.pi * 0.9
    theta = 0.03 * np.exp(sigma * t) * np.sin(omega * t + 0.3)
    m = studies.metrics(fake_result(t, theta))
    assert m["envelope_rate"] == pytest.approx(sigma, rel=1e-3)
    assert m["n_peaks"] >= 20
    assert m["max_abs_theta"] == pytest.approx(np.abs(theta).max())
    assert m["final_abs_theta"] == pytest.approx(abs(theta[-1]))
    assert m["status"] == "ok" and m["fallen"] is False


def test_envelope_about_a_reference_lean():
    t = np.arange(0.0, 10.0, 0.005)
    theta = -0.1 + 0.02 * np.exp(-0.4 * t) * np.cos(4.0 * t)
    assert studies.metrics(fake_result(t, theta), reference=-0.1)["envelope_rate"] == \
        pytest.approx(-0.4, rel=1e-3)
    m = studies.metrics(fake_result(t, theta), reference=-0.1)
    assert m["initial_abs_dev"] == pytest.approx(0.02)
    assert m["final_abs_dev"] < 1e-3


def test_fewer_than_three_peaks_give_nan():
    t = np.arange(0.0, 5.0, 0.01)
    m = studies.metrics(fake_result(t, 0.02 * np.exp(-t)))  # monotonic: no peak
    assert math.isnan(m["envelope_rate"]) and m["n_peaks"] == 0
    m = studies.metrics(fake_result(t, 0.02 * np.exp(-t) * np.cos(0.5 * t)))  # one peak
    assert math.isnan(m["envelope_rate"]) and m["n_peaks"] < 3


def test_settling_time():
    t = np.arange(0.0, 20.0, 0.01)
    theta = 0.2 * np.exp(-t)  # band: max(2 % of 0.2, 1e-3) = 4e-3 rad
    m = studies.metrics(fake_result(t, theta))
    expected = math.log(0.2 / (4e-3 + 0.2 * math.exp(-t[-1])))
    assert m["settling_time"] == pytest.approx(expected, abs=0.011)
    small = 5e-4 * np.cos(t)  # never leaves the 1e-3 rad band
    assert studies.metrics(fake_result(t, small))["settling_time"] == 0.0


def test_failed_and_fallen_runs():
    t = np.arange(0.0, 1.0, 0.01)
    theta = 0.02 * np.exp(4 * t)
    m = studies.metrics(fake_result(t, theta, "failed", "plant fell (fallen = true) in the step",
                                  0.99, fallen=(theta > 1.0).astype(float)))
    assert m["status"] == "failed" and m["fallen"] is True and m["fail_time"] == 0.99
    assert math.isnan(m["settling_time"])
    assert studies.classify(m) == "unstable"
    row = studies.failed_row("ValueError: boom")
    assert row["status"] == "failed" and row["reason"] == "ValueError: boom"
    assert set(row) == set(studies.METRICS)


def test_classify():
    """The sign of the growth rate outside the margin ln(2) / fitted span decides."""
    span = 30.0
    m = math.log(2.0) / span
    assert studies.growth.margin(span) == pytest.approx(0.0231, abs=1e-4)
    ok = {"status": "ok", "fallen": False, "fit_span": span}
    assert studies.classify({**ok, "growth_rate": -1.01 * m}) == "stable"
    assert studies.classify({**ok, "growth_rate": 1.01 * m}) == "unstable"
    assert studies.classify({**ok, "growth_rate": 0.99 * m}) == "undecided"
    assert studies.classify({**ok, "growth_rate": -0.99 * m}) == "undecided"
    assert studies.classify({**ok, "growth_rate": math.nan}) == "undecided"
    assert studies.classify({**ok, "growth_rate": -1.0, "fit_span": 0.0}) == "undecided"
    failed = {"status": "failed", "fallen": False, "fit_span": span}
    assert studies.classify({**failed, "growth_rate": 2.0}) == "unstable"  # grew, then failed
    assert studies.classify({**failed, "growth_rate": -2.0}) == "failed"  # did not finish
    assert studies.classify({**failed, "fallen": True, "growth_rate": math.nan}) == "unstable"


def test_near_boundary():
    """Within NEAR_MARGINS = 2 classifier margins of a zero predicted rate."""
    near = 2.0 * math.log(2.0) / 30.0
    rates = np.array([-1.01 * near, -0.99 * near, 0.0, 0.99 * near, 1.01 * near])
    assert studies.near_boundary(rates, 30.0).tolist() == [False, True, True, True, False]
    assert bool(studies.near_boundary(0.05, 3.0))  # a short run resolves less


# -- grids ------------------------------------------------------------------------------------

def fake_simulate(scenario):
    """Picklable stand-in for cosim.simulate: c1 = 1 raises, c1 = 2 falls."""
    c1 = scenario.components["controller"].start["c1"]
    t = np.arange(0.0, 2.0, 0.01)
    if c1 == 1.0:
        raise RuntimeError("solver exploded")
    if c1 == 2.0:
        return fake_result(t, 0.02 * np.exp(3 * t), "failed", "plant fell (fallen = true)",
                           2.0, fallen=np.exp(3 * t) > 40)
    return fake_result(t, 0.02 * np.exp(c1 * t) * np.cos(6 * t))


@pytest.mark.dask
@pytest.mark.slow
def test_run_grid_keeps_going_after_failures(scenario):
    key = "components.controller.start.c1"
    rows = studies.run_grid(scenario, {key: [-1.0, 1.0, 2.0, -0.5]}, workers=2,
                          simulate=fake_simulate, progress=False)
    assert [r[key] for r in rows] == [-1.0, 1.0, 2.0, -0.5]  # product order, not finish order
    assert [r["status"] for r in rows] == ["ok", "failed", "failed", "ok"]
    assert "RuntimeError: solver exploded" in rows[1]["reason"]
    assert rows[2]["fallen"] is True and rows[0]["fallen"] is False
    assert rows[0]["envelope_rate"] == pytest.approx(-1.0, rel=1e-3)
    assert rows[3]["envelope_rate"] == pytest.approx(-0.5, rel=1e-3)


@pytest.mark.dask
@pytest.mark.slow
def test_run_grid_end_to_end(scenario, tmp_path):
    """Real co-simulations: a stable run, a fall (c1 > 0 steers away from the fall) and an
    override the scenario rejects are three rows."""
    grid = {"components.controller.start.c1": [-4.0, 3.0], "experiment.step": [0.01, 0.03]}
    rows = studies.run_grid(scenario, grid, workers=2, progress=False)
    by = {(r["components.controller.start.c1"], r["experiment.step"]): r for r in rows}
    assert by[(-4.0, 0.01)]["status"] == "ok"
    assert by[(-4.0, 0.01)]["max_abs_theta"] < 0.15
    assert by[(3.0, 0.01)]["status"] == "failed" and by[(3.0, 0.01)]["fallen"] is True
    assert by[(3.0, 0.01)]["fail_time"] < 1.0
    for c1 in (-4.0, 3.0):  # stop = 1 s is not a multiple of 0.03 s
        assert by[(c1, 0.03)]["status"] == "failed"
        assert "ScenarioError" in by[(c1, 0.03)]["reason"]
    csv = studies.write_rows_csv(rows, tmp_path / "rows.csv")
    lines = csv.read_text().splitlines()
    assert lines[0].split(",")[:3] == ['"components.controller.start.c1"', '"experiment.step"',
                                       '"status"']
    assert len(lines) == 5
    png = studies.heatmap(rows, "components.controller.start.c1", "experiment.step",
                        "max_abs_theta", tmp_path / "map.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_csv_and_heatmap_of_synthetic_rows(tmp_path):
    rows = [{"a": a, "b": b, "status": "ok", "reason": 'x, "y"', "m": a * b, "flag": a > 1}
            for a in (1, 2) for b in (0.5, 1.5, 2.5)]
    text = studies.write_rows_csv(rows, tmp_path / "r.csv").read_text().splitlines()
    assert text[0] == '"a","b","status","reason","m","flag"'
    assert text[1] == "1,0.5,ok,x; 'y',0.5,0"  # no cell quoted: every line splits at commas
    assert text[4] == "2,0.5,ok,x; 'y',1.0,1"
    xs, ys, Z = studies.grid_matrix(rows, "a", "b", "m")
    assert xs == [1, 2] and ys == [0.5, 1.5, 2.5] and Z[2, 1] == 5.0
    studies.heatmap(rows, "a", "b", "m", tmp_path / "h.png")
    with pytest.raises(ValueError, match="2-D grid"):
        studies.heatmap(rows + rows[:1], "a", "b", "m", tmp_path / "h2.png")
    with pytest.raises(ValueError, match="no column"):
        studies.grid_matrix(rows, "a", "nope", "m")


# -- command line -----------------------------------------------------------------------------

def run_cli(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors
        return exc.code


def test_set_parsing():
    assert split_values('1,[2,3],"a,b"') == ["1", "[2,3]", '"a,b"']
    assert parse_set("experiment.step=0.01,0.02") == ("experiment.step", [0.01, 0.02])
    assert parse_set("components.controller.start.law=linear,modified")[1] == \
        ["linear", "modified"]


@pytest.mark.parametrize("argv, message", [
    ([], "required: SCENARIO"),
    (["{s}", "--set", "experiment.stop=1.0", "--bogus"], "unrecognized arguments: --bogus"),
    (["{s}", "--set", "experiment.stop=1.0", "--steps", "0.01"], "latency"),
    (["latency"], "needs SCENARIO"),
    (["{s}", "--set", "experiment.stop=1.0", "--start-at-equilibrium", "0.01"], "latency"),
    (["latency", "{s}", "--steps", "0.01", "--delays", "0", "--start-at-equilibrium", "0.7"],
     "--start-at-equilibrium"),
    (["latency", "{s}", "--steps", "0.01", "--delays", "0", "--metric", "n_peaks"],
     "--metric"),
    (["{s}"], "at least one --set"),
    (["{s}", "--set", "experiment.step"], "expected KEY=V1,V2"),
    (["{s}", "--set", "experiment.stop=1.0", "--metric", "colour"], "--metric"),
    (["{s}", "--set", "components.controller.start.c9=1,2"], "c9"),
    (["{s}", "--set", "experiment.stop=1.0", "--workers", "0"], "--workers"),
    (["no_such_scenario.toml", "--set", "experiment.stop=1"], "does not exist"),
    (["latency", "{s}", "--steps", "0.02,0.05"], "--delays: no default"),
    (["latency", "{s}", "--start-at-equilibrium", "0.01", "--start-from-scenario"],
     "exclude each other"),
    (["{s}", "--set", "experiment.stop=1.0", "--start-from-scenario"], "latency"),
    (["latency", "{s}", "--steps", "0.01,-1", "--delays", "0"], "--steps"),
    (["latency", "{s}", "--steps", "0.02", "--delays", "0.03"], "not a multiple"),
    (["latency", "{s}", "--steps", "0.01", "--delays", "1e9"], "at most 2000 steps"),
    (["latency", "{s}", "--steps", "0.01", "--delays", "0", "--set", "experiment.stop=1,2"],
     "one value"),
    (["{s}", "--set", "experiment.stop=1.0", "--set", "experiment.stop=2.0"],
     "--set experiment.stop: given twice"),
    (["latency", "{s}", "--steps", "0.01", "--delays", "0", "--set", "experiment.stop=1",
      "--set", "experiment.stop=2"], "--set experiment.stop: given twice"),
])
def test_cli_bad_arguments_exit_2(scenario, capsys, argv, message):
    argv = ["sweep"] + [a.format(s=scenario) for a in argv]
    assert run_cli(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err


@pytest.mark.dask
@pytest.mark.slow
def test_cli_grid_writes_csv_and_heatmap(scenario, tmp_path, capsys):
    out = tmp_path / "out"
    status = run_cli(["sweep", str(scenario), "--set", "components.controller.start.c1=-4,-3",
                      "--set", "experiment.step=0.01,0.02", "--set", "experiment.stop=0.4",
                      "--workers", "2", "--output-dir", str(out), "--metric", "max_abs_theta",
                      "--quiet"])
    assert status == 0
    assert "4 runs, 0 failed" in capsys.readouterr().out
    lines = (out / "sweep_test_sweep.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith('"components.controller.start.c1",'
                                                   '"experiment.step","experiment.stop","status"')
    data = read_by_every_reader(out / "sweep_test_sweep.csv")
    assert list(data["status"]) == ["ok"] * 4 and data["fallen"].dtype == np.int64
    assert list(data["fallen"]) == [0] * 4  # Booleans 0/1
    assert list(data["experiment.step"]) == [0.01, 0.02, 0.01, 0.02]
    assert (out / "sweep_test_sweep_max_abs_theta.png").is_file()


@pytest.mark.dask
@pytest.mark.slow
def test_cli_latency_writes_map_and_critical_delays(scenario, tmp_path, capsys):
    out = tmp_path / "out"
    status = run_cli(["sweep", "latency", str(scenario), "--steps", "0.05",
                      "--delays", "0,0.3", "--set", "experiment.stop=2.0", "--workers", "2",
                      "--output-dir", str(out), "--critical-delay-omegas", "6,7,8", "--quiet"])
    assert status == 0
    text = capsys.readouterr().out
    assert "2 cells: co-simulation agrees with the prediction in 2" in text
    data = read_by_every_reader(out / "sweep_test_latency.csv")
    for col in ("step", "delay", "observed", "rho", "predicted", "near_boundary", "agree"):
        assert col in data.dtype.names
    assert len(data) == 2 and list(data["agree"]) == [1, 1]  # Booleans 0/1
    assert (out / "sweep_test_latency.png").is_file()
    crit = (out / "sweep_test_critical_delay.csv").read_text().splitlines()
    assert crit[0] == '"omega0","critical_delay_h0.05"' and len(crit) == 4
    data = read_by_every_reader(out / "sweep_test_critical_delay.csv", numeric=True)
    assert list(data["omega0"]) == [6.0, 7.0, 8.0]
    assert (out / "sweep_test_critical_delay.png").is_file()
