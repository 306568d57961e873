"""The connection graph of a scenario: feedthrough loops, feedthrough order, feedback loops and
their effective latencies.

Effective loop latency (:func:`loop_latencies`, s): for every feedback loop through the
connections, the worst case over the loop's state components c (those whose loop output does
not depend directly on the loop's input into them; every component of a loop of direct
outputs) and over c's steps t_k of the age t_k - t_j of the information that reaches c's
inputs at t_k after going once round the loop, where t_j is the time of the output of c it
started from.  A component's own step is not counted (its outputs at t_j count as of t_j; so
a single-rate feedthrough loop without delays has 0).

The walk goes back one connection at a time from a receiver stepping at t_k: the configured
delay (``delay_steps`` of the receiver's steps) gives the exchange at t_k' = t_k - delay; there
the source (step multiple N) gives its output as of

* feedthrough: its last step t_j <= t_k' (zero-order hold of a multi-rate source);
* Jacobi: t_k' - N h if it steps at t_k' and the output depends directly on the loop's input
  into it (read before the new inputs are set), else its last step t_j <= t_k';
* Gauss-Seidel: when it steps at t_k', t_k' if visited before the receiver and t_k' - N h
  after it for a direct output; t_k' + N h before and t_k' after it for a state output; when
  idle, its last step t_j for a direct output and t_j + N h for a state output (it has run
  ahead to the end of its current step).

The walk is exact: integer steps over one hyperperiod of the step multiples.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from cosim.engine.model import Component, Connection, Experiment, Scenario


def _direct_successors(components: dict[str, Component],
                       conns: list[Connection]) -> dict[int, list[Connection]]:
    """c1 -> [c2]: c1 feeds an input that c2's source output depends on directly."""
    return {id(c1): [c2 for c2 in conns if c2.src == c1.dst and
                     c1.dst_var in components[c2.src].feedthrough(c2.src_var)] for c1 in conns}


def feedthrough_loop(components: dict[str, Component],
                     connections: Iterable[Connection]) -> list[Connection] | None:
    """A cycle of undelayed connections closed by direct feedthrough, or None."""
    conns = [c for c in connections if c.delay_steps == 0]
    succ = _direct_successors(components, conns)
    state: dict[int, int] = {}
    stack: list[Connection] = []

    def visit(c) -> list[Connection] | None:
        state[id(c)] = 1
        stack.append(c)
        for nxt in succ[id(c)]:
            if state.get(id(nxt)) == 1:
                return stack[stack.index(nxt):]
            if id(nxt) not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[id(c)] = 2
        return None

    for c in conns:
        if id(c) not in state:
            found = visit(c)
            if found:
                return list(found)
    return None


def topological_connections(components: dict[str, Component],
                            connections: Iterable[Connection]) -> list[Connection]:
    """Undelayed connections ordered so that each source's feedthrough inputs are set first
    (precondition: no :func:`feedthrough_loop`)."""
    conns = [c for c in connections if c.delay_steps == 0]
    done: list[Connection] = []
    seen: set[int] = set()

    def visit(c):
        if id(c) in seen:
            return
        seen.add(id(c))
        for prev in conns:  # connections feeding inputs that c's source depends on
            if prev.dst == c.src and prev.dst_var in components[c.src].feedthrough(c.src_var):
                visit(prev)
        done.append(c)

    for c in conns:
        visit(c)
    return done


def cycles(connections: Iterable[Connection]) -> list[list[Connection]]:
    """Simple cycles of connections (component level), each once (rotations removed)."""
    conns = list(connections)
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
    for cycle in cycles(scenario.connections):
        states = [j for j, c in enumerate(cycle)  # outputs not directly fed by the loop
                  if cycle[j - 1].dst_var not in comps[c.src].feedthrough(c.src_var)]
        steps = max(_loop_age(cycle[j:] + cycle[:j], comps, exp)
                    for j in states or range(len(cycle)))
        label = " -> ".join([c.src for c in cycle] + [cycle[0].src])
        loops[label] = max(loops.get(label, 0.0), steps * exp.step)
    return dict(sorted(loops.items()))


def _loop_age(cycle: list[Connection], comps: dict[str, Component], exp: Experiment) -> int:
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
                 comps: dict[str, Component], exp: Experiment) -> int:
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
