"""Rows of runs as CSV: one cell format, files written atomically, a journal of arriving rows.

A row is {column: value}; a table's columns are its rows' keys in order of first appearance
(:func:`columns_of`) unless given.  The header row has the column names in double quotes, as
a run's CSV (:func:`cosim.engine.resultfile.header_line`).  Cells (:func:`cell`): floats as
repr (``nan``, ``inf``), booleans (Python's and numpy's) as ``0``/``1`` as in a run's CSV
(:data:`cosim.engine.resultfile.BOOLEAN_TEXT`), integers as such, other values as text on one
line without a comma or a double quote (``,`` written as ``;``, ``"`` as ``'``), so that every
line splits at its commas (``numpy.genfromtxt``, ``fmpy.util.read_csv``) and no cell is
quoted; a missing cell is empty.

Files are written atomically (:func:`cosim.engine.files.write_atomic`: a temporary file in
the same directory, flushed to the disk, checked and renamed; WriteError if that fails), so a
reader sees the old file or the complete new one.  A :class:`Journal` appends each row to
``<csv>.partial`` as it arrives (flushed) and at the end writes the rows in their final order
to ``<csv>`` and removes the journal.  A journal that exists already belongs to a sweep that
did not finish (killed) or is running: it is never overwritten (:class:`UnfinishedJournal`).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.engine.files import WriteError, write_atomic
from cosim.engine.resultfile import BOOLEAN_TEXT, header_line
from fmukit.errors import BikefmuError


class UnfinishedJournal(BikefmuError):
    """The journal of a CSV exists already (the message names it and what to do; one line)."""


def cell(value) -> str:
    """One CSV cell (module docstring)."""
    if isinstance(value, bool | np.bool_):
        return BOOLEAN_TEXT[bool(value)]
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, np.floating):
        return repr(float(value))
    return " ".join(str(value).split()).replace(",", ";").replace('"', "'")


def columns_of(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """Every key of the rows, in order of first appearance."""
    cols: dict[str, None] = {}
    for row in rows:
        cols.update(dict.fromkeys(row))
    return list(cols)


def csv_line(row: Mapping[str, Any], columns: Sequence[str]) -> str:
    """The CSV line of ``row`` over ``columns`` (missing cells empty)."""
    return ",".join(cell(row[c]) if c in row else "" for c in columns)


def write_rows_csv(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike,
                   columns: Sequence[str] | None = None) -> Path:
    """Write the rows as CSV (a header, then one line per row), atomically; return the path.
    ``columns`` (default: :func:`columns_of` the rows) also gives the header of an empty
    table."""
    path = Path(path)
    cols = list(columns) if columns is not None else columns_of(rows)
    lines = [header_line(cols)] + [csv_line(r, cols) for r in rows]
    return write_atomic(path, [("\n".join(lines) + "\n").encode("utf-8")])


class Journal:
    """The rows of ``csv`` as they arrive (``<csv>.partial``) and the final CSV (module
    docstring); with ``csv`` None it keeps nothing.  UnfinishedJournal if ``<csv>.partial``
    exists; WriteError if the journal cannot be written."""

    def __init__(self, csv: Path | None, columns: Sequence[str]):
        self.csv, self.columns = csv, list(columns)
        self._fh, self._rows = None, 0
        if csv is None:
            return
        self.partial = csv.with_name(csv.name + ".partial")
        try:
            csv.parent.mkdir(parents=True, exist_ok=True)
            self._fh = self.partial.open("x", encoding="utf-8")
        except FileExistsError:
            raise UnfinishedJournal(
                f"{self.partial} holds the rows of a sweep into {csv} that did not finish "
                "(it was killed, or it is running); nothing was run: keep its rows by moving "
                "the file elsewhere, or delete it to discard them, then run again") from None
        except OSError as exc:
            raise WriteError(f"cannot write {self.partial}: {exc.strerror or exc}") from None
        self._write(header_line(self.columns))

    def _write(self, line: str) -> None:
        try:
            self._fh.write(line + "\n")
            self._fh.flush()
        except OSError as exc:
            raise WriteError(f"cannot write {self.partial}: {exc.strerror or exc}; the rows "
                             "written so far are kept in it") from None

    def append(self, row: Mapping[str, Any]) -> None:
        """Journal one arrived row."""
        if self._fh is not None:
            self._write(csv_line(row, self.columns))
            self._rows += 1

    def finish(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Write ``rows`` to the CSV atomically and remove the journal (kept if the CSV
        cannot be written: WriteError)."""
        if self.csv is None:
            return
        self._fh.close()
        write_rows_csv(rows, self.csv, self.columns)
        self.partial.unlink(missing_ok=True)
        self._fh = None

    def close(self) -> None:
        """After a sweep that did not finish: close the journal, kept if it holds a row
        (removed if it holds the header alone, or was finished)."""
        if self._fh is None:
            return
        with contextlib.suppress(OSError):  # a row that could not be written (a full disk)
            self._fh.close()
        self._fh = None
        if self._rows == 0:
            self.partial.unlink(missing_ok=True)
