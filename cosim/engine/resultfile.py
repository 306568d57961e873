"""The files of a run's result: a plain CSV and its JSON sidecar; :func:`write_csv` and
:func:`read_result`.

**The CSV** (``NAME.csv``), as FMPy's ``write_csv`` writes it and ``fmpy.util.read_csv``,
``numpy.genfromtxt(names=True, delimiter=",")`` and pandas read it: one header row of the
quoted column names (``"time","plant.theta",...``; a ``"`` in a name doubled), then one row
per communication point.  Real values are written as ``repr`` (the shortest text that reads
back to the same float64, bit for bit; ``nan``, ``inf``, ``-inf``), Integer and Boolean
columns as integers (Booleans ``0``/``1``, as fmusim writes them).  No comment lines, no
timestamps, no host names: identical inputs give identical bytes.

**The sidecar** (``NAME.json``, :func:`sidecar_path`: the CSV's name with ``.json``): a JSON
object, keys in this order: ``format`` (FORMAT), ``csv`` (the CSV's file name), ``csv_bytes``
and ``csv_sha256`` (its size and SHA-256: the sidecar describes that CSV and no other), then
:meth:`cosim.engine.results.Result.metadata` (scenario, overrides, versions, coupling, step,
loop, delays, events, loop latencies, status, reason, fail time, rows and the columns with
their FMI type and unit).  Numbers are JSON numbers written as ``repr`` (non-finite ones as
Python's ``json`` writes them: ``NaN``, ``Infinity``).

Both files are written together (:func:`cosim.engine.files.stage` then
:func:`~cosim.engine.files.commit`): each is written to a temporary file in its directory and
checked (its size on disk) before either replaces a previous file, so a failed write (a full
disk) keeps both previous files; the CSV is renamed first, then the sidecar.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from cosim.engine.files import Staged, commit, stage
from cosim.engine.results import INTEGER_TYPES, Result, as_table, make_data
from fmukit.errors import BikefmuError

#: the sidecar's ``format`` value
FORMAT = "bikefmu result 1"
#: the CSV text of False and True, in every CSV the project writes
BOOLEAN_TEXT = ("0", "1")


class ResultFileError(BikefmuError, ValueError):
    """A result file that cannot be read back: the message names the file, and the field or
    line, in one line."""


def sidecar_path(csv: str | Path) -> Path:
    """The sidecar of the CSV file ``csv``: its name with the suffix ``.json``."""
    return Path(csv).with_suffix(".json")


def header_line(names: Sequence[str]) -> str:
    """The header row of a CSV: each name in double quotes (``"`` doubled), comma-separated;
    no newline."""
    return ",".join('"' + name.replace('"', '""') + '"' for name in names)


def csv_header(result: Result) -> bytes:
    """The CSV's header row (module docstring), with its newline."""
    return (header_line(result.data.dtype.names) + "\n").encode("utf-8")


def integer_columns(result: Result) -> list[int]:
    """The positions (time = 0) of the columns of ``result`` written as integers."""
    return [i for i, name in enumerate(result.data.dtype.names)
            if result.type_of(name) in INTEGER_TYPES]


def csv_rows(values: np.ndarray, integers: Sequence[int] = ()) -> bytes:
    """The CSV lines of the rows of a 2-D float array: ``repr`` of each value, the columns at
    the positions ``integers`` as integers (ValueError if one is not integral)."""
    if len(integers) and len(values):
        ints = values[:, list(integers)]
        if not np.all(np.isfinite(ints)) or not np.all(ints == np.round(ints)):
            raise ValueError(f"an Integer or Boolean column (positions {list(integers)}) "
                             "holds a value that is not an integer")
        cells = values.astype(object)
        cells[:, list(integers)] = ints.astype(np.int64).astype(object)
        values = cells
    return "".join(",".join(map(repr, row)) + "\n" for row in values.tolist()).encode("utf-8")


def sidecar_bytes(result: Result, csv: Staged | None) -> bytes:
    """The sidecar of ``result`` (module docstring), describing the staged CSV ``csv`` (None:
    a run that is still going, whose CSV is not complete: ``csv_bytes`` and ``csv_sha256``
    null)."""
    meta: dict[str, Any] = {"format": FORMAT}
    if csv is not None:
        meta.update(csv=csv.path.name, csv_bytes=csv.size, csv_sha256=csv.sha256)
    else:
        meta.update(csv=None, csv_bytes=None, csv_sha256=None)
    meta.update(result.metadata())
    return (json.dumps(meta, indent=2, ensure_ascii=False, default=str) + "\n").encode("utf-8")


def write_result(result: Result, path: str | Path,
                 copy: Callable[[BinaryIO], int] | None = None) -> Path:
    """Write the CSV at ``path`` (its header, then ``result.data`` or, with ``copy``, the
    rows ``copy(fh)`` appends) and its sidecar, both checked before either replaces a
    previous file (module docstring); return the CSV's path.  WriteError on failure."""
    if copy is None:
        table = as_table(result.data)
        integers = integer_columns(result)

        def copy(fh: BinaryIO) -> int:  # the rows in chunks: no second copy of a long run
            n = 0
            for start in range(0, len(table), 4096):
                n += fh.write(csv_rows(table[start:start + 4096], integers))
            return n
    csv = stage(path, [csv_header(result)], copy)
    try:
        meta = stage(sidecar_path(path), [sidecar_bytes(result, csv)])
    except BaseException:
        csv.discard()
        raise
    return commit([csv, meta])[0]


def write_csv(result: Result, path: str | Path) -> Path:
    """Write ``result`` as the CSV at ``path`` and its sidecar ``NAME.json`` (module
    docstring); return the CSV's path.  :class:`~cosim.engine.files.WriteError` if they cannot
    be written (the previous files are kept); ValueError if ``data`` does not hold every row
    (``stride`` > 1)."""
    if result.stride != 1:
        raise ValueError(f"result.data holds every {result.stride}-th row only; the run's "
                         f"CSV streamed by simulate(..., csv=PATH) has them all")
    return write_result(result, path)


def _field(meta: dict, key: str, kinds: tuple[type, ...], where: Path, nullable=False):
    """``meta[key]``, of one of ``kinds`` (or None if ``nullable``); ResultFileError if not."""
    if key not in meta:
        raise ResultFileError(f"{where}: no {key!r}")
    value = meta[key]
    if value is None and nullable:
        return None
    if not isinstance(value, kinds) or isinstance(value, bool) and bool not in kinds:
        names = " or ".join(k.__name__ for k in kinds) + (" or null" if nullable else "")
        raise ResultFileError(f"{where}: {key}: expected {names}, got {value!r}")
    return value


def _read_sidecar(csv: Path) -> dict[str, Any]:
    side = sidecar_path(csv)
    try:
        text = side.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ResultFileError(f"{csv}: no sidecar {side.name} next to it (bikefmu writes "
                              "NAME.json with every NAME.csv of a run)") from None
    except OSError as exc:
        raise ResultFileError(f"cannot read {side}: {exc.strerror or exc}") from None
    try:
        meta = json.loads(text)
    except ValueError as exc:
        raise ResultFileError(f"{side}: not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else meta
        raise ResultFileError(f"{side}: format: expected {FORMAT!r}, got {got!r}")
    return meta


def _columns(meta: dict, side: Path) -> list[dict[str, Any]]:
    columns = _field(meta, "columns", (list,), side)
    for i, col in enumerate(columns):
        if (not isinstance(col, dict) or not isinstance(col.get("name"), str)
                or not isinstance(col.get("type"), str)
                or not isinstance(col.get("unit"), str | None)):
            raise ResultFileError(f"{side}: columns[{i}]: expected an object with a name, "
                                  f"a type and a unit (a string or null), got {col!r}")
    if not columns or columns[0]["name"] != "time":
        raise ResultFileError(f"{side}: columns[0]: expected the column 'time'")
    return columns


def read_result(path: str | Path) -> Result:
    """The :class:`~cosim.engine.results.Result` of the CSV at ``path`` and its sidecar
    (module docstring): ``data`` (float64, Booleans 0.0/1.0, as :func:`simulate` returns it;
    every value as written, bit for bit, but a NaN's sign and payload), the metadata, the
    versions of the run that wrote it.  ResultFileError (one line naming the file and the
    field or line) if either file is missing or malformed or the sidecar does not describe
    this CSV (its size or SHA-256 differ)."""
    import hashlib

    csv = Path(path)
    meta = _read_sidecar(csv)
    side = sidecar_path(csv)
    try:
        raw = csv.read_bytes()
    except OSError as exc:
        raise ResultFileError(f"cannot read {csv}: {exc.strerror or exc}") from None
    if meta.get("csv_sha256") is None:
        raise ResultFileError(f"{side}: status {meta.get('status')!r}: the run had not "
                              f"finished when it was written; its rows are in {csv}")
    if len(raw) != meta.get("csv_bytes") or hashlib.sha256(raw).hexdigest() != meta[
            "csv_sha256"]:
        raise ResultFileError(f"{side} does not describe {csv} (its size or SHA-256 differ: "
                              "the CSV was changed or replaced after its sidecar was written)")
    columns = _columns(meta, side)
    names = [c["name"] for c in columns]
    first, _, body = raw.partition(b"\n")
    if first.decode("utf-8") != header_line(names):
        raise ResultFileError(f"{csv}: line 1: expected the header {header_line(names)}")
    rows = _field(meta, "rows", (int,), side)
    table = np.loadtxt(io.BytesIO(body), delimiter=",", dtype=float, ndmin=2) if body else \
        np.zeros((0, len(names)))
    if table.shape != (rows, len(names)):
        raise ResultFileError(f"{csv}: {table.shape[0]} rows of {table.shape[1]} values, the "
                              f"sidecar says {rows} of {len(names)}")
    fail_time = _field(meta, "fail_time", (float, int), side, nullable=True)
    return Result(
        data=make_data(names[1:], table),
        scenario=_field(meta, "scenario", (str,), side),
        overrides=_field(meta, "overrides", (dict,), side),
        coupling=_field(meta, "coupling", (str,), side),
        step=float(_field(meta, "step", (float, int), side)),
        delays={k: float(v) for k, v in _field(meta, "delays", (dict,), side).items()},
        loops={k: float(v) for k, v in _field(meta, "loop_latencies", (dict,), side).items()},
        status=_field(meta, "status", (str,), side),
        reason=_field(meta, "reason", (str,), side),
        fail_time=None if fail_time is None else float(fail_time),
        loop=_field(meta, "loop", (str,), side),
        rows=rows,
        events=list(_field(meta, "events", (list,), side)),
        versions=dict(_field(meta, "versions", (dict,), side)),
        types={c["name"]: c["type"] for c in columns[1:]},
        units={c["name"]: c["unit"] for c in columns[1:] if c["unit"] is not None},
    )

