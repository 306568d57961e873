"""Scenario events: values set during a run, at a communication point.

A scenario's ``[[events]]``::

    [[events]]
    at = 30.0                                  # s, a communication point in [start, stop]
    set = { "plant.gyro_drift" = -0.02 }       # or: set = { plant = { gyro_drift = -0.02 } }

:func:`load_events` validates them up front (each error one line naming the key): ``at`` is
a communication point ``start + k step`` within [start, stop]; ``set`` names at least one
variable of a component, each a tunable parameter (FMI variability ``tunable``) or an input
that no connection feeds (a connected input gets its source's value at every point), with a
value of its type; the FMU checks the value's range when it is set.

Semantics, the same in both stepping loops (:func:`apply`, called by
:func:`cosim.engine.coupling.run` and :func:`cosim.engine.compiled.run`): the events of t_k
are set at the start of point k, before its exchange, in file order.  The values exchanged and
recorded at t_k (the row at t_k) and the steps from t_k see them; a multi-rate component that
is idle at t_k takes them at its next step.  An FMU that refuses a value stops the run there
(a failed run, with the FMU's message).
"""

from __future__ import annotations

import math
from typing import Any

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Fatal

from cosim.engine.checks import Context, check_keys, endpoint, number, table_of
from cosim.engine.components import check_value
from cosim.engine.instance import Instance
from cosim.engine.model import Component, Connection, Event, RunFailure, Setting

_EVENT_KEYS = ("at", "set")
#: relative tolerance of a time on the communication grid
_GRID_RTOL = 1e-9


def _point(ctx: Context, key: str, raw, start: float, stop: float, step: float) -> tuple:
    """(at, k) of ``events[i].at``: a communication point t_k within [start, stop] (``at`` as
    given, within rounding of t_k)."""
    at = number(ctx, raw, key)
    n = round((stop - start) / step)
    k = round((at - start) / step)
    on_grid = abs(start + k * step - at) <= _GRID_RTOL * max(abs(at), step)
    if not (0 <= k <= n and on_grid):
        below = min(max(math.floor((at - start) / step), 0), n)
        nearest = sorted({start + j * step for j in (below, min(below + 1, n))})
        raise ctx.error(key, f"{at!r} s is not allowed; allowed: a communication point start "
                             f"+ k step in [{start!r}, {stop!r}] s (step {step!r} s); nearest: "
                             f"{' or '.join(repr(t) for t in nearest)}")
    return at, k


def _names(ctx: Context, key: str, raw) -> list[tuple[str, str, Any]]:
    """(key of the value, 'component.variable', value) of a ``set`` table, in order: quoted
    dotted keys or a table per component."""
    table = table_of(ctx, raw, key)
    if not table:
        raise ctx.error(key, "no values; allowed: a table of \"component.variable\" = value")
    out = []
    for name, value in table.items():
        if isinstance(value, dict) and "." not in name:
            out += [(f"{key}.{name}.{var}", f"{name}.{var}", v) for var, v in value.items()]
        else:
            out.append((f"{key}.{name}", name, value))
    return out


def _setting(ctx: Context, key: str, text: str, value, components: dict[str, Component],
             fed: dict[tuple[str, str], int], connections) -> Setting:
    comp, var = endpoint(ctx, key, text, components)
    v = components[comp].variables[var]
    settable = ", ".join(n for n, w in components[comp].variables.items()
                         if w.variability == "tunable" or
                         (w.causality == "input" and (comp, n) not in fed)) or "none"
    if v.causality == "parameter" and v.variability != "tunable":
        raise ctx.error(key, f"{text} is a {v.variability} parameter: it cannot change after "
                             f"initialization; allowed: the tunable parameters and unconnected "
                             f"inputs of {comp} ({settable})")
    if v.causality not in ("parameter", "input"):
        raise ctx.error(key, f"{text} is an {v.causality}; allowed: the tunable parameters "
                             f"and unconnected inputs of {comp} ({settable})")
    if (comp, var) in fed:
        j = fed[(comp, var)]
        raise ctx.error(key, f"{text} is fed by connections[{j}] ({connections[j].label}): "
                             f"its value comes from the source at every point; allowed: the "
                             f"tunable parameters and unconnected inputs of {comp} ({settable})")
    check_value(ctx, key, v, value)
    return Setting(comp, var, value)


def load_events(ctx: Context, raw, components: dict[str, Component],
                connections: tuple[Connection, ...], start: float, stop: float,
                step: float) -> tuple[Event, ...]:
    """The ``events`` array of a scenario table (module doc), sorted by time (stable)."""
    if not isinstance(raw, list):
        raise ctx.error("events", "expected an array of tables ([[events]])")
    fed = {(c.dst, c.dst_var): j for j, c in enumerate(connections)}
    events = []
    for i, item in enumerate(raw):
        key = f"events[{i}]"
        item = table_of(ctx, item, key)
        check_keys(ctx, item, _EVENT_KEYS, key + ".")
        for k in _EVENT_KEYS:
            if k not in item:
                raise ctx.error(f"{key}.{k}", "missing")
        at, k = _point(ctx, f"{key}.at", item["at"], start, stop, step)
        settings, seen = [], set()
        for vkey, text, value in _names(ctx, f"{key}.set", item["set"]):
            s = _setting(ctx, vkey, text, value, components, fed, connections)
            if (s.component, s.variable) in seen:
                raise ctx.error(vkey, f"{text} is set twice in this event; each variable once")
            seen.add((s.component, s.variable))
            settings.append(s)
        events.append(Event(i, at, k, tuple(settings)))
    return tuple(sorted(events, key=lambda e: e.k))


def apply(events: tuple[Event, ...], k: int, t: float, instances: dict[str, Instance]) -> None:
    """Set the values of the events of point ``k`` at time ``t`` (module doc); RunFailure at
    ``t`` if an FMU refuses one."""
    for event in events:
        if event.k != k:
            continue
        for s in event.settings:
            inst = instances[s.component]
            mark = inst.n_messages
            try:
                inst.set(s.variable, s.value)
            except FMICallException as exc:
                inst.fatal = inst.fatal or exc.status == fmi2Fatal
                raise RunFailure(f"{s.component}: events[{event.index}] at t = {t!r} s: "
                                 f"setting {s.variable} = {s.value!r} failed with status "
                                 f"{exc.status}: {inst.last_error(mark)}", t) from None


def points(events: tuple[Event, ...]) -> list[int]:
    """The points that have events, in order, each once."""
    return sorted({e.k for e in events})
