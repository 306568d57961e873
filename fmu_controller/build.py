"""Build the steering-controller FMU (``SteeringController.fmu``) reproducibly.

``build_controller_fmu(out_dir)`` bundles the slave module, copies of ``laws.py`` and
``variables.py`` (the package ``bikefmu_controller_model``), of the FMU support
``fmukit`` (the package ``bikefmu_controller_fmi``) and a ``requirements.txt``
(numpy), and builds with :class:`fmukit.pythonfmu_build.PythonFmu`.  The same
sources and the same installed pythonfmu give a byte-identical FMU.  Command line:
``python -m fmu_controller.build OUT_DIR``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fmu_controller.variables import TABLE
from fmukit.pythonfmu_build import PythonFmu

FMU = PythonFmu(
    model_name="SteeringController", slave_module="bikefmu_steering_controller",
    source_package="fmu_controller", source_dir=Path(__file__).resolve().parent,
    model_package="bikefmu_controller_model", fmi_package="bikefmu_controller_fmi",
    model_files=("laws.py", "variables.py"), requirements=("numpy",))


def build_controller_fmu(out_dir: Path) -> Path:
    """Build ``SteeringController.fmu`` into ``out_dir`` (created if needed); return its path."""
    return FMU.build(out_dir, TABLE, canGetAndSetFMUstate=True, canSerializeFMUstate=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Build SteeringController.fmu")
    parser.add_argument("out_dir", type=Path, nargs="?", default=Path("."),
                        help="output directory (default: current directory)")
    args = parser.parse_args(argv)
    print(build_controller_fmu(args.out_dir))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
