"""The records of a co-simulation scenario, validated by :mod:`cosim.engine.loading`.

Times in s; a component's step is ``step_multiple`` times the communication step; a
connection's delay is a whole number of its receiver's steps.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from fmukit.errors import BikefmuError

#: the coupling schemes of ``experiment.coupling`` (:mod:`cosim.engine.coupling`)
COUPLINGS = ("feedthrough", "jacobi", "gauss-seidel")


class ScenarioError(BikefmuError, ValueError):
    """An invalid scenario file, key or value (the message names the file and the key)."""


class RunFailure(BikefmuError):
    """What stops a run: ``reason`` (one line) and ``time`` (s), the failure's time."""

    def __init__(self, reason: str, time: float):
        super().__init__(reason)
        self.reason, self.time = reason, time


class Item(NamedTuple):
    """An item of an Enumeration variable's declared type: its name and value."""

    name: str
    value: int


@dataclass(frozen=True)
class Variable:
    """One FMU variable as declared in modelDescription.xml.

    An Enumeration's start value (declared, and in a scenario's ``start``) is the name of its
    item; the FMU gets the item's value (:meth:`fmi_value`).
    """

    name: str
    type: str
    causality: str
    variability: str
    value_reference: int
    #: output only: names of the inputs it depends on directly (None: all inputs)
    dependencies: tuple[str, ...] | None = None
    #: the declared start value (float, int, bool or str by ``type``), None without one
    start: Any = None
    #: the declared unit (or its declared type's), None without one
    unit: str | None = None
    #: Enumeration only: the items of its declared type
    items: tuple[Item, ...] = ()

    def fmi_value(self, value: Any) -> Any:
        """``value`` as the FMU takes it: an Enumeration's item name as the item's value."""
        if self.type == "Enumeration" and isinstance(value, str):
            return next(item.value for item in self.items if item.name == value)
        return value


class BaseUnit(NamedTuple):
    """A unit's BaseUnit in modelDescription.xml: the SI exponents, ``factor`` and
    ``offset`` (value in the base unit = factor * value + offset)."""

    kg: int = 0
    m: int = 0
    s: int = 0
    A: int = 0
    K: int = 0
    mol: int = 0
    cd: int = 0
    rad: int = 0
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Component:
    """One FMU of a scenario; ``type`` is the component type it was given by, if any."""

    name: str
    fmu: Path
    type: str | None
    start: dict[str, Any]
    step_multiple: int
    model_name: str
    model_identifier: str
    guid: str
    variables: dict[str, Variable] = field(repr=False)
    #: unit name -> its BaseUnit, for the units of modelDescription.xml's UnitDefinitions
    #: that declare one
    base_units: dict[str, BaseUnit] = field(default_factory=dict, repr=False)

    @functools.cached_property
    def _inputs(self) -> tuple[str, ...]:
        """The input names, found once (an FMU may have tens of thousands of variables)."""
        return tuple(n for n, v in self.variables.items() if v.causality == "input")

    def inputs(self) -> list[str]:
        return list(self._inputs)

    def outputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "output"]

    def feedthrough(self, output: str) -> tuple[str, ...]:
        """The inputs that ``output`` depends on directly."""
        deps = self.variables[output].dependencies
        return self._inputs if deps is None else deps


@dataclass(frozen=True)
class Connection:
    src: str
    src_var: str
    dst: str
    dst_var: str
    #: delay in seconds (a multiple of the receiver's step) and in receiver steps
    delay: float = 0.0
    delay_steps: int = 0

    @property
    def label(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


class StopRule(NamedTuple):
    """``experiment.stop_when`` item: the run stops once this Boolean output is true after
    a step of its component."""

    component: str
    variable: str


@dataclass(frozen=True)
class Experiment:
    start: float
    stop: float
    step: float
    coupling: str
    order: tuple[str, ...]
    stop_when: tuple[StopRule, ...] = ()

    def stop_variables(self, component: str) -> tuple[str, ...]:
        """The variables of the stop rules of ``component``, in the scenario's order."""
        return tuple(r.variable for r in self.stop_when if r.component == component)

    @property
    def n_steps(self) -> int:
        return round((self.stop - self.start) / self.step)


@dataclass(frozen=True)
class Outputs:
    variables: tuple[str, ...]
    csv: str | None
    plot: str | None


class Setting(NamedTuple):
    """One value an event sets: ``component.variable = value``."""

    component: str
    variable: str
    value: Any


@dataclass(frozen=True)
class Event:
    """``events[index]``: at the communication point ``k`` (``at``: its time as given, s),
    before its exchange, the ``settings`` are set, in order (:mod:`cosim.engine.events`)."""

    index: int
    at: float
    k: int
    settings: tuple[Setting, ...]

    def __str__(self) -> str:
        values = ", ".join(f"{s.component}.{s.variable} = {s.value!r}" for s in self.settings)
        return f"t = {self.at!r} s: {values}"


@dataclass(frozen=True)
class Scenario:
    path: Path
    name: str
    description: str
    components: dict[str, Component]
    connections: tuple[Connection, ...]
    experiment: Experiment
    outputs: Outputs
    overrides: dict[str, Any]
    #: ``[[events]]``, by time (those of one time in file order)
    events: tuple[Event, ...] = ()
