"""Building the project's pythonfmu FMUs reproducibly.

:func:`build_python_fmu` builds the Python FMU of an :class:`~fmukit.spec.FmuSpec`: it stages
the bundled files (:func:`bundled_files`), runs pythonfmu's ``FmuBuilder.build_FMU`` with
``sys.path``/``sys.modules`` restored afterwards, and rewrites the result:

* ``modelDescription.xml`` is the one written from the spec
  (:mod:`fmukit.model_description`), pythonfmu's own is dropped;
* the archive is rewritten with sorted entries, fixed timestamps and permissions, and without
  ``__pycache__``/``.pyc`` files;
* ``documentation/`` is written from the spec (:mod:`fmukit.documentation`; the licenses:
  :data:`LICENSES`, the project's and the export library's);
* its ``binaries/linux64`` library is the project's build of the export library
  (:mod:`fmukit.export_library`), safe in native hosts; where that cannot be
  built (no g++ or Python.h, another platform) pythonfmu's own stays, with an
  :class:`~fmukit.export_library.ExportLibraryWarning`.  The support package
  records which library each platform's binary is (``export_library.MARKER``).

The project's modules travel into an FMU as copies under names of the FMU's own: their imports
of the project's packages are rewritten to those names (:func:`vendored`), so the FMU needs
nothing of this project at run time and two FMUs in one process do not share modules.
"""

from __future__ import annotations

import ast
import re
import sys
import tempfile
import warnings
import zipfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

from . import archive, documentation, export_library, release, table
from . import model_description as model_description_module
from . import spec as spec_module
from .archive import write_deterministic_zip
from .model_description import model_description
from .spec import (
    FMUKIT,
    PROJECT_LICENSE,
    Capabilities,
    FmuSpec,
    export_library_sources,
    module_files,
)

#: the CoSimulation capabilities of the Python FMUs (a pythonfmu slave with its own state
#: get/set/serialize)
CAPABILITIES = Capabilities(
    needs_execution_tool=True, can_handle_variable_communication_step_size=True,
    can_get_and_set_fmu_state=True, can_serialize_fmu_state=True)
#: the licenses a Python FMU carries: the project's and that of its binary, the export library
LICENSES = {**PROJECT_LICENSE,
            "pythonfmu-export-LICENSE.txt": FMUKIT / "pythonfmu_export" / "LICENSE"}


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


def pythonfmu_archive(slave_module: str, sources: Mapping[str, bytes], fmu_name: str,
                       support_package: str | None) -> tuple[dict[str, bytes], dict[str, bytes]]:
    """Run pythonfmu on the staged ``sources`` ({path in resources/: content}, the slave module
    ``<slave_module>.py`` among them) and install the export library; return the archive's
    entries ({name: content}, pythonfmu's modelDescription.xml among them) and the bundled
    files with the export library's marker in ``support_package`` (if given)."""
    from pythonfmu import FmuBuilder

    sources = dict(sources)
    top_level = sorted({Path(p).parts[0] for p in sources} - {f"{slave_module}.py"})
    module_names = [slave_module] + [Path(t).stem for t in top_level]
    with tempfile.TemporaryDirectory(prefix=f"{slave_module}_") as tmp:
        tmp_path = Path(tmp)
        stage = tmp_path / "src"
        stage.mkdir()
        for rel, content in sources.items():
            path = stage / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
        with isolated_import(module_names):
            raw_fmu = FmuBuilder.build_FMU(
                stage / f"{slave_module}.py", dest=tmp_path / "raw",
                project_files=[stage / t for t in top_level])
        with zipfile.ZipFile(raw_fmu) as zf:
            entries = {info.filename: zf.read(info) for info in zf.infolist()
                       if not info.is_dir() and _keep(info.filename)}
    libraries = install_export_library(entries, fmu_name)
    if support_package is not None:
        marker = f"{support_package}/{export_library.MARKER}"
        sources[marker] = export_library.marker(libraries)
        entries[f"resources/{marker}"] = sources[marker]
    return entries, sources


#: the slave runtime every Python FMU bundles (files of fmukit)
RUNTIME_FILES = ("errors.py", "slave.py", "table.py")


def runtime_files(package: str, model_name: str) -> tuple[dict[str, Path], dict[str, bytes]]:
    """The slave runtime of fmukit bundled as ``package``: ({path in resources/: file} for
    ``python_files``, {its ``__init__.py``: content} for ``generated``)."""
    init = f'"""Bundled copy of the fmukit slave runtime ({model_name}.fmu)."""\n'
    return ({f"{package}/{name}": FMUKIT / name for name in RUNTIME_FILES},
            {f"{package}/__init__.py": init.encode("utf-8")})


def build_files() -> tuple[Path, ...]:
    """The files of fmukit every Python FMU's build reads: its modules and the sources of the
    export library (for ``build_files``)."""
    modules = (sys.modules[__name__], spec_module, table, model_description_module, archive,
               export_library, release, documentation)
    return module_files(modules) + export_library_sources()


def pythonfmu_version() -> str:
    """``pythonfmu <version>`` of the installed pythonfmu."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return f"pythonfmu {version('pythonfmu')}"
    except PackageNotFoundError:  # pragma: no cover
        return "pythonfmu unknown"


def bundled_files(spec: FmuSpec) -> dict[str, bytes]:
    """{path in resources/: content} of everything a Python FMU bundles: its ``python_files``
    (Python modules :func:`vendored` with the spec's renames), its ``generated`` files and
    ``requirements.txt``."""
    renames = spec.python.renames
    files = {rel: vendored(path.read_bytes(), renames) if rel.endswith(".py")
             else path.read_bytes() for rel, path in spec.python_files.items()}
    requirements = "".join(f"{r}\n" for r in spec.python.requirements).encode("utf-8")
    return {**files, **spec.generated, "requirements.txt": requirements}


def build_python_fmu(spec: FmuSpec, out_dir: Path) -> Path:
    """Build ``out_dir/<model identifier>.fmu`` (created if needed) from the Python FMU
    ``spec``: pythonfmu's archive of :func:`bundled_files` with the project's export library
    and the modelDescription.xml written from the spec
    (:func:`fmukit.model_description.model_description`); return its path."""
    if spec.kind != "python":
        raise ValueError(f"{spec.model_identifier}: kind {spec.kind!r}: a Python FMU expected")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries, sources = pythonfmu_archive(spec.python.slave_module, bundled_files(spec),
                                          spec.fmu_name, spec.python.support_package)
    entries["modelDescription.xml"] = model_description(spec, sources)
    entries.update(documentation.documentation_files(spec))
    dest = out_dir / spec.fmu_name
    write_deterministic_zip(entries, dest)
    return dest
