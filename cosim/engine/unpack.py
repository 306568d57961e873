"""FMU archives extracted once per content into a cache directory.

The cache root is ``$BIKEFMU_CACHE`` (default ``~/.cache/bikefmu``); extractions go to
``<cache>/unpacked/<SHA-256 of the archive, 16 hex digits>``.  Concurrent extractions are
safe: each process extracts into its own temporary directory inside the cache and renames it
into place atomically; the loser of a race discards its copy and uses the winner's.

An extraction keeps a manifest of the archive's files (size and CRC-32); every reuse checks
the files against it and extracts again what was damaged (with a warning).  A damaged archive
(bad CRC), an FMU without its binary for this platform or a Python FMU without its slave
module raises :class:`FmuFileError` before anything is instantiated.

An archive is untrusted input: before anything is extracted, every member must be a regular
file or a directory (no symbolic link, device or pipe) named by a relative path inside the
extraction (no absolute path, drive or ``..``), and the declared sizes must add up to at most
MAX_UNPACKED_BYTES and fit in the cache's free space (else FmuFileError); the extraction never
writes more than a member declares, and the check of a reused extraction reads only the
regular files inside it.
"""

from __future__ import annotations

import compileall
import hashlib
import json
import logging
import os
import shutil
import stat
import tempfile
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from xml.etree import ElementTree as ET

from fmpy import platform, sharedLibraryExtension

from .model import ScenarioError

log = logging.getLogger(__name__)

#: the manifest of an extraction: {member name: [size, CRC-32]}
MANIFEST = ".bikefmu-manifest.json"
#: the most bytes the members of an archive may declare altogether
MAX_UNPACKED_BYTES = 2**30


class FmuFileError(ScenarioError):
    """A damaged or incomplete FMU archive, or an unusable cache (the message names it)."""


def cache_dir() -> Path:
    """The cache root: ``$BIKEFMU_CACHE`` or ``~/.cache/bikefmu``."""
    env = os.environ.get("BIKEFMU_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "bikefmu"


def publish(final: Path, fill: Callable[[Path], None], ready: Callable[[Path], bool]) -> Path:
    """Make the directory ``final``: ``fill`` a new temporary directory beside it, then rename
    it into place atomically (a leftover that is not ``ready`` is removed first; a concurrent
    process that got there first wins and its directory is kept)."""
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}-", dir=final.parent))
    except OSError as exc:
        raise FmuFileError(f"the cache {final.parent} is not a writable directory "
                           f"({exc.strerror or exc}); set BIKEFMU_CACHE to one") from None
    try:
        fill(tmp)
        if final.exists() and not ready(final):
            shutil.rmtree(final, ignore_errors=True)
        try:
            os.rename(tmp, final)  # atomic; fails if another process got there first
        except OSError:
            if not ready(final):
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def _inside(name: str) -> bool:
    """Whether the member name ``name`` is a relative path that stays inside its directory."""
    path = PurePosixPath(name.replace("\\", "/"))
    return bool(name) and not path.is_absolute() and ".." not in path.parts and \
        ":" not in path.parts[0]


def _damage(directory: Path) -> str | None:
    """What is wrong with the extraction ``directory`` (a missing or changed file, or a
    manifest naming something other than a regular file inside it), or None."""
    try:
        manifest = json.loads((directory / MANIFEST).read_text(encoding="utf-8"))
        entries = [(str(name), int(size), int(crc)) for name, (size, crc) in manifest.items()]
    except (OSError, ValueError, TypeError):
        return "no manifest"
    for name, size, crc in entries:
        if not _inside(name):
            return f"the manifest names {name!r}, not a file inside it"
        path = directory / name
        try:
            info = path.lstat()
            if not stat.S_ISREG(info.st_mode):
                return f"{name} is not a regular file"
            if info.st_size != size or zlib.crc32(path.read_bytes()) != crc:
                return f"{name} changed"
        except OSError:
            return f"{name} missing"
    return None


def _check_members(fmu: Path, zf: zipfile.ZipFile, free: int) -> None:
    """FmuFileError unless every member is a regular file or a directory inside the
    extraction and the declared sizes fit (module docstring); ``free``: the bytes free where
    the archive is extracted."""
    total = 0
    for info in zf.infolist():
        kind = stat.S_IFMT(info.external_attr >> 16)
        if not _inside(info.filename):
            raise FmuFileError(f"{fmu}: the archive member {info.filename!r} is not a relative "
                               "path inside the FMU; refused")
        if kind not in (0, stat.S_IFREG, stat.S_IFDIR):
            raise FmuFileError(f"{fmu}: the archive member {info.filename!r} is not a regular "
                               "file or a directory (a symbolic link, device or pipe); refused")
        total += info.file_size
    if total > MAX_UNPACKED_BYTES or total > free:
        raise FmuFileError(f"{fmu}: its members declare {total} bytes unpacked; allowed: at "
                           f"most {MAX_UNPACKED_BYTES} bytes and the {free} bytes free in the "
                           "cache")


def _check_contents(fmu: Path, zf: zipfile.ZipFile) -> None:
    """FmuFileError unless the archive has its model description, its binary for this
    platform and, for a Python FMU (pythonfmu's resources/slavemodule.txt and
    resources/pythonfmu/), its slave module."""
    names = set(zf.namelist())
    if "modelDescription.xml" not in names:
        raise FmuFileError(f"{fmu}: not an FMU (no modelDescription.xml)")
    cosim = ET.fromstring(zf.read("modelDescription.xml")).find("CoSimulation")
    identifier = cosim.get("modelIdentifier") if cosim is not None else None
    binary = f"binaries/{platform}/{identifier}{sharedLibraryExtension}"
    if identifier and binary not in names:
        raise FmuFileError(f"{fmu}: no binary {binary} for this platform (the modelIdentifier "
                           f"{identifier!r} names it)")
    python = "resources/slavemodule.txt" in names or any(
        n.startswith("resources/pythonfmu/") for n in names)  # a pythonfmu FMU
    if python and "resources/slavemodule.txt" not in names:
        raise FmuFileError(f"{fmu}: a Python FMU without resources/slavemodule.txt (the name of "
                           "its slave module)")
    if python:
        module = zf.read("resources/slavemodule.txt").decode("utf-8", "replace").strip()
        if f"resources/{module}.py" not in names:
            raise FmuFileError(f"{fmu}: a Python FMU whose slave module resources/{module}.py "
                               "is missing")


def _extract(fmu: Path, directory: Path) -> None:
    try:
        with zipfile.ZipFile(fmu) as zf:
            _check_members(fmu, zf, shutil.disk_usage(directory).free)
            _check_contents(fmu, zf)
            zf.extractall(directory)
            manifest = {i.filename: [i.file_size, i.CRC] for i in zf.infolist()
                        if not i.is_dir()}
    except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise FmuFileError(f"{fmu}: damaged FMU archive ({exc})") from None
    (directory / MANIFEST).write_text(json.dumps(manifest), encoding="utf-8")
    if (directory / "resources").is_dir():  # a module that does not compile is left to import
        compileall.compile_dir(directory / "resources", quiet=2)


def unpacked(fmu: Path) -> Path:
    """The directory holding the files of the archive ``fmu``, extracted once.

    Every later run of the same FMU (any path) reuses it after checking it against its
    manifest (extracted again, with a warning, if damaged).  The Python modules under
    ``resources/`` (Python-based FMUs) are byte-compiled at extraction (``compileall``; also
    when ``PYTHONDONTWRITEBYTECODE`` is set), so they are compiled once, not at every
    instantiation.  Raises FmuFileError for a damaged or incomplete archive or cache.
    """
    try:
        if not stat.S_ISREG(os.stat(fmu).st_mode):
            raise FmuFileError(f"{fmu}: not a regular file (a device, a pipe or a socket); "
                               "allowed: an FMU file")
        digest = hashlib.sha256(Path(fmu).read_bytes()).hexdigest()[:16]
    except OSError as exc:
        raise FmuFileError(f"{fmu}: cannot read the FMU ({exc.strerror or exc})") from None
    final = cache_dir() / "unpacked" / digest
    damage = _damage(final) if final.exists() else None
    if final.exists() and damage is None:
        return final
    if damage is not None:
        log.warning("%s: its unpacked copy %s was damaged (%s): extracted again", fmu, final,
                    damage)
    return publish(final, lambda tmp: _extract(fmu, tmp), lambda d: _damage(d) is None)
