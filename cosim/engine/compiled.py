"""The compiled stepping loop: a scheme's communication points run by the C extension
``cosim.engine._loop`` (``cosim/engine/_loop.c``).

:func:`run` is :func:`cosim.engine.coupling.run` in C: the same FMI calls in the same order
with the same arguments (the plan's batches of :mod:`cosim.engine.exchange`, the coupling of
:mod:`cosim.engine.coupling`), the same delay lines, the same rows and the same failures
(reason, time, rows up to the failure), on the master's own tables.  The extension calls the
FMUs' functions through their addresses; it returns to Python at the end, at a failure, when
the row buffer of the :class:`~cosim.engine.storage.RowStore` is full and at a SIGINT
(checked after every point, as the Python loop does), and Python makes the failure's
messages from the FMUs' logs exactly as the Python loop does.

The program handed to the extension (``_loop.loop``), tuples of addresses and numbers:

* components ``(doStep, component, step multiple, fmi2GetBoolean or 0, stop value
  references or 0, stop slots or 0, number of stop variables, fmi2GetBooleanStatus, message
  count)``, in the scenario's order; the extension
  marks a component left in fmi2Fatal in an array of C ints (``Instance.fatal``);
* ops ``(kind, owner, real, function, component, value references, n, values, first entry,
  entries, delay line, source)``: OP_READ and OP_WRITE a batch's call (its entries first),
  OP_ADVANCE a feedthrough delay line taking its source's value; an op runs at t_k when
  its owner's step multiple divides k;
* entries of a write ``(kind, index, source, delay line, getter, component, value
  reference)``: ENTRY_COPY the source element, ENTRY_PEEK the oldest value of the line,
  ENTRY_SHIFT the line shifted by the source (Jacobi), ENTRY_GET one value got from the
  source component through the line if any (Gauss-Seidel);
* delay lines ``(initial values, oldest first)``; recorded columns ``(address, real)``;
* Gauss-Seidel visits ``(component, first op, ops)`` in ``experiment.order``.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

from fmpy.fmi1 import FMICallException

from cosim.engine.coupling import Feedthrough, GaussSeidel, Scheme, call_failure, step_failure
from cosim.engine.exchange import Read, Write
from cosim.engine.instance import Batch, Instance, address, element
from cosim.engine.model import Experiment, RunFailure, Scenario
from cosim.engine.recorder import nonfinite_failure
from cosim.engine.results import Result
from cosim.engine.storage import RowStore

try:
    from cosim.engine import _loop
except ImportError:  # built without a C compiler: the Python loop runs every scenario
    _loop = None

#: the coupling schemes the compiled loop runs (experiment.coupling -> scheme code)
SCHEMES = {"feedthrough": 0, "jacobi": 0, "gauss-seidel": 1}
OP_READ, OP_WRITE, OP_ADVANCE = 0, 1, 2
ENTRY_COPY, ENTRY_PEEK, ENTRY_SHIFT, ENTRY_GET = 0, 1, 2, 3
(STOP_DONE, STOP_FULL, STOP_INTERRUPTED, STOP_CALL, STOP_STEP, STOP_RULE, STOP_NONFINITE,
 STOP_CHECK_READ, STOP_RAISED, STOP_TERMINATED) = range(10)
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


@dataclass(frozen=True)
class Stop:
    """Why ``_loop.run`` returned (its result tuple, named)."""

    code: int
    k: int
    rows: int
    component: int
    status: int
    rule: int
    mark: int
    exception: BaseException | None


def _real(table: ctypes.Array) -> bool:
    return table._type_ is ctypes.c_double


class _Program:
    """The tuples of ``_loop.loop`` for a scheme and its experiment (module docstring);
    keeps the ctypes objects they point into alive."""

    def __init__(self, scheme: Scheme, exp: Experiment):
        self.scheme = scheme
        self.index = {name: j for j, name in enumerate(scheme.instances)}
        self.ops: list[tuple] = []
        self.entries: list[tuple] = []
        self.line = {j: n for n, j in enumerate(scheme.lines)}
        self.lines = [(list(scheme.lines[j]),) for j in scheme.lines]
        self.visits: list[tuple] = []
        self._keep: list[ctypes.Array] = []
        plan = scheme.plan
        if isinstance(scheme, GaussSeidel):
            for name in exp.order:
                first = len(self.ops)
                for w in plan.writes_of.get(name, ()):
                    self._write(w, [self._get(slot, j) for slot, j in w.entries])
                for r in plan.reads_of.get(name, ()):
                    self._read(r)
                self.visits.append((self.index[name], first, len(self.ops) - first))
            return
        for item in plan.sequence:
            self._read(item) if isinstance(item, Read) else self._sequenced_write(item)
        for item in plan.rereads:
            self._read(item)
        if isinstance(scheme, Feedthrough):  # its lines advance after the reads
            for j, c in enumerate(scheme.connections):
                if c.delay_steps:
                    table, slot = plan.source_of[j]
                    self.ops.append((OP_ADVANCE, self.index[c.dst], _real(table), 0, 0, 0, 0,
                                     0, 0, 0, self.line[j], element(table, slot)))

    def _op(self, kind: int, owner: str, batch: Batch, entries: list[tuple]) -> None:
        call = batch.call(write=kind == OP_WRITE)
        self.ops.append((kind, self.index[owner], call.real, call.function, call.component,
                         call.vrs, call.n, call.values, len(self.entries), len(entries), -1,
                         0))
        self.entries += entries

    def _read(self, item: Read) -> None:
        self._op(OP_READ, item.component, item.batch, [])

    def _write(self, item: Write, entries: list[tuple]) -> None:
        self._op(OP_WRITE, item.component, item.batch, entries)

    def _sequenced_write(self, item: Write) -> None:
        """The entries of Feedthrough's or Jacobi's write: the pairs, then the lines."""
        entries = [(ENTRY_COPY, i, element(item.source, s), -1, 0, 0, 0)
                   for i, s in item.pairs]
        for i, j in item.buffered:
            if isinstance(self.scheme, Feedthrough):
                entries.append((ENTRY_PEEK, i, 0, self.line[j], 0, 0, 0))
            else:
                table, slot = self.scheme.plan.source_of[j]
                entries.append((ENTRY_SHIFT, i, element(table, slot), self.line[j], 0, 0, 0))
        self._write(item, entries)

    def _get(self, slot: int, j: int) -> tuple:
        """The Gauss-Seidel entry of connection j: its source's current value, one get."""
        c = self.scheme.connections[j]
        src: Instance = self.scheme.instances[c.src]
        var = src.vars[c.src_var]
        vr = (ctypes.c_uint * 1)(var.value_reference)
        self._keep.append(vr)
        return (ENTRY_GET, slot, 0, self.line.get(j, -1), address(src.function(
            _GETTERS[var.type])), src.component.value, ctypes.addressof(vr))

    def components(self) -> list[tuple]:
        out = []
        for i in self.scheme.instances.values():
            stop = i.stop_call
            out.append((i.do_step_address, i.component.value, i.N,
                        stop.function if stop else 0, stop.vrs if stop else 0,
                        stop.values if stop else 0, stop.n if stop else 0, i.status_address,
                        ctypes.addressof(i.message_count)))
        return out

    def columns(self) -> list[tuple]:
        """(address, real) of every recorded column (row index -> table slot)."""
        at, row = {}, 1
        for table in self.scheme.plan.tables:
            for slot in range(len(table)):
                at[row] = (element(table, slot), _real(table))
                row += 1
        return [at[r] for r in self.scheme.plan.columns]


def run(scheme: Scheme, exp: Experiment, result: Result, sigint, store: RowStore) -> None:
    """:func:`cosim.engine.coupling.run` in C: every communication point of ``exp`` by
    ``scheme``, the rows into ``store``; a failure or SIGINT ends it and is written into
    ``result``.  ``sigint``: the master's flag (its ``raised`` is set by SIGINT)."""
    program = _Program(scheme, exp)
    instances = list(scheme.instances.values())
    fatal = (ctypes.c_int * len(instances))()
    loop = _loop.loop(SCHEMES[exp.coupling], exp.start, exp.step, exp.n_steps,
                      ctypes.addressof(sigint.raised), ctypes.addressof(fatal),
                      program.components(), program.ops, program.entries, program.lines,
                      program.columns(), program.visits)
    k = 0
    while True:
        space = store.space()
        stop = Stop(*_loop.run(loop, k, space))
        store.commit(stop.rows)
        if stop.code != STOP_FULL:
            break
        k = stop.k
    for i, left_fatal in zip(instances, fatal):
        i.fatal = i.fatal or bool(left_fatal)
    t = exp.start + stop.k * exp.step
    if stop.code == STOP_INTERRUPTED:
        result.status = "interrupted"
        result.reason = f"interrupted (SIGINT) at t = {t!r} s"
        result.fail_time = t
    elif stop.code != STOP_DONE:
        failure = _failure(scheme, stop, t, space)
        result.status, result.reason, result.fail_time = "failed", failure.reason, failure.time


def _failure(scheme: Scheme, stop: Stop, t: float, space) -> RunFailure:
    """The RunFailure the Python loop raises for ``stop`` (raises what it would raise)."""
    if stop.code == STOP_RAISED:
        raise stop.exception
    if stop.code == STOP_NONFINITE:
        return nonfinite_failure(scheme.recorder.columns, space[stop.rows - 1, 1:].tolist(), t)
    i = list(scheme.instances.values())[stop.component]
    if stop.code == STOP_CALL:
        return call_failure(i, stop.status, t)
    if stop.code == STOP_CHECK_READ:
        raise FMICallException(function="fmi2GetBoolean", status=stop.status)
    return step_failure(i, stop.k, scheme.t0, scheme.h, stop.mark,
                        None if stop.code == STOP_RULE else stop.status,
                        None if stop.rule < 0 else i.stop_variables[stop.rule],
                        stop.code == STOP_TERMINATED)
