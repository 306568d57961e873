"""Result files written atomically: a temporary file in the target's directory, checked, then
renamed over the target.

A write that fails (a full disk, a quota, an I/O error) raises :class:`WriteError` and leaves
the previous file untouched, and so does a process killed during the write: the target is only
ever the old file or the complete new one.  The temporary file (``.NAME.PID-TOKEN.tmp``, a name
no other write shares, so that concurrent writers of one target never mix their bytes: the
last rename wins) is removed on failure; only a kill leaves it behind.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable, Iterable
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


def write_atomic(path: str | Path, chunks: Iterable[bytes],
                 copy: Callable[[BinaryIO], int] | None = None) -> Path:
    """Write ``chunks`` (then what ``copy(fh)`` appends, returning its byte count) to ``path``
    atomically (module docstring); return the path.  WriteError on failure."""
    path = Path(path)
    tmp = temporary(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as fh:
            written = 0
            for chunk in chunks:
                fh.write(chunk)
                written += len(chunk)
            if copy is not None:
                written += copy(fh)
            _checked_size(fh, written)
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if not isinstance(exc, OSError):
            raise
        kept = "the previous file is kept" if path.exists() else "nothing written"
        raise WriteError(f"cannot write {path}: {exc.strerror or exc}; {kept}") from None
    return path
