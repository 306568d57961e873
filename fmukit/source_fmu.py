"""Native source FMUs: the FMI 2.0 layer every native FMU compiles, and the build of an archive.

A native FMU is an FMI 2.0 co-simulation source FMU:

* ``sources/``: the FMI layer (``native/fmi2_common.{c,h}``, ``fmi2_instance.h``,
  ``fmi2_variables.c``, ``fmu_symbol.h``: :data:`FMI_LAYER`) and the model's own C files, the
  compiled ones listed in ``<SourceFiles>`` so that users compile them for their platform or
  HIL target (they need the FMI 2 headers and a C99 compiler; with the standard headers and
  ``-DFMI2_FUNCTION_PREFIX=<model identifier>_`` every external name is prefixed, so that
  several FMUs link into one program);
* ``binaries/<platform>/<model identifier>.so``, compiled here with ``gcc`` (:data:`CFLAGS`)
  against the FMI 2 headers that FMPy ships (``fmpy/c-code``);
* ``modelDescription.xml``: that of the model's Python FMU (the same variables, value
  references, units, descriptions, start values, output dependencies and default experiment)
  with its own ``modelName``, ``generationTool``, a ``CoSimulation`` element for the model
  identifier (:data:`CAPABILITIES`, the source files) and a GUID derived from the content.

``-ffp-contract=off`` keeps the compiler from fusing multiply-adds, so the C code computes bit
for bit what the Python code computes.  The archive is deterministic
(:func:`fmukit.archive.write_deterministic_zip`).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import uuid
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

from . import archive
from .errors import BikefmuError

#: the folder of the FMI layer's C sources
NATIVE = Path(__file__).resolve().parent / "native"
#: the FMI layer: compiled files, then headers (names in NATIVE and in an FMU's sources/)
FMI_LAYER_SOURCES = ("fmi2_common.c", "fmi2_variables.c")
FMI_LAYER_HEADERS = ("fmi2_common.h", "fmi2_instance.h", "fmu_symbol.h")
FMI_LAYER = FMI_LAYER_SOURCES + FMI_LAYER_HEADERS
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off", "-fvisibility=hidden")
#: the CoSimulation capabilities of the native FMUs (besides the model identifier)
CAPABILITIES = {
    "needsExecutionTool": "false",
    "canHandleVariableCommunicationStepSize": "true",
    "canInterpolateInputs": "false",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canNotUseMemoryManagementFunctions": "true",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
}


class NativeBuildError(BikefmuError, RuntimeError):
    """The C compiler is missing or failed (the message says which and why)."""


@dataclass(frozen=True)
class SourceFmu:
    """A native source FMU whose model description is derived from a Python FMU's."""

    model_identifier: str
    generation_tool: str                # the generationTool attribute
    source_files: tuple[str, ...]       # the compiled files, the <SourceFiles> list
    sources: dict[str, bytes] = field(repr=False)  # name in sources/: content (with headers)
    guid_namespace: uuid.UUID


def fmi_layer_files() -> dict[str, Path]:
    """{name in sources/: path} of the FMI layer every native FMU carries."""
    return {name: NATIVE / name for name in FMI_LAYER}


def fmi2_headers() -> Path:
    """The folder of the FMI 2 headers (``fmi2Functions.h``) that FMPy ships."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def compile_shared_object(sources_dir: Path, dest: Path, files: tuple[str, ...]) -> Path:
    """``gcc CFLAGS -I<FMI 2 headers> -o dest files -lm`` run in ``sources_dir``; return ``dest``."""
    gcc = shutil.which("gcc")
    if gcc is None:
        raise NativeBuildError("gcc not found on PATH: building a native FMU needs a C "
                               "compiler (e.g. apt-get install gcc)")
    command = [gcc, *CFLAGS, "-I", str(fmi2_headers()), "-o", str(dest), *files, "-lm"]
    proc = subprocess.run(command, cwd=sources_dir, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise NativeBuildError(f"gcc failed (exit {proc.returncode}) compiling {', '.join(files)}"
                               f" in {sources_dir}:\n{proc.stderr.strip()}")
    return Path(dest)


def python_model_description(build: Callable[[Path], Path]) -> bytes:
    """The modelDescription.xml of the Python FMU that ``build(out_dir)`` writes (built into a
    temporary directory)."""
    with tempfile.TemporaryDirectory(prefix="bikefmu_python_") as tmp, \
            zipfile.ZipFile(build(Path(tmp))) as zf:
        return zf.read("modelDescription.xml")


def native_model_description(python_xml: bytes, fmu: SourceFmu) -> bytes:
    """The Python FMU's modelDescription.xml turned into that of ``fmu`` (module doc)."""
    root = ET.fromstring(python_xml)
    root.set("modelName", fmu.model_identifier)
    root.set("generationTool", fmu.generation_tool)
    cosim = root.find("CoSimulation")
    cosim.clear()
    cosim.attrib.update({"modelIdentifier": fmu.model_identifier, **CAPABILITIES})
    files = ET.SubElement(cosim, "SourceFiles")
    for name in fmu.source_files:
        ET.SubElement(files, "File", {"name": name})
    sources = {f"sources/{name}": content for name, content in fmu.sources.items()}
    archive.set_content_guid(root, sources, fmu.guid_namespace)
    return archive.serialize_xml(root)


def write_source_fmu(fmu: SourceFmu, python_xml: bytes, out_dir: Path) -> Path:
    """Compile ``fmu``'s sources for this platform and write ``<model_identifier>.fmu`` (its
    sources, the binary, the model description) into ``out_dir``; return its path.

    Raises:
        NativeBuildError: if gcc is missing or fails.
    """
    from fmpy import platform, sharedLibraryExtension

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries = {f"sources/{name}": content for name, content in fmu.sources.items()}
    with tempfile.TemporaryDirectory(prefix="bikefmu_native_") as tmp:
        stage = Path(tmp) / "sources"
        stage.mkdir()
        for name, content in fmu.sources.items():
            (stage / name).write_bytes(content)
        library = compile_shared_object(
            stage, Path(tmp) / f"{fmu.model_identifier}{sharedLibraryExtension}",
            files=fmu.source_files)
        entries[f"binaries/{platform}/{library.name}"] = library.read_bytes()
    entries["modelDescription.xml"] = native_model_description(python_xml, fmu)
    dest = out_dir / f"{fmu.model_identifier}.fmu"
    archive.write_deterministic_zip(entries, dest)
    return dest
