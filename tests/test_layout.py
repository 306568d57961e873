"""The direction of the dependencies between the packages, from every import statement.

``fmu_controller`` <- ``fmu_plant`` <- ``cosim``: fmu_controller imports nothing of fmu_plant
or cosim, fmu_plant nothing of cosim; the generic master ``cosim/engine`` imports only the
standard library, numpy, fmpy and itself.  Every module is parsed with ``ast`` (imports inside
functions included, relative imports resolved); nothing is imported.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: package -> the packages it must not import
FORBIDDEN = {"fmu_controller": ("fmu_plant", "cosim"), "fmu_plant": ("cosim",)}
#: the generic master and what it may import besides the standard library
ENGINE = "cosim/engine"
ENGINE_ALLOWED = ("numpy", "fmpy", "cosim.engine")


def imported(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the module at ``path`` under ``root``;
    ``from X import a`` gives X, and X.a too when X is a relative package (``from . import a``)."""
    package = path.relative_to(root).with_suffix("").parts[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = list(package[:len(package) - node.level + 1]) if node.level else []
            name = ".".join([*base, *([node.module] if node.module else [])])
            out.append((node.lineno, name))
            if node.module is None:
                out += [(node.lineno, f"{name}.{alias.name}") for alias in node.names]
    return sorted(out)


def _within(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def violations(root: Path) -> list[str]:
    """Every import under ``root`` against the dependency direction, as "file:line: name"."""
    found = []
    for package, forbidden in FORBIDDEN.items():
        for path in sorted((root / package).rglob("*.py")):
            found += [f"{path.relative_to(root)}:{line}: {name}"
                      for line, name in imported(path, root) if _within(name, forbidden)]
    for path in sorted((root / ENGINE).rglob("*.py")):
        for line, name in imported(path, root):
            top = name.split(".")[0]
            if top not in sys.stdlib_module_names and not _within(name, ENGINE_ALLOWED):
                found.append(f"{path.relative_to(root)}:{line}: {name}")
    return found


def test_imports_follow_the_dependency_direction():
    assert (ROOT / ENGINE / "master.py").is_file()
    assert violations(ROOT) == []


def test_the_check_finds_planted_imports(tmp_path):
    planted = {
        "fmu_controller/fmi/bad.py": "def f():\n    from fmu_plant import params\n",
        "fmu_controller/worse.py": "import cosim.engine\n",
        "fmu_plant/bad.py": "import numpy\nfrom cosim.project import project_fmu\n",
        "fmu_plant/sub/rel.py": "from .. import whipple\nimport cosim.plot as p\n",
        "cosim/engine/bad.py": "import scipy.linalg\nfrom fmu_plant.whipple import Bicycle\n",
        "cosim/engine/rel.py": "from .. import project\nfrom . import model\n",
        "cosim/engine/good.py": "import math, ctypes\nimport numpy as np\nfrom fmpy import fmi2\n"
                                "from cosim.engine.model import Scenario\n",
        "cosim/project.py": "from fmu_plant.build import build_plant_fmu\n",  # allowed
    }
    for name, text in planted.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    found = violations(tmp_path)
    assert found == [
        "fmu_controller/fmi/bad.py:2: fmu_plant",
        "fmu_controller/worse.py:1: cosim.engine",
        "fmu_plant/bad.py:2: cosim.project",
        "fmu_plant/sub/rel.py:2: cosim.plot",
        "cosim/engine/bad.py:1: scipy.linalg",
        "cosim/engine/bad.py:2: fmu_plant.whipple",
        "cosim/engine/rel.py:1: cosim",
        "cosim/engine/rel.py:1: cosim.project",
    ], found
