"""The build spec of one FMU: everything its build reads, in one record (standard library only).

An :class:`FmuSpec` names the FMU (model identifier, kind, description, generation tool, GUID
namespace), declares its interface (the variable table and the :class:`Capabilities` of its
``CoSimulation`` element) and lists every input of its build:

* ``python_files``: the files a Python FMU bundles, ``{path in resources/: source file}``
  (the slave module ``<slave_module>.py``, the model's modules, the slave runtime, binaries such
  as the plant's accelerator), Python modules vendored with ``renames``;
* ``c_files``: the C sources and headers a native FMU carries, ``{name in sources/: source
  file}``, of which ``compiled`` are compiled (the ``<SourceFiles>`` list);
* ``generated``: files made by the spec's author at spec time, ``{path in resources/ or
  sources/: content}`` (e.g. ``defaults.json``, the plant's C variable table);
* ``build_files``: the files the build reads that the FMU does not carry and whose content
  determines it (the builders, the table modules, the generators, the fmukit modules used,
  the export library's sources);
* ``references``: the citations of the model (its ``documentation/index.html``) and
  ``licenses``: the license texts the FMU carries in ``documentation/licenses/``, ``{file
  name: source file}`` (the project's, and those of what the FMU carries).

The builders read nothing but the spec; :meth:`FmuSpec.input_files` is the set they may open
and the content the FMU cache is keyed on.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

from .table import Variable

KINDS = ("python", "native")
#: the folder of fmukit's own files
FMUKIT = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Capabilities:
    """The capability flags of an FMU's ``CoSimulation`` element (FMI 2.0 table 4.3)."""

    needs_execution_tool: bool
    can_handle_variable_communication_step_size: bool
    can_get_and_set_fmu_state: bool
    can_serialize_fmu_state: bool
    can_interpolate_inputs: bool = False
    can_be_instantiated_only_once_per_process: bool = False
    can_not_use_memory_management_functions: bool = True

    def attributes(self) -> dict[str, str]:
        """{FMI attribute name: "true"/"false"}."""
        flags = {
            "needsExecutionTool": self.needs_execution_tool,
            "canHandleVariableCommunicationStepSize":
                self.can_handle_variable_communication_step_size,
            "canInterpolateInputs": self.can_interpolate_inputs,
            "canBeInstantiatedOnlyOncePerProcess": self.can_be_instantiated_only_once_per_process,
            "canNotUseMemoryManagementFunctions": self.can_not_use_memory_management_functions,
            "canGetAndSetFMUstate": self.can_get_and_set_fmu_state,
            "canSerializeFMUstate": self.can_serialize_fmu_state,
        }
        return {name: "true" if value else "false" for name, value in flags.items()}


@dataclass(frozen=True)
class PythonPackaging:
    """How a Python FMU's files are packaged: its slave module (``<slave_module>.py`` in
    ``python_files``), the package renames of the vendored modules ({project package: bundled
    name}), the bundled copy of fmukit (it gets the export library's marker) and the
    ``requirements.txt`` lines."""

    slave_module: str
    renames: Mapping[str, str]
    support_package: str
    requirements: tuple[str, ...]


@dataclass(frozen=True)
class FmuSpec:
    """One FMU's build spec (module doc).  ``python`` is set for kind ``python`` only,
    ``c_files``/``compiled`` are empty unless kind is ``native``.

    Raises ValueError (naming the field) on an unknown kind, a compiled file neither in
    ``c_files`` nor in ``generated``, or Python packaging on a native FMU (or none on a Python FMU)."""

    model_identifier: str
    kind: str
    description: str
    generation_tool: str
    guid_namespace: uuid.UUID
    table: tuple[Variable, ...] = field(repr=False)
    capabilities: Capabilities
    python: PythonPackaging | None = None
    python_files: Mapping[str, Path] = field(default_factory=dict)
    c_files: Mapping[str, Path] = field(default_factory=dict)
    compiled: tuple[str, ...] = ()
    generated: Mapping[str, bytes] = field(default_factory=dict, repr=False)
    build_files: tuple[Path, ...] = ()
    references: tuple[str, ...] = ()
    licenses: Mapping[str, Path] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"{self.model_identifier}: kind {self.kind!r}: expected one of "
                             f"{', '.join(KINDS)}")
        if (self.python is None) != (self.kind == "native"):
            raise ValueError(f"{self.model_identifier}: python: packaging is given for "
                             "Python FMUs only, and required for them")
        missing = [n for n in self.compiled if n not in self.c_files and n not in self.generated]
        if missing:
            raise ValueError(f"{self.model_identifier}: compiled: {missing} are neither in "
                             "c_files nor generated")

    @property
    def fmu_name(self) -> str:
        return f"{self.model_identifier}.fmu"

    def input_files(self) -> tuple[Path, ...]:
        """Every file the build may read (bundled, carried, build and license files), sorted."""
        files = {*self.python_files.values(), *self.c_files.values(), *self.build_files,
                 *self.licenses.values()}
        return tuple(sorted(Path(f).resolve() for f in files))


def module_files(modules: Iterable[ModuleType]) -> tuple[Path, ...]:
    """The source files of ``modules`` (for ``build_files``)."""
    return tuple(Path(m.__file__).resolve() for m in modules)


#: the project's license (a link in fmukit to the top-level LICENSE), carried by every FMU
PROJECT_LICENSE = {"LICENSE.txt": FMUKIT / "LICENSE"}


def export_library_sources() -> tuple[Path, ...]:
    """The sources of the export library a Python FMU carries (``fmukit.export_library``)."""
    return tuple(sorted(p for p in (FMUKIT / "pythonfmu_export" / "src").rglob("*")
                        if p.is_file()))
