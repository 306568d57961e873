"""FMU archives extracted once per content into a cache directory.

The cache root is ``$BIKEFMU_CACHE`` (default ``~/.cache/bikefmu``); extractions go to
``<cache>/unpacked/<SHA-256 of the archive, 16 hex digits>``.  Concurrent extractions are
safe: each process extracts into its own temporary directory inside the cache and renames it
into place atomically; the loser of a race discards its copy and uses the winner's.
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


def cache_dir() -> Path:
    """The cache root: ``$BIKEFMU_CACHE`` or ``~/.cache/bikefmu``."""
    env = os.environ.get("BIKEFMU_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "bikefmu"


def publish(final: Path, fill: Callable[[Path], None], ready: Callable[[Path], bool]) -> Path:
    """Make the directory ``final``: ``fill`` a new temporary directory beside it, then rename
    it into place atomically (a leftover that is not ``ready`` is removed first; a concurrent
    process that got there first wins and its directory is kept)."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}-", dir=final.parent))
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


def _has_model_description(directory: Path) -> bool:
    return (directory / "modelDescription.xml").is_file()


def _extract(fmu: Path, directory: Path) -> None:
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(directory)
    if (directory / "resources").is_dir():  # a module that does not compile is left to import
        compileall.compile_dir(directory / "resources", quiet=2)


def unpacked(fmu: Path) -> Path:
    """The directory holding the files of the archive ``fmu``, extracted once.

    Every later run of the same FMU (any path) reuses it.  The Python modules under
    ``resources/`` (Python-based FMUs) are byte-compiled at extraction (``compileall``; also
    when ``PYTHONDONTWRITEBYTECODE`` is set), so they are compiled once, not at every
    instantiation.
    """
    digest = hashlib.sha256(Path(fmu).read_bytes()).hexdigest()[:16]
    final = cache_dir() / "unpacked" / digest
    if _has_model_description(final):
        return final
    return publish(final, lambda tmp: _extract(fmu, tmp), _has_model_description)
