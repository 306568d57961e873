"""The direction of the dependencies between the packages, from every import statement.

``fmukit`` <- ``fmu_controller`` <- ``fmu_plant`` <- ``cosim``: fmukit imports only the standard
library and itself (pythonfmu and FMPy inside functions, where a build or the slave runtime
needs them; the slave runtime, bundled into every Python FMU, imports pythonfmu); fmu_controller
imports nothing of fmu_plant or cosim; fmu_plant nothing of cosim, and of fmu_controller only
the control law (``fmu_controller.laws``); the generic master ``cosim/engine`` imports only the
standard library, numpy, fmpy, itself and the exception bases ``fmukit.errors``.  Every module is parsed with ``ast`` (imports inside
functions included, relative imports resolved); nothing is imported.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: package -> the packages it must not import
FORBIDDEN = {"fmukit": ("fmu_controller", "fmu_plant", "cosim"),
             "fmu_controller": ("fmu_plant", "cosim"), "fmu_plant": ("cosim",)}
#: package -> the only modules of another project package it may import (prefix -> allowed)
ONLY = {"fmu_plant": {"fmu_controller": ("fmu_controller.laws",)}}
#: the ground floor and the third-party packages it may import: at module level, only the
#: slave runtime (the module bundled into the Python FMUs) imports pythonfmu
TOOLKIT = "fmukit"
TOOLKIT_MODULE_LEVEL = {"fmukit/slave.py": ("pythonfmu",)}
TOOLKIT_LAZY = ("pythonfmu", "fmpy")
#: the generic master and what it may import besides the standard library
ENGINE = "cosim/engine"
ENGINE_ALLOWED = ("numpy", "fmpy", "cosim.engine", "fmukit.errors")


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


def _module_level_lines(path: Path) -> set[int]:
    """The lines of the import statements at the top level of the module (not in a function)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    return {node.lineno for node in tree.body if isinstance(node, ast.Import | ast.ImportFrom)}


def _toolkit_violations(root: Path) -> list[str]:
    found = []
    for path in sorted((root / TOOLKIT).rglob("*.py")):
        rel = str(path.relative_to(root))
        top_level = _module_level_lines(path)
        for line, name in imported(path, root):
            top = name.split(".")[0]
            if top in sys.stdlib_module_names or top in FORBIDDEN or top == "cosim":
                continue  # the project's packages: FORBIDDEN
            allowed = TOOLKIT_MODULE_LEVEL.get(rel, ()) + (
                () if line in top_level else TOOLKIT_LAZY)
            if not _within(name, allowed):
                found.append(f"{rel}:{line}: {name}")
    return found


def violations(root: Path) -> list[str]:
    """Every import under ``root`` against the dependency direction, as "file:line: name"."""
    found = []
    for package, forbidden in FORBIDDEN.items():
        only = ONLY.get(package, {})
        for path in sorted((root / package).rglob("*.py")):
            found += [f"{path.relative_to(root)}:{line}: {name}"
                      for line, name in imported(path, root) if _within(name, forbidden)
                      or any(_within(name, (other,)) and not _within(name, allowed)
                             for other, allowed in only.items())]
    for path in sorted((root / ENGINE).rglob("*.py")):
        for line, name in imported(path, root):
            top = name.split(".")[0]
            if top not in sys.stdlib_module_names and not _within(name, ENGINE_ALLOWED):
                found.append(f"{path.relative_to(root)}:{line}: {name}")
    return found + _toolkit_violations(root)


def test_imports_follow_the_dependency_direction():
    assert (ROOT / ENGINE / "master.py").is_file()
    assert violations(ROOT) == []


def test_the_check_finds_planted_imports(tmp_path):
    planted = {
        "fmukit/bad.py": "import numpy\nfrom fmu_controller import laws\n",
        "fmukit/lazy.py": "import json\nimport pythonfmu\ndef f():\n    import fmpy\n"
                          "    from pythonfmu import Fmi2Slave\n    import scipy\n",
        "fmukit/slave.py": "from pythonfmu import Fmi2Slave\nfrom . import table\n",  # allowed
        "fmu_controller/fmi/bad.py": "def f():\n    from fmu_plant import params\n",
        "fmu_controller/worse.py": "import cosim.engine\n",
        "fmu_plant/bad.py": "import numpy\nfrom cosim.project import project_fmu\n",
        "fmu_plant/sub/rel.py": "from .. import whipple\nimport cosim.plot as p\n",
        "cosim/engine/bad.py": "import scipy.linalg\nfrom fmu_plant.model.whipple import Bicycle\n",
        "cosim/engine/rel.py": "from .. import project\nfrom . import model\n",
        "cosim/engine/good.py": "import math, ctypes\nimport numpy as np\nfrom fmpy import fmi2\n"
                                "from cosim.engine.model import Scenario\n",
        "cosim/project.py": "from fmu_plant.fmu.build import build_plant_fmu\n",  # allowed
        "fmu_plant/law.py": "from fmu_controller.laws import sat\nimport fmukit.table\n"
                            "from fmu_controller.build import FMU\n",
    }
    for name, text in planted.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    found = violations(tmp_path)
    assert found == [
        "fmukit/bad.py:2: fmu_controller",
        "fmu_controller/fmi/bad.py:2: fmu_plant",
        "fmu_controller/worse.py:1: cosim.engine",
        "fmu_plant/bad.py:2: cosim.project",
        "fmu_plant/law.py:3: fmu_controller.build",
        "fmu_plant/sub/rel.py:2: cosim.plot",
        "cosim/engine/bad.py:1: scipy.linalg",
        "cosim/engine/bad.py:2: fmu_plant.model.whipple",
        "cosim/engine/rel.py:1: cosim",
        "cosim/engine/rel.py:1: cosim.project",
        "fmukit/bad.py:1: numpy",
        "fmukit/lazy.py:2: pythonfmu",
        "fmukit/lazy.py:6: scipy",
    ], found
