"""``bikefmu run`` end to end with the real FMUs: list, shipped scenario, failure, Ctrl-C."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FALLING_BICYCLE, read_sidecar

from cosim import shipped_scenarios
from cosim.cli import main
from cosim.cli.common import parse_value

pytestmark = pytest.mark.usefixtures("project_fmu_cache")


def _rows(csv):
    """(the sidecar, the rows as numpy.genfromtxt reads the plain CSV)."""
    return read_sidecar(csv), np.genfromtxt(csv, delimiter=",", names=True, ndmin=1)


def test_list(capsys):
    assert main(["run", "--list"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = [ln.split()[0] for ln in out]
    assert names == sorted(shipped_scenarios())
    assert {"straight", "circle_below_critical", "turn_right", "turn_left", "modified_straight",
            "modified_circle", "modified_limit_cycle", "modified_straight_native",
            "modified_drift_jump", "linear_drift_jump"} == set(names)
    assert all(len(ln.split(None, 1)) == 2 for ln in out)


@pytest.mark.slow
def test_shipped_scenario_end_to_end(tmp_path, capsys):
    code = main(["run", "modified_circle", "--set", "experiment.stop=0.5",
                 "--output-dir", str(tmp_path)])
    assert code == 0
    csv, png = tmp_path / "modified_circle.csv", tmp_path / "modified_circle.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header, data = _rows(csv)
    assert header["status"] == "ok" and header["coupling"] == "feedthrough"
    assert header["overrides"] == {"experiment.stop": 0.5}
    assert len(data) == 51 and data["time"][-1] == 0.5
    assert str(csv) in capsys.readouterr().out


@pytest.mark.slow
def test_failed_run_exit_1_and_complete_csv(tmp_path, capsys):
    scen = tmp_path / "fall.toml"
    scen.write_text(FALLING_BICYCLE)
    assert main(["run", str(scen), "--output-dir", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "failed at t =" in err and "fell" in err
    header, data = _rows(tmp_path / "out" / "fall.csv")
    assert header["status"] == "failed" and "fell" in header["reason"]
    fail_time = header["fail_time"]
    assert header["rows"] == len(data) == round(fail_time / 0.02)
    assert data["time"][-1] == pytest.approx(fail_time - 0.02)
    assert (tmp_path / "out" / "fall.png").exists()


@pytest.mark.parametrize("args, text", [
    (["nonexistent.toml"], "does not exist"),
    (["straight", "--set", "experiment.step=-1"], "experiment.step"),
    (["straight", "--set", "components.controller.start.c11=1"], "'c1'"),
    (["straight", "--set", "nokey"], "expected KEY=VALUE"),
    (["straight", "--set", "experiment.stop=1", "--set", "experiment.stop=2"],
     "--set experiment.stop: given twice"),
])
def test_bad_scenario_exit_2_one_line(tmp_path, capsys, args, text):
    assert main(["run", *args, "--output-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err and err.startswith("bikefmu run: error:")
    assert not list(tmp_path.iterdir())


def test_bad_parameter_value_is_a_bad_scenario(tmp_path, capsys):
    code = main(["run", "straight", "--set", "components.controller.start.omega0=-1",
                 "--output-dir", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err
    assert "components.controller.start" in err and "omega0" in err


def test_parse_value():
    assert parse_value("5") == 5 and parse_value("-0.1") == -0.1
    assert parse_value('"modified"') == "modified" and parse_value("modified") == "modified"
    assert parse_value("true") is True and parse_value('["a", "b"]') == ["a", "b"]


@pytest.mark.fault_injection
def test_ctrl_c_writes_partial_results_and_exits_130(tmp_path, capsys, sigint_after):
    # Ctrl-C 0.5 s into the stepping loop, long before the 2e6-step run could end
    sigint_after(0.5)
    code = main(["run", "straight", "--set", "experiment.stop=20000",
                 "--output-dir", str(tmp_path)])
    assert code == 130
    assert "interrupted" in capsys.readouterr().err
    header, data = _rows(tmp_path / "straight.csv")
    assert header["status"] == "interrupted"
    assert 1 < len(data) < 2000001
    assert data["time"][-1] == pytest.approx(header["fail_time"])


@pytest.mark.parametrize("where", ["a file", "under a file"])
def test_an_unusable_output_dir_is_refused_before_the_run(tmp_path, capsys, where):
    blocker = tmp_path / "results"
    blocker.write_text("a file")
    out = blocker if where == "a file" else blocker / "sub"
    status = main(["run", "modified_straight", "--output-dir", str(out)])
    err = capsys.readouterr().err
    assert status == 2
    assert f"{blocker} is a file, not a directory" in err and len(err.strip().splitlines()) == 1
    assert blocker.read_text() == "a file"
