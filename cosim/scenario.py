"""Co-simulation scenarios: TOML files loaded into validated dataclasses.

A scenario file::

    description = "one line shown by 'bikefmu run --list'"

    [components.plant]
    type = "plant"                  # "plant" | "controller" | "native_controller" | "native_plant"
    # fmu = "other/BicyclePlant.fmu" # or any FMI 2.0 co-simulation FMU (relative to this file)
    start = { theta0 = 0.02, gyro_drift = 0.03 }  # parameters / start values
    step_multiple = 1               # steps every N communication steps (multi-rate)

    [[connections]]
    from = "plant.theta_measured"
    to = "controller.theta_measured"
    delay = 0.02                    # seconds, or: delay_steps = 2 (steps of the receiver)

    [experiment]
    start = 0.0
    stop = 10.0
    step = 0.01                     # communication step h (s)
    coupling = "feedthrough"        # "feedthrough" | "jacobi" | "gauss-seidel"
    order = ["controller", "plant"] # gauss-seidel only (default: declaration order)

    [outputs]
    variables = ["plant.theta", "controller.intercept"]  # default: every input and output
    csv = "run.csv"                 # default: <scenario name>.csv
    plot = "run.png"                # default: <scenario name>.png

``load_scenario(path, overrides)`` applies ``overrides`` ({dotted key: value}, e.g.
``{"experiment.step": 0.01, "components.controller.start.c1": -3}``; list items by index,
``connections.0.delay``) to the file's table, then validates everything against the FMUs'
``modelDescription.xml`` before anything runs.  Every problem raises :class:`ScenarioError`
(a ValueError) naming the file, the key and what is allowed.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy import read_model_description

COUPLINGS = ("feedthrough", "jacobi", "gauss-seidel")
TYPES = {"plant": "BicyclePlant", "controller": "SteeringController",
         "native_controller": "SteeringControllerNative", "native_plant": "BicyclePlantNative"}

_TOP_KEYS = ("description", "components", "connections", "experiment", "outputs")
_COMPONENT_KEYS = ("type", "fmu", "start", "step_multiple")
_CONNECTION_KEYS = ("from", "to", "delay", "delay_steps")
_EXPERIMENT_KEYS = ("start", "stop", "step", "coupling", "order")
_OUTPUT_KEYS = ("variables", "csv", "plot")
#: relative tolerance when checking that times are multiples of a step
_MULTIPLE_RTOL = 1e-9


class ScenarioError(ValueError):
    """An invalid scenario file, key or value (the message names the file and the key)."""


@dataclass(frozen=True)
class Variable:
    """One FMU variable as declared in modelDescription.xml."""

    name: str
    type: str
    causality: str
    variability: str
    value_reference: int
    #: output only: names of the inputs it depends on directly (None: all inputs)
    dependencies: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Component:
    name: str
    fmu: Path
    type: str | None
    start: dict[str, Any]
    step_multiple: int
    model_name: str
    model_identifier: str
    guid: str
    variables: dict[str, Variable] = field(repr=False)

    def inputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "input"]

    def outputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "output"]

    def feedthrough(self, output: str) -> tuple[str, ...]:
        """The inputs that ``output`` depends on directly."""
        deps = self.variables[output].dependencies
        return tuple(self.inputs()) if deps is None else deps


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


@dataclass(frozen=True)
class Experiment:
    start: float
    stop: float
    step: float
    coupling: str
    order: tuple[str, ...]

    @property
    def n_steps(self) -> int:
        return round((self.stop - self.start) / self.step)


@dataclass(frozen=True)
class Outputs:
    variables: tuple[str, ...]
    csv: str | None
    plot: str | None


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


# --- helpers ---------------------------------------------------------------------------------

class _Ctx:
    def __init__(self, path: Path):
        self.path = path

    def error(self, key: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.path}: {key}: {problem}" if key else f"{self.path}: {problem}")


def _closest(name: str, candidates) -> str:
    matches = difflib.get_close_matches(name, list(candidates), n=3, cutoff=0.5)
    return f" (did you mean {', '.join(repr(m) for m in matches)}?)" if matches else ""


def _check_keys(ctx: _Ctx, table: dict, allowed, where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ctx.error(f"{where}{key}", f"unknown key{_closest(key, allowed)}; allowed: "
                                             f"{', '.join(allowed)}")


def _number(ctx: _Ctx, value, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ctx.error(key, f"{value!r} is not a finite number")
    return float(value)


def _table(ctx: _Ctx, value, key: str) -> dict:
    if not isinstance(value, dict):
        raise ctx.error(key, f"expected a table, got {value!r}")
    return value


def apply_overrides(table: dict, overrides: dict[str, Any], ctx: _Ctx) -> dict:
    """Set each dotted key of ``overrides`` in the nested ``table`` (in place; returned)."""
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        if not all(parts):
            raise ctx.error(dotted, "bad override key (expected dotted names like experiment.step)")
        node: Any = table
        for i, part in enumerate(parts[:-1]):
            where = ".".join(parts[:i + 1])
            if isinstance(node, list):
                try:
                    node = node[int(part)]
                except (ValueError, IndexError):
                    raise ctx.error(where, f"override: no list item {part!r} "
                                           f"(0..{len(node) - 1})") from None
            elif isinstance(node, dict):
                node = node.setdefault(part, {})
            else:
                raise ctx.error(where, f"override: {'.'.join(parts[:i])} is not a table")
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


def read_variables(fmu: Path) -> tuple[Any, dict[str, Variable]]:
    """(model description, {name: Variable}) of an FMI 2.0 co-simulation FMU."""
    md = read_model_description(str(fmu))
    deps: dict[str, tuple[str, ...] | None] = {}
    for unknown in md.outputs:
        d = unknown.dependencies
        deps[unknown.variable.name] = None if d is None else tuple(v.name for v in d)
    variables = {
        v.name: Variable(v.name, v.type, v.causality, v.variability, v.valueReference,
                         deps.get(v.name) if v.causality == "output" else None)
        for v in md.modelVariables
    }
    return md, variables


_PY_TYPES = {"Real": "a number", "Integer": "an integer", "Boolean": "true or false",
             "String": "a string", "Enumeration": "an integer"}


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


def _load_component(ctx: _Ctx, name: str, raw) -> Component:
    key = f"components.{name}"
    raw = _table(ctx, raw, key)
    _check_keys(ctx, raw, _COMPONENT_KEYS, key + ".")
    ctype = raw.get("type")
    if ctype is not None and ctype not in TYPES:
        raise ctx.error(f"{key}.type", f"{ctype!r} is not allowed{_closest(str(ctype), TYPES)}; "
                                       f"allowed: {', '.join(repr(t) for t in TYPES)}")
    if "fmu" in raw:
        if not isinstance(raw["fmu"], str):
            raise ctx.error(f"{key}.fmu", f"expected a path string, got {raw['fmu']!r}")
        fmu = (ctx.path.parent / raw["fmu"]).resolve()
        if not fmu.is_file():
            raise ctx.error(f"{key}.fmu", f"FMU file {fmu} does not exist")
    elif ctype is None:
        raise ctx.error(key, "needs 'fmu' (a path) or 'type' (" +
                        " or ".join(repr(t) for t in TYPES) + ")")
    else:
        from cosim.fmus import project_fmu
        fmu = project_fmu(TYPES[ctype])
    try:
        md, variables = read_variables(fmu)
    except Exception as exc:  # noqa: BLE001 - any unreadable FMU is a scenario error
        raise ctx.error(f"{key}.fmu", f"{fmu} is not a valid FMU ({type(exc).__name__}: "
                                      f"{' '.join(str(exc).split())})") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise ctx.error(f"{key}.fmu", f"{fmu}: FMI {md.fmiVersion} without FMI 2.0 "
                                      "co-simulation; allowed: FMI 2.0 co-simulation FMUs")
    start = dict(_table(ctx, raw.get("start", {}), f"{key}.start"))
    for var, value in start.items():
        vkey = f"{key}.start.{var}"
        settable = [n for n, v in variables.items() if v.causality in ("parameter", "input")]
        if var not in variables:
            raise ctx.error(vkey, f"{md.modelName} has no variable {var!r}"
                                  f"{_closest(var, settable)}")
        v = variables[var]
        if v.causality not in ("parameter", "input"):
            raise ctx.error(vkey, f"{var!r} is an {v.causality}; start values are allowed for "
                                  "parameters and inputs only")
        if not _type_ok(v.type, value) or (v.type == "Real" and not math.isfinite(value)):
            raise ctx.error(vkey, f"{value!r} has the wrong type: {var} is {v.type}, "
                                  f"expected {_PY_TYPES.get(v.type, v.type)}")
    multiple = raw.get("step_multiple", 1)
    if isinstance(multiple, bool) or not isinstance(multiple, int) or multiple < 1:
        raise ctx.error(f"{key}.step_multiple", f"{multiple!r} is not allowed; allowed: an "
                                                "integer >= 1")
    return Component(name=name, fmu=fmu, type=ctype, start=start, step_multiple=multiple,
                     model_name=md.modelName,
                     model_identifier=md.coSimulation.modelIdentifier, guid=md.guid, variables=variables)


def _endpoint(ctx: _Ctx, key: str, text, components: dict[str, Component]) -> tuple[str, str]:
    if not isinstance(text, str) or text.count(".") < 1:
        raise ctx.error(key, f"{text!r} is not 'component.variable'")
    comp, var = text.split(".", 1)
    if comp not in components:
        raise ctx.error(key, f"unknown component {comp!r}{_closest(comp, components)}; "
                             f"components: {', '.join(components)}")
    if var not in components[comp].variables:
        raise ctx.error(key, f"{comp} ({components[comp].model_name}) has no variable {var!r}"
                             f"{_closest(var, components[comp].variables)}")
    return comp, var


def _nearest_multiples(value: float, unit: float) -> str:
    lo = math.floor(value / unit) * unit
    return f"{lo!r} or {lo + unit!r}" if lo > 0 else f"0.0 or {unit!r}"


def _nearest_stops(start: float, span: float, unit: float) -> str:
    lo = max(math.floor(span / unit), 1)
    return f"{start + lo * unit!r} or {start + (lo + 1) * unit!r}"


def _load_connection(ctx: _Ctx, i: int, raw, components, step: float) -> Connection:
    key = f"connections[{i}]"
    raw = _table(ctx, raw, key)
    _check_keys(ctx, raw, _CONNECTION_KEYS, key + ".")
    for k in ("from", "to"):
        if k not in raw:
            raise ctx.error(f"{key}.{k}", "missing")
    src, src_var = _endpoint(ctx, f"{key}.from", raw["from"], components)
    dst, dst_var = _endpoint(ctx, f"{key}.to", raw["to"], components)
    sv, dv = components[src].variables[src_var], components[dst].variables[dst_var]
    if sv.causality != "output":
        raise ctx.error(f"{key}.from", f"{raw['from']} is an {sv.causality}; 'from' must be an "
                                       f"output ({', '.join(components[src].outputs())})")
    if dv.causality != "input":
        raise ctx.error(f"{key}.to", f"{raw['to']} is an {dv.causality}; 'to' must be an input "
                                     f"({', '.join(components[dst].inputs())})")
    if sv.type != dv.type:
        raise ctx.error(key, f"type mismatch: {raw['from']} is {sv.type}, {raw['to']} is "
                             f"{dv.type}; both ends must have the same type")
    h_dst = step * components[dst].step_multiple
    if "delay" in raw and "delay_steps" in raw:
        raise ctx.error(key, "give 'delay' (seconds) or 'delay_steps', not both")
    if "delay_steps" in raw:
        n = raw["delay_steps"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ctx.error(f"{key}.delay_steps", f"{n!r} is not allowed; allowed: an integer "
                                                  ">= 0")
        delay = n * h_dst
    else:
        delay = _number(ctx, raw.get("delay", 0.0), f"{key}.delay")
        if delay < 0:
            raise ctx.error(f"{key}.delay", f"{delay!r} is negative; allowed: >= 0, a multiple "
                                            f"of the receiver's step {h_dst!r} s")
        n = round(delay / h_dst)
        if abs(n * h_dst - delay) > _MULTIPLE_RTOL * max(delay, h_dst):
            raise ctx.error(f"{key}.delay", f"{delay!r} s is not a multiple of the step of "
                                            f"{dst} ({h_dst!r} s); nearest valid values: "
                                            f"{_nearest_multiples(delay, h_dst)}")
    return Connection(src, src_var, dst, dst_var, float(delay), int(n))


def feedthrough_loop(components: dict[str, Component],
                     connections) -> list[Connection] | None:
    """A cycle of undelayed connections closed by direct feedthrough, or None."""
    conns = [c for c in connections if c.delay_steps == 0]
    # c1 -> c2 when c1 feeds an input that c2's source output depends on directly
    succ = {id(c1): [c2 for c2 in conns if c2.src == c1.dst and
                     c1.dst_var in components[c2.src].feedthrough(c2.src_var)] for c1 in conns}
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


def topological_connections(components, connections) -> list[Connection]:
    """Undelayed connections ordered so that each source's feedthrough inputs are set first."""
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


def _multiple_of(value: float, unit: float) -> bool:
    n = round(value / unit)
    return n >= 1 and abs(n * unit - value) <= _MULTIPLE_RTOL * max(abs(value), unit)


#: the shipped scenarios: the top-level scenarios/ directory, through the link cosim/scenarios
#: in a checkout and as the package data cosim/scenarios of an installed wheel
SCENARIO_DIR = (Path(__file__).resolve().parent / "scenarios").resolve()


def resolve_scenario(name: str) -> Path:
    """A scenario file path, or the shipped scenario `scenarios/NAME.toml` for a bare name."""
    path = Path(name)
    if path.exists() or path.suffix:
        return path
    shipped = SCENARIO_DIR / f"{name}.toml"
    return shipped if shipped.exists() else path


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read, override and validate a scenario file (module docstring)."""
    path = Path(path)
    ctx = _Ctx(path)
    overrides = dict(overrides or {})
    try:
        with path.open("rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file does not exist") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read scenario file: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML: {exc}") from None
    apply_overrides(raw, overrides, ctx)
    _check_keys(ctx, raw, _TOP_KEYS, "")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ctx.error("description", f"expected a string, got {description!r}")

    # experiment first: delays are checked against the step
    exp = _table(ctx, raw.get("experiment", {}), "experiment")
    _check_keys(ctx, exp, _EXPERIMENT_KEYS, "experiment.")
    t0 = _number(ctx, exp.get("start", 0.0), "experiment.start")
    if "stop" not in exp:
        raise ctx.error("experiment.stop", "missing (the stop time in s)")
    t1 = _number(ctx, exp["stop"], "experiment.stop")
    h = _number(ctx, exp.get("step", 0.01), "experiment.step")
    if h <= 0:
        raise ctx.error("experiment.step", f"{h!r} is not allowed; allowed: a step > 0 s")
    if t1 <= t0:
        raise ctx.error("experiment.stop", f"{t1!r} is not allowed; allowed: stop > start "
                                           f"({t0!r})")
    coupling = exp.get("coupling", "feedthrough")
    if coupling not in COUPLINGS:
        raise ctx.error("experiment.coupling", f"{coupling!r} is not allowed"
                                               f"{_closest(str(coupling), COUPLINGS)}; allowed: "
                                               f"{', '.join(repr(c) for c in COUPLINGS)}")

    comps_raw = _table(ctx, raw.get("components", {}), "components")
    if not comps_raw:
        raise ctx.error("components", "no components")
    components = {name: _load_component(ctx, name, c) for name, c in comps_raw.items()}

    span = t1 - t0
    for c in components.values():
        hc = h * c.step_multiple
        key = (f"components.{c.name}.step_multiple" if c.step_multiple > 1
               else "experiment.stop")
        if not _multiple_of(span, hc):
            raise ctx.error(key, f"stop - start = {span!r} s is not a multiple of the step of "
                                 f"{c.name} ({hc!r} s); nearest valid stop times: "
                                 f"{_nearest_stops(t0, span, hc)}")

    order_raw = exp.get("order", list(components))
    if "order" in exp and coupling != "gauss-seidel":
        raise ctx.error("experiment.order", "only allowed with coupling = 'gauss-seidel'")
    if not isinstance(order_raw, list) or sorted(map(str, order_raw)) != sorted(components):
        raise ctx.error("experiment.order", f"{order_raw!r} is not allowed; allowed: every "
                                            f"component exactly once ({', '.join(components)})")

    conns_raw = raw.get("connections", [])
    if not isinstance(conns_raw, list):
        raise ctx.error("connections", "expected an array of tables ([[connections]])")
    connections = tuple(_load_connection(ctx, i, c, components, h) for i, c in
                        enumerate(conns_raw))
    into: dict[tuple[str, str], int] = {}
    for i, c in enumerate(connections):
        if (c.dst, c.dst_var) in into:
            j = into[(c.dst, c.dst_var)]
            raise ctx.error(f"connections[{i}].to", f"{c.dst}.{c.dst_var} is already fed by "
                                                    f"connections[{j}] "
                                                    f"({connections[j].label}); an input "
                                                    "takes one connection")
        into[(c.dst, c.dst_var)] = i
    if coupling == "feedthrough":
        loop = feedthrough_loop(components, connections)
        if loop:
            names = " -> ".join(f"{c.src}.{c.src_var} -> {c.dst}.{c.dst_var}" for c in loop)
            raise ctx.error("connections", f"algebraic loop of direct feedthrough: {names}; "
                                           "break it with a delay or use coupling 'jacobi'")

    out = _table(ctx, raw.get("outputs", {}), "outputs")
    _check_keys(ctx, out, _OUTPUT_KEYS, "outputs.")
    if "variables" in out:
        if not isinstance(out["variables"], list):
            raise ctx.error("outputs.variables", "expected a list of 'component.variable'")
        variables = []
        for i, text in enumerate(out["variables"]):
            comp, var = _endpoint(ctx, f"outputs.variables[{i}]", text, components)
            if components[comp].variables[var].type not in ("Real", "Integer", "Boolean"):
                raise ctx.error(f"outputs.variables[{i}]", f"{text} is "
                                f"{components[comp].variables[var].type}; allowed: Real, "
                                "Integer or Boolean variables")
            variables.append(f"{comp}.{var}")
    else:
        variables = [f"{c.name}.{n}" for c in components.values()
                     for n, v in c.variables.items()
                     if v.causality in ("input", "output")
                     and v.type in ("Real", "Integer", "Boolean")]
    for k in ("csv", "plot"):
        if k in out and not isinstance(out[k], str):
            raise ctx.error(f"outputs.{k}", f"expected a path string, got {out[k]!r}")

    return Scenario(
        path=path.resolve(), name=path.stem, description=description, components=components,
        connections=connections,
        experiment=Experiment(t0, t1, h, coupling, tuple(order_raw)),
        outputs=Outputs(tuple(variables), out.get("csv"), out.get("plot")),
        overrides=overrides,
    )
