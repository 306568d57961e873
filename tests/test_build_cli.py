"""Tests of ``bikefmu build``: both FMUs, reproducible XML, parameter sets, bad parameter file."""

from __future__ import annotations

import zipfile

import pytest
from fmpy import read_model_description

from cosim.cli import main

FMUS = ("BicyclePlant.fmu", "SteeringController.fmu")


def _xml(path):
    with zipfile.ZipFile(path) as zf:
        return zf.read("modelDescription.xml")


def test_build_twice_is_reproducible(tmp_path, capsys):
    first, second = tmp_path / "a", tmp_path / "b"
    assert main(["build", "--out", str(first)]) == 0
    assert main(["build", "--out", str(second)]) == 0
    for name in FMUS:
        assert (first / name).is_file() and (second / name).is_file(), name
        assert _xml(first / name) == _xml(second / name), name
    printed = capsys.readouterr().out.split()
    assert str(first / FMUS[0]) in printed and str(first / FMUS[1]) in printed


def test_build_with_benchmark_parameters(tmp_path):
    assert main(["build", "--out", str(tmp_path), "--params", "benchmark"]) == 0
    md = read_model_description(str(tmp_path / "BicyclePlant.fmu"))
    w, = [v for v in md.modelVariables if v.name == "w"]
    assert float(w.start) == pytest.approx(1.02)


def test_build_bad_parameter_file(tmp_path, capsys):
    missing = tmp_path / "nosuchfile.toml"
    out = tmp_path / "out"
    assert main(["build", "--out", str(out), "--params", str(missing)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].strip(), captured.err
    assert "nosuchfile.toml" in lines[0]
    assert not any(out.glob("*.fmu"))
