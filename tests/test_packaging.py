"""The wheel: ``pip wheel`` of a copy of the source tree.

It carries the shipped scenarios and studies, the sources of the export library and the
licenses: ``bikefmu run --list`` and ``bikefmu montecarlo --list`` from the unpacked wheel (no
checkout on the path) list all of them.  ``auditwheel`` finds its compiled extensions within a
manylinux policy and repairs it into a manylinux wheel, which installs in a fresh virtual
environment and runs the main job there from another directory.  The extensions use only the
stable ABI of CPython 3.11 (``abi3``): every later CPython on the machine loads them and gets
the same numbers."""

from __future__ import annotations

import glob
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p.name for p in (ROOT / "scenarios").glob("*.toml"))
STUDIES = sorted(p.name for p in (ROOT / "scenarios" / "studies").glob("*.toml"))


#: the files of the source tree a wheel is built from
SOURCE_FILES = ("pyproject.toml", "setup.py", "README.md", "LICENSE", "THIRD_PARTY_NOTICES.md")
SOURCE_DIRS = ("fmukit", "fmu_plant", "fmu_controller", "cosim", "scenarios")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel ``pip wheel`` builds from a copy of the source tree (so that the build writes
    nothing into it)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCE_FILES:
        shutil.copy2(ROOT / name, src / name)
    for name in SOURCE_DIRS:
        shutil.copytree(ROOT / name, src / name, symlinks=True, ignore=shutil.ignore_patterns(
            "__pycache__", "*.so", "*.fmu"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", str(src), "-w",
                    str(tmp / "dist")], check=True, timeout=600, capture_output=True)
    built, = (tmp / "dist").glob("bikefmu-*.whl")
    return built


@pytest.mark.slow
def test_wheel_contains_the_shipped_scenarios_and_the_licenses(wheel, tmp_path):
    assert len(SHIPPED) == 10 and len(STUDIES) == 2
    with zipfile.ZipFile(wheel) as zf:
        info = next(n for n in zf.namelist() if n.endswith(".dist-info/METADATA"))
        metadata = zf.read(info).decode()
        assert "License-Expression: BSD-2-Clause" in metadata
        licenses = info.rpartition("/")[0] + "/licenses/"
        for name in ("LICENSE", "THIRD_PARTY_NOTICES.md", "fmukit/pythonfmu_export/LICENSE"):
            assert zf.read(licenses + name) == (ROOT / name).read_bytes(), name
        pins = re.findall(r"^Requires-Dist: ([^;\n]*)$", metadata, re.MULTILINE)
        assert pins and not [p for p in pins if "==" in p], pins  # ranges, never exact pins
        names = zf.namelist()
        for directory, shipped in (("scenarios", SHIPPED), ("scenarios/studies", STUDIES)):
            packaged = sorted(n.split("/")[-1] for n in names
                              if n.rpartition("/")[0] == f"cosim/{directory}")
            assert packaged == shipped
            for name in shipped:
                assert zf.read(f"cosim/{directory}/{name}") == \
                    (ROOT / directory / name).read_bytes()
        export = ROOT / "fmukit" / "pythonfmu_export"
        vendored = sorted(str(p.relative_to(ROOT)) for p in export.rglob("*") if p.is_file())
        assert "fmukit/pythonfmu_export/LICENSE" in vendored and len(vendored) > 12
        assert sorted(n for n in names if n.startswith(str(export.relative_to(ROOT)))) == vendored
        zf.extractall(tmp_path / "site")
    out = subprocess.run(
        [sys.executable, "-c", ("import sys; sys.path[0:0] = [sys.argv[1]]; "
         "import cosim; from cosim.cli import main; print(cosim.__file__); main(['run', '--list']);"
         " print('--'); main(['montecarlo', '--list'])"),
         str(tmp_path / "site")],
        cwd=tmp_path, check=True, timeout=120, capture_output=True, text=True).stdout.splitlines()
    assert out[0] == str(tmp_path / "site" / "cosim" / "__init__.py")
    scenarios, studies = out[1:out.index("--")], out[out.index("--") + 1:]
    assert sorted(line.split()[0] + ".toml" for line in scenarios) == SHIPPED
    assert sorted(line.split(":")[0] + ".toml" for line in studies) == STUDIES


def _auditwheel(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "auditwheel", *args], capture_output=True,
                          text=True, timeout=300, check=True)


@pytest.mark.slow
def test_the_repaired_manylinux_wheel_runs_the_main_job_in_a_fresh_venv(wheel, tmp_path):
    shown = _auditwheel("show", str(wheel))
    policy = re.search(r'platform tag:\s*"(manylinux_(\d+)_(\d+)_x86_64)"', shown.stdout)
    assert policy, shown.stdout
    print(f"auditwheel show: {policy.group(1)}")
    assert (int(policy.group(2)), int(policy.group(3))) <= (2, 17)  # manylinux2014 or older
    assert "requires no external shared libraries" in shown.stdout
    _auditwheel("repair", str(wheel), "-w", str(tmp_path / "repaired"))
    repaired, = (tmp_path / "repaired").glob("bikefmu-*.whl")
    assert "-cp311-abi3-" in repaired.name and policy.group(1) in repaired.name
    venv = tmp_path / "venv"  # the dependencies from this environment, bikefmu from the wheel
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)],
                   check=True, timeout=120)
    python = venv / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    str(repaired)], check=True, timeout=300, capture_output=True)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "BIKEFMU_CACHE")}
    env["BIKEFMU_CACHE"] = str(tmp_path / "cache")
    code = ("import cosim, fmu_plant.model._whipple_ext as x, cosim.engine._loop as y; "
            "print(cosim.__file__, x.__file__, y.__file__)")
    located = subprocess.run([str(python), "-c", code], cwd=work, env=env, capture_output=True,
                             text=True, timeout=120, check=True).stdout.split()
    assert all(path.startswith(str(venv)) for path in located), located
    run = subprocess.run([str(venv / "bin" / "bikefmu"), "run", "modified_straight",
                          "--output-dir", str(work)], cwd=work, env=env, capture_output=True,
                         text=True, timeout=900, check=False)
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    rows = [line for line in (work / "modified_straight.csv").read_text().splitlines()
            if not line.startswith("#")]
    assert len(rows) == 1 + 6001  # header and t = 0, 0.01, ..., 60 s


#: loads the two extensions by path (no package, no numpy) and prints the kernel constants of a
#: parameter set and the lean row at one point, as hex floats
_EXTENSION_PROBE = """
import array, importlib.util, json, sys
def load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
ext, loop = load("_whipple_ext", sys.argv[1]), load("_loop", sys.argv[2])
K = ext.constants(json.loads(sys.argv[3]))
row = ext.lean_row(0.1, -0.2, 0.0, array.array("d", K))
print(json.dumps([[x.hex() for x in K], [x.hex() for x in row], loop.ENTRY_GET]))
"""


def _later_cpythons() -> list[str]:
    """The CPython >= 3.12 interpreters on this machine (pyenv's and those on PATH)."""
    found = {os.path.realpath(p) for p in glob.glob(os.path.expanduser(
        "~/.pyenv/versions/3.1[2-9]*/bin/python3"))}
    found |= {os.path.realpath(p) for minor in range(12, 20)
              if (p := shutil.which(f"python3.{minor}")) and "/shims/" not in p}
    return sorted(found)


def test_the_extensions_load_in_every_later_cpython():
    from dataclasses import astuple

    from cosim.engine import _loop
    from fmu_plant.model import _whipple_ext
    from fmu_plant.model.params import paper

    for module in (_whipple_ext, _loop):
        assert module.__file__.endswith(".abi3.so"), module.__file__
    later = _later_cpythons()
    if not later:
        pytest.skip("no CPython >= 3.12 on this machine (e.g. pyenv install 3.12)")
    args = [_whipple_ext.__file__, _loop.__file__, json.dumps(list(astuple(paper())))]

    def probe(python: str) -> list:
        proc = subprocess.run([python, "-c", _EXTENSION_PROBE, *args], capture_output=True,
                              text=True, timeout=60, check=True, env={"PATH": os.defpath})
        return json.loads(proc.stdout)

    expected = probe(sys.executable)
    assert len(expected[0]) > 10 and len(expected[1]) == 10
    for python in later:
        assert probe(python) == expected, python
    print(f"the abi3 extensions give the same bits in {len(later)} later CPythons: {later}")
