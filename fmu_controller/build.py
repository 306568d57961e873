"""Build the steering-controller FMU (``SteeringController.fmu``) reproducibly.

``build_controller_fmu(out_dir)`` bundles the slave module, copies of ``laws.py`` and
``variables.py`` (the package ``bikefmu_controller_model``), of the FMU support
``fmu_controller.fmi`` (the package ``bikefmu_controller_fmi``) and a ``requirements.txt``, and
builds with :func:`fmu_controller.fmi.pythonfmu_build.build_fmu`.  The same sources and the same
installed pythonfmu give a byte-identical FMU.  Command line: ``python -m fmu_controller.build
OUT_DIR``.
"""

from __future__ import annotations

import argparse
import uuid
from pathlib import Path

from fmu_controller.fmi import pythonfmu_build, table
from fmu_controller.variables import TABLE

HERE = Path(__file__).resolve().parent

#: module name of the slave inside the FMU (unique on purpose)
SLAVE_MODULE = "bikefmu_steering_controller"
#: the FMU's names of the bundled packages
MODEL_PACKAGE = "bikefmu_controller_model"
FMI_PACKAGE = "bikefmu_controller_fmi"
RENAMES = {"fmu_controller.fmi": FMI_PACKAGE, "fmu_controller": MODEL_PACKAGE}
MODEL_NAME = "SteeringController"
FMU_NAME = f"{MODEL_NAME}.fmu"

REQUIREMENTS = "numpy\n"

_GUID_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "bikefmu:fmu_controller:SteeringController")

#: the FMU support files every Python FMU bundles (paths relative to fmu_controller/fmi/)
FMI_FILES = ("__init__.py", "slave.py", "table.py")


def fmi_sources(package: str, renames: dict[str, str]) -> dict[str, bytes]:
    """The bundled copy of ``fmu_controller.fmi`` as the FMU's ``package``."""
    return pythonfmu_build.bundle(package, {f: HERE / "fmi" / f for f in FMI_FILES}, renames)


def model_sources() -> dict[str, bytes]:
    """{path inside resources/: content} of everything bundled besides the slave module."""
    init = b'"""Bundled copy of the bikefmu steering control law (SteeringController.fmu)."""\n'
    return {
        f"{MODEL_PACKAGE}/__init__.py": init,
        **pythonfmu_build.bundle(MODEL_PACKAGE, {"laws.py": HERE / "laws.py",
                                                 "variables.py": HERE / "variables.py"}, RENAMES),
        **fmi_sources(FMI_PACKAGE, RENAMES),
        "requirements.txt": REQUIREMENTS.encode("utf-8"),
    }


def build_controller_fmu(out_dir: Path) -> Path:
    """Build ``SteeringController.fmu`` into ``out_dir`` (created if needed); return its path."""
    return pythonfmu_build.build_fmu(
        slave_module=SLAVE_MODULE,
        slave_source=pythonfmu_build.vendored((HERE / f"{SLAVE_MODULE}.py").read_bytes(),
                                              RENAMES),
        sources=model_sources(),
        fmu_name=FMU_NAME,
        out_dir=Path(out_dir),
        guid_namespace=_GUID_NAMESPACE,
        units=table.units(TABLE),
        dependencies=table.dependencies(TABLE),
        canGetAndSetFMUstate=True,
        canSerializeFMUstate=True,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Build SteeringController.fmu")
    parser.add_argument("out_dir", type=Path, nargs="?", default=Path("."),
                        help="output directory (default: current directory)")
    args = parser.parse_args(argv)
    print(build_controller_fmu(args.out_dir))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
