"""A scenario's components: their FMU files, variables and start values, checked.

:func:`load_component` turns a ``[components.NAME]`` table into a
:class:`~cosim.engine.model.Component`: the FMU (its ``fmu`` path, the FMU of its ``type``
through ``component_types``, or a resolver's), its variables from modelDescription.xml
(:func:`read_variables`) and the start values, each checked against its variable.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from fmpy import read_model_description

from cosim.engine.checks import Context, check_keys, closest, table_of
from cosim.engine.model import BaseUnit, Component, Item, Variable

#: component type -> function returning the path of its FMU
ComponentTypes = Mapping[str, Callable[[], Path]]
#: ``resolver(component name, component table) -> FMU path`` (cosim.engine.loading)
FmuResolver = Callable[[str, dict], Path]

_COMPONENT_KEYS = ("type", "fmu", "start", "step_multiple")
#: the range of an FMI 2 Integer (fmi2Integer is a 32-bit int)
INT32_MIN, INT32_MAX = -2**31, 2**31 - 1
_PY_TYPES = {"Real": "a number", "Integer": "an integer", "Boolean": "true or false",
             "String": "a string", "Enumeration": "an item name or its value"}


def _start(kind: str, text: str | None) -> Any:
    """A declared start value of FMI type ``kind`` as a Python value (None: none declared)."""
    if text is None:
        return None
    if kind == "Real":
        return float(text)
    if kind in ("Integer", "Enumeration"):
        return int(text)
    if kind == "Boolean":
        return str(text).lower() in ("true", "1")
    return text


def _items(v) -> tuple[Item, ...]:
    """The items of an FMPy Enumeration variable's declared type (none for other types)."""
    if v.type != "Enumeration" or v.declaredType is None:
        return ()
    return tuple(Item(item.name, int(item.value)) for item in v.declaredType.items)


def _item_name(items: tuple[Item, ...], value: Any) -> Any:
    """The name of the item of ``value`` (``value`` itself if no item has it)."""
    return next((item.name for item in items if item.value == value), value)


def read_variables(fmu: Path) -> tuple[Any, dict[str, Variable]]:
    """(model description, {name: Variable}) of an FMI 2.0 co-simulation FMU (an
    Enumeration's start value as its item's name)."""
    md = read_model_description(str(fmu))
    deps: dict[str, tuple[str, ...] | None] = {}
    for unknown in md.outputs:
        d = unknown.dependencies
        deps[unknown.variable.name] = None if d is None else tuple(v.name for v in d)
    variables = {
        v.name: Variable(v.name, v.type, v.causality, v.variability, v.valueReference,
                         deps.get(v.name) if v.causality == "output" else None,
                         _item_name(_items(v), _start(v.type, v.start)),
                         v.unit or (v.declaredType.unit if v.declaredType is not None
                                    else None), _items(v))
        for v in md.modelVariables
    }
    return md, variables


def _enumeration_item(ctx: Context, key: str, v: Variable, value) -> str | int:
    """The name of the item ``value`` (a name or a value) of the Enumeration ``v``; a
    ScenarioError listing the allowed names if there is none (an FMU without declared items
    gets an integer as it is)."""
    if not v.items and isinstance(value, int) and not isinstance(value, bool):
        return value
    for item in v.items:
        if value == item.name or (not isinstance(value, bool) and value == item.value):
            return item.name
    names = [item.name for item in v.items]
    hint = closest(value, names) if isinstance(value, str) else ""
    raise ctx.error(key, f"{value!r} is not allowed{hint}; allowed: "
                         f"{', '.join(repr(n) for n in names)} (or their values "
                         f"{', '.join(str(item.value) for item in v.items)})")


def _type_ok(kind: str, value) -> bool:
    if kind == "Real":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind in ("Integer", "Enumeration"):
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "Boolean":
        return isinstance(value, bool)
    if kind == "String":
        return isinstance(value, str)
    return False


def _component_fmu(ctx: Context, name: str, raw: dict, types: ComponentTypes,
                   resolver: FmuResolver | None) -> Path:
    """The FMU of a component table: its ``fmu`` path, else the FMU of its ``type``; with a
    ``resolver``, ``resolver(name, raw)`` for either."""
    key = f"components.{name}"
    ctype = raw.get("type")
    if ctype is not None and ctype not in types:
        allowed = ", ".join(repr(t) for t in types) or "none (give 'fmu', a path)"
        raise ctx.error(f"{key}.type", f"{ctype!r} is not allowed{closest(str(ctype), types)}; "
                                       f"allowed: {allowed}")
    if "fmu" in raw:
        if not isinstance(raw["fmu"], str):
            raise ctx.error(f"{key}.fmu", f"expected a path string, got {raw['fmu']!r}")
        fmu = (ctx.path.parent / raw["fmu"]).resolve() if resolver is None else \
            resolver(name, raw)
        if fmu.is_dir():
            raise ctx.error(f"{key}.fmu", f"{fmu} is a directory; allowed: an FMU file (the "
                                          ".fmu archive, not an unpacked folder)")
        if not fmu.exists():
            raise ctx.error(f"{key}.fmu", f"FMU file {fmu} does not exist")
        if not fmu.is_file():
            raise ctx.error(f"{key}.fmu", f"{fmu} is not a regular file (a device, a pipe or "
                                          "a socket); allowed: an FMU file")
        return fmu
    if ctype is None:
        if not types:
            raise ctx.error(key, "needs 'fmu' (a path)")
        raise ctx.error(key, "needs 'fmu' (a path) or 'type' (" +
                        " or ".join(repr(t) for t in types) + ")")
    return types[ctype]() if resolver is None else resolver(name, raw)


def _check_start(ctx: Context, key: str, start: dict, model_name: str,
                 variables: dict[str, Variable]) -> None:
    """ScenarioError naming the first start value that is not allowed; an Enumeration's value
    becomes its item's name in ``start``."""
    settable = [n for n, v in variables.items() if v.causality in ("parameter", "input")]
    for var, value in start.items():
        vkey = f"{key}.start.{var}"
        if var not in variables:
            raise ctx.error(vkey, f"{model_name} has no variable {var!r}"
                                  f"{closest(var, settable)}")
        v = variables[var]
        if v.causality not in ("parameter", "input"):
            raise ctx.error(vkey, f"{var!r} is an {v.causality}; start values are allowed for "
                                  "parameters and inputs only")
        if v.type == "Enumeration":
            start[var] = _enumeration_item(ctx, vkey, v, value)
            continue
        check_value(ctx, vkey, v, value)


def check_value(ctx: Context, key: str, v: Variable, value) -> None:
    """``value`` (at ``key``) has the type of the variable ``v``, is not nan and fits an FMI
    Integer; the FMU checks its own range."""
    if not _type_ok(v.type, value):
        raise ctx.error(key, f"{value!r} has the wrong type: {v.name} is {v.type}, "
                             f"expected {_PY_TYPES.get(v.type, v.type)}")
    if v.type == "Real" and math.isnan(value):
        raise ctx.error(key, f"nan is not allowed: {v.name} needs a number (inf and -inf are "
                             "passed on to the FMU, which checks its own range)")
    if v.type in ("Integer", "Enumeration") and not INT32_MIN <= value <= INT32_MAX:
        raise ctx.error(key, f"{value!r} is out of range: an FMI Integer is in "
                             f"[{INT32_MIN}, {INT32_MAX}]")


def load_component(ctx: Context, name: str, raw, types: ComponentTypes,
                    resolver: FmuResolver | None) -> Component:
    key = f"components.{name}"
    raw = table_of(ctx, raw, key)
    check_keys(ctx, raw, _COMPONENT_KEYS, key + ".")
    fmu = _component_fmu(ctx, name, raw, types, resolver)
    try:
        md, variables = read_variables(fmu)
    except Exception as exc:  # noqa: BLE001 - any unreadable FMU is a scenario error
        raise ctx.error(f"{key}.fmu", f"{fmu} is not a valid FMU ({type(exc).__name__}: "
                                      f"{' '.join(str(exc).split())})") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise ctx.error(f"{key}.fmu", f"{fmu}: FMI {md.fmiVersion} without FMI 2.0 "
                                      "co-simulation; allowed: FMI 2.0 co-simulation FMUs")
    start = dict(table_of(ctx, raw.get("start", {}), f"{key}.start"))
    _check_start(ctx, key, start, md.modelName, variables)
    multiple = raw.get("step_multiple", 1)
    if isinstance(multiple, bool) or not isinstance(multiple, int) or multiple < 1:
        raise ctx.error(f"{key}.step_multiple", f"{multiple!r} is not allowed; allowed: an "
                                                "integer >= 1")
    return Component(name=name, fmu=fmu, type=raw.get("type"), start=start,
                     step_multiple=multiple, model_name=md.modelName,
                     model_identifier=md.coSimulation.modelIdentifier, guid=md.guid,
                     variables=variables,
                     base_units={u.name: BaseUnit(*(getattr(u.baseUnit, f)
                                                    for f in BaseUnit._fields))
                                 for u in md.unitDefinitions if u.baseUnit is not None})
