"""Build the bicycle-plant FMU (``BicyclePlant.fmu``) reproducibly.

``build_plant_fmu(out_dir, params=None)`` bundles the slave module
``bikefmu_bicycle_plant.py``, the model as the package ``bikefmu_plant_model`` inside
``resources/`` (``whipple.py``, ``whipple_generated.py``, ``noise.py``, ``params.py``, the compiled
accelerator ``_whipple_ext*.so`` if it was built, and ``defaults.json``: the physical parameter
set, ``paper`` unless ``params`` is given), a copy of ``cosim/fmu_guard.py`` (as
``bikefmu_plant_guard``) and a ``requirements.txt`` (numpy, scipy), and builds with
``cosim.fmu_tools.build_fmu`` (units, output dependencies, content GUID, deterministic zip).

The bundled ``params.py`` differs from the source in one line: its ``import tomli_w`` (needed
only to write parameter files) is made optional, so the FMU needs nothing but numpy and scipy.
The accelerator is a binary for the build platform; on another platform ``whipple.py`` falls
back to the generated Python code.  ``systems.py`` is not bundled (the slave has its own
vector field).  Command line: ``python -m fmu_plant.build OUT_DIR``.
"""

from __future__ import annotations

import argparse
import json
import uuid
from pathlib import Path

from cosim import fmu_tools
from fmu_plant.params import BicycleParameters, paper

HERE = Path(__file__).resolve().parent
COSIM = HERE.parent / "cosim"

SLAVE_MODULE = "bikefmu_bicycle_plant"
MODEL_PACKAGE = "bikefmu_plant_model"
GUARD_MODULE = "bikefmu_plant_guard"
MODEL_NAME = "BicyclePlant"
FMU_NAME = f"{MODEL_NAME}.fmu"
REQUIREMENTS = "numpy\nscipy\n"

_GUID_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "bikefmu:fmu_plant:BicyclePlant")

_TOMLI_W_IMPORT = "import tomli_w\n"
_TOMLI_W_OPTIONAL = ("try:  # bundled copy inside BicyclePlant.fmu: writing TOML is not needed\n"
                     "    import tomli_w\n"
                     "except ImportError:\n"
                     "    tomli_w = None\n")


def _bundled_params_source() -> bytes:
    text = (HERE / "params.py").read_text(encoding="utf-8")
    if text.count(_TOMLI_W_IMPORT) != 1:
        raise RuntimeError("fmu_plant/params.py: expected exactly one 'import tomli_w' line")
    return text.replace(_TOMLI_W_IMPORT, _TOMLI_W_OPTIONAL).encode("utf-8")


def model_sources(params: BicycleParameters | None = None) -> dict[str, bytes]:
    """{path inside resources/: content} of everything bundled besides the slave module."""
    params = paper() if params is None else params
    pkg = MODEL_PACKAGE
    sources = {
        f"{pkg}/__init__.py": b'"""Bundled copy of the bikefmu Whipple model (BicyclePlant.fmu)."""\n',
        f"{pkg}/whipple.py": (HERE / "whipple.py").read_bytes(),
        f"{pkg}/whipple_generated.py": (HERE / "whipple_generated.py").read_bytes(),
        f"{pkg}/noise.py": (HERE / "noise.py").read_bytes(),
        f"{pkg}/params.py": _bundled_params_source(),
        f"{pkg}/defaults.json": (json.dumps(params.to_dict(), indent=1) + "\n").encode("utf-8"),
        f"{GUARD_MODULE}.py": (COSIM / "fmu_guard.py").read_bytes(),
        "requirements.txt": REQUIREMENTS.encode("utf-8"),
    }
    for ext in sorted(HERE.glob("_whipple_ext*.so")):
        sources[f"{pkg}/{ext.name}"] = ext.read_bytes()
    return sources


def build_plant_fmu(out_dir: Path, params: BicycleParameters | None = None) -> Path:
    """Build ``BicyclePlant.fmu`` into ``out_dir`` (created if needed); return its path.

    ``params``: the default physical parameters of the FMU (default: the ``paper`` set).
    """
    return fmu_tools.build_fmu(
        slave_module=SLAVE_MODULE,
        slave_source=(HERE / f"{SLAVE_MODULE}.py").read_bytes(),
        sources=model_sources(params),
        fmu_name=FMU_NAME,
        out_dir=Path(out_dir),
        guid_namespace=_GUID_NAMESPACE,
        canGetAndSetFMUstate=True,
        canSerializeFMUstate=True,
        canHandleVariableCommunicationStepSize=True,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Build BicyclePlant.fmu")
    parser.add_argument("out_dir", type=Path, nargs="?", default=Path("."))
    parser.add_argument("--params", default=None, help="parameter set name or file")
    args = parser.parse_args(argv)
    from fmu_plant.params import get_parameters
    params = get_parameters(args.params) if args.params else None
    print(build_plant_fmu(args.out_dir, params))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
