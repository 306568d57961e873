"""The rows of a run, recorded at every communication point.

A row is ``time`` then the current contents of every table of a plan
(:attr:`cosim.engine.exchange.Plan.tables`).  :class:`Rows` appends them as raw bytes to typed
arrays (no Python object per row, nothing for the garbage collector); :class:`Recorder` also
stops the run at the first non-finite value (NaN, inf) in a recorded column, the row with it
kept, and hands the recorded columns to a :class:`~cosim.engine.storage.RowStore` in chunks.
"""

from __future__ import annotations

import array
import ctypes
import math
from collections.abc import Sequence

import numpy as np

from cosim.engine.exchange import Plan
from cosim.engine.model import RunFailure
from cosim.engine.storage import CHUNK_ROWS, RowStore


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

    def nonfinite_now(self) -> bool:
        """A Real table may hold a NaN or an inf now (its sum is not finite: check the
        entries, the sum of finite values may overflow)."""
        return not all(math.isfinite(sum(values)) for values in self._reals)

    def current(self) -> list[float]:
        """The row as it would be appended now, without the time."""
        return [float(v) for table in self._tables for v in table]

    def clear(self) -> None:
        """Forget the rows appended so far."""
        del self.times[:]
        for buffer in self._buffers:
            del buffer[:]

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


def nonfinite_failure(columns: Sequence[str], values: Sequence[float],
                      t: float) -> RunFailure | None:
    """The failure of a row at time ``t`` (s) whose recorded ``values`` (in the order of
    ``columns``) are not all finite: "NaN in a, b and inf in c at t = T s"; None if they are."""
    kinds: dict[str, list[str]] = {}
    for name, value in zip(columns, values):
        if not math.isfinite(value):
            kinds.setdefault("NaN" if math.isnan(value) else repr(float(value)), []).append(name)
    if not kinds:
        return None
    what = " and ".join(f"{kind} in {', '.join(names)}" for kind, names in kinds.items())
    return RunFailure(f"{what} at t = {t!r} s", t)


class Recorder(Rows):
    """The rows of a run with the plan's recorded ``columns`` ("component.variable" names),
    handed to ``store`` every CHUNK_ROWS rows and by :meth:`flush`."""

    def __init__(self, plan: Plan, columns: Sequence[str], store: RowStore):
        super().__init__(plan.tables)
        self.columns = list(columns)
        self._index = list(plan.columns)
        self._store = store
        self._limit = min(CHUNK_ROWS, len(store.space()))

    def record(self, t: float) -> None:
        """Append the row at time ``t`` (s); RunFailure if a recorded value is not finite."""
        self.append(t)
        if len(self) >= self._limit:
            self.flush()
        if self.nonfinite_now():  # which recorded values?
            row = [t, *self.current()]
            failure = nonfinite_failure(self.columns, [row[j] for j in self._index], t)
            if failure is not None:
                raise failure

    def flush(self) -> None:
        """Hand the rows appended so far to the store."""
        n = len(self)
        if n:
            self._store.space()[:n] = self.table()[:, [0, *self._index]]
            self._store.commit(n)
            self.clear()
            self._limit = min(CHUNK_ROWS, max(1, len(self._store.space())))
