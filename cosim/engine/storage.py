"""Where the rows of a run go, and how large a run is before it starts.

A run has ``n_steps + 1`` rows of ``1 + len(outputs.variables)`` float64 values (time, then
the recorded columns), and a delay line of ``delay_steps`` values per delayed connection (at
most LINE_VALUE_BYTES each).  :func:`data_stride` checks that size up front:

* kept in memory (``simulate(scenario)``): refused (ScenarioError) if the rows and the delay
  lines need more memory than the machine has, a :class:`LargeRunWarning` above WARN_BYTES;
* streamed to a CSV file (``simulate(scenario, csv=PATH)``, ``bikefmu run``): refused if
  twice the file's largest size (CSV_VALUE_BYTES per value; the streamed rows and the final
  file exist together while it is completed) exceeds the free space where PATH goes, or if
  the delay lines and the rows kept in ``Result.data`` (at most MEMORY_LIMIT bytes) need more
  memory than the machine has; a LargeRunWarning above WARN_BYTES of CSV.

:class:`RowStore` receives the rows in chunks: the loop fills :meth:`RowStore.space` and
commits them (:meth:`RowStore.commit`), at most CHUNK_ROWS rows at a time when the rows are
streamed or a ``progress`` callback wants the number of rows of each chunk.  In memory every row goes straight into
``Result.data``.  A streamed run also appends each chunk (at most CHUNK_ROWS rows) to
``PATH.PID-TOKEN.part`` (:class:`CsvStream`; a name of this run alone, so that concurrent runs
into one PATH never mix their rows: the last to finish wins), flushed to the operating system
after each chunk, its sidecar ``PATH.PID-TOKEN.json`` (status ``running``) written at the
start: a killed run leaves both files, the ``.part`` with every row up to the last chunk (a
kill during a write may cut its last line), and the previous PATH and its sidecar untouched;
at the end PATH and its sidecar are written together (:func:`cosim.engine.resultfile.write_result`:
both checked before either replaces a previous file) and the ``.part`` file and its sidecar
are removed.  ``Result.data`` of a streamed run holds every row if they take at
most MEMORY_LIMIT bytes, else every ``stride``-th row from the first (``Result.stride``, the
smallest that fits); the CSV has every row.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from cosim.engine.files import WriteError, temporary, write_atomic
from cosim.engine.model import Scenario, ScenarioError
from cosim.engine.resultfile import (
    csv_header,
    csv_rows,
    integer_columns,
    sidecar_bytes,
    sidecar_path,
    write_result,
)
from cosim.engine.results import Result, make_data
from fmukit.errors import BikefmuWarning

#: rows per chunk of a streamed run
CHUNK_ROWS = 4096
#: bytes of the longest CSV value: the repr of a float64 and its separator
CSV_VALUE_BYTES = 25
#: bytes above which a run is warned about (memory, or CSV)
WARN_BYTES = 2**30
#: bytes of rows a streamed run keeps in ``Result.data``
MEMORY_LIMIT = 2**28
#: bytes of a value of a delay line (the Python loop's: a pointer and a float object)
LINE_VALUE_BYTES = 32


class LargeRunWarning(BikefmuWarning):
    """A run whose rows take more than WARN_BYTES (memory or CSV)."""


@dataclass(frozen=True)
class RunSize:
    """The rows of a run: ``rows`` rows of ``width`` values; ``line_values``: the values of
    its delay lines."""

    rows: int
    width: int
    line_values: int = 0

    @property
    def memory_bytes(self) -> int:
        return self.rows * self.width * 8

    @property
    def line_bytes(self) -> int:
        """The delay lines' largest size in memory."""
        return self.line_values * LINE_VALUE_BYTES

    @property
    def csv_bytes(self) -> int:
        """The CSV's largest size (its rows; the header aside)."""
        return self.rows * self.width * CSV_VALUE_BYTES

    def __str__(self) -> str:
        lines = (f" and {self.line_values} values of delay lines" if self.line_values
                 else "")
        return f"{self.rows} rows of {self.width} values{lines}"


def run_size(scenario: Scenario) -> RunSize:
    return RunSize(scenario.experiment.n_steps + 1, 1 + len(scenario.outputs.variables),
                   sum(c.delay_steps for c in scenario.connections))


def _bytes(n: int) -> str:
    """``n`` bytes in decimal units (``"1.5 GB"``)."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def _physical_memory() -> int:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return 2**63


def _existing(path: Path) -> Path:
    """The nearest existing directory of ``path`` (itself included)."""
    path = path.resolve()
    while not path.is_dir():
        path = path.parent
    return path


_ADVICE = "record fewer variables, shorten experiment.stop or lengthen experiment.step"


def data_stride(scenario: Scenario, csv: str | Path | None) -> int:
    """Check the run's size (module docstring) and return the stride of its ``Result.data``;
    ScenarioError if it cannot fit."""
    size = run_size(scenario)
    memory = _physical_memory()
    kept = size.memory_bytes if csv is None else min(size.memory_bytes, MEMORY_LIMIT)
    if csv is not None and kept + size.line_bytes > memory:
        raise ScenarioError(f"{scenario.path}: experiment: the run's {size} need "
                            f"{_bytes(kept + size.line_bytes)} of memory, this machine has "
                            f"{_bytes(memory)}; shorten the connections' delays, {_ADVICE}")
    if csv is None:
        need, have = size.memory_bytes + size.line_bytes, memory
        refusal = (f"need {_bytes(need)} of memory, this machine has {_bytes(have)}; stream "
                   f"them to a CSV file (simulate(..., csv=PATH), bikefmu run), {_ADVICE}")
        large, warning = need, f"take {_bytes(need)} of memory"
    else:
        directory = _existing(Path(csv).parent)
        need, have = 2 * size.csv_bytes, shutil.disk_usage(directory).free
        refusal = (f"need up to {_bytes(need)} on disk (the CSV twice while it is completed), "
                   f"{directory} has {_bytes(have)} free; {_ADVICE}")
        large = size.csv_bytes
        warning = f"take up to {_bytes(large)} of CSV in {Path(csv)}"
    if need > have:
        raise ScenarioError(f"{scenario.path}: experiment: the run's {size} {refusal}")
    if large > WARN_BYTES:
        warnings.warn(f"{scenario.path}: the run's {size} {warning}", LargeRunWarning,
                      stacklevel=3)
    return 1 if csv is None else max(1, -(-size.memory_bytes // MEMORY_LIMIT))


class CsvStream:
    """The rows of a run appended to ``part`` (``PATH.PID-TOKEN.part``, its sidecar
    ``PATH.PID-TOKEN.json``) as it goes; :meth:`finish` writes PATH and its sidecar (module
    docstring).  WriteError if a write fails (``part`` and its sidecar are then removed)."""

    def __init__(self, path: str | Path, result: Result):
        self.path = Path(path)
        self.part = temporary(self.path, "part", hidden=False)
        header = csv_header(result)
        self._body = len(header)
        self._integers = integer_columns(result)
        self._fh: BinaryIO | None = None
        try:
            self.part.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.part, "xb")  # noqa: SIM115 - closed by finish or discard
            self._fh.write(header)
            self._fh.flush()
            write_atomic(sidecar_path(self.part),
                         [sidecar_bytes(dataclasses.replace(result, status="running"), None)])
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        self.discard()
        if isinstance(exc, WriteError):
            raise exc
        kept = "the previous file is kept" if self.path.exists() else "nothing written"
        raise WriteError(f"cannot write {self.part}: {exc.strerror or exc}; {kept}") from None

    def write(self, values: np.ndarray) -> None:
        """Append the rows of a 2-D float array."""
        try:
            self._fh.write(csv_rows(values, self._integers))
            self._fh.flush()
        except OSError as exc:
            self._fail(exc)

    def finish(self, result: Result) -> Path:
        """Write PATH and its sidecar: ``result``'s header and the streamed rows; remove
        ``part`` and its sidecar; return PATH."""
        self._fh.close()

        def rows(fh: BinaryIO) -> int:
            with open(self.part, "rb") as src:
                src.seek(self._body)
                shutil.copyfileobj(src, fh, 2**20)
                return os.fstat(src.fileno()).st_size - self._body
        try:
            write_result(result, self.path, rows)
        finally:
            self.part.unlink(missing_ok=True)
            sidecar_path(self.part).unlink(missing_ok=True)
        return self.path

    def discard(self) -> None:
        """Close and remove ``part``."""
        if self._fh is not None:
            self._fh.close()
        self.part.unlink(missing_ok=True)
        sidecar_path(self.part).unlink(missing_ok=True)


class RowStore:
    """The rows of a run: ``rows`` rows of time and ``columns`` (module docstring)."""

    def __init__(self, columns, rows: int, stride: int = 1, stream: CsvStream | None = None,
                 progress: Callable[[int], None] | None = None):
        self.total, self.stride, self.stream, self.progress = rows, stride, stream, progress
        self.rows = 0
        dtype = make_data(columns, []).dtype
        self._data = np.zeros(-(-rows // stride), dtype=dtype)
        width = len(dtype.names)
        self._values = self._data.view(np.float64).reshape(-1, width)
        self._chunk = np.empty((min(CHUNK_ROWS, rows), width)) if stride > 1 else None

    def space(self) -> np.ndarray:
        """The (m, width) float array where the next m rows go (m >= 1 until every row is
        in)."""
        left = self.total - self.rows
        if self._chunk is not None:
            return self._chunk[:left]
        n = left if self.stream is None and self.progress is None else min(left, CHUNK_ROWS)
        return self._values[self.rows:self.rows + n]

    def commit(self, n: int) -> None:
        """The first ``n`` rows of :meth:`space` are filled."""
        if self._chunk is None:
            chunk = self._values[self.rows:self.rows + n]
        else:
            chunk = self._chunk[:n]
            first = -self.rows % self.stride
            kept = chunk[first::self.stride]
            start = (self.rows + first) // self.stride
            self._values[start:start + len(kept)] = kept
        if self.stream is not None:
            self.stream.write(chunk)
        self.rows += n
        if self.progress is not None:
            self.progress(n)

    def data(self) -> np.ndarray:
        """The rows kept so far (``Result.data``)."""
        return self._data[:-(-self.rows // self.stride)]
