"""Build the native steering-controller FMU (``SteeringControllerNative.fmu``): no Python needed.

An FMI 2.0 co-simulation source FMU:

* ``sources/``: the FMI layer of the native FMUs ``native/fmi2_common.{c,h}``, the controller's
  model on it ``native/fmi2_steering_controller.c`` and the law ``native/controller_law.{c,h}``
  generated from ``laws.py`` by ``tools/gen_native_controller.py``,
  listed in ``<SourceFiles>`` so that users compile them for their platform or HIL target
  (they need the FMI 2 headers and a C99 compiler);
* ``binaries/<platform>/SteeringControllerNative.so``, compiled here with ``gcc`` (``CFLAGS``)
  against the FMI 2 headers that FMPy ships (``fmpy/c-code``);
* ``modelDescription.xml``: that of the Python controller FMU (built alongside by
  ``build_controller_fmu``: the same variables, value references, units, descriptions, start
  values, output dependencies and default experiment) with its own ``modelName``,
  ``generationTool``, a ``CoSimulation`` element for the model identifier
  ``SteeringControllerNative`` (no execution tool, FMU state get/set/serialize, the source
  files) and a GUID derived from the content.

``-ffp-contract=off`` keeps the compiler from fusing multiply-adds, so the C law computes
bit for bit what the Python law computes.  The archive is deterministic
(``cosim.fmu_tools.write_deterministic_zip``).  Command line: ``bikefmu build --native``.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from cosim import fmu_tools
from fmu_controller.build import build_controller_fmu

NATIVE = Path(__file__).resolve().parent / "native"

MODEL_IDENTIFIER = "SteeringControllerNative"
FMU_NAME = f"{MODEL_IDENTIFIER}.fmu"
#: compiled C files (the <SourceFiles> list), then the headers they include
SOURCE_FILES = ("fmi2_common.c", "fmi2_steering_controller.c", "controller_law.c")
HEADERS = ("fmi2_common.h", "controller_law.h")
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off", "-fvisibility=hidden")
COSIMULATION = {
    "modelIdentifier": MODEL_IDENTIFIER,
    "needsExecutionTool": "false",
    "canHandleVariableCommunicationStepSize": "true",
    "canInterpolateInputs": "false",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canNotUseMemoryManagementFunctions": "true",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
}

_GUID_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL,
                             "bikefmu:fmu_controller:SteeringControllerNative")


class NativeBuildError(RuntimeError):
    """The C compiler is missing or failed (the message says which and why)."""


def fmi2_headers() -> Path:
    """The folder of the FMI 2 headers (``fmi2Functions.h``) that FMPy ships."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def compile_shared_object(sources_dir: Path, dest: Path, files=SOURCE_FILES) -> Path:
    """``gcc CFLAGS -I<FMI 2 headers> -o dest files -lm`` run in ``sources_dir``; return ``dest``."""
    gcc = shutil.which("gcc")
    if gcc is None:
        raise NativeBuildError("gcc not found on PATH: building SteeringControllerNative.fmu "
                               "needs a C compiler (e.g. apt-get install gcc)")
    command = [gcc, *CFLAGS, "-I", str(fmi2_headers()), "-o", str(dest), *files, "-lm"]
    proc = subprocess.run(command, cwd=sources_dir, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise NativeBuildError(f"gcc failed (exit {proc.returncode}) compiling {', '.join(files)}"
                               f" in {sources_dir}:\n{proc.stderr.strip()}")
    return Path(dest)


def native_model_description(python_xml: bytes, sources: dict[str, bytes]) -> bytes:
    """The Python controller FMU's modelDescription.xml turned into the native one (module doc)."""
    root = ET.fromstring(python_xml)
    root.set("modelName", MODEL_IDENTIFIER)
    root.set("generationTool", "bikefmu fmu_controller/build_native.py (gcc)")
    cosim = root.find("CoSimulation")
    cosim.clear()
    cosim.attrib.update(COSIMULATION)
    files = ET.SubElement(cosim, "SourceFiles")
    for name in SOURCE_FILES:
        ET.SubElement(files, "File", {"name": name})
    fmu_tools.set_content_guid(root, sources, _GUID_NAMESPACE)
    return fmu_tools.serialize_xml(root)


def build_native_controller_fmu(out_dir: Path) -> Path:
    """Build ``SteeringControllerNative.fmu`` into ``out_dir`` (created if needed); return its path.

    Raises:
        NativeBuildError: if gcc is missing or fails.
    """
    from fmpy import platform, sharedLibraryExtension

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sources = {f"sources/{name}": (NATIVE / name).read_bytes()
               for name in SOURCE_FILES + HEADERS}
    with tempfile.TemporaryDirectory(prefix="bikefmu_native_") as tmp:
        tmp_path = Path(tmp)
        with zipfile.ZipFile(build_controller_fmu(tmp_path / "python")) as zf:
            python_xml = zf.read("modelDescription.xml")
        stage = tmp_path / "sources"
        stage.mkdir()
        for rel, content in sources.items():
            (tmp_path / rel).write_bytes(content)
        library = compile_shared_object(stage, tmp_path / f"{MODEL_IDENTIFIER}"
                                                           f"{sharedLibraryExtension}")
        entries = dict(sources)
        entries[f"binaries/{platform}/{library.name}"] = library.read_bytes()
    entries["modelDescription.xml"] = native_model_description(python_xml, sources)
    dest = out_dir / FMU_NAME
    fmu_tools.write_deterministic_zip(entries, dest)
    return dest
