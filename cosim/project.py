"""The project's FMUs and scenarios: component types, shipped scenarios, ``load_scenario``.

``project_fmu(name)`` returns the path of ``BicyclePlant.fmu``, ``SteeringController.fmu``,
``SteeringControllerNative.fmu`` or ``BicyclePlantNative.fmu`` (the native FMUs are compiled from
C with zig, the ``ziglang`` dependency, for every platform of :mod:`fmukit.platforms`), built on first use from its build spec (:data:`SPECS`, defined beside each
builder).  The FMU lives in ``<cache>/<name>-<hash>/<name>.fmu`` where ``<cache>`` is
:func:`cosim.engine.unpack.cache_dir` and ``<hash>`` is a SHA-256 (first 16 hex digits) of
exactly the spec's inputs (:func:`source_files`: the bundled, carried and build files, and the
spec's generated files) and of the installed pythonfmu version.  Editing any of them makes a new
hash, hence a rebuild; a fresh clone needs no build step.  Concurrent builds are safe
(:func:`cosim.engine.unpack.publish`).

A scenario component ``type = "plant"``, ``"controller"``, ``"native_controller"`` or
``"native_plant"``
(:data:`COMPONENT_TYPES`) stands for the project FMU; :func:`load_scenario` and
:func:`load_scenario_text` are the engine's loaders with these types, :func:`simulate` the
engine's run with the project's warning about the steer servo's rate limit
(:mod:`cosim.rate_limit`).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import logging
import math
import tomllib
import warnings
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from cosim.engine.components import FmuResolver
from cosim.engine.loading import load_scenario as load_with_types
from cosim.engine.loading import load_scenario_text as load_text_with_types
from cosim.engine.model import Component, Scenario, ScenarioError
from cosim.engine.unpack import cache_dir, publish
from fmukit.pythonfmu_build import pythonfmu_version
from fmukit.release import generation_date
from fmukit.spec import FmuSpec

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parent.parent
#: the checkout the build specs name their files in (ROOT unless a test moves ROOT)
_CHECKOUT = ROOT

PLANT = "BicyclePlant"
CONTROLLER = "SteeringController"
NATIVE_CONTROLLER = "SteeringControllerNative"
NATIVE_PLANT = "BicyclePlantNative"
NAMES = (PLANT, CONTROLLER, NATIVE_CONTROLLER, NATIVE_PLANT)

#: FMU name -> "module:attribute" of its build spec (:class:`fmukit.spec.FmuSpec`, or a function
#: giving it for the default parameters)
SPECS = {PLANT: "fmu_plant.fmu.build:plant_spec",
         CONTROLLER: "fmu_controller.build:SPEC",
         NATIVE_CONTROLLER: "fmu_controller.build_native:SPEC",
         NATIVE_PLANT: "fmu_plant.fmu.build_native:native_plant_spec"}

#: the shipped scenarios: the top-level scenarios/ directory, through the link cosim/scenarios
#: in a checkout and as the package data cosim/scenarios of an installed wheel
SCENARIO_DIR = (Path(__file__).resolve().parent / "scenarios").resolve()


@functools.cache
def fmu_spec(name: str) -> FmuSpec:
    """The build spec of the project FMU ``name`` (:data:`SPECS`).

    Raises ValueError if ``name`` is not one of :data:`NAMES`.
    """
    if name not in SPECS:
        raise ValueError(f"unknown project FMU {name!r}: expected one of {', '.join(NAMES)}")
    module, attribute = SPECS[name].split(":")
    spec = getattr(importlib.import_module(module), attribute)
    return spec() if callable(spec) else spec


def source_files(name: str) -> list[Path]:
    """The files whose content determines the FMU ``name``: its spec's input files
    (:meth:`fmukit.spec.FmuSpec.input_files`), under :data:`ROOT`, sorted."""
    return [ROOT / path.relative_to(_CHECKOUT) for path in fmu_spec(name).input_files()]


def source_hash(name: str) -> str:
    """SHA-256 (16 hex digits) of the spec inputs of ``name`` (:func:`source_files` and the
    spec's generated files), the pythonfmu version and the generation date
    (:func:`fmukit.release.generation_date`, which ``SOURCE_DATE_EPOCH`` sets)."""
    digest = hashlib.sha256(f"{name}\0{pythonfmu_version()}\0{generation_date()}\0".encode())
    for path in source_files(name):
        digest.update(str(path.relative_to(ROOT)).encode() + b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    generated = fmu_spec(name).generated
    for file_name in sorted(generated):
        digest.update(f"generated/{file_name}".encode() + b"\0" + generated[file_name] + b"\0")
    return digest.hexdigest()[:16]


def _build(spec: FmuSpec, out_dir: Path) -> Path:
    """Build the FMU of ``spec`` into ``out_dir``: pythonfmu or a native source FMU."""
    if spec.kind == "python":
        from fmukit.pythonfmu_build import build_python_fmu
        return build_python_fmu(spec, out_dir)
    from fmukit.source_fmu import write_source_fmu
    return write_source_fmu(spec, out_dir)


def _valid(fmu: Path) -> bool:
    """The archive is complete and every member's CRC is right (checked once per process and
    version of the file)."""
    try:
        stat = fmu.stat()
    except OSError:
        return False
    return _intact(str(fmu), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=64)
def _intact(path: str, mtime_ns: int, size: int) -> bool:
    try:
        with zipfile.ZipFile(path) as zf:
            return "modelDescription.xml" in zf.namelist() and zf.testzip() is None
    except (OSError, zipfile.BadZipFile, zlib.error, EOFError):
        return False


def project_fmu(name: str) -> Path:
    """Path of the project's FMU ``name`` (one of ``NAMES``).

    Built into the cache on first use or when its sources changed (module docstring).
    """
    if name not in NAMES:
        raise ValueError(f"unknown project FMU {name!r}: expected one of {', '.join(NAMES)}")
    final_dir = cache_dir() / f"{name}-{source_hash(name)}"
    fmu = final_dir / f"{name}.fmu"
    if _valid(fmu):
        return fmu
    if final_dir.exists():
        log.warning("%s: the cached build is damaged: built again", fmu)

    spec = fmu_spec(name)

    def build(tmp: Path) -> None:
        built = _build(spec, tmp)
        if built.name != fmu.name:  # pragma: no cover - the build scripts fix the name
            raise RuntimeError(f"build of {name} produced {built.name}")

    publish(final_dir, build, lambda directory: _valid(directory / fmu.name))
    return fmu


#: scenario component type -> the project FMU it stands for (built on first use)
COMPONENT_TYPES: dict[str, Callable[[], Path]] = {
    "plant": functools.partial(project_fmu, PLANT),
    "controller": functools.partial(project_fmu, CONTROLLER),
    "native_controller": functools.partial(project_fmu, NATIVE_CONTROLLER),
    "native_plant": functools.partial(project_fmu, NATIVE_PLANT),
}


#: scenario component types of the project's plants and controllers
PLANT_TYPES = ("plant", "native_plant")
CONTROLLER_TYPES = ("controller", "native_controller")


def is_plant(component: Component) -> bool:
    """The component is a project plant: its type is one of PLANT_TYPES or its FMU is
    ``BicyclePlant`` or ``BicyclePlantNative`` (given by path)."""
    return component.type in PLANT_TYPES or component.model_name in (PLANT, NATIVE_PLANT)


def is_controller(component: Component) -> bool:
    """The component is a project controller (CONTROLLER_TYPES, or the controller FMUs')."""
    return (component.type in CONTROLLER_TYPES
            or component.model_name in (CONTROLLER, NATIVE_CONTROLLER))


def start_values(component: Component) -> dict[str, Any]:
    """The component's parameter/input start values: modelDescription defaults, then the
    scenario's ``start`` table."""
    values = {name: v.start for name, v in component.variables.items() if v.start is not None}
    values.update(component.start)
    return values


def plant_bicycle(values: dict[str, Any]):
    """The :class:`~fmu_plant.model.whipple.Bicycle` of a plant's parameter values ({file
    key: value}, e.g. :func:`start_values`)."""
    from fmu_plant.model.params import FIELD_INFO, BicycleParameters
    from fmu_plant.model.whipple import Bicycle

    return Bicycle(BicycleParameters.from_dict({info.key: values[info.key]
                                                for info in FIELD_INFO}))


def check_plant_substeps(scenario: Scenario) -> None:
    """ScenarioError if a plant component (type ``plant`` or ``native_plant``) with integrator
    ``rk4`` in its start values would refuse every step: more RK4 substeps per step than
    :data:`fmu_plant.fmu.plant.MAX_SUBSTEPS` (:func:`fmu_plant.fmu.plant.substep_refusal`)."""
    from fmu_plant.fmu.plant import substep_refusal
    from fmu_plant.fmu.variables import defaults

    settings = defaults()
    for name, comp in scenario.components.items():
        if comp.type not in ("plant", "native_plant"):
            continue
        start = {**settings, **comp.start}
        max_substep = start["max_substep"]
        if start["integrator"] != "rk4" or isinstance(max_substep, bool) or not (
                isinstance(max_substep, (int, float)) and 0.0 < max_substep < math.inf):
            continue  # another integrator, or a value the FMU itself refuses
        refusal = substep_refusal(scenario.experiment.step * comp.step_multiple,
                                  float(max_substep))
        if refusal is not None:
            raise ScenarioError(f"{scenario.path}: components.{name}.start.max_substep: the "
                                f"plant would refuse every step: {refusal}")


def check_event_values(scenario: Scenario) -> None:
    """ScenarioError naming ``events[i].set.COMPONENT.VARIABLE`` and the allowed range if an
    event sets a tunable parameter of a project plant or controller out of its range: the
    FMU's own check (:func:`fmu_plant.fmu.variables.validate_tuned`; for a controller its law
    with the start values and the earlier events' values, :class:`fmu_controller.laws.ControlLaw`),
    which would refuse it during the run."""
    from dataclasses import fields

    from fmu_controller.laws import ControlLaw
    from fmu_plant.fmu.variables import TUNABLE, validate_tuned

    law_fields = {f.name for f in fields(ControlLaw)}
    laws = {name: {k: v for k, v in comp.start.items() if k in law_fields}
            for name, comp in scenario.components.items()
            if comp.type in ("controller", "native_controller")}
    for event in scenario.events:
        for s in event.settings:
            comp = scenario.components[s.component]
            try:
                if comp.type in ("plant", "native_plant") and s.variable in TUNABLE:
                    validate_tuned(s.variable, s.value)
                elif s.component in laws and s.variable in law_fields:
                    ControlLaw(**{**laws[s.component], s.variable: s.value})
                    laws[s.component][s.variable] = s.value
            except ValueError as exc:
                raise ScenarioError(f"{scenario.path}: events[{event.index}].set."
                                    f"{s.component}.{s.variable}: {exc}") from None


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None,
                  fmu_resolver: FmuResolver | None = None) -> Scenario:
    """:func:`cosim.engine.loading.load_scenario` with the project's :data:`COMPONENT_TYPES`,
    then :func:`check_plant_substeps` and :func:`check_event_values`."""
    scenario = load_with_types(path, overrides, COMPONENT_TYPES, fmu_resolver)
    check_plant_substeps(scenario)
    check_event_values(scenario)
    return scenario


def load_scenario_text(text: str, path: str | Path, overrides: dict[str, Any] | None = None,
                       fmu_resolver: FmuResolver | None = None) -> Scenario:
    """:func:`cosim.engine.loading.load_scenario_text` with the project's
    :data:`COMPONENT_TYPES`, then :func:`check_event_values`."""
    scenario = load_text_with_types(text, path, overrides, COMPONENT_TYPES, fmu_resolver)
    check_event_values(scenario)
    return scenario


def simulate(scenario: Scenario, **options):
    """:func:`cosim.engine.master.simulate` (the same keyword options and Result), then a
    :class:`cosim.rate_limit.RateLimitWarning` for each plant whose steer servo was at its
    rate limit in most of the run's steps (:func:`cosim.rate_limit.rate_limit_warnings`)."""
    from cosim.engine.master import simulate as run
    from cosim.rate_limit import RateLimitWarning, rate_limit_warnings

    result = run(scenario, **options)
    for line in rate_limit_warnings(scenario, result):
        warnings.warn(line, RateLimitWarning, stacklevel=2)
    return result


def resolve_scenario(name: str, directory: Path = SCENARIO_DIR) -> Path:
    """A scenario file path, or the shipped scenario `scenarios/NAME.toml` for a bare name
    (``directory/NAME.toml`` for another directory of shipped files)."""
    path = Path(name)
    if path.exists() or path.suffix:
        return path
    shipped = directory / f"{name}.toml"
    return shipped if shipped.exists() else path


class ShippedScenario(NamedTuple):
    path: Path
    #: its ``description``, on one line
    description: str


def shipped_scenarios() -> dict[str, ShippedScenario]:
    """{name: (path, description)} of the scenarios shipped in ``scenarios/``."""
    out = {}
    for path in sorted(SCENARIO_DIR.glob("*.toml")):
        try:
            with path.open("rb") as fh:
                description = tomllib.load(fh).get("description", "")
        except (OSError, tomllib.TOMLDecodeError) as exc:
            description = f"(unreadable: {exc})"
        out[path.stem] = ShippedScenario(path, " ".join(str(description).split()))
    return out
