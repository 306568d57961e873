"""Result files other tools read: the plain CSV and its JSON sidecar, ``read_result`` and
``bikefmu plot``.

* ``read_result(write_csv(result))`` is the result: every float bit for bit (a NaN as NaN),
  Booleans and Integers, the metadata; also the CSV a real run streamed;
* every CSV the project writes is read by ``numpy.genfromtxt(names=True, delimiter=",")``, the
  csv module, pandas (when installed) and, for a run's CSV, ``fmpy.util.read_csv``; Booleans
  are ``0``/``1`` in each (a run's CSV, sweep and study tables);
* the sidecar has the documented keys and describes its CSV (size, SHA-256); a failed run
  keeps its rows and says why;
* ``bikefmu plot`` draws the variables asked for, with the sidecar's units and a legend; a
  missing variable or sidecar is one line, exit 2.
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest
from conftest import FALLING_BICYCLE, read_by_every_reader, read_sidecar

from cosim import Result, ResultFileError, load_scenario, read_result, simulate, write_csv
from cosim.cli import main
from cosim.engine.results import make_data
from cosim.plot import variables_figure
from cosim.project import resolve_scenario
from cosim.studies.rows import write_rows_csv

pytestmark = pytest.mark.usefixtures("project_fmu_cache")

#: the sidecar's keys, in order
SIDECAR_KEYS = ["format", "csv", "csv_bytes", "csv_sha256", "scenario", "overrides",
                "versions", "coupling", "step", "loop", "delays", "events", "loop_latencies",
                "loop_latency", "status", "reason", "fail_time", "rows", "columns"]


def _bits(data: np.ndarray) -> dict[str, list]:
    """Each column's float64 bits, a NaN as the text "nan" (its sign and payload not kept)."""
    return {name: ["nan" if math.isnan(v) else np.float64(v).view(np.uint64).item()
                   for v in data[name].tolist()] for name in data.dtype.names}


def assert_same_result(got: Result, want: Result) -> None:
    assert got.data.dtype == want.data.dtype
    assert _bits(got.data) == _bits(want.data)
    for name in ("scenario", "overrides", "coupling", "step", "delays", "loops", "status",
                 "reason", "fail_time", "loop", "stride", "events", "versions", "types",
                 "units"):
        assert getattr(got, name) == getattr(want, name), name
    assert len(got) == len(want)


def _synthetic() -> Result:
    """Floats of every kind (random bits, subnormals, -0.0, +-inf, NaN), a Boolean and an
    Integer column, a failed run with events and overrides."""
    rng = np.random.default_rng(7)
    n = 400
    bits = rng.integers(0, 2**64, n, dtype=np.uint64).view(np.float64)
    bits[~np.isfinite(bits)] = 1.5
    special = [0.1, 1 / 3, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
               math.inf, -math.inf, math.nan, 1e16, 123456789.0, -2.5e-300]
    bits[:len(special)] = special
    rows = np.column_stack([np.arange(n) * 0.01, bits, rng.random(n) < 0.5,
                            rng.integers(-2**31, 2**31, n)])
    return Result(data=make_data(["p.x", "p.fallen", "c.count"], rows), scenario="s.toml",
                  overrides={"experiment.stop": 4.0, "components.c.start.law": "linear",
                             "components.p.start.k": [1, 2.5]},
                  coupling="jacobi", step=0.01, delays={"p.x -> c.u": 0.02},
                  loops={"p -> c -> p": 0.03}, status="failed",
                  reason='NaN in p.x, c.y at t = 1.0 s ("quoted")', fail_time=3.99,
                  loop="python", rows=n, events=["t = 1.0 s: p.k = 2.0"],
                  types={"p.x": "Real", "p.fallen": "Boolean", "c.count": "Integer"},
                  units={"p.x": "m"})


def test_read_result_of_write_csv_is_the_result_bit_for_bit(tmp_path):
    result = _synthetic()
    csv = write_csv(result, tmp_path / "run.csv")
    assert_same_result(read_result(csv), result)
    lines = csv.read_text().splitlines()
    assert lines[0] == '"time","p.x","p.fallen","c.count"'
    assert {ln.split(",")[2] for ln in lines[1:]} == {"0", "1"}  # Booleans 0/1
    assert all(ln.split(",")[3].lstrip("-").isdigit() for ln in lines[1:])  # Integers
    assert [ln.split(",")[1] for ln in lines[7:10]] == ["inf", "-inf", "nan"]


def test_the_sidecar_holds_the_metadata_and_describes_its_csv(tmp_path):
    result = _synthetic()
    csv = write_csv(result, tmp_path / "run.csv")
    side = read_sidecar(csv)
    assert list(side) == SIDECAR_KEYS
    assert side["format"] == "bikefmu result 1" and side["csv"] == "run.csv"
    raw = csv.read_bytes()
    assert side["csv_bytes"] == len(raw) and side["csv_sha256"] == hashlib.sha256(
        raw).hexdigest()
    assert side["overrides"] == {"components.c.start.law": "linear",
                                 "components.p.start.k": [1, 2.5], "experiment.stop": 4.0}
    assert side["status"] == "failed" and side["fail_time"] == 3.99 and side["rows"] == 400
    assert side["reason"] == 'NaN in p.x, c.y at t = 1.0 s ("quoted")'
    assert side["loop_latencies"] == {"p -> c -> p": 0.03} and side["loop_latency"] == 0.03
    assert side["columns"] == [{"name": "time", "type": "Real", "unit": "s"},
                               {"name": "p.x", "type": "Real", "unit": "m"},
                               {"name": "p.fallen", "type": "Boolean", "unit": None},
                               {"name": "c.count", "type": "Integer", "unit": None}]


def test_read_result_refuses_a_csv_its_sidecar_does_not_describe(tmp_path):
    csv = write_csv(_synthetic(), tmp_path / "run.csv")
    csv.write_bytes(csv.read_bytes().replace(b"\n0.0,", b"\n0.5,", 1))  # same size
    with pytest.raises(ResultFileError, match=r"run\.json does not describe .*run\.csv"):
        read_result(csv)
    csv.with_suffix(".json").unlink()
    with pytest.raises(ResultFileError, match=r"run\.csv: no sidecar run\.json next to it"):
        read_result(csv)
    csv.with_suffix(".json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ResultFileError, match="format: expected 'bikefmu result 1'"):
        read_result(csv)


def test_a_run_streamed_to_csv_reads_back_as_the_run(tmp_path):
    scenario = load_scenario(resolve_scenario("straight"), {"experiment.stop": 0.3})
    csv = tmp_path / "straight.csv"
    result = simulate(scenario, csv=csv)
    assert_same_result(read_result(csv), result)
    assert result.types["plant.fallen"] == "Boolean" and result.units["plant.theta"] == "rad"
    data = read_by_every_reader(csv, numeric=True)
    assert len(data) == 31 and data["plant.fallen"].dtype == np.int64
    assert set(data["plant.fallen"]) == {0}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["straight.csv", "straight.json"]


def test_a_failed_run_keeps_its_rows_in_both_files(tmp_path, capsys):
    scen = tmp_path / "fall.toml"
    scen.write_text(FALLING_BICYCLE)
    assert main(["run", str(scen), "--output-dir", str(tmp_path / "out"), "--quiet"]) == 1
    csv = tmp_path / "out" / "fall.csv"
    side = read_sidecar(csv)
    data = read_by_every_reader(csv, numeric=True)
    assert side["status"] == "failed" and "fell" in side["reason"]
    assert side["rows"] == len(data) == round(side["fail_time"] / 0.02)
    result = read_result(csv)
    assert result.status == "failed" and result.fail_time == side["fail_time"]
    assert len(result) == len(data) and result["time"][-1] == data["time"][-1]
    capsys.readouterr()


def test_tables_write_booleans_as_0_and_1_and_text_without_commas(tmp_path):
    rows = [{"status": "failed", "reason": 'NaN in a, b ("x")', "fallen": np.bool_(True),
             "agree": False, "n": 3, "x": 0.1, "t": math.nan},
            {"status": "ok", "reason": "", "fallen": False, "agree": True, "n": 4, "x": 1e-300,
             "t": 1.5}]
    csv = write_rows_csv(rows, tmp_path / "table.csv")
    assert csv.read_text().splitlines() == [
        '"status","reason","fallen","agree","n","x","t"',
        "failed,NaN in a; b ('x'),1,0,3,0.1,nan",
        "ok,,0,1,4,1e-300,1.5"]
    data = read_by_every_reader(csv)
    assert list(data["fallen"]) == [1, 0] and list(data["agree"]) == [0, 1]
    assert data["fallen"].dtype == np.int64 and list(data["x"]) == [0.1, 1e-300]


def test_critical_speed_study_files_are_read_by_every_reader(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["montecarlo", "critical-speed", "--samples", "40", "--output-dir",
                 str(out)]) == 0
    capsys.readouterr()
    samples = read_by_every_reader(out / "critical-speed_samples.csv")
    summary = read_by_every_reader(out / "critical-speed_summary.csv")
    assert len(samples) == 40 and len(summary) >= 1
    for data in (samples, summary):
        for name in data.dtype.names:
            assert data[name].dtype.kind in "fiU", name  # numbers, 0/1 and words


# --- bikefmu plot ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def run_csv(tmp_path_factory, project_fmu_cache):
    out = tmp_path_factory.mktemp("plot")
    scenario = load_scenario(resolve_scenario("modified_straight"), {"experiment.stop": 0.5})
    simulate(scenario, csv=out / "run.csv")
    return out / "run.csv"


def test_the_figure_has_the_variables_their_units_and_a_legend(run_csv):
    result = read_result(run_csv)
    fig = variables_figure(result, ["plant.theta", "controller.intercept", "plant.phi_r_dot",
                                    "plant.fallen"])
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == ["[rad]", "plant.phi_r_dot [rad/s]",
                                                "plant.fallen [no unit]"]
    assert [[t.get_text() for t in ax.get_legend().get_texts()] for ax in axes] == [
        ["plant.theta", "controller.intercept"], ["plant.phi_r_dot"], ["plant.fallen"]]
    assert axes[-1].get_xlabel() == "time [s]"
    line = axes[0].get_lines()[0]
    np.testing.assert_array_equal(line.get_xdata(), result["time"])
    np.testing.assert_array_equal(line.get_ydata(), result["plant.theta"])
    assert axes[2].get_lines()[0].get_drawstyle() == "steps-post"  # a Boolean


def test_bikefmu_plot_writes_the_png(run_csv, tmp_path, capsys):
    png = tmp_path / "theta.png"
    assert main(["plot", str(run_csv), "plant.theta", "plant.delta", "--out", str(png)]) == 0
    assert capsys.readouterr().out == f"{png}\n"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", str(run_csv), "plant.theta"]) == 0
    assert (run_csv.parent / "run_plot.png").is_file()


@pytest.mark.parametrize("args, text", [
    (["plant.thet"], ("run.csv: no variable 'plant.thet' (did you mean 'plant.theta'?); "
                      "available: plant.steer_command, ")),
    (["plant.theta", "nope"], "run.csv: no variable 'nope'; available: plant.steer_command, "),
])
def test_bikefmu_plot_of_a_missing_variable_lists_the_available_ones(run_csv, capsys, args,
                                                                     text):
    assert main(["plot", str(run_csv), *args, "--out", str(run_csv.parent / "x.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("bikefmu plot: error: ") and text in err
    assert "controller.intercept" in err and not (run_csv.parent / "x.png").exists()


def test_bikefmu_plot_without_a_sidecar_is_one_line(tmp_path, capsys):
    (tmp_path / "other.csv").write_text('"time","x"\n0.0,1.0\n')
    assert main(["plot", str(tmp_path / "other.csv"), "x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "other.csv: no sidecar other.json next to it" in err
