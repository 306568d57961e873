"""The committed generated code is what its generator in tools/ generates (not stale, not edited).

tools/derive_whipple.py writes fmu_plant/whipple_generated.{py,h}; tools/derive_modelica.py
writes fmu_plant/whipple_modelica_generated.py from the same derivation.  Each test reruns the
symbolic derivation (about half a minute; deselect with -m "not slow").
"""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GENERATOR = ROOT / "tools" / "derive_whipple.py"
GENERATED = ROOT / "fmu_plant" / "whipple_generated.py"
MODELICA_GENERATOR = ROOT / "tools" / "derive_modelica.py"
MODELICA_GENERATED = ROOT / "fmu_plant" / "whipple_modelica_generated.py"


def assert_fresh(generator: Path, generated: Path) -> None:
    """Rerun generator's generate() and compare every file with the committed one."""
    sympy = pytest.importorskip("sympy", reason="sympy is needed to rerun the derivation")
    committed = generated.read_text(encoding="utf-8")
    header = re.search(r"^Generator: .*, sympy (\S+)\.$", committed, re.MULTILINE)
    assert header, f"{generated.name} names no sympy version in its header"
    if sympy.__version__ != header[1]:
        pytest.skip(f"{generated.name} was generated with sympy {header[1]}, sympy "
                    f"{sympy.__version__} is installed: the output depends on its version")
    spec = importlib.util.spec_from_file_location(generator.stem, generator)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    outputs = module.generate()  # {path: text}
    assert generated in outputs
    for path, text in outputs.items():
        assert path.read_text(encoding="utf-8") == text, (
            f"{path.relative_to(ROOT)} is stale: regenerate with python "
            f"{generator.relative_to(ROOT)}"
        )


@pytest.mark.slow
def test_generated_files_are_fresh():
    assert_fresh(GENERATOR, GENERATED)


@pytest.mark.slow
def test_generated_modelica_equations_are_fresh():
    assert_fresh(MODELICA_GENERATOR, MODELICA_GENERATED)
