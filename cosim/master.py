"""Fixed-step co-simulation master: ``simulate(scenario) -> Result``.

Every component is an FMI 2.0 co-simulation FMU run with ``fmpy.fmi2.FMU2Slave``
(:class:`cosim.instance.Instance`: the FMU's files extracted once per archive, the instance
created with ``loggingOn`` so that its messages go to the ``bikefmu.cosim`` logger); the
values are exchanged in the batches planned by :func:`cosim.exchange.plan`.  Start values are
set in initialization mode.  The
communication points are ``t_k = start + k h``; a component with ``step_multiple = N`` steps
from ``t_k`` to ``t_k + N h`` at every ``k`` that is a multiple of ``N`` and is *idle*
otherwise: its inputs are only sampled at its own steps (zero-order hold) and its outputs, as
seen by the other components and in the result, are held from its last step.

Coupling schemes (``experiment.coupling``):

* ``feedthrough`` (default): at each communication point the values are propagated in the
  topological order of the direct feedthrough declared in ModelStructure/Outputs, so a
  controller whose output depends directly on its input acts on the plant's current output
  (no computational delay).  A feedthrough cycle is rejected when the scenario is loaded.
* ``jacobi``: all outputs are read first (a feedthrough output therefore still reflects the
  inputs of the previous step), then all inputs are set, then all components step.
* ``gauss-seidel``: the components are visited in ``experiment.order``; each one gets the
  freshest outputs of the others (already advanced ones included, and an idle multi-rate
  component's output at the end of its current step) and steps at once.

Delays: each delayed connection has a ring buffer of ``delay / h_receiver`` samples, filled
initially with the source's output right after initialization; it is sampled at the
receiver's steps.

Rows: one per communication point (the last at ``stop``), recorded after the exchange, i.e.
each component's inputs are the values it steps with.  Under Gauss-Seidel each component's
values are taken just before it steps.

Failures during the run (an exception from ``doStep``, e.g. fmi2Discard, a true ``fallen``
output, a NaN in a recorded value) stop the run; every row up to that point is kept and the
Result has ``status = "failed"``, ``reason`` and ``fail_time``.  SIGINT (Ctrl-C) stops the run
at the next communication point and raises :class:`SimulationInterrupted` carrying the partial
Result (``status = "interrupted"``).  A component that fails to initialise (a parameter out of
range) raises :class:`~cosim.scenario.ScenarioError`.

Effective loop latency (``Result.loops``, seconds): for every feedback loop through the
connections, the worst case over the loop's state components c (those whose loop output does
not depend directly on the loop's input into them, e.g. the plant; every component of a loop
of direct outputs) and over c's steps t_k of the age t_k - t_j of the information that
reaches c's inputs at t_k after going once round the loop, where t_j is the time of the
output of c it started from.  A component's own step is not counted (its outputs at t_j count
as of t_j; so a single-rate feedthrough loop without delays has 0).  Going back one connection from a receiver stepping at t_k: the configured delay
(``delay_steps`` of the receiver's steps) gives the exchange at t_k' = t_k - delay; there the
source (step multiple N) gives its output as of

* feedthrough: its last step t_j <= t_k' (zero-order hold of a multi-rate source);
* Jacobi: t_k' - N h if it steps at t_k' and the output depends directly on the loop's input
  into it (read before the new inputs are set), else its last step t_j <= t_k';
* Gauss-Seidel: when it steps at t_k', t_k' if visited before the receiver and t_k' - N h
  after it for a direct output; t_k' + N h before and t_k' after it for a state output; when
  idle, its last step t_j for a direct output and t_j + N h for a state output (it has run
  ahead to the end of its current step).

The walk is exact (integer steps over one hyperperiod of the step multiples).  For example a
plant at h with a controller at 4 h under feedthrough: (4 - 1) h plus the configured delays.
"""

from __future__ import annotations

import collections
import math
import os
import signal
import sys
import threading

from fmpy.fmi1 import FMICallException

from cosim.exchange import Plan, Read, Rows, Write, plan
from cosim.instance import FMI2_FATAL, Instance
from cosim.results import Result, make_data
from cosim.scenario import Component, Connection, Scenario, ScenarioError


class SimulationInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``simulate``: ``.result`` holds every row simulated so far."""

    def __init__(self, result: Result):
        super().__init__(result.reason)
        self.result = result


class _Failure(Exception):
    def __init__(self, reason: str, time: float):
        super().__init__(reason)
        self.reason, self.time = reason, time


def _forget_imports(dirs: list[str]) -> None:
    """Drop the sys.path entries and modules that pythonfmu added from the FMUs' directories.

    pythonfmu puts an FMU's ``resources`` folder on sys.path and imports its slave module by
    name; left behind, a later instance of a rebuilt FMU (another directory, the same module
    names) would get the stale module.
    """
    roots = tuple({os.path.join(p, "") for d in dirs for p in (d, os.path.realpath(d))})
    if not roots:
        return

    def inside(path: str) -> bool:  # no realpath per module: it costs a syscall per part
        return bool(path) and os.path.join(os.path.normpath(path), "").startswith(roots)

    sys.path[:] = [p for p in sys.path if not inside(p)]
    for name, module in list(sys.modules.items()):
        if inside(getattr(module, "__file__", None) or ""):
            del sys.modules[name]


def _cycles(scenario: Scenario) -> list[list[Connection]]:
    """Simple cycles of connections (component level), each once (rotations removed)."""
    conns = list(scenario.connections)
    found = []

    def walk(path: list[int], visited: set[str]):
        last = conns[path[-1]]
        for j, c in enumerate(conns):
            if c.src != last.dst or j < path[0]:
                continue
            if c.dst == conns[path[0]].src:
                found.append([conns[i] for i in path] + [c])
            elif c.dst not in visited:
                walk(path + [j], visited | {c.dst})

    for i, c in enumerate(conns):
        if c.src == c.dst:
            found.append([c])
        else:
            walk([i], {c.src, c.dst})
    return found


def loop_latencies(scenario: Scenario) -> dict[str, float]:
    """{"a -> b -> a": worst effective latency (s)} of each feedback loop (module docstring)."""
    exp, comps = scenario.experiment, scenario.components
    loops: dict[str, float] = {}
    for cycle in _cycles(scenario):
        states = [j for j, c in enumerate(cycle)  # outputs not directly fed by the loop
                  if cycle[j - 1].dst_var not in comps[c.src].feedthrough(c.src_var)]
        steps = max(_loop_age(cycle[j:] + cycle[:j], comps, exp)
                    for j in states or range(len(cycle)))
        label = " -> ".join([c.src for c in cycle] + [cycle[0].src])
        loops[label] = max(loops.get(label, 0.0), steps * exp.step)
    return dict(sorted(loops.items()))


def _loop_age(cycle: list[Connection], comps: dict[str, Component], exp) -> int:
    """Worst age (base steps) at cycle[0].src's steps of what comes back round ``cycle``."""
    n = {name: comps[name].step_multiple for name in {c.src for c in cycle}}
    period = math.lcm(*n.values())
    start = period * (2 + sum(c.delay_steps * n[c.dst] + 2 * n[c.src] for c in cycle))
    worst = 0
    for k0 in range(start, start + period, n[cycle[0].src]):
        k = k0
        for j in range(len(cycle) - 1, -1, -1):  # back along the loop
            k = _source_time(cycle[j], cycle[j - 1], k - cycle[j].delay_steps * n[cycle[j].dst],
                             n, comps, exp)
        worst = max(worst, k0 - k)
    return worst


def _source_time(c: Connection, incoming: Connection, k: int, n: dict[str, int],
                 comps: dict[str, Component], exp) -> int:
    """The step index as of which c's source output is that its receiver gets at step k."""
    N = n[c.src]
    last = k - k % N
    direct = incoming.dst_var in comps[c.src].feedthrough(c.src_var)
    if exp.coupling == "jacobi":
        return k - N if k == last and direct else last
    if exp.coupling == "gauss-seidel":
        if k != last:  # idle: its last step (direct) or the end of its current step
            return last if direct else last + N
        before = exp.order.index(c.src) < exp.order.index(c.dst)
        if direct:
            return k if before else k - N
        return k + N if before else k
    return last


class _SigintFlag:
    """Turn SIGINT into a flag checked between steps (main thread only)."""

    def __init__(self):
        self.hit = False
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, _signum, _frame):
        self.hit = True

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


def simulate(scenario: Scenario) -> Result:
    """Run ``scenario`` (module docstring) and return the Result."""
    exp = scenario.experiment
    columns = list(scenario.outputs.variables)
    result = Result(
        data=make_data(columns, []), scenario=str(scenario.path), overrides=scenario.overrides,
        coupling=exp.coupling, step=exp.step,
        delays={c.label: c.delay for c in scenario.connections},
        loops=loop_latencies(scenario))
    instances: dict[str, Instance] = {}
    rows: Rows | None = None
    exchange: Plan | None = None
    try:
        for name, comp in scenario.components.items():
            instances[name] = inst = Instance(comp)
            mark = inst.n_messages
            try:
                inst.initialize(exp.start, exp.stop)
            except FMICallException:
                raise ScenarioError(f"{scenario.path}: components.{name}.start: {name} failed "
                                    f"to initialize: {inst.last_error(mark)}") from None
        exchange = plan(scenario, instances)
        rows = Rows(exchange.tables)
        with _SigintFlag() as sigint:
            _run(scenario, instances, exchange, rows, result, sigint)
    finally:
        if rows is not None and len(rows):
            result.data = make_data(columns, rows.table()[:, [0, *exchange.columns]])
        for inst in instances.values():
            inst.close()
        _forget_imports([inst.unzipdir for inst in instances.values()])
    if result.status == "interrupted":
        raise SimulationInterrupted(result)
    return result


def _operation(item: Read | Write, buffers: dict[int, collections.deque], jacobi: bool,
               source_of: dict):
    """The call of one plan item as a function of no argument."""
    batch = item.batch
    if isinstance(item, Read):
        return batch.read
    dst, src, pairs, buffered = batch.values, item.source, item.pairs, item.buffered
    write = batch.write
    if not buffered:
        def set_inputs():
            for i, s in pairs:
                dst[i] = src[s]
            write()
        return set_inputs
    lines = [(i, buffers[j], *source_of[j]) for i, j in buffered]

    def set_buffered_inputs():
        for i, s in pairs:
            dst[i] = src[s]
        for i, line, table, s in lines:
            if jacobi:  # the source's value now enters the line, the oldest leaves it
                line.append(table[s])
                dst[i] = line.popleft()
            else:  # feedthrough: the oldest value; the line advances after the reads
                dst[i] = line[0]
        write()
    return set_buffered_inputs


def _run(scenario: Scenario, inst: dict[str, Instance], exchange: Plan, rows: Rows,
         result: Result, sigint: _SigintFlag) -> None:
    exp = scenario.experiment
    h, n, t0 = exp.step, exp.n_steps, exp.start
    conns: list[Connection] = list(scenario.connections)
    jacobi, gauss_seidel = exp.coupling == "jacobi", exp.coupling == "gauss-seidel"
    multi_rate = any(i.N != 1 for i in inst.values())
    columns = scenario.outputs.variables
    source_of = exchange.source_of

    def read_all() -> None:  # every value, right after initialization
        for item in exchange.sequence:
            if isinstance(item, Read):
                item.batch.read()
        for reads in exchange.reads_of.values():
            for item in reads:
                item.batch.read()
        for i in inst.values():
            i.fallen()

    def failed_call(name: str, exc: FMICallException, t: float) -> _Failure:
        i = inst[name]
        i.fatal = i.fatal or exc.status == FMI2_FATAL
        return _Failure(f"{name}: an FMI call at t = {t!r} s failed with status {exc.status}: "
                        f"{i.last_error()}", t)

    try:
        read_all()
    except FMICallException as exc:
        raise ScenarioError(f"{scenario.path}: reading the initial values failed: {exc}") \
            from None
    buffers = {j: collections.deque([source_of[j][0][source_of[j][1]]] * c.delay_steps)
               for j, c in enumerate(conns) if c.delay_steps}
    # (buffer, source table, source slot, receiver) of the feedthrough delay lines
    advancing = [] if jacobi or gauss_seidel else [
        (buffers[j], *source_of[j], c.dst) for j, c in enumerate(conns) if c.delay_steps]
    steppers = list(inst.items())

    operations = [(item.component, _operation(item, buffers, jacobi, source_of))
                  for item in exchange.sequence]
    rereads = [(item.component, item.batch.read) for item in exchange.rereads]
    schedules: dict[tuple, tuple] = {}

    def schedule(k: int) -> tuple:
        """(operations, rereads, steppers, delay lines) of the components active at t_k."""
        if not multi_rate:
            return operations, rereads, steppers, advancing
        active = tuple(k % i.N == 0 for i in inst.values())
        if active not in schedules:
            on = {name for name, a in zip(inst, active) if a}
            schedules[active] = ([op for op in operations if op[0] in on],
                                 [op for op in rereads if op[0] in on],
                                 [s for s in steppers if s[0] in on],
                                 [a for a in advancing if a[3] in on])
        return schedules[active]

    def step(i: Instance, k: int) -> None:
        t, t_end = t0 + k * h, t0 + (k + i.N) * h
        hc = h * i.N
        mark = i.n_messages
        try:
            i.do_step(t, hc)
        except FMICallException as exc:
            if i.fallen():
                raise _Failure(f"{i.name} fell (fallen = true) in the step from t = {t!r} s: "
                               f"{i.last_error(mark)}", t_end) from None
            raise _Failure(f"{i.name}: doStep from t = {t!r} s (h = {hc!r} s) failed with "
                           f"status {exc.status}: {i.last_error(mark)}", t) from None
        if i.fallen():
            raise _Failure(f"{i.name} fell (fallen = true) in the step from t = {t!r} s",
                           t_end)

    def record(t: float) -> None:
        rows.append(t)
        if rows.nan_now():  # which recorded values?
            row = [t, *rows.current()]
            bad = [name for name, j in zip(columns, exchange.columns) if math.isnan(row[j])]
            if bad:
                raise _Failure(f"NaN in {', '.join(bad)} at t = {t!r} s", t)

    def visit(name: str, k: int, last: bool) -> None:
        """Gauss-Seidel: the freshest inputs of one component, its values, its step."""
        i = inst[name]
        for w in exchange.writes_of.get(name, ()):
            for slot, j in w.entries:  # live values, also from an idle source
                c = conns[j]
                value = inst[c.src].get(c.src_var)
                if c.delay_steps:
                    buffers[j].append(value)
                    value = buffers[j].popleft()
                w.batch.values[slot] = value
            w.batch.write()
        for r in exchange.reads_of.get(name, ()):
            r.batch.read()
        if not last:
            step(i, k)

    current = None
    try:
        for k in range(n + 1):
            last = k == n
            t = t0 + k * h
            if gauss_seidel:
                failure = None
                for name in exp.order:
                    if k % inst[name].N:
                        continue
                    try:
                        visit(name, k, last or failure is not None)
                    except _Failure as f:
                        failure = f
                    except FMICallException as exc:
                        failure = failed_call(name, exc, t)
                record(t)
                if failure is not None:
                    raise failure
            else:
                ops, reads, stepping, lines = schedule(k)
                try:
                    for current, op in ops:
                        op()
                    for current, op in reads:
                        op()
                except FMICallException as exc:
                    raise failed_call(current, exc, t) from None
                for line, table, slot, _ in lines:
                    line.append(table[slot])
                    line.popleft()
                record(t)
                if not last:
                    for _, i in stepping:
                        step(i, k)
            if sigint.hit and not last:
                result.status = "interrupted"
                result.reason = f"interrupted (SIGINT) at t = {t!r} s"
                result.fail_time = t
                return
    except _Failure as f:
        result.status, result.reason, result.fail_time = "failed", f.reason, f.time
