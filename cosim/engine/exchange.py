"""What the master reads and sets at a communication point, planned once per run.

Every value the run needs (recorded variables and connection sources) has a slot in a table
of current values, one ctypes array per FMI type; every connected input has a slot in a table
of input values.  A :class:`~cosim.engine.instance.Batch` reads or writes a contiguous run of slots
of one component in one FMI call, so one communication point costs one get per component
and level and one set per receiving component and level, not one call per connection.

Levels (coupling ``feedthrough``): a variable is read at level 0 when none of the inputs it
depends on directly (ModelStructure/Outputs) is fed by an undelayed connection; otherwise at
one more than the highest level of the sources of those inputs.  An input is set right after
its source's level is read.  A component's variables that nothing read later depends on are
moved to its highest level, so that a controller is read once, after its input was set.
Delayed inputs are set first, from their ring buffers.  The stop variables of a component
(``experiment.stop_when``) are read by the master's check after each of its steps
(:meth:`~cosim.engine.instance.Instance.stop_rule`), into their slots, and by no batch, when
all of them have slots (they are placed together at the end of the Boolean table).

Coupling ``jacobi``: every component is read (level 0), every input is set, then the outputs
that depend directly on a connected input are read again (the recorded values are those after
the exchange; the first read includes them, with the inputs of the previous step).  Coupling
``gauss-seidel`` uses the same tables, with one read and one write per component and kind; its
visiting order is :class:`cosim.engine.coupling.GaussSeidel`'s.

A row of the run (:mod:`cosim.engine.recorder`) is ``time`` then every slot of every table
(:attr:`Plan.tables`, in order); :attr:`Plan.columns` gives the row index of each recorded
column.
"""

from __future__ import annotations

import collections
import ctypes
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from cosim.engine.instance import Batch, Instance, value_array, view
from cosim.engine.model import Connection, Scenario, ScenarioError

#: FMI types a connection or a recorded column may have
KINDS = ("Real", "Integer", "Enumeration", "Boolean")


class ReadGroup(NamedTuple):
    """Where a read variable goes: its FMI ``kind``, its component's ``position`` in the
    scenario, its feedthrough ``level`` and ``after_set`` (1: an output that depends directly
    on a connected input, read again after the inputs are set; jacobi, gauss-seidel).  The
    variables of one group are read in one batch; groups sort by these fields in order."""

    kind: str
    position: int
    level: int
    after_set: int


class WriteGroup(NamedTuple):
    """Where a connection's input is set: its FMI ``kind``, its receiver's ``position`` in the
    scenario and the ``level`` after whose reads it is set (-1: first, a delayed input)."""

    kind: str
    position: int
    level: int


class Slot(NamedTuple):
    """Where a current value is kept: element ``index`` of ``table``."""

    table: ctypes.Array
    index: int


@dataclass
class Read:
    """A batch read of variables of one component into their slots: ``batch.values`` is a
    view of the kind's table of current values."""

    component: str
    batch: Batch


@dataclass
class Write:
    """A batch set of inputs of one component.

    Before the call, ``batch.values[i] = source[s]`` for every ``(i, s)`` in ``pairs``
    (``source`` is the table of current values of the kind); the entries of ``buffered``,
    ``(i, connection index)``, come from the connections' delay lines
    (:mod:`cosim.engine.coupling`).
    ``entries`` lists ``(i, connection index)`` for every input of the batch.
    """

    component: str
    batch: Batch
    source: ctypes.Array
    pairs: list[tuple[int, int]]
    buffered: list[tuple[int, int]]
    entries: list[tuple[int, int]]


@dataclass
class Plan:
    """Tables, batches and the order of the FMI calls of one communication point."""

    #: ctypes arrays whose elements make up a row after ``time``
    tables: list[ctypes.Array]
    #: row index (time = 0) of every recorded column, in the scenario's order
    columns: list[int]
    #: feedthrough and jacobi: the reads and writes of a communication point, in order
    sequence: list[Read | Write]
    #: jacobi: the reads after the inputs were set
    rereads: list[Read]
    #: gauss-seidel: per component, the reads of all its variables and writes of all its inputs
    reads_of: dict[str, list[Read]]
    writes_of: dict[str, list[Write]]
    #: connection index -> the slot of its source value
    source_of: dict[int, Slot]


def _kind(scenario: Scenario, comp: str, var: str) -> str:
    kind = scenario.components[comp].variables[var].type
    if kind not in KINDS:
        raise ScenarioError(f"{scenario.path}: {comp}.{var} is a {kind} variable; the master "
                            f"exchanges and records only {', '.join(KINDS)} variables")
    return kind


def _read_levels(scenario: Scenario, reads: dict[str, list[str]]) -> dict[tuple[str, str], int]:
    """Level of every read variable under feedthrough coupling (module docstring)."""
    comps, conns = scenario.components, scenario.connections
    feeding = {(c.dst, c.dst_var): c for c in conns if c.delay_steps == 0}
    memo: dict[tuple[str, str], int] = {}

    def deps(comp: str, var: str) -> tuple[str, ...]:
        output = comps[comp].variables[var].causality == "output"
        return comps[comp].feedthrough(var) if output else ()

    def level(comp: str, var: str) -> int:
        if (comp, var) not in memo:
            sources = [feeding[(comp, d)] for d in deps(comp, var) if (comp, d) in feeding]
            memo[(comp, var)] = max((1 + level(c.src, c.src_var) for c in sources), default=0)
        return memo[(comp, var)]

    levels = {(comp, var): level(comp, var) for comp, names in reads.items() for var in names}
    needed = {(comp, d) for (comp, var) in levels for d in deps(comp, var)}
    for comp, names in reads.items():
        top = max((levels[(comp, v)] for v in names), default=0)
        for var in names:
            fed = [(c.dst, c.dst_var) for c in conns
                   if (c.src, c.src_var) == (comp, var) and c.delay_steps == 0]
            if not any(f in needed for f in fed):
                levels[(comp, var)] = top
    return levels


def _read_groups(scenario: Scenario,
                 reads: list[tuple[str, str]]) -> dict[tuple[str, str], ReadGroup]:
    """The ReadGroup of every read (component, variable).

    The level is the feedthrough level (module docstring) under feedthrough coupling, 0
    otherwise; the after-set flag (jacobi and gauss-seidel) marks an output that depends
    directly on a connected input of its component.
    """
    comps = scenario.components
    order = {name: i for i, name in enumerate(comps)}
    if scenario.experiment.coupling == "feedthrough":
        by_comp: dict[str, list[str]] = collections.defaultdict(list)
        for comp, var in reads:
            by_comp[comp].append(var)
        levels = _read_levels(scenario, by_comp)
        after = dict.fromkeys(reads, 0)
    else:
        connected = {(c.dst, c.dst_var) for c in scenario.connections}
        levels = dict.fromkeys(reads, 0)
        after = {(comp, var): int(comps[comp].variables[var].causality == "output" and any(
            (comp, d) in connected for d in comps[comp].feedthrough(var)))
            for comp, var in reads}
    return {cv: ReadGroup(_kind(scenario, *cv), order[cv[0]], levels[cv], after[cv])
            for cv in reads}


def _write_groups(scenario: Scenario,
                  rgroup: dict[tuple[str, str], ReadGroup]) -> dict[int, WriteGroup]:
    """The WriteGroup of every connection (by index): under feedthrough a delayed input is set
    first (level -1), an undelayed one at its source's level."""
    order = {name: i for i, name in enumerate(scenario.components)}
    feedthrough = scenario.experiment.coupling == "feedthrough"

    def level(c: Connection) -> int:
        if not feedthrough:
            return 0
        return -1 if c.delay_steps else rgroup[(c.src, c.src_var)].level
    return {j: WriteGroup(_kind(scenario, c.dst, c.dst_var), order[c.dst], level(c))
            for j, c in enumerate(scenario.connections)}


def _slots(groups: dict, last: list = ()) -> tuple[dict, dict[str, ctypes.Array]]:
    """({key: slot}, {kind: table}): slots contiguous per group (ReadGroup, WriteGroup), in the
    order of ``groups``, then the keys of ``last`` at the end of their kind's table, in the
    order of ``last``."""
    slot, tables = {}, {}
    at_end = {key: n for n, key in enumerate(last)}
    for kind in KINDS:
        members = sorted(((key in at_end, at_end.get(key, 0)), g, i, key)
                         for i, (key, g) in enumerate(groups.items()) if g.kind == kind)
        slot.update({key: n for n, (*_, key) in enumerate(members)})
        if members:
            tables[kind] = value_array(kind, len(members))
    return slot, tables


def _grouped(groups: dict, members, key) -> dict[tuple, list]:
    """{group: members in ``key`` order}, the groups by (level, position, kind)."""
    out: dict[tuple, list] = {}
    for m in sorted(members, key=key):
        out.setdefault(groups[m], []).append(m)
    return dict(sorted(out.items(), key=lambda kv: (kv[0].level, kv[0].position, kv[0].kind)))


class _RowPart(NamedTuple):
    """Tables of a row (one per kind), the slot of every key in them, every key's group and
    the (component, variable) of a key."""

    tables: dict[str, ctypes.Array]
    slots: dict
    groups: dict
    name: Callable[[object], tuple[str, str]]


def _row_layout(parts: tuple[_RowPart, ...]) -> tuple[list[ctypes.Array],
                                                      dict[tuple[str, str], int]]:
    """(tables, {(component, variable): row index}) of a row: time, then the tables of each
    part in order."""
    tables, index, row = [], {}, 1
    for part in parts:
        for kind, arr in part.tables.items():
            tables.append(arr)
            index.update({part.name(key): row + n for key, n in part.slots.items()
                          if part.groups[key].kind == kind})
            row += len(arr)
    return tables, index


def plan(scenario: Scenario, instances: dict[str, Instance]) -> Plan:
    """The tables, batches and call order of ``scenario`` for the running ``instances``."""
    conns = list(scenario.connections)
    connected = {(c.dst, c.dst_var) for c in conns}
    wanted = [tuple(col.split(".", 1)) for col in scenario.outputs.variables]
    reads = list(dict.fromkeys([cv for cv in wanted if cv not in connected]
                               + [(c.src, c.src_var) for c in conns]))
    rgroup = _read_groups(scenario, reads)
    wgroup = _write_groups(scenario, rgroup)
    # the stop variables of a component, all read, are read by its check after every step
    # (Instance.stop_rule) into their slots: no batch reads them
    checked = [(name, v) for name, i in instances.items()
               if set(i.stop_variables) <= {var for comp, var in reads if comp == name}
               for v in i.stop_variables]
    batched = [cv for cv in reads if cv not in frozenset(checked)]
    slot, values = _slots(rgroup, checked)
    in_slot, inputs = _slots(wgroup)
    for name, i in instances.items():
        if i.stop_variables and (name, i.stop_variables[0]) in checked:
            i.stop_into(view(values["Boolean"], slot[(name, i.stop_variables[0])],
                             len(i.stop_variables)))

    tables, index = _row_layout((_RowPart(values, slot, rgroup, lambda cv: cv),
                                 _RowPart(inputs, in_slot, wgroup,
                                          lambda j: (conns[j].dst, conns[j].dst_var))))
    columns = [index[cv] for cv in wanted]

    def read(g: tuple, cvs: list[tuple[str, str]]) -> Read:
        comp, start = cvs[0][0], slot[cvs[0]]
        return Read(comp, Batch(instances[comp], [v for _, v in cvs],
                                view(values[g.kind], start, len(cvs))))

    def write(g: tuple, js: list[int]) -> Write:
        comp, kind, start = conns[js[0]].dst, g.kind, in_slot[js[0]]
        batch = Batch(instances[comp], [conns[j].dst_var for j in js],
                      view(inputs[kind], start, len(js)))
        pairs = [(in_slot[j] - start, slot[(conns[j].src, conns[j].src_var)])
                 for j in js if not conns[j].delay_steps]
        buffered = [(in_slot[j] - start, j) for j in js if conns[j].delay_steps]
        return Write(comp, batch, values[kind], pairs, buffered,
                     [(in_slot[j] - start, j) for j in js])

    source_of = {j: Slot(values[rgroup[(c.src, c.src_var)].kind], slot[(c.src, c.src_var)])
                 for j, c in enumerate(conns)}
    wgroups = _grouped(wgroup, wgroup, in_slot.get)
    if scenario.experiment.coupling == "gauss-seidel":  # one read, one write per component, kind
        reads_of: dict[str, list[Read]] = collections.defaultdict(list)
        writes_of: dict[str, list[Write]] = collections.defaultdict(list)
        for g, cvs in _grouped({cv: g._replace(level=0, after_set=0)
                                for cv, g in rgroup.items()},
                               batched, slot.get).items():
            reads_of[cvs[0][0]].append(read(g, cvs))
        for g, js in wgroups.items():
            writes_of[conns[js[0]].dst].append(write(g, js))
        return Plan(tables, columns, [], [], dict(reads_of), dict(writes_of), source_of)

    # the first reads of a component span both its after-set flags (adjacent slots)
    first = _grouped({cv: g._replace(after_set=0) for cv, g in rgroup.items()}, batched,
                     slot.get)
    sequence: list[Read | Write] = []
    top = max([g.level for g in first] + [g.level for g in wgroups], default=0)
    for level in range(-1, top + 1):
        sequence += [read(g, cvs) for g, cvs in first.items() if g.level == level]
        sequence += [write(g, js) for g, js in wgroups.items() if g.level == level]
    rereads = [read(g, cvs) for g, cvs in _grouped(rgroup, batched, slot.get).items()
               if g.after_set]
    return Plan(tables, columns, sequence, rereads, {}, {}, source_of)
