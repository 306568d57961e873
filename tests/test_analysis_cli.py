"""Tests of ``bikefmu analyze <what>``: JSON keys, tables, plots and one-line errors."""

import json

import pytest

from cosim.cli import main

MODIFIED = ["equilibria", "--law", "modified", "--c1", "-4", "--omega0", "7", "--eps", "0.1",
            "--delta1", "0.1"]


def run_json(capsys, *argv):
    assert main(["analyze", *argv, "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert captured.out.count("\n") == 1
    return json.loads(captured.out)


def run_error(capsys, *argv):
    with pytest.raises(SystemExit) as info:  # argparse errors exit, handler errors return 2
        raise SystemExit(main(["analyze", *argv]))
    assert info.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("bikefmu analyze")
    assert "Traceback" not in captured.err
    return lines[0]


def test_readme_main_command(capsys):
    assert main(["analyze", "critical-speed", "--c1", "-4"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("omega_c"))
    assert float(line.split()[-1]) == pytest.approx(6.26, rel=0.005)


def test_critical_speed_json(capsys):
    data = run_json(capsys, "critical-speed", "--c1", "-4")
    assert set(data) == {"c1", "omega_c", "a", "b"}
    assert data["c1"] == -4.0
    assert data["omega_c"] == pytest.approx(6.26, rel=0.005)
    assert data["a"] == pytest.approx(6.7342, rel=0.01)
    assert data["b"] == pytest.approx(129.9576, rel=0.01)


def test_critical_speed_benchmark_params(capsys):
    paper = run_json(capsys, "critical-speed", "--c1", "-4")
    bench = run_json(capsys, "critical-speed", "--c1", "-4", "--params", "benchmark")
    assert bench["omega_c"] != pytest.approx(paper["omega_c"], rel=0.01)


def test_self_stable_json(capsys):
    data = run_json(capsys, "self-stable")
    assert set(data) == {"omega_min", "omega_max", "v_min", "v_max"}
    assert data["omega_min"] == pytest.approx(10.25, rel=0.01)
    assert data["omega_max"] == pytest.approx(20.32, rel=0.01)


@pytest.mark.parametrize("option", [["--omega", "15"], ["--speed", "3.9"]])
def test_eigenvalues_json(capsys, option):
    data = run_json(capsys, "eigenvalues", *option)
    assert set(data) == {"eigenvalues"}
    assert len(data["eigenvalues"]) == 4
    assert all(len(e) == 2 for e in data["eigenvalues"])
    assert max(re for re, _ in data["eigenvalues"]) < 0  # inside the self-stable range


def test_eigenvalues_plot(tmp_path, capsys):
    path = tmp_path / "eig.png"
    assert main(["analyze", "eigenvalues", "--plot", str(path)]) == 0
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_equilibria_json(capsys):
    data = run_json(capsys, "equilibria", "--c0", "0", "--c1", "-4", "--omega0", "6")
    assert set(data) == {"equilibria"}
    keys = {"theta", "delta", "stable", "eigenvalues", "curvature", "radius"}
    assert all(set(e) == keys for e in data["equilibria"])
    upright = data["equilibria"][0]
    assert upright["theta"] == 0.0 and upright["radius"] is None and not upright["stable"]
    pair = data["equilibria"][1:3]
    assert all(e["stable"] for e in pair)
    assert pair[0]["theta"] == pytest.approx(-pair[1]["theta"], rel=1e-10)


def test_equilibria_table(capsys):
    assert main(["analyze", "equilibria", "--c0", "0.1", "--c1", "-4", "--omega0", "7"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split()[:4] == ["theta", "delta", "curvature", "radius"]


def test_equilibria_modified_json(capsys):
    data = run_json(capsys, *MODIFIED, "--delta-star", "0.5")
    keys = {"theta", "c0", "delta", "stable", "eigenvalues", "curvature", "radius"}
    assert data["equilibria"] and all(set(e) == keys for e in data["equilibria"])
    assert all(e["delta"] == 0.5 for e in data["equilibria"])
    assert all(len(e["eigenvalues"]) == 3 for e in data["equilibria"])


def test_equilibria_modified_plot(tmp_path, capsys):
    path = tmp_path / "eq.png"
    argv = ["analyze", *MODIFIED, "--delta-star", "0", "--delta-star-range", "-0.5", "0.5",
            "--plot", str(path)]
    assert main(argv) == 0
    assert path.stat().st_size > 1000


def test_drift_json(capsys):
    data = run_json(capsys, "drift", "--delta-measured", "0", "--theta-measured", "0.02",
                    "--omega0", "7")
    assert set(data) == {"theta", "drift"}
    assert data == {"theta": 0.0, "drift": 0.02}


def test_regions_json_and_table(tmp_path, capsys):
    data = run_json(capsys, "regions", "--c1-range", "-10", "40", "--omega-range", "-2", "20",
                    "--points", "51")
    assert {"c1", "omega0", "region", "definitions", "summary", "c1_star", "region_ii"} <= set(data)
    assert len(data["region"]) == 51 and all(len(row) == 51 for row in data["region"])
    assert set(data["definitions"]) == {"I", "II", "III"}
    assert data["summary"]["I"]["points"] > 0 and data["summary"]["III"]["points"] > 0
    assert data["summary"]["II"]["points"] > 0  # backward running, c1 in (19.1, 22.3)
    assert data["summary"]["II"]["omega0_max"] < 0 < data["summary"]["II"]["c1_min"]
    assert data["region_ii"]["c1_max"] == pytest.approx(data["c1_star"], rel=1e-14)
    path = tmp_path / "regions.png"
    assert main(["analyze", "regions", "--points", "21", "--plot", str(path)]) == 0
    out = capsys.readouterr().out
    assert "c1* = -m11/m12" in out and "III" in out and "Region II from its boundaries" in out
    assert path.stat().st_size > 20_000


def test_negative_numbers_in_any_notation_are_values(capsys):
    data = run_json(capsys, "critical-speed", "--c1", "-1e-300")
    assert data["c1"] == -1e-300 and data["omega_c"] > 1e150
    assert run_json(capsys, "critical-speed", "--c1", "-4E0")["c1"] == -4.0


def test_backward_speeds_are_accepted(capsys):
    eq = run_json(capsys, "equilibria", "--c0", "0", "--c1", "21", "--omega0", "-0.5")
    upright = next(e for e in eq["equilibria"] if e["theta"] == 0.0)
    assert upright["stable"] is True
    assert len(run_json(capsys, "eigenvalues", "--omega", "-3")["eigenvalues"]) == 4


def test_hopf_json(capsys):
    from fmu_plant.analysis import hopf
    data = run_json(capsys, "hopf", "--c1", "-4", "--eps", "0.1", "--delta1", "0.1")
    from fmu_controller.laws import ControlLaw
    from fmu_plant.model.whipple import Bicycle

    expected = hopf.hopf(Bicycle(), ControlLaw("modified", c1=-4.0, eps=0.1, delta1=0.1))
    assert set(data) == {"omega_c_tilde", "frequency", "lyapunov", "supercritical"}
    assert data["omega_c_tilde"] == pytest.approx(expected.omega_c_tilde, rel=1e-12)


def test_hopf_speed_matches_alpha1():
    from fmu_controller.laws import ControlLaw
    from fmu_plant.analysis import hopf
    from fmu_plant.analysis.stability import alpha1
    from fmu_plant.model.whipple import Bicycle

    bike = Bicycle()
    omega = hopf.hopf(bike, ControlLaw("modified", c1=-4.0, eps=0.1, delta1=0.1)).omega_c_tilde
    assert alpha1(bike, -4.0, omega) == pytest.approx(1.0, rel=1e-6)


@pytest.mark.slow
def test_limit_cycle_json(capsys):
    data = run_json(capsys, "limit-cycle", "--c1", "-4", "--omega0", "7.5", "--eps", "0.1",
                    "--delta1", "0.1")
    assert {"theta_amplitude", "delta_amplitude", "c0_amplitude", "period"} <= set(data)
    assert data["period"] > 0


def test_sensitivity_json(capsys):
    data = run_json(capsys, "sensitivity", "--c1", "-4")
    assert {"omega_c", "indices", "bound", "omega_c_range", "independent"} <= set(data)
    assert isinstance(data["independent"], list)


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["critical-speed"], "--c1"),
        (["critical-speed", "--c1", "2"], "c1 < 0"),
        (["critical-speed", "--c1", "-4", "--params", "nope"], "nope"),
        (["eigenvalues"], "--omega"),
        (["equilibria", "--c1", "-4", "--omega0", "7"], "--c0"),
        (["equilibria", "--c0", "0", "--c1", "-4", "--omega0", "0"], "omega0"),
        ([*MODIFIED[:-4], "--eps", "0", "--delta1", "0.1", "--delta-star", "0"], "eps"),
        ([*MODIFIED[:-4], "--eps", "-1", "--delta1", "0.1", "--delta-star", "0"], "eps"),
        ([*MODIFIED[:-2], "--delta1", "0", "--delta-star", "0"], "delta1"),
        (["equilibria", "--c0", "2", "--c1", "0", "--omega0", "7"], "no equilibrium"),
        (["equilibria", "--law", "modified", "--c1", "-4", "--omega0", "60", "--eps", "0.1",
          "--delta1", "0.1", "--delta-star", "1.2"], "no equilibrium"),
        (["drift", "--delta-measured", "1.2", "--theta-measured", "0", "--omega0", "60"],
         "no steady lean"),
        (["drift", "--delta-measured", "0.1", "--theta-measured", "0", "--omega0", "0"], "omega0"),
        (["hopf", "--c1", "-4", "--eps", "0", "--delta1", "0.1"], "eps"),
        (["limit-cycle", "--c1", "-4", "--omega0", "0", "--eps", "0.1", "--delta1", "0.1"],
         "omega0"),
        (["regions", "--omega-range", "10", "0"], "A < B"),
        (["critical-speed", "--c1", "-inf"], "--c1 must be finite"),
        (["eigenvalues", "--omega", "1e300"], "too large"),
        (["nonsense"], "nonsense"),
    ],
)
def test_errors_exit_2_with_one_line(capsys, argv, fragment):
    assert fragment in run_error(capsys, *argv)
