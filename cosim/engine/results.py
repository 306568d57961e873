"""Results of a co-simulation run: the Result record and its CSV file.

``Result.data`` is a numpy structured array with a ``time`` field and one float64 field per
recorded ``"component.variable"`` (Booleans as 0.0/1.0); it holds every row of the run, or,
for a run streamed to a CSV file that does not fit in memory, every ``stride``-th row
(:mod:`cosim.engine.storage`).  The CSV file has the metadata as commented header lines
(``# key: value``), the column names, then one row per sample with ``repr`` floats: identical
inputs give identical bytes (no timestamps, no host names).  ``write_csv`` writes it
atomically (:func:`cosim.engine.files.write_atomic`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.engine.files import write_atomic


def versions() -> dict[str, str]:
    """Versions of bikefmu, fmpy, pythonfmu and numpy (``unknown`` when not installed)."""
    from importlib.metadata import PackageNotFoundError, version
    out = {}
    for name in ("bikefmu", "fmpy", "pythonfmu", "numpy"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "unknown"
    return out


@dataclass
class Result:
    """One run: the recorded samples (module docstring) and what produced them."""

    data: np.ndarray
    scenario: str
    overrides: dict[str, Any]
    coupling: str
    step: float
    #: {connection label: delay in s}
    delays: dict[str, float]
    #: {loop label: effective latency in s} (configured delays + the scheme's implicit step)
    loops: dict[str, float]
    status: str = "ok"  # "ok" | "failed" | "interrupted" ("running" in a partial CSV)
    reason: str = ""
    fail_time: float | None = None
    #: the stepping loop that ran ("python", "compiled"; :func:`cosim.engine.master.simulate`)
    loop: str = "python"
    #: the number of rows of the run (None: those of ``data``)
    rows: int | None = None
    #: ``data`` holds the rows 0, stride, 2 stride, ... of the run
    stride: int = 1
    #: the scenario's events, each as text (``Event.__str__``), in the order they are set
    events: list[str] = field(default_factory=list)
    versions: dict[str, str] = field(default_factory=versions)

    @property
    def loop_latency(self) -> float | None:
        """The largest effective loop latency (s), None without a feedback loop."""
        return max(self.loops.values()) if self.loops else None

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self.data.dtype.names[1:])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def __len__(self) -> int:
        """The number of rows of the run (``data`` may hold fewer: ``stride``)."""
        return len(self.data) if self.rows is None else self.rows

    def metadata(self) -> dict[str, str]:
        """The header lines of the CSV, in order ({key: value text})."""
        meta = {"scenario": self.scenario}
        meta["overrides"] = ", ".join(f"{k}={v!r}" for k, v in sorted(self.overrides.items()))
        for name, ver in self.versions.items():
            meta[f"version {name}"] = ver
        meta["coupling"] = self.coupling
        meta["step"] = repr(self.step)
        meta["loop"] = self.loop
        for label, delay in self.delays.items():
            meta[f"delay {label}"] = repr(delay)
        for i, event in enumerate(self.events):
            meta[f"event {i}"] = event
        for label, latency in self.loops.items():
            meta[f"loop latency {label}"] = repr(latency)
        meta["loop latency"] = repr(self.loop_latency)
        meta["status"] = self.status
        meta["reason"] = self.reason
        meta["fail time"] = repr(self.fail_time)
        meta["rows"] = "" if self.status == "running" else str(len(self))
        return meta


def make_data(columns, rows) -> np.ndarray:
    """Structured array with fields ``time`` and ``columns`` from rows (a sequence of row
    tuples or a 2-D array)."""
    dtype = [("time", "f8")] + [(c, "f8") for c in columns]
    arr = np.zeros(len(rows), dtype=dtype)
    if len(rows):
        values = np.asarray(rows, dtype=float)
        for i, name in enumerate(arr.dtype.names):
            arr[name] = values[:, i]
    return arr


def _text(value: str) -> str:
    return " ".join(str(value).split())


def csv_header(result: Result) -> bytes:
    """The CSV's metadata lines and column names (module docstring)."""
    lines = [f"# {key}: {_text(value)}" for key, value in result.metadata().items()]
    lines.append(",".join(result.data.dtype.names))
    return ("\n".join(lines) + "\n").encode("utf-8")


def csv_rows(values: np.ndarray) -> bytes:
    """The CSV lines of the rows of a 2-D float array (``repr`` of each value)."""
    return "".join(",".join(map(repr, row)) + "\n" for row in values.tolist()).encode("utf-8")


def as_table(data: np.ndarray) -> np.ndarray:
    """The structured array of :func:`make_data` as a 2-D float array."""
    from numpy.lib.recfunctions import structured_to_unstructured
    return structured_to_unstructured(data, dtype=float)


def write_csv(result: Result, path: str | Path) -> Path:
    """Write the metadata header and ``result.data`` (module docstring) atomically; return the
    path.  :class:`~cosim.engine.files.WriteError` if it cannot be written (the previous file
    is kept); ValueError if ``data`` does not hold every row (``stride`` > 1)."""
    if result.stride != 1:
        raise ValueError(f"result.data holds every {result.stride}-th row only; the run's "
                         f"CSV streamed by simulate(..., csv=PATH) has them all")
    return write_atomic(path, [csv_header(result), csv_rows(as_table(result.data))])
