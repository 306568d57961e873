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


# -- archives as untrusted input ----------------------------------------------------------------

def _with_member(fmu: Path, dest: Path, info: zipfile.ZipInfo, data: bytes = b"") -> Path:
    _copy(fmu, dest)
    with zipfile.ZipFile(dest, "a") as out:
        out.writestr(info, data)
    return dest


def _symlink(name: str) -> zipfile.ZipInfo:
    """A symbolic link member (its data, the target, is given when it is written)."""
    import stat
    info = zipfile.ZipInfo(name)
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info


@pytest.mark.parametrize("member, fragment", [
    (zipfile.ZipInfo("/dev/zero"), "'/dev/zero' is not a relative path inside the FMU"),
    (zipfile.ZipInfo("resources/../../escape.txt"), "is not a relative path inside the FMU"),
    (_symlink("resources/link"), "'resources/link' is not a regular file or a directory"),
])
def test_an_archive_member_outside_the_fmu_or_not_a_file_is_refused(tmp_path, member,
                                                                       fragment):
    fmu = _with_member(project_fmu("BicyclePlantNative"), tmp_path / "Hostile.fmu", member,
                       b"/dev/zero")
    with pytest.raises(FmuFileError) as refused:
        unpacked(fmu)
    assert fragment in str(refused.value) and str(refused.value).endswith("; refused")
    assert not (tmp_path / "escape.txt").exists()


def test_a_cache_manifest_naming_a_device_is_not_read(tmp_path, monkeypatch, caplog):
    """A manifest that names /dev/zero (an extraction of an old version, or tampered with) is
    damage: the extraction is made again, /dev/zero is never read."""
    import json
    fmu = _copy(project_fmu("BicyclePlantNative"), tmp_path / "Plant.fmu")
    monkeypatch.setenv("BIKEFMU_CACHE", str(tmp_path / "cache"))
    directory = unpacked(fmu)
    manifest = directory / ".bikefmu-manifest.json"
    entries = json.loads(manifest.read_text())
    manifest.write_text(json.dumps({**entries, "/dev/zero": [1, 0]}))
    with caplog.at_level(logging.WARNING):
        assert unpacked(fmu) == directory
    assert "'/dev/zero', not a file inside it" in caplog.text
    assert "/dev/zero" not in json.loads(manifest.read_text())


def test_a_zip_bomb_is_refused_before_extraction(tmp_path, monkeypatch):
    from cosim.engine import unpack

    info = zipfile.ZipInfo("resources/zeros.bin")
    info.compress_type = zipfile.ZIP_DEFLATED
    fmu = _with_member(project_fmu("BicyclePlantNative"), tmp_path / "Bomb.fmu", info,
                       bytes(20_000_000))
    monkeypatch.setenv("BIKEFMU_CACHE", str(tmp_path / "cache"))
    assert fmu.stat().st_size < 1_000_000
    monkeypatch.setattr(unpack, "MAX_UNPACKED_BYTES", 10_000_000)
    with pytest.raises(FmuFileError, match=r"declare \d+ bytes unpacked; allowed: at most "
                                           r"10000000 bytes"):
        unpacked(fmu)
    monkeypatch.setattr(unpack, "MAX_UNPACKED_BYTES", 2**30)
    free = type("Usage", (), {"free": 15_000_000})()
    monkeypatch.setattr(unpack.shutil, "disk_usage", lambda path: free)
    with pytest.raises(FmuFileError, match="and the 15000000 bytes free in the cache"):
        unpacked(fmu)
    assert not list((tmp_path / "cache" / "unpacked").iterdir())


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/null"])
def test_a_device_as_fmu_is_one_line(tmp_path, capsys, device):
    err = _run_error(capsys, _scenario(tmp_path, Path(device)), tmp_path)
    assert f"components.plant.fmu: {device} is not a regular file" in err
    with pytest.raises(FmuFileError, match="not a regular file"):
        unpacked(Path(device))


def test_an_fmu_whose_binary_does_not_load_is_one_line(tmp_path, capsys):
    from fmpy import platform
    binary = f"binaries/{platform}/BicyclePlantNative.so"
    fmu = _copy(project_fmu("BicyclePlantNative"), tmp_path / "BadBinary.fmu",
                replace={binary: b"not a shared library"})
    err = _run_error(capsys, _scenario(tmp_path, fmu), tmp_path)
    assert "components.plant.fmu: plant failed to instantiate: its binary does not load " \
           "(Failed to load shared library" in err
    assert binary.rsplit("/", 1)[-1] in err and "file too short" in err
