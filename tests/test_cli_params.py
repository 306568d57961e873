"""Tests of ``bikefmu params show|check``."""

import json

import pytest

from cosim.cli import main
from fmu_plant.model.params import benchmark, paper, save


def test_show_default_is_paper_table(capsys):
    assert main(["params", "show"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "parameter set: paper"
    assert len(out) == 1 + 26
    assert out[1].split()[:3] == ["w", "0.935", "m"]
    assert out[3].split()[:3] == ["lambda", "0.175", "rad"]
    assert any(line.split()[:2] == ["I_s_xz", "-0.1215"] for line in out)


def test_show_benchmark_json(capsys):
    assert main(["params", "show", "--params", "benchmark", "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    assert json.loads(out) == benchmark().to_dict()


def test_show_file(tmp_path, capsys):
    path = tmp_path / "p.toml"
    save(paper(), path)
    assert main(["params", "show", "--params", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == paper().to_dict()


def test_show_unknown_set_fails_with_one_line(capsys):
    assert main(["params", "show", "--params", "nope"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert (
        captured.err
        == "bikefmu: error: unknown parameter set 'nope': expected 'paper', 'benchmark' or a .toml/.json file\n"
    )


def test_check_ok(tmp_path, capsys):
    path = tmp_path / "p.json"
    save(benchmark(), path)
    assert main(["params", "check", str(path)]) == 0
    assert capsys.readouterr().out == f"{path}: ok\n"


def test_check_invalid_value(tmp_path, capsys):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(paper().to_dict() | {"z_h": 0.0}), encoding="utf-8")
    assert main(["params", "check", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert (
        captured.err
        == f"{path}: z_h = 0.0 m is out of range: must be > 0 (mass centre above the ground)\n"
    )


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("absent.toml", None, "No such file or directory"),
        ("bad.toml", "w = [\n", "invalid TOML"),
        ("keys.toml", "w = 1.0\nwheelbase = 1.0\n", "unknown parameter key(s): wheelbase"),
        ("p.yaml", "w: 1\n", "unsupported parameter file type '.yaml'"),
    ],
)
def test_check_errors_are_one_line_without_traceback(tmp_path, capsys, name, text, message):
    path = tmp_path / name
    if text is not None:
        path.write_text(text, encoding="utf-8")
    assert main(["params", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{path}: ") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize(
    "argv", [[], ["params"], ["params", "check"], ["params", "show", "--bogus"], ["nosuch"]]
)
def test_bad_arguments_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "error:" in capsys.readouterr().err
