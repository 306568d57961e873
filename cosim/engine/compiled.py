"""The compiled stepping loop: a scheme's communication points run by the C extension
``cosim.engine._loop`` (``cosim/engine/_loop.c``).

:func:`run` is :func:`cosim.engine.coupling.run` in C: the same FMI calls in the same order
with the same arguments (the plan's batches of :mod:`cosim.engine.exchange`, the coupling of
:mod:`cosim.engine.coupling`), the same delay lines, the same rows and the same failures
(reason, time, rows up to the failure), on the master's own tables.  The extension calls the
FMUs' functions through their addresses; it returns to Python at the end, at a failure, when
the row buffer of the :class:`~cosim.engine.storage.RowStore` is full, at a SIGINT
(checked after every point, as the Python loop does) and before a point with events (its
row buffer ends there), and Python makes the failure's messages from the FMUs' logs exactly
as the Python loop does and sets the events' values (:func:`cosim.engine.events.apply`, the
Python loop's calls) before the extension goes on with that point.

The program handed to the extension is a :class:`~cosim.engine.program.Loop` and its arrays
of records (:mod:`cosim.engine.program`, one definition with ``_loop.h``; its layout is
checked at import), the codes (OP_*, ENTRY_*, STOP_*, SCHEME_*) the extension's constants:

* components, in the scenario's order: doStep, the stop check (fmi2GetBoolean of the stop
  variables into their slots), fmi2GetBooleanStatus where fmi2Terminated is asked; the
  extension marks a component left in fmi2Fatal in an array of C ints (``Instance.fatal``);
* ops: OP_READ and OP_WRITE a batch's call (its entries first), OP_ADVANCE a feedthrough delay
  line taking its source's value; an op runs at t_k when its owner's step multiple divides k;
* entries of a write: ENTRY_COPY the source element, ENTRY_PEEK the oldest value of the line,
  ENTRY_SHIFT the line shifted by the source (Jacobi), ENTRY_GET one value got from the
  source component through the line if any (Gauss-Seidel);
* delay lines (ring buffers of the initial values, oldest first); recorded columns;
* Gauss-Seidel visits (component, its ops) in ``experiment.order``.
"""

from __future__ import annotations

import ctypes

from fmpy.fmi1 import FMICallException

from cosim.engine import events
from cosim.engine import program as records
from cosim.engine.coupling import Feedthrough, GaussSeidel, Scheme, call_failure, step_failure
from cosim.engine.exchange import Read, Write
from cosim.engine.instance import Batch, Instance, address, element
from cosim.engine.model import Experiment, RunFailure, Scenario
from cosim.engine.program import Column, Component, Entry, Line, Loop, Op, Stop, Visit, array
from cosim.engine.recorder import nonfinite_failure
from cosim.engine.results import Result
from cosim.engine.storage import RowStore

try:
    from cosim.engine import _loop
except ImportError:  # built without a C compiler: the Python loop runs every scenario
    _loop = None
else:
    records.check_layout(records.RECORDS, _loop.layout())

#: the coupling schemes the compiled loop runs (experiment.coupling -> the extension's code)
SCHEMES = {"feedthrough": "SCHEME_SEQUENCED", "jacobi": "SCHEME_SEQUENCED",
           "gauss-seidel": "SCHEME_GAUSS_SEIDEL"}
#: FMI type -> getter of one value (the FMPy method a Gauss-Seidel visit calls)
_GETTERS = {"Real": "fmi2GetReal", "Integer": "fmi2GetInteger",
            "Enumeration": "fmi2GetInteger", "Boolean": "fmi2GetBoolean"}


def unavailable(scenario: Scenario) -> str | None:
    """Why the compiled loop cannot run ``scenario``, None if it can."""
    if _loop is None:
        return "the compiled loop is not built (no C compiler at install)"
    if scenario.experiment.coupling not in SCHEMES:
        return f"coupling {scenario.experiment.coupling!r} has no compiled loop"
    return None


def _real(table: ctypes.Array) -> bool:
    return table._type_ is ctypes.c_double


class _Program:
    """The records of a scheme and its experiment (module docstring), in arrays it keeps
    alive with every ctypes object they point into."""

    def __init__(self, scheme: Scheme, exp: Experiment):
        self.scheme = scheme
        self.index = {name: j for j, name in enumerate(scheme.instances)}
        self.ops: list[Op] = []
        self.entries: list[Entry] = []
        self.line = {j: n for n, j in enumerate(scheme.lines)}
        self._keep: list[ctypes.Array] = []
        self.lines = [self._line(list(scheme.lines[j])) for j in scheme.lines]
        self.visits: list[Visit] = []
        plan = scheme.plan
        if isinstance(scheme, GaussSeidel):
            for name in exp.order:
                first = len(self.ops)
                for w in plan.writes_of.get(name, ()):
                    self._write(w, [self._get(slot, j) for slot, j in w.entries])
                for r in plan.reads_of.get(name, ()):
                    self._read(r)
                self.visits.append(Visit(self.index[name], first, len(self.ops) - first))
            return
        for item in plan.sequence:
            self._read(item) if isinstance(item, Read) else self._sequenced_write(item)
        for item in plan.rereads:
            self._read(item)
        if isinstance(scheme, Feedthrough):  # its lines advance after the reads
            for j, c in enumerate(scheme.connections):
                if c.delay_steps:
                    table, slot = plan.source_of[j]
                    self.ops.append(Op(kind=_loop.OP_ADVANCE, owner=self.index[c.dst],
                                       real=_real(table), line=self.line[j],
                                       source=element(table, slot)))

    def _line(self, values: list[float]) -> Line:
        ring = (ctypes.c_double * len(values))(*values)
        self._keep.append(ring)
        return Line(ctypes.addressof(ring), len(values), 0)

    def _op(self, kind: int, owner: str, batch: Batch, entries: list[Entry]) -> None:
        call = batch.call(write=kind == _loop.OP_WRITE)
        self.ops.append(Op(kind=kind, owner=self.index[owner], real=call.real,
                           call=call.function, component=call.component, vrs=call.vrs,
                           n=call.n, values=call.values, first=len(self.entries),
                           count=len(entries), line=-1))
        self.entries += entries

    def _read(self, item: Read) -> None:
        self._op(_loop.OP_READ, item.component, item.batch, [])

    def _write(self, item: Write, entries: list[Entry]) -> None:
        self._op(_loop.OP_WRITE, item.component, item.batch, entries)

    def _sequenced_write(self, item: Write) -> None:
        """The entries of Feedthrough's or Jacobi's write: the pairs, then the lines."""
        entries = [Entry(kind=_loop.ENTRY_COPY, index=i, source=element(item.source, s),
                         line=-1) for i, s in item.pairs]
        for i, j in item.buffered:
            if isinstance(self.scheme, Feedthrough):
                entries.append(Entry(kind=_loop.ENTRY_PEEK, index=i, line=self.line[j]))
            else:
                table, slot = self.scheme.plan.source_of[j]
                entries.append(Entry(kind=_loop.ENTRY_SHIFT, index=i,
                                     source=element(table, slot), line=self.line[j]))
        self._write(item, entries)

    def _get(self, slot: int, j: int) -> Entry:
        """The Gauss-Seidel entry of connection j: its source's current value, one get."""
        c = self.scheme.connections[j]
        src: Instance = self.scheme.instances[c.src]
        var = src.vars[c.src_var]
        vr = (ctypes.c_uint * 1)(var.value_reference)
        self._keep.append(vr)
        return Entry(kind=_loop.ENTRY_GET, index=slot, line=self.line.get(j, -1),
                     get=address(src.function(_GETTERS[var.type])),
                     component=src.component.value, vr=ctypes.addressof(vr))

    def components(self) -> list[Component]:
        out = []
        for i in self.scheme.instances.values():
            stop = i.stop_call
            out.append(Component(
                do_step=i.do_step_address, component=i.component.value, N=i.N,
                get_stop=stop.function if stop else None, stop_vrs=stop.vrs if stop else None,
                n_stop=stop.n if stop else 0, stop=stop.values if stop else None,
                get_status=i.status_address or None,
                messages=ctypes.addressof(i.message_count)))
        return out

    def columns(self) -> list[Column]:
        """The address of every recorded column (row index -> table slot)."""
        at, row = {}, 1
        for table in self.scheme.plan.tables:
            for slot in range(len(table)):
                at[row] = Column(element(table, slot), _real(table))
                row += 1
        return [at[r] for r in self.scheme.plan.columns]

    def loop(self, exp: Experiment, sigint: ctypes.c_int, fatal: ctypes.Array) -> Loop:
        """The Loop of the program (its arrays kept alive by this object)."""
        tables = [array(r, items) for r, items in (
            (Component, self.components()), (Op, self.ops), (Entry, self.entries),
            (Line, self.lines), (Column, self.columns()), (Visit, self.visits))]
        self._keep += tables
        return Loop(getattr(_loop, SCHEMES[exp.coupling]), exp.start, exp.step, exp.n_steps,
                    ctypes.addressof(sigint), ctypes.addressof(fatal),
                    *(ctypes.addressof(t) for t in tables), *(len(t) for t in tables))


def run(scheme: Scheme, exp: Experiment, result: Result, sigint, store: RowStore) -> None:
    """:func:`cosim.engine.coupling.run` in C: every communication point of ``exp`` by
    ``scheme``, the rows into ``store``; a failure or SIGINT ends it and is written into
    ``result``.  ``sigint``: the master's flag (its ``raised`` is set by SIGINT)."""
    program = _Program(scheme, exp)
    instances = list(scheme.instances.values())
    fatal = (ctypes.c_int * len(instances))()
    loop = program.loop(exp, sigint.raised, fatal)
    stop = Stop()
    k = 0
    at = events.points(scheme.events)  # the loop returns before each of them
    try:
        while True:
            if at and at[0] == k:
                events.apply(scheme.events, at.pop(0), exp.start + k * exp.step,
                             scheme.instances)
            space = store.space()
            if at:
                space = space[:at[0] - k]
            exception = _loop.run(ctypes.addressof(loop), k, space, ctypes.addressof(stop))
            store.commit(stop.rows)
            if stop.code != _loop.STOP_FULL:
                break
            k = stop.k
    except RunFailure as f:  # an event refused: the Python loop's failure
        result.status, result.reason, result.fail_time = "failed", f.reason, f.time
        return
    finally:
        for i, left_fatal in zip(instances, fatal):
            i.fatal = i.fatal or bool(left_fatal)
    t = exp.start + stop.k * exp.step
    if stop.code == _loop.STOP_INTERRUPTED:
        result.status = "interrupted"
        result.reason = f"interrupted ({sigint.name}) at t = {t!r} s"
        result.fail_time = t
    elif stop.code != _loop.STOP_DONE:
        failure = _failure(scheme, stop, exception, t, space)
        result.status, result.reason, result.fail_time = "failed", failure.reason, failure.time


def _failure(scheme: Scheme, stop: Stop, exception: BaseException | None, t: float,
             space) -> RunFailure:
    """The RunFailure the Python loop raises for ``stop`` (raises what it would raise:
    ``exception`` for STOP_RAISED)."""
    if stop.code == _loop.STOP_RAISED:
        raise exception
    if stop.code == _loop.STOP_NONFINITE:
        return nonfinite_failure(scheme.recorder.columns, space[stop.rows - 1, 1:].tolist(), t)
    i = list(scheme.instances.values())[stop.component]
    if stop.code == _loop.STOP_CALL:
        return call_failure(i, stop.status, t)
    if stop.code == _loop.STOP_CHECK_READ:
        raise FMICallException(function="fmi2GetBoolean", status=stop.status)
    return step_failure(i, stop.k, scheme.t0, scheme.h, stop.mark,
                        None if stop.code == _loop.STOP_RULE else stop.status,
                        None if stop.rule < 0 else i.stop_variables[stop.rule],
                        stop.code == _loop.STOP_TERMINATED)
