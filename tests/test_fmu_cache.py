"""Hostile FMU files and caches: damaged archives, incomplete FMUs, a damaged or unusable cache.

Each case is refused before anything is instantiated with one line naming the file (exit 2),
or repaired with a warning; none crashes the process.
"""

from __future__ import annotations

import logging
import zipfile
from pathlib import Path

import pytest
from conftest import CLOSED_LOOP_CONNECTIONS

from cosim import load_scenario, project_fmu, simulate
from cosim.cli import main
from cosim.engine.unpack import FmuFileError, unpacked

pytestmark = pytest.mark.usefixtures("project_fmu_cache")

SCENARIO = """
[components.plant]
fmu = "{plant}"
start = {{ theta0 = 0.02, integrator = "rk4" }}
[components.controller]
type = "controller"
start = {{ law = "linear", c1 = -4.0, omega0 = 7.0 }}
""" + CLOSED_LOOP_CONNECTIONS + """
[experiment]
stop = 0.2
step = 0.01
"""


def _copy(fmu: Path, dest: Path, drop: str = "", replace: dict | None = None) -> Path:
    """A copy of the archive without the member ``drop`` and with members replaced."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(dest, "w") as out:
        for info in src.infolist():
            if info.filename != drop:
                out.writestr(info, (replace or {}).get(info.filename, src.read(info)))
    return dest


def _scenario(tmp_path: Path, plant: Path) -> Path:
    path = tmp_path / "loop.toml"
    path.write_text(SCENARIO.format(plant=plant.as_posix()))
    return path


def _run_error(capsys, path: Path, tmp_path: Path) -> str:
    assert main(["run", str(path), "--output-dir", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


@pytest.mark.parametrize("drop, fragment", [
    ("resources/slavemodule.txt", "a Python FMU without resources/slavemodule.txt"),
    ("resources/bikefmu_bicycle_plant.py", ("slave module resources/bikefmu_bicycle_plant.py is "
                                           "missing")),
    ("binaries/linux64/BicyclePlant.so", "no binary binaries/linux64/BicyclePlant.so"),
])
def test_incomplete_python_fmus_are_refused(tmp_path, capsys, drop, fragment):
    broken = _copy(project_fmu("BicyclePlant"), tmp_path / "BicyclePlant.fmu", drop=drop)
    assert fragment in _run_error(capsys, _scenario(tmp_path, broken), tmp_path)


def test_a_damaged_archive_is_refused(tmp_path, capsys):
    good = project_fmu("BicyclePlant")
    raw = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as zf:
        info = zf.getinfo("resources/bikefmu_plant_model/fmu/plant.py")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    raw[start + 100] ^= 0xFF  # inside the compressed data: the CRC no longer matches
    damaged = tmp_path / "BicyclePlant.fmu"
    damaged.write_bytes(bytes(raw))
    assert "damaged FMU archive" in _run_error(capsys, _scenario(tmp_path, damaged), tmp_path)


def test_a_file_missing_from_the_unpacked_cache_is_extracted_again(tmp_path, caplog):
    fmu = project_fmu("BicyclePlant")
    directory = unpacked(fmu)
    (directory / "resources" / "slavemodule.txt").unlink()
    with caplog.at_level(logging.WARNING):
        assert unpacked(fmu) == directory
    assert "was damaged (resources/slavemodule.txt missing): extracted again" in caplog.text
    assert (directory / "resources" / "slavemodule.txt").is_file()
    result = simulate(load_scenario(_scenario(tmp_path, fmu)))
    assert result.status == "ok" and len(result) == 21


def test_a_changed_file_in_the_unpacked_cache_is_extracted_again(tmp_path, caplog):
    fmu = project_fmu("SteeringController")
    directory = unpacked(fmu)
    slave = directory / "resources" / "bikefmu_steering_controller.py"
    slave.write_text("raise SystemExit('broken')\n")
    with caplog.at_level(logging.WARNING):
        unpacked(fmu)
    assert "bikefmu_steering_controller.py changed" in caplog.text
    assert "SteeringController" in slave.read_text()


def test_a_damaged_cached_project_fmu_is_built_again(caplog):
    fmu = project_fmu("SteeringController")
    fmu.write_bytes(fmu.read_bytes()[: fmu.stat().st_size // 2])  # truncated
    with caplog.at_level(logging.WARNING):
        again = project_fmu("SteeringController")
    assert again == fmu and zipfile.ZipFile(fmu).testzip() is None
    assert "the cached build is damaged: built again" in caplog.text


@pytest.mark.parametrize("kind", ["a file", "under a file"])
def test_an_unusable_cache_is_named(tmp_path, monkeypatch, kind):
    fmu = project_fmu("SteeringController")
    blocker = tmp_path / "cache"
    blocker.write_text("not a directory")
    monkeypatch.setenv("BIKEFMU_CACHE", str(blocker if kind == "a file" else blocker / "sub"))
    with pytest.raises(FmuFileError, match=r"is not a writable directory .*set BIKEFMU_CACHE"):
        unpacked(fmu)
