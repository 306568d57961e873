"""The project FMUs are built on first use into the cache and rebuilt when sources change."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import pytest

from cosim import project


@pytest.mark.slow
def test_built_once_and_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("BIKEFMU_CACHE", str(tmp_path))
    path = project.project_fmu("SteeringController")
    assert path.parent.parent == tmp_path and path.name == "SteeringController.fmu"
    assert project.source_hash("SteeringController") in path.parent.name
    with zipfile.ZipFile(path) as zf:
        assert "modelDescription.xml" in zf.namelist()
    mtime = path.stat().st_mtime_ns
    assert project.project_fmu("SteeringController") == path
    assert path.stat().st_mtime_ns == mtime
    assert _cache_entries(tmp_path) == [path.parent.name, "pythonfmu-export"]  # no temp dirs


def _cache_entries(cache) -> list[str]:
    """The directories of a cache after builds of the controller FMU: the FMU's, then the
    export library's (whose one key directory holds the library alone)."""
    (key,) = (cache / "pythonfmu-export").iterdir()
    assert [p.name for p in key.iterdir()] == ["libpythonfmu-export.so"]
    return sorted(p.name for p in cache.iterdir())


def test_hash_changes_with_the_sources(monkeypatch, tmp_path):
    names = {f.name for f in project.source_files("SteeringController")}
    assert {"laws.py", "variables.py", "bikefmu_steering_controller.py", "build.py", "slave.py",
            "table.py"} <= names
    assert project.ROOT / "fmu_plant" / "model" / "generated" / "whipple.py" in project.source_files(
        "BicyclePlant")
    for f in project.source_files("SteeringController"):
        rel = f.relative_to(project.ROOT)
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(f.read_bytes())
    before = project.source_hash("SteeringController")
    monkeypatch.setattr(project, "ROOT", tmp_path)
    assert project.source_hash("SteeringController") == before
    laws = tmp_path / "fmu_controller" / "laws.py"
    laws.write_bytes(laws.read_bytes() + b"\n# changed\n")
    assert project.source_hash("SteeringController") != before
    with pytest.raises(ValueError, match="unknown project FMU"):
        project.project_fmu("Bicycle")


@pytest.mark.slow
def test_concurrent_builds(tmp_path):
    code = (f"import sys; sys.path.insert(0, {str(project.ROOT)!r}); "
            "from cosim import project_fmu; print(project_fmu('SteeringController'))")
    env = {**os.environ, "BIKEFMU_CACHE": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env) for _ in range(3)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    paths = {o.strip() for o, _ in outs}
    assert len(paths) == 1
    assert _cache_entries(tmp_path) == [paths.pop().split("/")[-2], "pythonfmu-export"]
