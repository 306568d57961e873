"""The rows of a run, recorded at every communication point.

A row is ``time`` then the current contents of every table of a plan
(:attr:`cosim.engine.exchange.Plan.tables`).  :class:`Rows` appends them as raw bytes to typed
arrays (no Python object per row, nothing for the garbage collector); :class:`Recorder` also
stops the run at a NaN in a recorded column and gives the recorded columns as the structured
array of a :class:`~cosim.engine.results.Result`.
"""

from __future__ import annotations

import array
import ctypes
import math
from collections.abc import Sequence

import numpy as np

from cosim.engine.exchange import Plan
from cosim.engine.model import RunFailure
from cosim.engine.results import make_data


class Rows:
    """The rows of a run: ``time``, then the current contents of every table of a plan."""

    def __init__(self, tables: list[ctypes.Array]):
        self._tables = tables
        self._bytes = [memoryview(t).cast("B") for t in tables]
        self._buffers = [array.array("d" if t._type_ is ctypes.c_double else "i") for t in tables]
        self._reals = [memoryview(t).cast("B").cast("d") for t in tables
                       if t._type_ is ctypes.c_double]
        self.times = array.array("d")

    def append(self, t: float) -> None:
        """Record the tables as they are now, at time ``t`` (s)."""
        self.times.append(t)
        for buffer, raw in zip(self._buffers, self._bytes):
            buffer.frombytes(raw)

    def nan_now(self) -> bool:
        """A Real table holds a NaN now (or an inf - inf pair: check the entries)."""
        return any(math.isnan(sum(values)) for values in self._reals)

    def current(self) -> list[float]:
        """The row as it would be appended now, without the time."""
        return [float(v) for table in self._tables for v in table]

    def __len__(self) -> int:
        return len(self.times)

    def table(self) -> np.ndarray:
        """All rows as an (n, 1 + table entries) float array."""
        n = len(self.times)
        parts = [np.frombuffer(self.times, dtype=float).reshape(n, 1)]
        for buffer, t in zip(self._buffers, self._tables):
            dtype = float if t._type_ is ctypes.c_double else np.intc
            parts.append(np.frombuffer(buffer, dtype=dtype).reshape(n, len(t)).astype(float))
        return np.hstack(parts)


class Recorder(Rows):
    """The rows of a run with the plan's recorded ``columns`` ("component.variable" names)."""

    def __init__(self, plan: Plan, columns: Sequence[str]):
        super().__init__(plan.tables)
        self._names = list(columns)
        self._index = list(plan.columns)

    def record(self, t: float) -> None:
        """Append the row at time ``t`` (s); RunFailure if a recorded column is NaN."""
        self.append(t)
        if self.nan_now():  # which recorded values?
            row = [t, *self.current()]
            bad = [name for name, j in zip(self._names, self._index) if math.isnan(row[j])]
            if bad:
                raise RunFailure(f"NaN in {', '.join(bad)} at t = {t!r} s", t)

    def data(self) -> np.ndarray:
        """The recorded columns of every row (:func:`~cosim.engine.results.make_data`)."""
        if not len(self):
            return make_data(self._names, [])
        return make_data(self._names, self.table()[:, [0, *self._index]])
