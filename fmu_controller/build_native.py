"""Build the native steering-controller FMU (``SteeringControllerNative.fmu``): no Python needed.

A source FMU of :mod:`fmukit.source_fmu`: the FMI layer, the controller's model on it
``native/fmi2_steering_controller.c`` and the law ``native/controller_law.{c,h}`` generated
from ``laws.py`` by ``python -m fmu_controller.codegen.native_law``; its modelDescription.xml
is that of the Python controller FMU (built alongside by ``build_controller_fmu``) with the
native FMU's names and capabilities.  Command line: ``bikefmu build --native``.
"""

from __future__ import annotations

import uuid
from pathlib import Path

from fmu_controller.build import build_controller_fmu
from fmukit.source_fmu import (
    FMI_LAYER_SOURCES,
    SourceFmu,
    fmi_layer_files,
    python_model_description,
    write_source_fmu,
)

NATIVE = Path(__file__).resolve().parent / "native"

MODEL_IDENTIFIER = "SteeringControllerNative"
FMU_NAME = f"{MODEL_IDENTIFIER}.fmu"
#: the controller's own C files: compiled, then headers
MODEL_SOURCES = ("fmi2_steering_controller.c", "controller_law.c")
MODEL_HEADERS = ("controller_law.h",)
#: compiled C files (the <SourceFiles> list)
SOURCE_FILES = FMI_LAYER_SOURCES + MODEL_SOURCES

_GUID_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL,
                             "bikefmu:fmu_controller:SteeringControllerNative")


def source_paths() -> dict[str, Path]:
    """{name in sources/: path} of every file the FMU's sources/ holds."""
    return {**fmi_layer_files(), **{name: NATIVE / name for name in MODEL_SOURCES + MODEL_HEADERS}}


def build_native_controller_fmu(out_dir: Path) -> Path:
    """Build ``SteeringControllerNative.fmu`` into ``out_dir`` (created if needed); return its path.

    Raises:
        fmukit.source_fmu.NativeBuildError: if gcc is missing or fails.
    """
    fmu = SourceFmu(MODEL_IDENTIFIER, "bikefmu fmu_controller/build_native.py (gcc)",
                    SOURCE_FILES, {name: path.read_bytes() for name, path in source_paths().items()},
                    _GUID_NAMESPACE)
    return write_source_fmu(fmu, python_model_description(build_controller_fmu), out_dir)
