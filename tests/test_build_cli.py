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


@pytest.mark.parametrize("where", ["file", "under a file"])
def test_build_out_to_a_file_or_under_a_file_is_one_line(tmp_path, capsys, where):
    blocker = tmp_path / "dist"
    blocker.write_text("not a directory\n")
    out = blocker if where == "file" else blocker / "sub"
    assert main(["build", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"bikefmu: error: --out {out}: {blocker} is a file, not a directory\n"
    assert blocker.read_text() == "not a directory\n"


@pytest.fixture
def small_disk(tmp_path):
    """A directory on a tmpfs of 300 kB (skipped where mounting is not permitted), unmounted
    at teardown."""
    import subprocess
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(disk)],
                             capture_output=True, check=False, timeout=30)
    if mounted.returncode != 0:
        pytest.skip("mounting a tmpfs is not permitted here")
    try:
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=False, timeout=30)


def test_build_on_a_full_disk_keeps_the_previous_fmu(small_disk, capsys):
    """A disk too small for the plant FMU (800 kB on 300 kB): one line, exit 1, the previous
    FMU intact and no partial file."""
    (small_disk / "BicyclePlant.fmu").write_bytes(b"the previous FMU")
    assert main(["build", "--out", str(small_disk)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"cannot write {small_disk / 'BicyclePlant.fmu'}: No space left on device; the " \
           "previous file is kept" in err
    assert (small_disk / "BicyclePlant.fmu").read_bytes() == b"the previous FMU"
    assert sorted(p.name for p in small_disk.iterdir()) == ["BicyclePlant.fmu"]


def test_build_writes_every_fmu_whole(tmp_path):
    out = tmp_path / "dist"
    assert main(["build", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(FMUS)
    for name in FMUS:
        with zipfile.ZipFile(out / name) as zf:
            assert zf.testzip() is None and "modelDescription.xml" in zf.namelist()
