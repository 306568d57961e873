"""The project's build of pythonfmu's FMI 2 export library (standard library only).

Every pythonfmu FMU's binary is pythonfmu's ``libpythonfmu-export``.  The one in the pythonfmu
0.7.0 wheel crashes native hosts at exit and on some invalid calls; ``pythonfmu_export/`` holds
its sources with the project's patch (``pythonfmu_export/README.md``).  :func:`build_library`
compiles them with g++ against the headers of the running Python (stable ABI, libpython not
linked: the host provides it), once per content into the cache.

Which library an FMU carries for each platform is written into its support package
(:data:`MARKER`, read by ``slave.export_library``): ``linux64 bikefmu <key>`` for this build,
``<platform> pythonfmu <version>`` for pythonfmu's own binary.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from .errors import BikefmuError, BikefmuWarning

#: the patched sources (src/pythonfmu/*.cpp|hpp, src/fmi/*.h)
SOURCE_DIR = Path(__file__).resolve().with_name("pythonfmu_export")
#: the compiled files, relative to SOURCE_DIR
SOURCES = ("src/pythonfmu/fmi2.cpp", "src/pythonfmu/PySlaveInstance.cpp")
#: the FMI platform this build is for
PLATFORM = "linux64"
COMPILE_FLAGS = ("-std=c++17", "-O2", "-fPIC", "-shared", "-DPy_LIMITED_API")
#: -z nodelete: the thread that initializes the interpreter waits in the library until exit
LINK_FLAGS = ("-Wl,-z,nodelete", "-Wl,-soname,libpythonfmu-export.so")
#: the marker's name inside an FMU's support package
MARKER = "export_library.txt"
#: the marker's name of this build
PATCHED = "bikefmu"


class ExportLibraryError(BikefmuError, RuntimeError):
    """The library cannot be built here, or the compiler failed (the message says why)."""


class ExportLibraryWarning(BikefmuWarning):
    """An FMU was built with pythonfmu's own export library (not safe in native hosts)."""


def cache_root() -> Path:
    """The build cache: ``$BIKEFMU_CACHE`` or ``~/.cache/bikefmu``."""
    env = os.environ.get("BIKEFMU_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "bikefmu"


def unavailable() -> str | None:
    """Why the library cannot be built here (not Linux x86-64, no g++, no Python.h), or None."""
    if sys.platform != "linux" or platform.machine() != "x86_64":
        return f"the export library is built for {PLATFORM} only (this is {sys.platform} " \
               f"{platform.machine()})"
    if _compiler() is None:
        return f"no C++ compiler ({os.environ.get('CXX', 'g++')}) on PATH"
    if not Path(_include(), "Python.h").is_file():
        return f"no Python.h in {_include()} (install the Python development headers)"
    return None


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CXX", "g++"))


def _include() -> str:
    return sysconfig.get_paths()["include"]


def library_key() -> str:
    """SHA-256 (16 hex digits) of the sources, the flags, the compiler's version and the
    Python include directory.  Precondition: :func:`unavailable` is None."""
    cxx = _compiler()
    digest = hashlib.sha256("\0".join((*COMPILE_FLAGS, *LINK_FLAGS, _include())).encode())
    for path in sorted(p for p in (SOURCE_DIR / "src").rglob("*") if p.is_file()):
        digest.update(str(path.relative_to(SOURCE_DIR)).encode() + b"\0" + path.read_bytes())
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True, check=False)
    digest.update(version.stdout.encode())
    return digest.hexdigest()[:16]


def build_library(cache: Path | None = None) -> Path:
    """``<cache>/pythonfmu-export/<key>/libpythonfmu-export.so`` (default cache:
    :func:`cache_root`), compiled if it is not there yet (a few seconds).  Concurrent builds
    of one key are safe (atomic rename).

    Raises:
        ExportLibraryError: if :func:`unavailable` gives a reason or the compiler fails.
    """
    reason = unavailable()
    if reason is not None:
        raise ExportLibraryError(reason)
    key = library_key()
    out = Path(cache or cache_root()) / "pythonfmu-export" / key / "libpythonfmu-export.so"
    if out.is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        lib = Path(tmp) / out.name
        command = [_compiler(), *COMPILE_FLAGS, f"-I{_include()}", f"-I{SOURCE_DIR / 'src'}",
                   f"-I{SOURCE_DIR / 'src' / 'pythonfmu'}",
                   *[str(SOURCE_DIR / s) for s in SOURCES], *LINK_FLAGS, "-o", str(lib)]
        proc = subprocess.run(command, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise ExportLibraryError(f"{command[0]} failed (exit {proc.returncode}):\n"
                                     f"{proc.stderr.strip()[-3000:]}")
        lib.replace(out)
    return out


def marker(libraries: dict[str, str]) -> bytes:
    """The marker file: one line ``<platform> <library> <version or key>`` per platform."""
    return "".join(f"{p} {libraries[p]}\n" for p in sorted(libraries)).encode("ascii")
