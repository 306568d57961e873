"""Results of a co-simulation run: the Result record.

``Result.data`` is a numpy structured array with a ``time`` field and one float64 field per
recorded ``"component.variable"`` (Booleans as 0.0/1.0); it holds every row of the run, or,
for a run streamed to a CSV file that does not fit in memory, every ``stride``-th row
(:mod:`cosim.engine.storage`).  ``Result.types`` and ``Result.units`` give each recorded
column's FMI type and unit; :meth:`Result.metadata` is what ran, as the sidecar of the result
files holds it (:mod:`cosim.engine.resultfile`: the CSV, its sidecar, ``write_csv``,
``read_result``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: the FMI types recorded as integers (written as such: :mod:`cosim.engine.resultfile`)
INTEGER_TYPES = ("Integer", "Boolean", "Enumeration")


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
    #: {recorded column: its FMI type} ("Real", "Integer", "Boolean"; a column not given:
    #: "Real")
    types: dict[str, str] = field(default_factory=dict)
    #: {recorded column: its unit} (a column not given has none); ``time`` is in s
    units: dict[str, str] = field(default_factory=dict)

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

    def type_of(self, column: str) -> str:
        """The FMI type of a column ("Real" for ``time`` and columns not in ``types``)."""
        return self.types.get(column, "Real")

    def unit_of(self, column: str) -> str | None:
        """The unit of a column ("s" for ``time``, None if it has none)."""
        return "s" if column == "time" else self.units.get(column)

    def metadata(self) -> dict[str, Any]:
        """What ran and how it ended, as JSON values (the sidecar's keys but the file's own,
        :mod:`cosim.engine.resultfile`): scenario, overrides ({key: value}, sorted),
        versions, coupling, step (s), loop, delays ({connection: s}), events (text),
        loop_latencies ({loop: s}), loop_latency (s, null without a loop), status, reason,
        fail_time (s or null), rows (null while running), columns ([{name, type, unit}], time
        first)."""
        return {
            "scenario": self.scenario,
            "overrides": dict(sorted(self.overrides.items())),
            "versions": dict(self.versions),
            "coupling": self.coupling,
            "step": self.step,
            "loop": self.loop,
            "delays": dict(self.delays),
            "events": list(self.events),
            "loop_latencies": dict(self.loops),
            "loop_latency": self.loop_latency,
            "status": self.status,
            "reason": self.reason,
            "fail_time": self.fail_time,
            "rows": None if self.status == "running" else len(self),
            "columns": [{"name": name, "type": self.type_of(name), "unit": self.unit_of(name)}
                        for name in self.data.dtype.names],
        }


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


def as_table(data: np.ndarray) -> np.ndarray:
    """The structured array of :func:`make_data` as a 2-D float array."""
    from numpy.lib.recfunctions import structured_to_unstructured
    return structured_to_unstructured(data, dtype=float)
