"""Build the native plant FMU (``BicyclePlantNative.fmu``): the plant with no Python at run time.

A source FMU of :mod:`fmukit.source_fmu`: the FMI layer, the plant's model on it
(``native/fmi2_bicycle_plant.c``), its parameter checks (``native/plant_checks.{c,h}``), the
stepping (``native/plant_model.{c,h}``, which the Python plant's accelerator compiles too) on
the generated equations (``fmu_plant/model/generated/whipple.h``), the sensor-noise generator
(``native/noise.{c,h}``) and the variable table ``plant_variables.{c,h}``, generated here from
the Python plant's variables (:mod:`fmu_plant.fmu.native_table`).  Its modelDescription.xml is
that of ``BicyclePlant.fmu`` built with the same ``params`` with the native FMU's names and
capabilities.

Only the integrator 'rk4' is compiled: the FMU refuses 'dop853' at initialization (set
``integrator = "rk4"``).  The archive is deterministic.  Command line: ``bikefmu build
--native``.
"""

from __future__ import annotations

import uuid
from pathlib import Path

from fmu_plant.fmu.build import build_plant_fmu
from fmu_plant.fmu.native_table import plant_variables
from fmu_plant.model.params import BicycleParameters, paper
from fmukit.source_fmu import (
    FMI_LAYER_SOURCES,
    SourceFmu,
    fmi_layer_files,
    python_model_description,
    write_source_fmu,
)

HERE = Path(__file__).resolve().parent
NATIVE = HERE / "native"

MODEL_IDENTIFIER = "BicyclePlantNative"
FMU_NAME = f"{MODEL_IDENTIFIER}.fmu"
#: compiled C files (the <SourceFiles> list); plant_variables.c is generated
SOURCE_FILES = (*FMI_LAYER_SOURCES, "fmi2_bicycle_plant.c", "plant_checks.c", "plant_model.c",
                "noise.c", "plant_variables.c")
#: the source files kept in the repository: sources/ name -> path
FIXED_SOURCES = {
    **fmi_layer_files(),
    "fmi2_bicycle_plant.c": NATIVE / "fmi2_bicycle_plant.c",
    "plant_checks.c": NATIVE / "plant_checks.c",
    "plant_checks.h": NATIVE / "plant_checks.h",
    "plant_model.c": NATIVE / "plant_model.c",
    "plant_model.h": NATIVE / "plant_model.h",
    "noise.c": NATIVE / "noise.c",
    "noise.h": NATIVE / "noise.h",
    "whipple.h": HERE.parent / "model" / "generated" / "whipple.h",
}

_GUID_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "bikefmu:fmu_plant:BicyclePlantNative")


def native_plant_sources(python_xml: bytes, params: BicycleParameters) -> dict[str, bytes]:
    """{name in sources/: content}: the fixed sources and the generated variable table."""
    sources = {name: path.read_bytes() for name, path in FIXED_SOURCES.items()}
    for name, text in plant_variables(python_xml, params).items():
        sources[name] = text.encode("ascii")
    return dict(sorted(sources.items()))


def build_native_plant_fmu(out_dir: Path, params: BicycleParameters | None = None) -> Path:
    """Build ``BicyclePlantNative.fmu`` into ``out_dir`` (created if needed); return its path.

    ``params``: the default physical parameters (default: the ``paper`` set), as for
    ``build_plant_fmu``.

    Raises:
        fmukit.source_fmu.NativeBuildError: if gcc is missing or fails.
    """
    params = paper() if params is None else params
    python_xml = python_model_description(lambda out: build_plant_fmu(out, params))
    fmu = SourceFmu(MODEL_IDENTIFIER, "bikefmu fmu_plant/fmu/build_native.py (gcc)", SOURCE_FILES,
                    native_plant_sources(python_xml, params), _GUID_NAMESPACE)
    return write_source_fmu(fmu, python_xml, out_dir)
