"""Results of a co-simulation run: the Result record and its CSV file.

``Result.data`` is a numpy structured array with a ``time`` field and one float64 field per
recorded ``"component.variable"`` (Booleans as 0.0/1.0).  ``write_csv`` writes the metadata as
commented header lines (``# key: value``), the column names, then one row per sample with
``repr`` floats: identical inputs give identical bytes (no timestamps, no host names).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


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
    status: str = "ok"  # "ok" | "failed" | "interrupted"
    reason: str = ""
    fail_time: float | None = None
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
        return len(self.data)

    def metadata(self) -> dict[str, str]:
        """The header lines of the CSV, in order ({key: value text})."""
        meta = {"scenario": self.scenario}
        meta["overrides"] = ", ".join(f"{k}={v!r}" for k, v in sorted(self.overrides.items()))
        for name, ver in self.versions.items():
            meta[f"version {name}"] = ver
        meta["coupling"] = self.coupling
        meta["step"] = repr(self.step)
        for label, delay in self.delays.items():
            meta[f"delay {label}"] = repr(delay)
        for label, latency in self.loops.items():
            meta[f"loop latency {label}"] = repr(latency)
        meta["loop latency"] = repr(self.loop_latency)
        meta["status"] = self.status
        meta["reason"] = self.reason
        meta["fail time"] = repr(self.fail_time)
        meta["rows"] = str(len(self.data))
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


def write_csv(result: Result, path: str | Path) -> Path:
    """Write the metadata header and the samples (module docstring); return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"# {key}: {_text(value)}" for key, value in result.metadata().items()]
    names = result.data.dtype.names
    lines.append(",".join(names))
    cols = [result.data[n].tolist() for n in names]
    for row in zip(*cols):
        lines.append(",".join(repr(float(v)) for v in row))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
