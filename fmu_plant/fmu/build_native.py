"""Build the native plant FMU (``BicyclePlantNative.fmu``): the plant with no Python at run time.

``native_plant_spec(params=None)`` is its build spec, a source FMU of
:mod:`fmukit.source_fmu`: the FMI layer, the plant's model on it
(``native/fmi2_bicycle_plant.c``), its parameter checks (``native/plant_checks.{c,h}``), the
stepping (``native/plant_model.{c,h}``, which the Python plant's accelerator compiles too) on
the generated equations (``fmu_plant/model/generated/whipple.h``), the sensor-noise generator
(``native/noise.{c,h}``) and the variable table ``plant_variables.{c,h}``, generated here from
the Python plant's variables (:mod:`fmu_plant.fmu.native_table`).  Its variables and
description are those of ``BicyclePlant.fmu`` built with the same ``params``
(:func:`fmu_plant.fmu.build.plant_spec`).

Only the integrator 'rk4' (the default) is compiled: the FMU refuses 'dop853' at
initialization.  The archive is deterministic.  Command line: ``bikefmu build
--native``.
"""

from __future__ import annotations

import uuid
from pathlib import Path

from fmu_plant.fmu import build, native_table, plant
from fmu_plant.fmu.native_table import plant_variables
from fmu_plant.model.params import BicycleParameters, paper
from fmukit import c_translate, release, source_fmu
from fmukit.model_description import model_description
from fmukit.spec import PROJECT_LICENSE, FmuSpec, module_files

HERE = Path(__file__).resolve().parent
NATIVE = HERE / "native"

#: the plant's own C files in native/, compiled ones first (plant_variables.c is generated)
MODEL_SOURCES = ("fmi2_bicycle_plant.c", "plant_checks.c", "plant_model.c", "noise.c")
MODEL_HEADERS = ("plant_checks.h", "plant_model.h", "noise.h")
#: the generated equations the stepping includes
EQUATIONS = HERE.parent / "model" / "generated" / "whipple.h"


def native_plant_spec(params: BicycleParameters | None = None) -> FmuSpec:
    """The build spec of ``BicyclePlantNative.fmu`` whose physical parameters start at
    ``params`` (default: the ``paper`` set), as for ``build_plant_fmu``."""
    python = build.plant_spec(params)
    params = paper() if params is None else params
    generated = plant_variables(model_description(python, {}), params)
    return FmuSpec(
        model_identifier="BicyclePlantNative", kind="native", description=python.description,
        generation_tool=f"bikefmu {release.VERSION} fmu_plant/fmu/build_native.py (zig cc)",
        guid_namespace=uuid.uuid5(uuid.NAMESPACE_URL, "bikefmu:fmu_plant:BicyclePlantNative"),
        table=python.table, capabilities=source_fmu.CAPABILITIES,
        c_files={**source_fmu.fmi_layer_files(),
                 **{name: NATIVE / name for name in MODEL_SOURCES + MODEL_HEADERS},
                 "whipple.h": EQUATIONS},
        compiled=(*source_fmu.FMI_LAYER_SOURCES, *MODEL_SOURCES, native_table.SOURCE),
        generated={name: text.encode("ascii") for name, text in generated.items()},
        # the Python plant's spec (pythonfmu_build makes it) gives the table and the XML the C
        # table is checked against
        build_files=(Path(__file__).resolve(), *module_files((
            build, build.variables, build.params_module, build.pythonfmu_build, plant,
            native_table, c_translate)), *source_fmu.build_files()),
        references=python.references, licenses=PROJECT_LICENSE)


def build_native_plant_fmu(out_dir: Path, params: BicycleParameters | None = None) -> Path:
    """Build ``BicyclePlantNative.fmu`` into ``out_dir`` (created if needed); return its path.

    ``params``: the default physical parameters (default: the ``paper`` set), as for
    ``build_plant_fmu``.

    Raises:
        fmukit.platforms.NativeBuildError: if zig is missing or fails.
    """
    return source_fmu.write_source_fmu(native_plant_spec(params), out_dir)
