"""The committed generated code is what the generators generate (not stale, not edited).

``python -m fmu_plant.model.codegen`` writes fmu_plant/model/generated/{whipple.py, whipple.h, modelica.py}
from one derivation, which the test runs once (about half a minute; deselect with
-m "not slow").
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "fmu_plant" / "model" / "generated"


@pytest.mark.slow
def test_generated_files_are_fresh():
    sympy = pytest.importorskip("sympy", reason="sympy is needed to rerun the derivation")
    for name in ("whipple.py", "modelica.py"):
        committed = (GENERATED / name).read_text(encoding="utf-8")
        header = re.search(r"^Generator: .*, sympy (\S+)\.$", committed, re.MULTILINE)
        assert header, f"{name} names no sympy version in its header"
        if sympy.__version__ != header[1]:
            pytest.skip(f"{name} was generated with sympy {header[1]}, sympy "
                        f"{sympy.__version__} is installed: the output depends on its version")
    from fmu_plant.model.codegen.__main__ import generate

    outputs = generate()  # {path: text}
    assert set(outputs) == {GENERATED / n for n in ("whipple.py", "whipple.h", "modelica.py")}
    for path, text in outputs.items():
        assert path.read_text(encoding="utf-8") == text, (
            f"{path.relative_to(ROOT)} is stale: regenerate with python -m fmu_plant.model.codegen")
