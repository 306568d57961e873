"""Build the bicycle-plant FMU (``BicyclePlant.fmu``) reproducibly.

``build_plant_fmu(out_dir, params=None)`` bundles the slave module ``bikefmu_bicycle_plant.py``,
the model as the package ``bikefmu_plant_model`` inside ``resources/`` (copies of ``plant.py``,
``variables.py``, ``whipple.py``, ``params.py``, ``generated/whipple.py``, the compiled
accelerator ``_whipple_ext*.so`` if it was built, and ``defaults.json``: the physical parameter
set, ``paper`` unless ``params`` is given), the FMU support ``fmu_controller.fmi`` (as
``bikefmu_plant_fmi``) and a ``requirements.txt`` (numpy, scipy), and builds with
:func:`fmu_controller.fmi.pythonfmu_build.build_fmu`.

The accelerator is a binary for the build platform; on another platform ``whipple.py`` falls
back to the generated Python code.  Command line: ``python -m fmu_plant.build OUT_DIR``.
"""

from __future__ import annotations

import argparse
import json
import uuid
from pathlib import Path

from fmu_controller.build import fmi_sources
from fmu_controller.fmi import pythonfmu_build, table
from fmu_plant.params import BicycleParameters, get_parameters, paper
from fmu_plant.variables import TABLE

HERE = Path(__file__).resolve().parent

SLAVE_MODULE = "bikefmu_bicycle_plant"
MODEL_PACKAGE = "bikefmu_plant_model"
FMI_PACKAGE = "bikefmu_plant_fmi"
RENAMES = {"fmu_controller.fmi": FMI_PACKAGE, "fmu_plant": MODEL_PACKAGE}
MODEL_NAME = "BicyclePlant"
FMU_NAME = f"{MODEL_NAME}.fmu"
REQUIREMENTS = "numpy\nscipy\n"

#: the bundled modules of fmu_plant (paths relative to fmu_plant/)
MODEL_FILES = ("plant.py", "variables.py", "whipple.py", "params.py", "generated/__init__.py",
               "generated/whipple.py")

_GUID_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "bikefmu:fmu_plant:BicyclePlant")


def model_sources(params: BicycleParameters | None = None) -> dict[str, bytes]:
    """{path inside resources/: content} of everything bundled besides the slave module."""
    params = paper() if params is None else params
    pkg = MODEL_PACKAGE
    files = {name: HERE / name for name in MODEL_FILES}
    files.update({ext.name: ext for ext in sorted(HERE.glob("_whipple_ext*.so"))})
    init = b'"""Bundled copy of the bikefmu Whipple model (BicyclePlant.fmu)."""\n'
    return {
        f"{pkg}/__init__.py": init,
        **pythonfmu_build.bundle(pkg, files, RENAMES),
        f"{pkg}/defaults.json": (json.dumps(params.to_dict(), indent=1) + "\n").encode("utf-8"),
        **fmi_sources(FMI_PACKAGE, RENAMES),
        "requirements.txt": REQUIREMENTS.encode("utf-8"),
    }


def build_plant_fmu(out_dir: Path, params: BicycleParameters | None = None) -> Path:
    """Build ``BicyclePlant.fmu`` into ``out_dir`` (created if needed); return its path.

    ``params``: the default physical parameters of the FMU (default: the ``paper`` set).
    """
    return pythonfmu_build.build_fmu(
        slave_module=SLAVE_MODULE,
        slave_source=pythonfmu_build.vendored((HERE / f"{SLAVE_MODULE}.py").read_bytes(),
                                              RENAMES),
        sources=model_sources(params),
        fmu_name=FMU_NAME,
        out_dir=Path(out_dir),
        guid_namespace=_GUID_NAMESPACE,
        units=table.units(TABLE),
        dependencies=table.dependencies(TABLE),
        canGetAndSetFMUstate=True,
        canSerializeFMUstate=True,
        canHandleVariableCommunicationStepSize=True,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Build BicyclePlant.fmu")
    parser.add_argument("out_dir", type=Path, nargs="?", default=Path("."))
    parser.add_argument("--params", default=None, help="parameter set name or file")
    args = parser.parse_args(argv)
    params = get_parameters(args.params) if args.params else None
    print(build_plant_fmu(args.out_dir, params))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
