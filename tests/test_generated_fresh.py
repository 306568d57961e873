"""The committed generated code is what the generators in tools/ generate (not stale, not edited).

tools/derive_whipple.py writes fmu_plant/whipple_generated.{py,h}; tools/derive_modelica.py
writes fmu_plant/whipple_modelica_generated.py from the same derivation, which the test runs
once for both (about half a minute; deselect with -m "not slow").
"""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GENERATOR = ROOT / "tools" / "derive_modelica.py"  # loads tools/derive_whipple.py as .dw
GENERATED = (ROOT / "fmu_plant" / "whipple_generated.py",
             ROOT / "fmu_plant" / "whipple_modelica_generated.py")


@pytest.mark.slow
def test_generated_files_are_fresh():
    sympy = pytest.importorskip("sympy", reason="sympy is needed to rerun the derivation")
    for generated in GENERATED:
        committed = generated.read_text(encoding="utf-8")
        header = re.search(r"^Generator: .*, sympy (\S+)\.$", committed, re.MULTILINE)
        assert header, f"{generated.name} names no sympy version in its header"
        if sympy.__version__ != header[1]:
            pytest.skip(f"{generated.name} was generated with sympy {header[1]}, sympy "
                        f"{sympy.__version__} is installed: the output depends on its version")
    spec = importlib.util.spec_from_file_location("derive_modelica", GENERATOR)
    derive_modelica = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(derive_modelica)
    derive_whipple = derive_modelica.dw
    d = derive_whipple.derive()
    outputs = {**derive_whipple.generate(d), **derive_modelica.generate(d)}  # {path: text}
    assert set(GENERATED) <= set(outputs)
    for path, text in outputs.items():
        generator = "derive_modelica" if path == GENERATED[1] else "derive_whipple"
        assert path.read_text(encoding="utf-8") == text, (
            f"{path.relative_to(ROOT)} is stale: regenerate with python tools/{generator}.py"
        )
