"""Build the steering-controller FMU (``SteeringController.fmu``) reproducibly.

:data:`SPEC` is its build spec (:class:`fmukit.spec.FmuSpec`): the slave module, copies of
``laws.py`` and ``variables.py`` (the package ``bikefmu_controller_model``), of the slave
runtime of ``fmukit`` (the package ``bikefmu_controller_fmi``) and a ``requirements.txt``
(numpy); ``build_controller_fmu(out_dir)`` builds it with
:func:`fmukit.pythonfmu_build.build_python_fmu`.  The same sources and the same installed
pythonfmu give a byte-identical FMU.  Command line: ``python -m fmu_controller.build OUT_DIR``.
"""

from __future__ import annotations

import argparse
import uuid
from pathlib import Path

from fmu_controller import variables
from fmukit import pythonfmu_build, release
from fmukit.spec import FmuSpec, PythonPackaging

HERE = Path(__file__).resolve().parent
MODEL_PACKAGE = "bikefmu_controller_model"
FMI_PACKAGE = "bikefmu_controller_fmi"
SLAVE_MODULE = "bikefmu_steering_controller"

#: the description of the controller FMUs (Python and native)
DESCRIPTION = (
    "Bicycle steering controller (lean positive right, steer positive left). "
    "steer_command = clip(c1*theta_measured + c0~, +-steer_limit), computed from the current "
    "input whenever read (direct feedthrough); wheel_speed_command = omega0; intercept = c0~. "
    "Law 'linear': c0~ = c0. Law 'modified': d c0~/dt = eps*sat((c1*theta_measured + c0~ - "
    "delta_star)/delta1), c0~(start) = c0, advanced exactly over each communication step with "
    "theta_measured held at its value at the step start. delta_measured is checked but unused "
    "(ideal steer servo). Bad parameters fail initialization; non-finite inputs or h <= 0 make "
    "doStep return fmi2Discard without changing the state."
)


#: the citation of the controller FMUs' laws (their documentation/index.html)
REFERENCES = (
    ("The steering laws of bikefmu (fmu_controller/laws.py, the derivation and stability "
    "analysis in docs/theory.md): steer into the fall, delta = c1*theta + c0 with c1 < 0, and "
    "the modified law whose intercept c0~ integrates the saturated steer error."),
    ("J. P. Meijaard, J. M. Papadopoulos, A. Ruina, A. L. Schwab, \"Linearized dynamics "
    "equations for the balance and steer of a bicycle: a benchmark and review\", Proc. R. "
    "Soc. A 463 (2007) 1955-1982, doi:10.1098/rspa.2007.0091: the bicycle the laws balance."),
)


def _spec() -> FmuSpec:
    runtime, runtime_init = pythonfmu_build.runtime_files(FMI_PACKAGE, "SteeringController")
    init = '"""Bundled copy of the bikefmu model (SteeringController.fmu)."""\n'
    return FmuSpec(
        model_identifier="SteeringController", kind="python", description=DESCRIPTION,
        generation_tool=(f"bikefmu {release.VERSION} fmu_controller/build.py "
                         f"({pythonfmu_build.pythonfmu_version()})"),
        guid_namespace=uuid.uuid5(uuid.NAMESPACE_URL,
                                  "bikefmu:fmu_controller:SteeringController"),
        table=variables.TABLE,
        capabilities=pythonfmu_build.CAPABILITIES,
        python=PythonPackaging(
            slave_module=SLAVE_MODULE,
            renames={"fmukit": FMI_PACKAGE, "fmu_controller": MODEL_PACKAGE},
            support_package=FMI_PACKAGE, requirements=("numpy",)),
        python_files={f"{SLAVE_MODULE}.py": HERE / f"{SLAVE_MODULE}.py",
                      **{f"{MODEL_PACKAGE}/{name}": HERE / name
                         for name in ("laws.py", "variables.py")},
                      **runtime},
        generated={f"{MODEL_PACKAGE}/__init__.py": init.encode("utf-8"), **runtime_init},
        build_files=(Path(__file__).resolve(), *pythonfmu_build.build_files()),
        references=REFERENCES, licenses=pythonfmu_build.LICENSES)


#: the build spec of SteeringController.fmu
SPEC = _spec()


def build_controller_fmu(out_dir: Path) -> Path:
    """Build ``SteeringController.fmu`` into ``out_dir`` (created if needed); return its path."""
    return pythonfmu_build.build_python_fmu(SPEC, out_dir)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Build SteeringController.fmu")
    parser.add_argument("out_dir", type=Path, nargs="?", default=Path("."),
                        help="output directory (default: current directory)")
    args = parser.parse_args(argv)
    print(build_controller_fmu(args.out_dir))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
