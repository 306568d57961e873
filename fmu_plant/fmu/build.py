"""Build the bicycle-plant FMU (``BicyclePlant.fmu``) reproducibly.

``plant_spec(params=None)`` is its build spec (:class:`fmukit.spec.FmuSpec`): the slave module
``bikefmu_bicycle_plant.py``, the model as the package ``bikefmu_plant_model`` inside
``resources/`` (copies of ``plant.py``, ``variables.py``, ``whipple.py``, ``params.py``,
``noise.py``, ``generated/whipple.py``, the compiled accelerator ``_whipple_ext*.so`` if it was
built, and ``defaults.json``: the physical parameter set, ``paper`` unless ``params`` is
given), the slave runtime of ``fmukit`` (as ``bikefmu_plant_fmi``) and a ``requirements.txt``
(numpy, scipy); ``build_plant_fmu(out_dir, params=None)`` builds it with
:func:`fmukit.pythonfmu_build.build_python_fmu`.

The accelerator is a binary for the build platform; on another platform ``whipple.py`` falls
back to the generated Python code.  Command line: ``python -m fmu_plant.fmu.build OUT_DIR``.
"""

from __future__ import annotations

import argparse
import json
import uuid
from pathlib import Path

from fmu_plant.fmu import variables
from fmu_plant.model import params as params_module
from fmu_plant.model.params import BicycleParameters, get_parameters, paper
from fmukit import pythonfmu_build, release
from fmukit.spec import FmuSpec, PythonPackaging

HERE = Path(__file__).resolve().parent
#: the package fmu_plant: the bundled files are named relative to it
PACKAGE = HERE.parent
MODEL_PACKAGE = "bikefmu_plant_model"
FMI_PACKAGE = "bikefmu_plant_fmi"
SLAVE_MODULE = "bikefmu_bicycle_plant"
#: the bundled modules of fmu_plant (relative to it)
MODEL_FILES = ("fmu/__init__.py", "fmu/plant.py", "fmu/variables.py", "fmu/noise.py",
               "model/__init__.py", "model/whipple.py", "model/params.py",
               "model/generated/__init__.py", "model/generated/whipple.py")

#: the description of the plant FMUs (Python and native)
DESCRIPTION = (
    "Nonlinear Whipple bicycle (lean positive right, steer positive left). Mode 'servo': "
    "rate-limited second-order steer servo following steer_command and prescribed rear-wheel "
    "speed; mode 'torque': full 5-D model driven by steer and drive torques. Each "
    "communication step is integrated with fixed-step RK4 (integrator 'rk4', the default: "
    "substeps <= max_substep) or, in BicyclePlant.fmu only, with scipy solve_ivp DOP853 "
    "(integrator 'dop853', rtol 1e-10, atol 1e-12). "
    "Lean sensor with drift, white noise and random-walk bias. A step in which |theta| "
    "would exceed fall_angle is refused (fmi2Discard, the state kept at the step's start) "
    "and sets 'fallen'."
)


#: the citations of the plant FMUs' model (their documentation/index.html)
REFERENCES = (
    ("F. J. W. Whipple, \"The stability of the motion of a bicycle\", Quarterly Journal of Pure "
    "and Applied Mathematics 30 (1899) 312-348: the model (rear wheel, rear frame with rider, "
    "front frame, front wheel; knife-edge wheels rolling without slip)."),
    ("J. P. Meijaard, J. M. Papadopoulos, A. Ruina, A. L. Schwab, \"Linearized dynamics "
    "equations for the balance and steer of a bicycle: a benchmark and review\", Proc. R. "
    "Soc. A 463 (2007) 1955-1982, doi:10.1098/rspa.2007.0091: the benchmark the model is "
    "tested against; its Table 1 is the parameter set 'benchmark' (the FMU's defaults are the "
    "project's set 'paper' unless built with --params)."),
    ("P. Basu-Mandal, A. Chatterjee, J. M. Papadopoulos, \"Hands-free circular motions of a "
    "benchmark bicycle\", Proc. R. Soc. A 463 (2007) 1983-2003, doi:10.1098/rspa.2007.1849: "
    "the nonlinear benchmark state the accelerations are tested against."),
)


def defaults_json(params: BicycleParameters) -> bytes:
    """The ``defaults.json`` the slave reads its physical parameters from."""
    return (json.dumps(params.to_dict(), indent=1) + "\n").encode("utf-8")


def plant_spec(params: BicycleParameters | None = None) -> FmuSpec:
    """The build spec of ``BicyclePlant.fmu`` whose physical parameters start at ``params``
    (default: the ``paper`` set)."""
    params = paper() if params is None else params
    runtime, runtime_init = pythonfmu_build.runtime_files(FMI_PACKAGE, "BicyclePlant")
    accelerators = sorted((PACKAGE / "model").glob("_whipple_ext*.so"))
    init = '"""Bundled copy of the bikefmu model (BicyclePlant.fmu)."""\n'
    return FmuSpec(
        model_identifier="BicyclePlant", kind="python", description=DESCRIPTION,
        generation_tool=(f"bikefmu {release.VERSION} fmu_plant/fmu/build.py "
                         f"({pythonfmu_build.pythonfmu_version()})"),
        guid_namespace=uuid.uuid5(uuid.NAMESPACE_URL, "bikefmu:fmu_plant:BicyclePlant"),
        table=variables.table(params),
        capabilities=pythonfmu_build.CAPABILITIES,
        python=PythonPackaging(
            slave_module=SLAVE_MODULE,
            renames={"fmukit": FMI_PACKAGE, "fmu_plant": MODEL_PACKAGE},
            support_package=FMI_PACKAGE, requirements=("numpy", "scipy")),
        python_files={f"{SLAVE_MODULE}.py": HERE / f"{SLAVE_MODULE}.py",
                      **{f"{MODEL_PACKAGE}/{name}": PACKAGE / name for name in MODEL_FILES},
                      **{f"{MODEL_PACKAGE}/model/{ext.name}": ext for ext in accelerators},
                      **runtime},
        generated={f"{MODEL_PACKAGE}/__init__.py": init.encode("utf-8"),
                   f"{MODEL_PACKAGE}/fmu/defaults.json": defaults_json(params), **runtime_init},
        build_files=(Path(__file__).resolve(), Path(variables.__file__).resolve(),
                     Path(params_module.__file__).resolve(), *pythonfmu_build.build_files()),
        references=REFERENCES, licenses=pythonfmu_build.LICENSES)


def build_plant_fmu(out_dir: Path, params: BicycleParameters | None = None) -> Path:
    """Build ``BicyclePlant.fmu`` into ``out_dir`` (created if needed); return its path.

    ``params``: the default physical parameters of the FMU (default: the ``paper`` set).
    """
    return pythonfmu_build.build_python_fmu(plant_spec(params), out_dir)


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
