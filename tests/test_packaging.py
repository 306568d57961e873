"""The wheel carries the shipped scenarios and studies and the sources of the export library:
``pip wheel`` of a copy of the source tree, then ``bikefmu run --list`` and ``bikefmu
montecarlo --list`` from the unpacked wheel (no checkout on the path) list all of them."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p.name for p in (ROOT / "scenarios").glob("*.toml"))
STUDIES = sorted(p.name for p in (ROOT / "scenarios" / "studies").glob("*.toml"))


@pytest.mark.slow
def test_wheel_contains_the_shipped_scenarios(tmp_path):
    assert len(SHIPPED) == 8 and len(STUDIES) == 2
    src = tmp_path / "src"  # a copy, so that the build writes nothing into the source tree
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("fmukit", "fmu_plant", "fmu_controller", "cosim", "scenarios"):
        shutil.copytree(ROOT / name, src / name, symlinks=True, ignore=shutil.ignore_patterns(
            "__pycache__", "*.so", "*.fmu"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", str(src), "-w",
                    str(tmp_path / "dist")], check=True, timeout=600, capture_output=True)
    wheel, = (tmp_path / "dist").glob("bikefmu-*.whl")
    with zipfile.ZipFile(wheel) as zf:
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
