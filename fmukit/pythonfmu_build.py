"""Building the project's pythonfmu FMUs reproducibly.

``build_fmu`` stages the slave module and its bundled sources (``{path in resources/: bytes}``),
runs pythonfmu's ``FmuBuilder.build_FMU`` with ``sys.path``/``sys.modules`` restored
afterwards, and post-processes the result:

* ``modelDescription.xml``: ``unit`` on every Real and the ``UnitDefinitions`` they need, output
  dependencies in ``ModelStructure/Outputs`` and the outputs (``initial = calculated``) with
  the dependencies of their initial values in ``ModelStructure/InitialUnknowns`` (pythonfmu
  writes neither), no ``generationDateAndTime``, and a GUID derived from the bundled sources
  and the XML;
* the archive is rewritten with sorted entries, fixed timestamps and permissions, and without
  ``__pycache__``/``.pyc`` files;
* its ``binaries/linux64`` library is the project's build of the export library
  (:mod:`fmukit.export_library`), safe in native hosts; where that cannot be
  built (no g++ or Python.h, another platform) pythonfmu's own stays, with an
  :class:`~fmukit.export_library.ExportLibraryWarning`.  The support package
  records which library each platform's binary is (``export_library.MARKER``).

The project's modules travel into an FMU as copies under names of the FMU's own
(:func:`bundle`): their imports of the project's packages are rewritten to those names
(:func:`vendored`), so the FMU needs nothing of this project at run time and two FMUs in one
process do not share modules.
"""

from __future__ import annotations

import ast
import collections
import re
import sys
import tempfile
import uuid
import warnings
import zipfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from . import export_library
from . import table as _table
from .archive import serialize_xml, set_content_guid, write_deterministic_zip

#: unit name -> exponents of the SI base units (FMI 2 BaseUnit attributes)
UNIT_DEFINITIONS: dict[str, dict[str, str] | None] = {
    "1": {},
    "rad": {"rad": "1"},
    "rad/rad": {},
    "rad/s": {"s": "-1", "rad": "1"},
    "rad/s2": {"s": "-2", "rad": "1"},
    "rad/sqrt(s)": None,  # not expressible with the integer exponents of FMI 2: no BaseUnit
    "s": {"s": "1"},
    "m": {"m": "1"},
    "kg": {"kg": "1"},
    "kg.m2": {"kg": "1", "m": "2"},
    "m/s2": {"m": "1", "s": "-2"},
    "N.m": {"kg": "1", "m": "2", "s": "-2"},
}

@contextmanager
def isolated_import(module_names: Iterable[str]) -> Iterator[None]:
    """Let pythonfmu import staged modules, then restore sys.path and sys.modules.

    pythonfmu imports the script as a top-level module and leaves its folder on sys.path; a
    stale entry would later shadow the module of an FMU loaded in this process.  Submodules
    (``name.*``) of the listed names are handled too.
    """
    names = tuple(module_names)

    def ours(mod: str) -> bool:
        return any(mod == n or mod.startswith(n + ".") for n in names)

    saved_path = list(sys.path)
    saved_modules = {m: sys.modules.pop(m) for m in list(sys.modules) if ours(m)}
    saved_bytecode = sys.dont_write_bytecode
    sys.dont_write_bytecode = True
    try:
        yield
    finally:
        sys.dont_write_bytecode = saved_bytecode
        sys.path[:] = saved_path
        for m in [m for m in sys.modules if ours(m)]:
            del sys.modules[m]
        sys.modules.update(saved_modules)


def postprocess_model_description(xml: bytes, units: Mapping[str, str],
                                  dependencies: Mapping[str, tuple],
                                  initial_dependencies: Mapping[str, tuple | None],
                                  sources: Mapping[str, bytes],
                                  guid_namespace: uuid.UUID) -> bytes:
    """Units, output dependencies, initial unknowns, no generation date, content-derived GUID
    (module doc).  ``initial_dependencies``: {output: the inputs and parameters its initial
    value depends on, None for all}."""
    root = ET.fromstring(xml)
    root.attrib.pop("generationDateAndTime", None)
    root.set("guid", "")

    variables = root.find("ModelVariables")
    index_of: dict[str, int] = {}
    used_units = set()
    for i, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        index_of[name] = i
        real = sv.find("Real")
        if real is None:
            continue
        unit = units[name]  # every Real must have a unit: KeyError otherwise
        used_units.add(unit)
        attrib = {"unit": unit, **{k: v for k, v in real.attrib.items() if k != "unit"}}
        real.attrib.clear()
        real.attrib.update(attrib)

    unit_defs = ET.Element("UnitDefinitions")
    for unit in sorted(used_units):
        element = ET.SubElement(unit_defs, "Unit", {"name": unit})
        if UNIT_DEFINITIONS[unit] is not None:
            ET.SubElement(element, "BaseUnit", UNIT_DEFINITIONS[unit])
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    # FMI 2 order: ModelExchange, CoSimulation, UnitDefinitions, TypeDefinitions, ...
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, unit_defs)

    name_of = {i: n for n, i in index_of.items()}
    outputs = root.find("ModelStructure/Outputs")
    for unknown in outputs.findall("Unknown"):
        name = name_of[int(unknown.get("index"))]
        deps = [str(index_of[d]) for d in dependencies[name]]
        unknown.set("dependencies", " ".join(deps))
        unknown.set("dependenciesKind", " ".join("dependent" for _ in deps))
    structure = root.find("ModelStructure")
    for old in structure.findall("InitialUnknowns"):
        structure.remove(old)
    initial = ET.SubElement(structure, "InitialUnknowns")  # after Outputs (no Derivatives)
    for unknown in outputs.findall("Unknown"):
        element = ET.SubElement(initial, "Unknown", {"index": unknown.get("index")})
        deps = initial_dependencies[name_of[int(unknown.get("index"))]]
        if deps is not None:
            element.set("dependencies", " ".join(str(index_of[d]) for d in deps))

    set_content_guid(root, sources, guid_namespace)
    return serialize_xml(root)


#: the project's top-level packages: a bundled module may not import them
PROJECT_PACKAGES = ("fmukit", "fmu_plant", "fmu_controller", "cosim")


def vendored(source: bytes, renames: Mapping[str, str]) -> bytes:
    """``source`` with every ``import``/``from`` of a package in ``renames`` ({dotted package:
    bundled name}, the longest match wins) rewritten to the bundled name.

    Raises ValueError if an import of a project package is left (e.g. one not in ``renames``).
    """
    keys = "|".join(re.escape(k) for k in sorted(renames, key=len, reverse=True))
    pattern = re.compile(rf"^(\s*)(from|import)(\s+)({keys})\b", re.MULTILINE)
    text = pattern.sub(lambda m: m[1] + m[2] + m[3] + renames[m[4]], source.decode("utf-8"))
    for node in ast.walk(ast.parse(text)):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
            [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
        left = [n for n in names if n.split(".")[0] in PROJECT_PACKAGES]
        if left:
            raise ValueError(f"line {node.lineno}: import of {left[0]} is not bundled")
    return text.encode("utf-8")


def bundle(package: str, files: Mapping[str, Path], renames: Mapping[str, str]
           ) -> dict[str, bytes]:
    """{``package/relative path``: content} of ``files`` ({relative path: source file}) for an
    FMU's ``resources/``: Python modules :func:`vendored`, other files as they are."""
    return {f"{package}/{rel}": vendored(path.read_bytes(), renames) if rel.endswith(".py")
            else path.read_bytes() for rel, path in files.items()}


def _keep(name: str) -> bool:
    return "__pycache__" not in name.split("/") and not name.endswith(".pyc")


def install_export_library(entries: dict[str, bytes], fmu_name: str) -> dict[str, str]:
    """Replace the ``binaries/linux64`` library of the archive ``entries`` ({name: content})
    by the project's build (or warn, module doc); return {platform: library} for the marker."""
    from importlib.metadata import version

    stock = f"pythonfmu {version('pythonfmu')}"
    binaries = {name.split("/")[1]: name for name in entries if name.startswith("binaries/")}
    libraries = {p: stock for p in binaries}
    reason = export_library.unavailable()
    if reason is None:
        built = export_library.build_library()
        name = f"binaries/{export_library.PLATFORM}/{Path(fmu_name).stem}.so"
        entries[binaries.get(export_library.PLATFORM, name)] = built.read_bytes()
        libraries[export_library.PLATFORM] = f"{export_library.PATCHED} {built.parent.name}"
    else:
        warnings.warn(f"{fmu_name}: {reason}: it carries pythonfmu's own export library, "
                      "which crashes native FMI hosts at exit (use it in Python hosts only)",
                      export_library.ExportLibraryWarning, stacklevel=3)
    return libraries


def build_fmu(*, slave_module: str, slave_source: bytes, sources: Mapping[str, bytes],
              fmu_name: str, out_dir: Path, guid_namespace: uuid.UUID, units: Mapping[str, str],
              dependencies: Mapping[str, tuple[str, ...]],
              initial_dependencies: Mapping[str, tuple[str, ...] | None] | None = None,
              support_package: str | None = None, **options) -> Path:
    """Build ``out_dir/fmu_name`` from the slave source and the bundled ``sources``.

    ``sources`` maps paths relative to ``resources/`` (e.g. ``"x.py"``, ``"pkg/y.py"``) to
    their content; ``units`` gives the unit of every Real variable and ``dependencies`` the
    inputs each output depends on directly, ``initial_dependencies`` the inputs and parameters
    the initial value of each output depends on (None, or an output missing: all; see
    ``fmukit.table``); ``support_package`` is the bundled copy of ``fmukit``, if any (it gets the
    marker of the export library); ``options`` go to ``FmuBuilder.build_FMU`` (e.g.
    ``canGetAndSetFMUstate``).
    """
    from pythonfmu import FmuBuilder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    all_sources = {f"{slave_module}.py": slave_source, **sources}
    top_level = sorted({Path(p).parts[0] for p in sources})
    module_names = [slave_module] + [Path(t).stem for t in top_level]
    with tempfile.TemporaryDirectory(prefix=f"{slave_module}_") as tmp:
        tmp_path = Path(tmp)
        stage = tmp_path / "src"
        stage.mkdir()
        for rel, content in all_sources.items():
            path = stage / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
        with isolated_import(module_names):
            raw_fmu = FmuBuilder.build_FMU(
                stage / f"{slave_module}.py", dest=tmp_path / "raw",
                project_files=[stage / t for t in top_level], **options)
        with zipfile.ZipFile(raw_fmu) as zf:
            entries = {info.filename: zf.read(info) for info in zf.infolist()
                       if not info.is_dir() and _keep(info.filename)}
        libraries = install_export_library(entries, fmu_name)
        if support_package is not None:
            marker = f"{support_package}/{export_library.MARKER}"
            all_sources[marker] = export_library.marker(libraries)
            entries[f"resources/{marker}"] = all_sources[marker]
        entries["modelDescription.xml"] = postprocess_model_description(
            entries["modelDescription.xml"], units, dependencies,
            collections.defaultdict(lambda: None, initial_dependencies or {}), all_sources,
            guid_namespace)
        dest = out_dir / fmu_name
        write_deterministic_zip(entries, dest)
    return dest


#: the slave runtime every Python FMU bundles (paths relative to fmukit/)
FMI_FILES = ("errors.py", "slave.py", "table.py")


@dataclass(frozen=True)
class PythonFmu:
    """One of the project's Python FMUs: its names and the modules it bundles.

    The slave module ``slave_dir/slave_module.py`` (``slave_dir``: ``source_dir`` unless
    given) and the ``model_files`` (relative to ``source_dir``, the directory of the package
    ``source_package``) are bundled as the package ``model_package``, the slave runtime of
    ``fmukit`` (:data:`FMI_FILES`) as ``fmi_package`` (:func:`bundle`).
    """

    model_name: str
    slave_module: str
    source_package: str
    source_dir: Path
    model_package: str
    fmi_package: str
    model_files: tuple[str, ...]
    requirements: tuple[str, ...]
    slave_dir: Path | None = None

    @property
    def renames(self) -> dict[str, str]:
        return {"fmukit": self.fmi_package, self.source_package: self.model_package}

    @property
    def slave_path(self) -> Path:
        return (self.slave_dir or self.source_dir) / f"{self.slave_module}.py"

    def sources(self, extra: Mapping[str, bytes] | None = None) -> dict[str, bytes]:
        """{path inside resources/: content} of everything bundled besides the slave module;
        ``extra``: more files of the model package ({path in the package: content})."""
        init = f'"""Bundled copy of the bikefmu model ({self.model_name}.fmu)."""\n'
        runtime = f'"""Bundled copy of the fmukit slave runtime ({self.model_name}.fmu)."""\n'
        fmi_dir = Path(__file__).resolve().parent
        return {
            f"{self.model_package}/__init__.py": init.encode("utf-8"),
            **bundle(self.model_package, {f: self.source_dir / f for f in self.model_files},
                     self.renames),
            **{f"{self.model_package}/{name}": data for name, data in (extra or {}).items()},
            f"{self.fmi_package}/__init__.py": runtime.encode("utf-8"),
            **bundle(self.fmi_package, {f: fmi_dir / f for f in FMI_FILES}, self.renames),
            "requirements.txt": "".join(f"{r}\n" for r in self.requirements).encode("utf-8"),
        }

    def build(self, out_dir: Path, variables: Iterable[_table.Variable],
              extra: Mapping[str, bytes] | None = None, **options) -> Path:
        """Build ``out_dir/<model_name>.fmu`` (:func:`build_fmu`) with the units and output
        dependencies of ``variables``; ``options`` go to pythonfmu (capability flags)."""
        variables = tuple(variables)
        return build_fmu(
            slave_module=self.slave_module,
            slave_source=vendored(self.slave_path.read_bytes(), self.renames),
            sources=self.sources(extra), fmu_name=f"{self.model_name}.fmu", out_dir=Path(out_dir),
            guid_namespace=uuid.uuid5(uuid.NAMESPACE_URL,
                                      f"bikefmu:{self.source_package}:{self.model_name}"),
            units=_table.units(variables), dependencies=_table.dependencies(variables),
            initial_dependencies=_table.initial_dependencies(variables),
            support_package=self.fmi_package, **options)
