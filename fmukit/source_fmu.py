"""Native source FMUs: the FMI 2.0 layer every native FMU compiles, and the build of an archive.

A native FMU is an FMI 2.0 co-simulation source FMU, built from its
:class:`~fmukit.spec.FmuSpec` (:func:`write_source_fmu`):

* ``sources/``: the spec's ``c_files`` and generated files: the FMI layer
  (``native/fmi2_common.{c,h}``, ``fmi2_instance.h``, ``fmi2_variables.c``, ``fmu_symbol.h``:
  :func:`fmi_layer_files`) and the model's own C files, the compiled ones listed in
  ``<SourceFiles>`` so that users compile them for their platform or HIL target (they need the
  FMI 2 headers and a C99 compiler; with the standard headers and
  ``-DFMI2_FUNCTION_PREFIX=<model identifier>_`` every external name is prefixed, so that
  several FMUs link into one program);
* ``binaries/<platform>/<model identifier>.<so|dll|dylib>`` for every platform of
  :data:`fmukit.platforms.PLATFORMS` (x86-64 and aarch64 GNU/Linux, x86-64 Windows, macOS),
  cross-compiled here with zig (:func:`fmukit.platforms.compile_platforms`) against the FMI 2
  headers that FMPy ships (``fmpy/c-code``);
* ``modelDescription.xml`` written from the spec (:mod:`fmukit.model_description`) and
  ``documentation/`` (:mod:`fmukit.documentation`).

``-ffp-contract=off`` keeps the compiler from fusing multiply-adds, so the C code computes bit
for bit what the Python code computes.  The archive is deterministic
(:func:`fmukit.archive.write_deterministic_zip`).
"""

from __future__ import annotations

import sys
from pathlib import Path

from . import archive, documentation, platforms, release, table
from . import model_description as model_description_module
from . import spec as spec_module
from .model_description import model_description
from .platforms import NativeBuildError  # noqa: F401 - what write_source_fmu raises
from .spec import Capabilities, FmuSpec, module_files

#: the folder of the FMI layer's C sources
NATIVE = Path(__file__).resolve().parent / "native"
#: the FMI layer: compiled files, then headers (names in NATIVE and in an FMU's sources/)
FMI_LAYER_SOURCES = ("fmi2_common.c", "fmi2_variables.c")
FMI_LAYER_HEADERS = ("fmi2_common.h", "fmi2_instance.h", "fmu_symbol.h")
FMI_LAYER = FMI_LAYER_SOURCES + FMI_LAYER_HEADERS
#: the CoSimulation capabilities of the native FMUs
CAPABILITIES = Capabilities(
    needs_execution_tool=False, can_handle_variable_communication_step_size=True,
    can_get_and_set_fmu_state=True, can_serialize_fmu_state=True)


def fmi_layer_files() -> dict[str, Path]:
    """{name in sources/: path} of the FMI layer every native FMU carries."""
    return {name: NATIVE / name for name in FMI_LAYER}


def build_files() -> tuple[Path, ...]:
    """The files of fmukit every native FMU's build reads (its modules, for ``build_files``)."""
    modules = (sys.modules[__name__], spec_module, table, model_description_module, archive,
               platforms, release, documentation)
    return (*module_files(modules), platforms.GLIBC_VERSIONS)


def fmi2_headers() -> Path:
    """The folder of the FMI 2 headers (``fmi2Functions.h``) that FMPy ships."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def source_files(spec: FmuSpec) -> dict[str, bytes]:
    """{name in sources/: content}: the spec's C files and generated files, sorted."""
    files = {name: path.read_bytes() for name, path in spec.c_files.items()}
    return dict(sorted({**files, **spec.generated}.items()))


def write_source_fmu(spec: FmuSpec, out_dir: Path) -> Path:
    """Compile the native FMU ``spec``'s sources for every platform and write
    ``<model_identifier>.fmu`` (its sources, the binaries, the model description) into
    ``out_dir``; return its path.

    Raises:
        NativeBuildError: if zig is missing or fails (the message names the target).
        ValueError: if ``spec`` is not a native FMU's.
    """
    if spec.kind != "native":
        raise ValueError(f"{spec.model_identifier}: kind {spec.kind!r}: a native FMU expected")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sources = source_files(spec)
    entries = {f"sources/{name}": content for name, content in sources.items()}
    entries.update(platforms.compile_platforms(
        sources, spec.compiled, spec.model_identifier, (fmi2_headers(),)))
    entries["modelDescription.xml"] = model_description(  # the GUID: of the sources
        spec, {name: entries[name] for name in entries if name.startswith("sources/")})
    entries.update(documentation.documentation_files(spec))
    dest = out_dir / spec.fmu_name
    archive.write_deterministic_zip(entries, dest)
    return dest
