"""Result files written atomically: a temporary file in the target's directory, checked, then
renamed over the target.

A write that fails (a full disk, a quota, an I/O error) raises :class:`WriteError` and leaves
the previous file untouched, and so does a process killed during the write: the target is only
ever the old file or the complete new one.  The temporary file (``.NAME.PID-TOKEN.tmp``, a name
no other write shares, so that concurrent writers of one target never mix their bytes: the
last rename wins) is removed on failure; only a kill leaves it behind.

Files that belong together (a result's CSV and its sidecar) are written in two phases:
:func:`stage` writes and checks each temporary file (its size on disk, its SHA-256), then
:func:`commit` renames them all; a write that fails in the first phase keeps every previous
file.  :func:`write_atomic` is both phases for one file.
"""

from __future__ import annotations

import hashlib
import os
import secrets
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from fmukit.errors import BikefmuError


class WriteError(BikefmuError, OSError):
    """A result file could not be written; the message names it and the cause (one line)."""


def temporary(path: Path, suffix: str = "tmp", hidden: bool = True) -> Path:
    """A temporary name of ``path`` in its directory that no other call gives:
    ``.NAME.PID-TOKEN.SUFFIX`` (``NAME.PID-TOKEN.SUFFIX`` unless ``hidden``)."""
    dot = "." if hidden else ""
    return path.with_name(f"{dot}{path.name}.{os.getpid()}-{secrets.token_hex(4)}.{suffix}")


def _checked_size(fh: BinaryIO, expected: int) -> None:
    """Flush ``fh`` to the disk; OSError unless the file has ``expected`` bytes."""
    fh.flush()
    os.fsync(fh.fileno())
    size = os.fstat(fh.fileno()).st_size
    if size != expected:
        raise OSError(f"{size} bytes on disk, {expected} written")


@dataclass(frozen=True)
class Staged:
    """A checked temporary file ``tmp`` of ``path``: ``size`` bytes with SHA-256 ``sha256``
    (hex digits)."""

    path: Path
    tmp: Path
    size: int
    sha256: str

    def discard(self) -> None:
        """Remove the temporary file."""
        self.tmp.unlink(missing_ok=True)


class _Hashing:
    """A binary file's ``write`` that also feeds a SHA-256 and counts the bytes."""

    def __init__(self, fh: BinaryIO):
        self._fh, self.hash, self.size = fh, hashlib.sha256(), 0

    def write(self, data) -> int:
        self.hash.update(data)
        self.size += len(data)
        return self._fh.write(data)


def _error(path: Path, exc: OSError) -> WriteError:
    kept = "the previous file is kept" if path.exists() else "nothing written"
    return WriteError(f"cannot write {path}: {exc.strerror or exc}; {kept}")


def stage(path: str | Path, chunks: Iterable[bytes],
          copy: Callable[[BinaryIO], int] | None = None) -> Staged:
    """Write ``chunks`` (then what ``copy(fh)`` appends through ``fh.write``, returning its
    byte count) to a temporary file of ``path`` (module docstring), flushed to the disk and
    checked; ``path`` is not touched.  WriteError on failure (the temporary file removed)."""
    path = Path(path)
    tmp = temporary(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as fh:
            out = _Hashing(fh)
            for chunk in chunks:
                out.write(chunk)
            written = out.size
            if copy is not None:
                written += copy(out)  # type: ignore[arg-type]
            if written != out.size:
                raise OSError(f"{out.size} bytes copied, {written} counted")
            _checked_size(fh, written)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if not isinstance(exc, OSError):
            raise
        raise _error(path, exc) from None
    return Staged(path, tmp, written, out.hash.hexdigest())


def commit(staged: Sequence[Staged]) -> list[Path]:
    """Rename every staged file over its target, in order; return the targets.  WriteError
    if a rename fails (the files not yet renamed keep their previous contents; every
    temporary file left is removed)."""
    done = []
    try:
        for s in staged:
            os.replace(s.tmp, s.path)
            done.append(s.path)
    except OSError as exc:
        failed = staged[len(done)]
        raise _error(failed.path, exc) from None
    finally:
        for s in staged[len(done):]:
            s.discard()
    return done


def write_atomic(path: str | Path, chunks: Iterable[bytes],
                 copy: Callable[[BinaryIO], int] | None = None) -> Path:
    """Write ``chunks`` (then what ``copy(fh)`` appends, returning its byte count) to ``path``
    atomically (module docstring); return the path.  WriteError on failure."""
    return commit([stage(path, chunks, copy)])[0]
