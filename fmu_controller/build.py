"""Build the steering-controller FMU (``SteeringController.fmu``) reproducibly.

``build_controller_fmu(out_dir)`` bundles the slave module, a copy of ``laws.py`` (under the
unique module name ``bikefmu_controller_laws``), a copy of ``fmu_controller/fmi/guard.py`` (as
``bikefmu_controller_guard``) and a ``requirements.txt``, and builds with
``fmu_controller.fmi.pythonfmu_build.build_fmu``: units and output dependencies in ``modelDescription.xml``, no
``generationDateAndTime``, a GUID derived from the content, and a deterministic archive.

The same sources and the same installed pythonfmu therefore give a byte-identical
``modelDescription.xml`` (and FMU).  Command line: ``python -m fmu_controller.build OUT_DIR``.
"""

from __future__ import annotations

import argparse
import uuid
from pathlib import Path

from fmu_controller.fmi import guard, pythonfmu_build

HERE = Path(__file__).resolve().parent

#: module name of the slave inside the FMU (unique on purpose)
SLAVE_MODULE = "bikefmu_steering_controller"
#: module name of the bundled copy of laws.py inside the FMU
LAWS_MODULE = "bikefmu_controller_laws"
#: module name of the bundled copy of fmi/guard.py inside the FMU
GUARD_MODULE = "bikefmu_controller_guard"
MODEL_NAME = "SteeringController"
FMU_NAME = f"{MODEL_NAME}.fmu"

REQUIREMENTS = "numpy\n"

_GUID_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "bikefmu:fmu_controller:SteeringController")


def build_controller_fmu(out_dir: Path) -> Path:
    """Build ``SteeringController.fmu`` into ``out_dir`` (created if needed); return its path."""
    return pythonfmu_build.build_fmu(
        slave_module=SLAVE_MODULE,
        slave_source=(HERE / f"{SLAVE_MODULE}.py").read_bytes(),
        sources={
            f"{LAWS_MODULE}.py": (HERE / "laws.py").read_bytes(),
            f"{GUARD_MODULE}.py": Path(guard.__file__).read_bytes(),
            "requirements.txt": REQUIREMENTS.encode("utf-8"),
        },
        fmu_name=FMU_NAME,
        out_dir=Path(out_dir),
        guid_namespace=_GUID_NAMESPACE,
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
