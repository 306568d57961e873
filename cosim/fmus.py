"""The project's own FMUs, built on first use into a cache directory.

``project_fmu(name)`` returns the path of ``BicyclePlant.fmu``, ``SteeringController.fmu``,
``SteeringControllerNative.fmu`` or ``BicyclePlantNative.fmu`` (the controller and the plant
compiled from C; need gcc).
The FMU lives in ``<cache>/<name>-<hash>/<name>.fmu`` where ``<cache>`` is ``$BIKEFMU_CACHE``
(default ``~/.cache/bikefmu``) and ``<hash>`` is a SHA-256 (first 16 hex digits) of every source
file that goes into that FMU (slave module, bundled model files, build scripts, the shared
build tools and guard) and of the installed pythonfmu version.  Editing any of them makes a new
hash, hence a rebuild; a fresh clone needs no build step.

Concurrent builds are safe: each process builds into its own temporary directory inside the
cache and renames it into place atomically; the loser of a race discards its copy and uses
the winner's.
"""

from __future__ import annotations

import compileall
import hashlib
import os
import shutil
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

PLANT = "BicyclePlant"
CONTROLLER = "SteeringController"
NATIVE_CONTROLLER = "SteeringControllerNative"
NATIVE_PLANT = "BicyclePlantNative"
NAMES = (PLANT, CONTROLLER, NATIVE_CONTROLLER, NATIVE_PLANT)

_COMMON = ("fmu_controller/fmi/__init__.py", "fmu_controller/fmi/pythonfmu_build.py",
           "fmu_controller/fmi/archive.py", "fmu_controller/fmi/slave.py",
           "fmu_controller/fmi/table.py")
_PLANT_SOURCES = ("fmu_plant/bikefmu_bicycle_plant.py", "fmu_plant/plant.py",
                  "fmu_plant/variables.py", "fmu_plant/whipple.py", "fmu_plant/params.py",
                  "fmu_plant/noise.py", "fmu_plant/generated/__init__.py",
                  "fmu_plant/generated/whipple.py", "fmu_plant/build.py",
                  "fmu_controller/build.py")
_CONTROLLER_SOURCES = ("fmu_controller/bikefmu_steering_controller.py",
                       "fmu_controller/laws.py", "fmu_controller/variables.py",
                       "fmu_controller/build.py")
_NATIVE_SOURCES = ("fmu_controller/build_native.py", "fmu_controller/native/fmi2_common.c",
                   "fmu_controller/native/fmi2_common.h",
                   "fmu_controller/native/fmi2_steering_controller.c",
                   "fmu_controller/native/controller_law.c",
                   "fmu_controller/native/controller_law.h")
_NATIVE_PLANT_SOURCES = ("fmu_controller/build_native.py", "fmu_controller/native/fmi2_common.c",
                         "fmu_controller/native/fmi2_common.h", "fmu_plant/build_native.py",
                         "fmu_plant/native_table.py", "fmu_plant/generated/whipple.h",
                         "fmu_controller/codegen/native_law.py",
                         *(f"fmu_plant/native/{name}" for name in (
                             "fmi2_bicycle_plant.c", "plant_checks.c", "plant_checks.h",
                             "plant_model.c", "plant_model.h", "noise.c", "noise.h")))


def cache_dir() -> Path:
    """The cache root: ``$BIKEFMU_CACHE`` or ``~/.cache/bikefmu``."""
    env = os.environ.get("BIKEFMU_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "bikefmu"


def source_files(name: str) -> list[Path]:
    """The source files whose content determines the FMU ``name``."""
    if name == PLANT:
        files = [ROOT / p for p in _PLANT_SOURCES + _COMMON]
        files += sorted((ROOT / "fmu_plant").glob("_whipple_ext*.so"))
    elif name == CONTROLLER:
        files = [ROOT / p for p in _CONTROLLER_SOURCES + _COMMON]
    elif name == NATIVE_CONTROLLER:  # its modelDescription.xml is derived from the controller's
        files = [ROOT / p for p in _CONTROLLER_SOURCES + _COMMON + _NATIVE_SOURCES]
    elif name == NATIVE_PLANT:  # its modelDescription.xml and variable table: the plant's
        files = [ROOT / p for p in _PLANT_SOURCES + _COMMON + _NATIVE_PLANT_SOURCES]
    else:
        raise ValueError(f"unknown project FMU {name!r}: expected one of {', '.join(NAMES)}")
    return files


def source_hash(name: str) -> str:
    """SHA-256 (16 hex digits) of the sources of ``name`` and the pythonfmu version."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        pythonfmu_version = version("pythonfmu")
    except PackageNotFoundError:  # pragma: no cover
        pythonfmu_version = "unknown"
    digest = hashlib.sha256(f"{name}\0pythonfmu {pythonfmu_version}\0".encode())
    for path in source_files(name):
        digest.update(str(path.relative_to(ROOT)).encode() + b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()[:16]


def _builder(name: str) -> Callable[[Path], Path]:
    if name == PLANT:
        from fmu_plant.build import build_plant_fmu
        return build_plant_fmu
    if name == NATIVE_CONTROLLER:
        from fmu_controller.build_native import build_native_controller_fmu
        return build_native_controller_fmu
    if name == NATIVE_PLANT:
        from fmu_plant.build_native import build_native_plant_fmu
        return build_native_plant_fmu
    from fmu_controller.build import build_controller_fmu
    return build_controller_fmu


def _valid(fmu: Path) -> bool:
    try:
        with zipfile.ZipFile(fmu) as zf:
            return "modelDescription.xml" in zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def project_fmu(name: str) -> Path:
    """Path of the project's FMU ``name`` (one of ``NAMES``).

    Built into the cache on first use or when its sources changed (module docstring).
    """
    if name not in NAMES:
        raise ValueError(f"unknown project FMU {name!r}: expected one of {', '.join(NAMES)}")
    root = cache_dir()
    final_dir = root / f"{name}-{source_hash(name)}"
    fmu = final_dir / f"{name}.fmu"
    if _valid(fmu):
        return fmu
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=root))
    try:
        built = _builder(name)(tmp)
        if built.name != fmu.name:  # pragma: no cover - the build scripts fix the name
            raise RuntimeError(f"build of {name} produced {built.name}")
        if final_dir.exists() and not _valid(fmu):
            shutil.rmtree(final_dir, ignore_errors=True)  # a broken leftover
        try:
            os.rename(tmp, final_dir)  # atomic; fails if another process got there first
        except OSError:
            if not _valid(fmu):
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return fmu


def unpacked(fmu: Path) -> Path:
    """The directory holding the files of the archive ``fmu``, extracted once.

    ``<cache>/unpacked/<SHA-256 of the archive, 16 hex digits>``: every later run of the same
    FMU (any path) reuses it.  The Python modules under ``resources/`` (Python-based FMUs) are
    byte-compiled at extraction (``compileall``; also when ``PYTHONDONTWRITEBYTECODE`` is set),
    so they are compiled once, not at every instantiation.  The extraction is atomic (temporary
    directory, then rename), like the builds.
    """
    digest = hashlib.sha256(Path(fmu).read_bytes()).hexdigest()[:16]
    root = cache_dir() / "unpacked"
    final = root / digest
    if (final / "modelDescription.xml").is_file():
        return final
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{digest}-", dir=root))
    try:
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(tmp)
        if (tmp / "resources").is_dir():  # a module that does not compile is left to import
            compileall.compile_dir(tmp / "resources", quiet=2)
        try:
            os.rename(tmp, final)
        except OSError:
            if not (final / "modelDescription.xml").is_file():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final
