"""Checks of the values of a scenario's tables; every error names the file and the dotted key.

Also :func:`apply_overrides`, which sets dotted keys in a scenario's table.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Any

from cosim.engine.model import Component, ScenarioError


class Context:
    """The scenario file being loaded: makes the errors that name it."""

    def __init__(self, path: Path):
        self.path = path

    def error(self, key: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.path}: {key}: {problem}" if key else f"{self.path}: {problem}")


def closest(name: str, candidates) -> str:
    """A hint naming the candidates close to ``name`` (`` (did you mean 'a'?)``), or ""."""
    matches = difflib.get_close_matches(name, list(candidates), n=3, cutoff=0.5)
    return f" (did you mean {', '.join(repr(m) for m in matches)}?)" if matches else ""


def check_keys(ctx: Context, table: dict, allowed, where: str) -> None:
    """Every key of ``table`` is in ``allowed`` (``where``: the table's dotted prefix)."""
    for key in table:
        if key not in allowed:
            raise ctx.error(f"{where}{key}", f"unknown key{closest(key, allowed)}; allowed: "
                                             f"{', '.join(allowed)}")


def number(ctx: Context, value, key: str) -> float:
    """``value`` as a finite float (not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ctx.error(key, f"{value!r} is not a finite number")
    return float(value)


def endpoint(ctx: Context, key: str, text, components: dict[str, Component]) -> tuple[str, str]:
    """(component, variable) of the text ``component.variable`` at ``key``: a variable of a
    component of ``components``."""
    if not isinstance(text, str) or text.count(".") < 1:
        raise ctx.error(key, f"{text!r} is not 'component.variable'")
    comp, var = text.split(".", 1)
    if comp not in components:
        raise ctx.error(key, f"unknown component {comp!r}{closest(comp, components)}; "
                             f"components: {', '.join(components)}")
    if var not in components[comp].variables:
        raise ctx.error(key, f"{comp} ({components[comp].model_name}) has no variable {var!r}"
                             f"{closest(var, components[comp].variables)}")
    return comp, var


def table_of(ctx: Context, value, key: str) -> dict:
    """``value``, which must be a table."""
    if not isinstance(value, dict):
        raise ctx.error(key, f"expected a table, got {value!r}")
    return value


def _child(ctx: Context, node: Any, part: str, parts: list[str], i: int) -> Any:
    """The item ``part`` of the list or table ``node`` (a table is created if missing)."""
    where = ".".join(parts[:i + 1])
    if isinstance(node, list):
        try:
            return node[int(part)]
        except (ValueError, IndexError):
            raise ctx.error(where, f"override: no list item {part!r} "
                                   f"(0..{len(node) - 1})") from None
    if isinstance(node, dict):
        return node.setdefault(part, {})
    raise ctx.error(where, f"override: {'.'.join(parts[:i])} is not a table")


def apply_overrides(table: dict, overrides: dict[str, Any], ctx: Context) -> dict:
    """Set each dotted key of ``overrides`` in the nested ``table`` (in place; returned)."""
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        if not all(parts):
            raise ctx.error(dotted, "bad override key (expected dotted names like experiment.step)")
        node: Any = table
        for i, part in enumerate(parts[:-1]):
            node = _child(ctx, node, part, parts, i)
        last = parts[-1]
        if isinstance(node, list):
            try:
                node[int(last)] = value
            except (ValueError, IndexError):
                raise ctx.error(dotted, f"override: no list item {last!r}") from None
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ctx.error(dotted, "override: parent is not a table")
    return table
