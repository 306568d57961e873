"""Build the bicycle-plant FMU (``BicyclePlant.fmu``) reproducibly.

``build_plant_fmu(out_dir, params=None)`` bundles the slave module ``bikefmu_bicycle_plant.py``,
the model as the package ``bikefmu_plant_model`` inside ``resources/`` (copies of ``plant.py``,
``variables.py``, ``whipple.py``, ``params.py``, ``noise.py``, ``generated/whipple.py``, the compiled
accelerator ``_whipple_ext*.so`` if it was built, and ``defaults.json``: the physical parameter
set, ``paper`` unless ``params`` is given), the FMU support ``fmukit`` (as
``bikefmu_plant_fmi``) and a ``requirements.txt`` (numpy, scipy), and builds with
:class:`fmukit.pythonfmu_build.PythonFmu`.

The accelerator is a binary for the build platform; on another platform ``whipple.py`` falls
back to the generated Python code.  Command line: ``python -m fmu_plant.fmu.build OUT_DIR``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fmu_plant.fmu.variables import TABLE
from fmu_plant.model.params import BicycleParameters, get_parameters, paper
from fmukit.pythonfmu_build import PythonFmu

HERE = Path(__file__).resolve().parent
#: the package fmu_plant: the bundled files are named relative to it
PACKAGE = HERE.parent

FMU = PythonFmu(
    model_name="BicyclePlant", slave_module="bikefmu_bicycle_plant", source_package="fmu_plant",
    source_dir=PACKAGE, slave_dir=HERE, model_package="bikefmu_plant_model",
    fmi_package="bikefmu_plant_fmi",
    model_files=("fmu/__init__.py", "fmu/plant.py", "fmu/variables.py", "fmu/noise.py",
                 "model/__init__.py", "model/whipple.py", "model/params.py",
                 "model/generated/__init__.py", "model/generated/whipple.py"),
    requirements=("numpy", "scipy"))


def build_plant_fmu(out_dir: Path, params: BicycleParameters | None = None) -> Path:
    """Build ``BicyclePlant.fmu`` into ``out_dir`` (created if needed); return its path.

    ``params``: the default physical parameters of the FMU (default: the ``paper`` set).
    """
    params = paper() if params is None else params
    extra = {f"model/{ext.name}": ext.read_bytes()
             for ext in sorted((PACKAGE / "model").glob("_whipple_ext*.so"))}
    extra["fmu/defaults.json"] = (json.dumps(params.to_dict(), indent=1) + "\n").encode("utf-8")
    return FMU.build(out_dir, TABLE, extra, canGetAndSetFMUstate=True,
                     canSerializeFMUstate=True, canHandleVariableCommunicationStepSize=True)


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
