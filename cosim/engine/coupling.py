"""Coupling schemes: what the master does at a communication point t_k = start + k h, and
the Python stepping loop over the points (:func:`run`).

A component with ``step_multiple = N`` steps from t_k to t_k + N h at every k that is a
multiple of N and is idle otherwise: its inputs are only sampled at its own steps (zero-order
hold) and its outputs, as seen by the other components and in the result, are held from its
last step.  No component steps at the last point (t_n = stop).

* ``feedthrough`` (:class:`Feedthrough`): the values are propagated in the topological order of
  the direct feedthrough declared in ModelStructure/Outputs (the levels of
  :func:`cosim.engine.exchange.plan`), so a controller whose output depends directly on its
  input acts on the plant's current output (no computational delay).
* ``jacobi`` (:class:`Jacobi`): all outputs are read first (a feedthrough output therefore
  still reflects the inputs of the previous step), then all inputs are set, then all
  components step.
* ``gauss-seidel`` (:class:`GaussSeidel`): the components are visited in ``experiment.order``;
  each one gets the freshest outputs of the others (already advanced ones included, and an
  idle multi-rate component's output at the end of its current step) and steps at once.

Delays: each delayed connection has a ring buffer (delay line) of ``delay_steps`` samples,
filled initially with the source's output right after initialization; it is sampled at the
receiver's steps.

Rows (:class:`~cosim.engine.recorder.Recorder`): one per communication point, recorded after
the exchange, i.e. each component's inputs are the values it steps with; under Gauss-Seidel
each component's values are taken just before it steps.

Events (``[[events]]``, :mod:`cosim.engine.events`): the values of the events of t_k are set
at the start of point k, before its exchange, so the row at t_k and the steps from t_k see
them.

A failed FMI call, a failed step, a stop rule (``experiment.stop_when``: a Boolean output of
the component true after its step) and a NaN or an inf in a recorded column raise
:class:`~cosim.engine.model.RunFailure`.  A scenario without stop rules takes the FMI 2.0
route: a step that returns fmi2Discard from a component that then answers
fmi2GetBooleanStatus(fmi2Terminated) with true (it cannot go on) ends the run the same way, at
the end of the refused step, with the component's message; with stop rules, and from a
component that does not say so, a refused step is a failed step.
"""

from __future__ import annotations

import collections
import ctypes
from collections.abc import Callable
from typing import Any, NamedTuple

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard, fmi2Fatal

from cosim.engine import events
from cosim.engine.exchange import Plan, Read, Write
from cosim.engine.instance import Instance
from cosim.engine.model import Experiment, RunFailure, Scenario
from cosim.engine.recorder import Recorder
from cosim.engine.results import Result


def step(i: Instance, k: int, t0: float, h: float) -> None:
    """fmi2DoStep of ``i`` from t_k over its own step N h, then its stop rules' check.

    RunFailure (:func:`step_failure`) if the step fails or a stop variable is true.
    """
    t = t0 + k * h
    mark = i.n_messages
    try:
        i.do_step(t, h * i.N)
    except FMICallException as exc:
        rule = i.stop_rule()
        ended = exc.status == fmi2Discard and rule is None and i.terminated()
        raise step_failure(i, k, t0, h, mark, exc.status, rule, ended) from None
    rule = i.stop_rule()
    if rule is not None:
        raise step_failure(i, k, t0, h, mark, None, rule)


def step_failure(i: Instance, k: int, t0: float, h: float, mark: int, status: int | None,
                 rule: str | None, terminated: bool = False) -> RunFailure:
    """The RunFailure of the step of ``i`` from t_k: doStep returned ``status`` (None: it
    succeeded), ``rule`` is the stop variable found true after it (None: none) and
    ``terminated`` whether ``i`` then asked to end the simulation; ``mark`` is the number of
    its messages before the step.  At t_k if the step failed, at t_k + N h if a stop rule
    held or ``i`` terminated in it."""
    t, t_end = t0 + k * h, t0 + (k + i.N) * h
    if status is None:
        return RunFailure(f"{i.name} fell ({rule} = true) in the step from t = {t!r} s", t_end)
    if rule is not None:
        return RunFailure(f"{i.name} fell ({rule} = true) in the step from t = {t!r} s: "
                          f"{i.last_error(mark)}", t_end)
    if terminated:
        return RunFailure(f"{i.name} terminated the simulation (doStep fmi2Discard, "
                          f"fmi2Terminated) in the step from t = {t!r} s: {i.last_error(mark)}",
                          t_end)
    return RunFailure(f"{i.name}: doStep from t = {t!r} s (h = {h * i.N!r} s) failed with "
                      f"status {status}: {i.last_error(mark)}", t)


def call_failure(i: Instance, status: int, t: float) -> RunFailure:
    """The RunFailure of a get or set of ``i`` at time ``t`` (s) that returned ``status``."""
    i.fatal = i.fatal or status == fmi2Fatal
    return RunFailure(f"{i.name}: an FMI call at t = {t!r} s failed with status {status}: "
                      f"{i.last_error()}", t)


class _Call(NamedTuple):
    """One FMI call of a communication point (a batch read or write) of ``component``."""

    component: str
    call: Callable[[], None]


class _Advance(NamedTuple):
    """A feedthrough delay line that takes its source's value after the reads of a point."""

    line: collections.deque
    table: ctypes.Array
    slot: int
    receiver: str


class _Schedule(NamedTuple):
    """The calls of one communication point for the components active at it, in order."""

    exchange: list[_Call]
    rereads: list[_Call]
    steppers: list[Instance]
    advancing: list[_Advance]

    def only(self, on: set[str]) -> _Schedule:
        """The calls of the components named in ``on``."""
        return _Schedule([c for c in self.exchange if c.component in on],
                         [c for c in self.rereads if c.component in on],
                         [i for i in self.steppers if i.name in on],
                         [a for a in self.advancing if a.receiver in on])


class Scheme:
    """A coupling scheme running on initialized ``instances`` with the batches of ``plan``.

    Precondition: every value of the plan was read once after initialization (the delay
    lines start from the sources' values).
    """

    def __init__(self, scenario: Scenario, instances: dict[str, Instance], plan: Plan,
                 recorder: Recorder):
        exp = scenario.experiment
        self.t0, self.h = exp.start, exp.step
        self.instances, self.plan, self.recorder = instances, plan, recorder
        self.connections = list(scenario.connections)
        self.events = scenario.events
        #: connection index -> delay line, the oldest value first
        self.lines: dict[int, collections.deque] = {}
        for j, c in enumerate(self.connections):
            if c.delay_steps:
                table, slot = plan.source_of[j]
                self.lines[j] = collections.deque([table[slot]] * c.delay_steps)

    def point(self, k: int, t: float, last: bool) -> None:
        """Exchange the values at t_k = ``t``, record the row, step the components active
        at k (none if ``last``); RunFailure stops the run."""
        raise NotImplementedError


class _Sequenced(Scheme):
    """The plan's sequence of reads and writes, its rereads, the row, then the steps."""

    def __init__(self, scenario: Scenario, instances: dict[str, Instance], plan: Plan,
                 recorder: Recorder):
        super().__init__(scenario, instances, plan, recorder)
        self._all = _Schedule(
            [_Call(item.component, self._call(item)) for item in plan.sequence],
            [_Call(item.component, item.batch.read) for item in plan.rereads],
            list(instances.values()), self._advancing())
        self._multi_rate = any(i.N != 1 for i in instances.values())
        self._schedules: dict[tuple[bool, ...], _Schedule] = {}

    def _call(self, item: Read | Write) -> Callable[[], None]:
        if isinstance(item, Read):
            return item.batch.read
        if item.buffered:
            return self._buffered_write(item)
        dst, src, pairs, write = item.batch.values, item.source, item.pairs, item.batch.write

        def set_inputs():
            for i, s in pairs:
                dst[i] = src[s]
            write()
        return set_inputs

    def _buffered_write(self, item: Write) -> Callable[[], None]:
        """The write of a batch with delayed inputs."""
        raise NotImplementedError

    def _advancing(self) -> list[_Advance]:
        """The delay lines that take their source's value after the reads of a point."""
        return []

    def _schedule(self, k: int) -> _Schedule:
        if not self._multi_rate:
            return self._all
        active = tuple(k % i.N == 0 for i in self.instances.values())
        schedule = self._schedules.get(active)
        if schedule is None:
            on = {name for name, a in zip(self.instances, active) if a}
            schedule = self._schedules[active] = self._all.only(on)
        return schedule

    def point(self, k: int, t: float, last: bool) -> None:
        s = self._schedule(k)
        current = ""
        try:
            for current, call in s.exchange:
                call()
            for current, call in s.rereads:
                call()
        except FMICallException as exc:
            raise call_failure(self.instances[current], exc.status, t) from None
        for line, table, slot, _ in s.advancing:
            line.append(table[slot])
            line.popleft()
        self.recorder.record(t)
        if not last:
            t0, h = self.t0, self.h
            for i in s.steppers:
                step(i, k, t0, h)


class Feedthrough(_Sequenced):
    """``feedthrough``: a delayed input gets the oldest value of its line; the lines advance
    after the reads of the point.  The delayed inputs are set first, in batches of their own
    (level -1 of :func:`cosim.engine.exchange.plan`)."""

    def _buffered_write(self, item: Write) -> Callable[[], None]:
        dst, write = item.batch.values, item.batch.write
        lines = [(i, self.lines[j]) for i, j in item.buffered]

        def set_buffered_inputs():
            for i, line in lines:
                dst[i] = line[0]
            write()
        return set_buffered_inputs

    def _advancing(self) -> list[_Advance]:
        return [_Advance(self.lines[j], *self.plan.source_of[j], c.dst)
                for j, c in enumerate(self.connections) if c.delay_steps]


class Jacobi(_Sequenced):
    """``jacobi``: at the write of a delayed input its source's value (read at this point)
    enters the line and the oldest leaves it."""

    def _buffered_write(self, item: Write) -> Callable[[], None]:
        dst, src, pairs, write = item.batch.values, item.source, item.pairs, item.batch.write
        lines = [(i, self.lines[j], *self.plan.source_of[j]) for i, j in item.buffered]

        def set_buffered_inputs():
            for i, s in pairs:
                dst[i] = src[s]
            for i, line, table, s in lines:
                line.append(table[s])
                dst[i] = line.popleft()
            write()
        return set_buffered_inputs


class GaussSeidel(Scheme):
    """``gauss-seidel``: each active component in ``experiment.order`` gets the current
    outputs of its sources, is read and steps; after a failure the remaining components are
    still read (their row is complete) but do not step."""

    def __init__(self, scenario: Scenario, instances: dict[str, Instance], plan: Plan,
                 recorder: Recorder):
        super().__init__(scenario, instances, plan, recorder)
        self._order = [instances[name] for name in scenario.experiment.order]

    def _visit(self, i: Instance, k: int, last: bool) -> None:
        inst = self.instances
        for w in self.plan.writes_of.get(i.name, ()):
            for slot, j in w.entries:  # live values, also from an idle source
                c = self.connections[j]
                value = inst[c.src].get(c.src_var)
                if c.delay_steps:
                    self.lines[j].append(value)
                    value = self.lines[j].popleft()
                w.batch.values[slot] = value
            w.batch.write()
        for r in self.plan.reads_of.get(i.name, ()):
            r.batch.read()
        if not last:
            step(i, k, self.t0, self.h)

    def point(self, k: int, t: float, last: bool) -> None:
        failure = None
        for i in self._order:
            if k % i.N:
                continue
            try:
                self._visit(i, k, last or failure is not None)
            except RunFailure as f:
                failure = f
            except FMICallException as exc:
                failure = call_failure(i, exc.status, t)
        self.recorder.record(t)
        if failure is not None:
            raise failure


#: experiment.coupling -> its scheme
SCHEMES: dict[str, type[Scheme]] = {"feedthrough": Feedthrough, "jacobi": Jacobi,
                                    "gauss-seidel": GaussSeidel}


def run(scheme: Scheme, exp: Experiment, result: Result, sigint: Any) -> None:
    """The Python stepping loop: every communication point of ``exp`` by ``scheme``, the
    scenario's events of a point set first (:func:`cosim.engine.events.apply`); a failure, or
    a SIGINT (``sigint.hit`` true, checked after every point but the last), ends it and is
    written into ``result`` (``status``, ``reason``, ``fail_time``)."""
    h, n, t0 = exp.step, exp.n_steps, exp.start
    point = scheme.point
    at = set(events.points(scheme.events))
    try:
        for k in range(n + 1):
            last = k == n
            t = t0 + k * h
            if k in at:
                events.apply(scheme.events, k, t, scheme.instances)
            point(k, t, last)
            if sigint.hit and not last:
                result.status = "interrupted"
                result.reason = f"interrupted ({sigint.name}) at t = {t!r} s"
                result.fail_time = t
                return
    except RunFailure as f:
        result.status, result.reason, result.fail_time = "failed", f.reason, f.time
