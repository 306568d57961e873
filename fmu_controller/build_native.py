"""Build the native steering-controller FMU (``SteeringControllerNative.fmu``): no Python needed.

:data:`SPEC` is its build spec, a source FMU of :mod:`fmukit.source_fmu`: the FMI layer, the
controller's model on it ``native/fmi2_steering_controller.c`` and the law
``native/controller_law.{c,h}`` generated from ``laws.py`` by ``python -m
fmu_controller.codegen.native_law``; the variables and description are those of the Python
controller FMU (:data:`fmu_controller.build.SPEC`).  Command line: ``bikefmu build --native``.
"""

from __future__ import annotations

import uuid
from pathlib import Path

from fmu_controller import build
from fmukit import release, source_fmu
from fmukit.spec import PROJECT_LICENSE, FmuSpec, module_files

NATIVE = Path(__file__).resolve().parent / "native"

#: the controller's own C files: compiled, then headers
MODEL_SOURCES = ("fmi2_steering_controller.c", "controller_law.c")
MODEL_HEADERS = ("controller_law.h",)

#: the build spec of SteeringControllerNative.fmu
SPEC = FmuSpec(
    model_identifier="SteeringControllerNative", kind="native",
    description=build.SPEC.description,
    generation_tool=f"bikefmu {release.VERSION} fmu_controller/build_native.py (zig cc)",
    guid_namespace=uuid.uuid5(uuid.NAMESPACE_URL,
                              "bikefmu:fmu_controller:SteeringControllerNative"),
    table=build.SPEC.table, capabilities=source_fmu.CAPABILITIES,
    c_files={**source_fmu.fmi_layer_files(),
             **{name: NATIVE / name for name in MODEL_SOURCES + MODEL_HEADERS}},
    compiled=source_fmu.FMI_LAYER_SOURCES + MODEL_SOURCES,
    build_files=(Path(__file__).resolve(), *module_files((build, build.variables)),
                 *source_fmu.build_files()),
    references=build.SPEC.references, licenses=PROJECT_LICENSE)


def build_native_controller_fmu(out_dir: Path) -> Path:
    """Build ``SteeringControllerNative.fmu`` into ``out_dir`` (created if needed); return its path.

    Raises:
        fmukit.platforms.NativeBuildError: if zig is missing or fails.
    """
    return source_fmu.write_source_fmu(SPEC, out_dir)
