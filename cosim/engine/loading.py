"""Co-simulation scenarios: TOML files loaded into validated records (:mod:`cosim.engine.model`).

A scenario file::

    description = "one line shown by 'bikefmu run --list'"

    [components.plant]
    type = "plant"                  # a component type of ``component_types``, or:
    # fmu = "other/BicyclePlant.fmu" # any FMI 2.0 co-simulation FMU (relative to this file)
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
    stop_when = ["plant.done"]      # Boolean outputs: the run stops once one is true after
                                    # its component's step (default: none)

    [outputs]
    variables = ["plant.theta", "controller.intercept"]  # default: every input and output
    csv = "run.csv"                 # default: <scenario name>.csv
    plot = "run.png"                # default: <scenario name>.png

    [[events]]                      # default: none (cosim.engine.events)
    at = 5.0                        # a communication point (s)
    set = { "plant.gyro_drift" = -0.02 }  # tunable parameters, unconnected inputs

``load_scenario(path, overrides, component_types)`` applies ``overrides`` ({dotted key: value},
e.g. ``{"experiment.step": 0.01, "components.controller.start.c1": -3}``; list items by index,
``connections.0.delay``) to the file's table, then validates everything against the FMUs'
``modelDescription.xml`` before anything runs.  ``component_types`` maps each allowed
``type`` to a function of no argument returning the FMU's path (called only for the types the
scenario uses).  ``load_scenario_text(text, path, ...)`` does the same for the TOML text of a
scenario file.  With an ``fmu_resolver`` (:data:`FmuResolver`), every component's FMU, by
``type`` or ``fmu`` alike, is ``fmu_resolver(name, table)`` once the component's table (after
the overrides) has passed the usual checks: the FMU files of another machine replaced by local
copies.  Every problem raises :class:`~cosim.engine.model.ScenarioError` (a ValueError) naming
the file, the key and what is allowed.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path, PurePath
from typing import Any

from cosim.engine.checks import (
    Context,
    apply_overrides,
    check_keys,
    closest,
    endpoint,
    number,
    table_of,
)
from cosim.engine.components import ComponentTypes, FmuResolver, load_component
from cosim.engine.events import load_events
from cosim.engine.graph import feedthrough_loop
from cosim.engine.model import (
    COUPLINGS,
    Component,
    Connection,
    Experiment,
    Outputs,
    Scenario,
    ScenarioError,
    StopRule,
)

_TOP_KEYS = ("description", "components", "connections", "experiment", "outputs", "events")
#: the most communication steps of a run
MAX_STEPS = 10**9
_CONNECTION_KEYS = ("from", "to", "delay", "delay_steps")
_EXPERIMENT_KEYS = ("start", "stop", "step", "coupling", "order", "stop_when")
_OUTPUT_KEYS = ("variables", "csv", "plot")
#: relative tolerance when checking that times are multiples of a step
_MULTIPLE_RTOL = 1e-9


def _nearest_multiples(value: float, unit: float) -> str:
    lo = math.floor(value / unit) * unit
    return f"{lo!r} or {lo + unit!r}" if lo > 0 else f"0.0 or {unit!r}"


def _nearest_stops(start: float, span: float, unit: float) -> str:
    lo = max(math.floor(span / unit), 1)
    return f"{start + lo * unit!r} or {start + (lo + 1) * unit!r}"


def _multiple_of(value: float, unit: float) -> bool:
    n = round(value / unit)
    return n >= 1 and abs(n * unit - value) <= _MULTIPLE_RTOL * max(abs(value), unit)


def _delay(ctx: Context, key: str, raw: dict, dst: str, h_dst: float,
           span: float) -> tuple[float, int]:
    """(delay in s, in receiver steps) of a connection table; at most the run's length
    ``span`` (s): a longer delay line would hold values no input ever gets."""
    if "delay" in raw and "delay_steps" in raw:
        raise ctx.error(key, "give 'delay' (seconds) or 'delay_steps', not both")
    most = round(span / h_dst)
    if "delay_steps" in raw:
        n = raw["delay_steps"]
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= most:
            raise ctx.error(f"{key}.delay_steps", f"{n!r} is not allowed; allowed: an integer "
                                                  f"from 0 to {most} (the run's {span!r} s in "
                                                  f"steps of {dst}, {h_dst!r} s)")
        return n * h_dst, n
    delay = number(ctx, raw.get("delay", 0.0), f"{key}.delay")
    if not 0 <= delay <= span * (1 + _MULTIPLE_RTOL):
        raise ctx.error(f"{key}.delay", f"{delay!r} s is not allowed; allowed: from 0 to the "
                                        f"run's length {span!r} s, a multiple of the "
                                        f"receiver's step {h_dst!r} s")
    n = round(delay / h_dst)
    if abs(n * h_dst - delay) > _MULTIPLE_RTOL * max(delay, h_dst):
        raise ctx.error(f"{key}.delay", f"{delay!r} s is not a multiple of the step of "
                                        f"{dst} ({h_dst!r} s); nearest valid values: "
                                        f"{_nearest_multiples(delay, h_dst)}")
    return delay, n


def _load_connection(ctx: Context, i: int, raw, components, step: float,
                     span: float) -> Connection:
    key = f"connections[{i}]"
    raw = table_of(ctx, raw, key)
    check_keys(ctx, raw, _CONNECTION_KEYS, key + ".")
    for k in ("from", "to"):
        if k not in raw:
            raise ctx.error(f"{key}.{k}", "missing")
    src, src_var = endpoint(ctx, f"{key}.from", raw["from"], components)
    dst, dst_var = endpoint(ctx, f"{key}.to", raw["to"], components)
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
    delay, n = _delay(ctx, key, raw, dst, step * components[dst].step_multiple, span)
    return Connection(src, src_var, dst, dst_var, float(delay), int(n))


def _read_toml(path: Path) -> dict:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file does not exist") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read scenario file: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason})") from None


def _load_experiment(ctx: Context, raw: dict) -> dict:
    """The experiment table with start, stop, step and coupling checked (order: later)."""
    exp = table_of(ctx, raw.get("experiment", {}), "experiment")
    check_keys(ctx, exp, _EXPERIMENT_KEYS, "experiment.")
    t0 = number(ctx, exp.get("start", 0.0), "experiment.start")
    if "stop" not in exp:
        raise ctx.error("experiment.stop", "missing (the stop time in s)")
    t1 = number(ctx, exp["stop"], "experiment.stop")
    h = number(ctx, exp.get("step", 0.01), "experiment.step")
    if h <= 0:
        raise ctx.error("experiment.step", f"{h!r} is not allowed; allowed: a step > 0 s")
    if t1 <= t0:
        raise ctx.error("experiment.stop", f"{t1!r} is not allowed; allowed: stop > start "
                                           f"({t0!r})")
    steps = (t1 - t0) / h
    if not steps <= MAX_STEPS:
        raise ctx.error("experiment.step", f"{h!r} s gives {steps:.3g} communication steps from "
                                           f"{t0!r} to {t1!r} s; allowed: at most {MAX_STEPS:.0e} "
                                           "(a larger step or a shorter run)")
    coupling = exp.get("coupling", "feedthrough")
    if coupling not in COUPLINGS:
        raise ctx.error("experiment.coupling", f"{coupling!r} is not allowed"
                                               f"{closest(str(coupling), COUPLINGS)}; allowed: "
                                               f"{', '.join(repr(c) for c in COUPLINGS)}")
    return {**exp, "start": t0, "stop": t1, "step": h, "coupling": coupling}


def _check_grid(ctx: Context, exp: dict, components: dict[str, Component]) -> None:
    """stop - start is a multiple of every component's step."""
    t0, h = exp["start"], exp["step"]
    span = exp["stop"] - t0
    for c in components.values():
        hc = h * c.step_multiple
        key = (f"components.{c.name}.step_multiple" if c.step_multiple > 1
               else "experiment.stop")
        if not _multiple_of(span, hc):
            raise ctx.error(key, f"stop - start = {span!r} s is not a multiple of the step of "
                                 f"{c.name} ({hc!r} s); nearest valid stop times: "
                                 f"{_nearest_stops(t0, span, hc)}")


def _load_order(ctx: Context, exp: dict, components: dict[str, Component]) -> tuple[str, ...]:
    order = exp.get("order", list(components))
    if "order" in exp and exp["coupling"] != "gauss-seidel":
        raise ctx.error("experiment.order", "only allowed with coupling = 'gauss-seidel'")
    if not isinstance(order, list) or sorted(map(str, order)) != sorted(components):
        raise ctx.error("experiment.order", f"{order!r} is not allowed; allowed: every "
                                            f"component exactly once ({', '.join(components)})")
    return tuple(order)


def _load_stop_when(ctx: Context, exp: dict,
                    components: dict[str, Component]) -> tuple[StopRule, ...]:
    """``experiment.stop_when``: distinct Boolean outputs, as 'component.variable'."""
    items = exp.get("stop_when", [])
    if not isinstance(items, list):
        raise ctx.error("experiment.stop_when", f"{items!r} is not allowed; allowed: a list of "
                                                "'component.variable' Boolean outputs")
    rules: list[StopRule] = []
    for i, text in enumerate(items):
        key = f"experiment.stop_when[{i}]"
        rule = StopRule(*endpoint(ctx, key, text, components))
        v = components[rule.component].variables[rule.variable]
        if v.type != "Boolean" or v.causality != "output":
            booleans = [n for n, b in components[rule.component].variables.items()
                        if b.type == "Boolean" and b.causality == "output"]
            raise ctx.error(key, f"{text} is a {v.type} {v.causality}; allowed: a Boolean "
                                 f"output of {rule.component} ({', '.join(booleans) or 'none'})")
        if rule in rules:
            raise ctx.error(key, f"{text} is listed already; each variable once")
        rules.append(rule)
    return tuple(rules)


def _load_connections(ctx: Context, raw: dict, components: dict[str, Component],
                      exp: dict) -> tuple[Connection, ...]:
    conns_raw = raw.get("connections", [])
    if not isinstance(conns_raw, list):
        raise ctx.error("connections", "expected an array of tables ([[connections]])")
    span = exp["stop"] - exp["start"]
    connections = tuple(_load_connection(ctx, i, c, components, exp["step"], span)
                        for i, c in enumerate(conns_raw))
    into: dict[tuple[str, str], int] = {}
    for i, c in enumerate(connections):
        if (c.dst, c.dst_var) in into:
            j = into[(c.dst, c.dst_var)]
            raise ctx.error(f"connections[{i}].to", f"{c.dst}.{c.dst_var} is already fed by "
                                                    f"connections[{j}] "
                                                    f"({connections[j].label}); an input "
                                                    "takes one connection")
        into[(c.dst, c.dst_var)] = i
    if exp["coupling"] == "feedthrough":
        loop = feedthrough_loop(components, connections)
        if loop:
            names = " -> ".join(f"{c.src}.{c.src_var} -> {c.dst}.{c.dst_var}" for c in loop)
            raise ctx.error("connections", f"algebraic loop of direct feedthrough: {names}; "
                                           "break it with a delay or use coupling 'jacobi'")
    return connections


def _load_outputs(ctx: Context, raw: dict, components: dict[str, Component]) -> Outputs:
    out = table_of(ctx, raw.get("outputs", {}), "outputs")
    check_keys(ctx, out, _OUTPUT_KEYS, "outputs.")
    if "variables" in out:
        if not isinstance(out["variables"], list):
            raise ctx.error("outputs.variables", "expected a list of 'component.variable'")
        variables: dict[str, int] = {}  # {column: its index}, in order
        for i, text in enumerate(out["variables"]):
            comp, var = endpoint(ctx, f"outputs.variables[{i}]", text, components)
            if f"{comp}.{var}" in variables:
                raise ctx.error(f"outputs.variables[{i}]", f"{text} is listed already "
                                f"(outputs.variables[{variables[f'{comp}.{var}']}]); "
                                "each variable once")
            if components[comp].variables[var].type not in ("Real", "Integer", "Boolean"):
                raise ctx.error(f"outputs.variables[{i}]", f"{text} is "
                                f"{components[comp].variables[var].type}; allowed: Real, "
                                "Integer or Boolean variables")
            variables[f"{comp}.{var}"] = i
    else:
        variables = [f"{c.name}.{n}" for c in components.values()
                     for n, v in c.variables.items()
                     if v.causality in ("input", "output")
                     and v.type in ("Real", "Integer", "Boolean")]
    for k, suffix in (("csv", ".csv"), ("plot", ".png")):
        if k not in out:
            continue
        if not isinstance(out[k], str):
            raise ctx.error(f"outputs.{k}", f"expected a path string, got {out[k]!r}")
        name = PurePath(out[k])
        if name.is_absolute() or ".." in name.parts or not name.parts:
            raise ctx.error(f"outputs.{k}", f"{out[k]!r} is not allowed: a file name relative to "
                                            "the output directory, without '..'")
        if name.suffix.lower() != suffix:
            raise ctx.error(f"outputs.{k}", f"{out[k]!r} is not allowed: a {suffix} file")
    return Outputs(tuple(variables), out.get("csv"), out.get("plot"))


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None,
                  component_types: ComponentTypes | None = None,
                  fmu_resolver: FmuResolver | None = None) -> Scenario:
    """Read, override and validate a scenario file (module docstring)."""
    path = Path(path)
    return _scenario(_read_toml(path), path, dict(overrides or {}), component_types or {},
                     fmu_resolver)


def load_scenario_text(text: str, path: str | Path, overrides: dict[str, Any] | None = None,
                       component_types: ComponentTypes | None = None,
                       fmu_resolver: FmuResolver | None = None) -> Scenario:
    """As :func:`load_scenario` for the TOML ``text`` of a scenario file; ``path`` names it in
    messages and in ``Scenario.path``/``name`` (no file is read from it) and relative ``fmu``
    paths are relative to its directory (without an ``fmu_resolver``)."""
    path = Path(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML: {exc}") from None
    return _scenario(raw, path, dict(overrides or {}), component_types or {}, fmu_resolver)


def _scenario(raw: dict, path: Path, overrides: dict[str, Any], types: ComponentTypes,
              resolver: FmuResolver | None) -> Scenario:
    """Override and validate the table ``raw`` of the scenario file ``path``."""
    ctx = Context(path)
    raw = apply_overrides(raw, overrides, ctx)
    check_keys(ctx, raw, _TOP_KEYS, "")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ctx.error("description", f"expected a string, got {description!r}")
    exp = _load_experiment(ctx, raw)  # first: delays are checked against the step
    comps_raw = table_of(ctx, raw.get("components", {}), "components")
    if not comps_raw:
        raise ctx.error("components", "no components")
    components = {name: load_component(ctx, name, c, types, resolver)
                  for name, c in comps_raw.items()}
    _check_grid(ctx, exp, components)
    order = _load_order(ctx, exp, components)
    connections = _load_connections(ctx, raw, components, exp)
    return Scenario(
        path=path.resolve(), name=path.stem, description=description, components=components,
        connections=connections,
        experiment=Experiment(exp["start"], exp["stop"], exp["step"], exp["coupling"], order,
                              _load_stop_when(ctx, exp, components)),
        outputs=_load_outputs(ctx, raw, components), overrides=overrides,
        events=load_events(ctx, raw.get("events", []), components, connections, exp["start"],
                           exp["stop"], exp["step"]),
    )
