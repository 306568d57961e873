"""The C variable table of BicyclePlantNative.fmu, generated from the Python plant's variables.

``plant_variables(model_description, params)`` returns ``{file name: text}`` of
``plant_variables.h`` and ``plant_variables.c`` (written into the native FMU's ``sources/`` at
build time, never kept by hand), from:

* the Python plant FMU's ``modelDescription.xml``: every variable's name and value reference,
  the start values of the String and Integer parameters;
* ``fmu_plant/bikefmu_bicycle_plant.py``: the input order (that of ``plant_model.h``) and start
  values, the state index of each state output (``_STATE_INDEX``), the mode and integrator
  names, the seed range, and for each non-physical Real parameter of ``_OTHER_PARAMETERS`` its
  default, unit, allowed-range text and check, translated from the Python source into a C
  predicate (``Predicate``: ``_finite(v)``, comparisons, chains, ``and``/``or``/``not``,
  numbers and constant expressions such as ``math.pi / 2``; anything else is a
  ``TableError``);
* ``params``: the physical parameter set the Python FMU was built with (its defaults), and
  ``fmu_plant.params.FIELD_INFO``: their keys and units (of their messages).

The Real start values are the Python plant's own doubles, so both FMUs start from the same
values.
"""

from __future__ import annotations

import ast
import inspect
import json
import math
import operator
from dataclasses import dataclass
from xml.etree import ElementTree as ET

from fmu_plant import bikefmu_bicycle_plant as slave
from fmu_plant.params import FIELD_INFO, BicycleParameters

#: the input order of plant_model.h (u[0..3])
PLANT_INPUTS = ("steer_command", "wheel_speed_command", "steer_torque_input", "drive_torque")
#: the modes of plant_model.h (PLANT_SERVO, PLANT_TORQUE)
PLANT_MODES = ("servo", "torque")
HEADER = "plant_variables.h"
SOURCE = "plant_variables.c"

_COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
            ast.NotEq: "!="}
_BOOL = {ast.And: " && ", ast.Or: " || "}
_ARITHMETIC = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
               ast.Div: operator.truediv}


class TableError(ValueError):
    """The Python plant's tables cannot be turned into C (the message says what)."""


@dataclass(frozen=True)
class Variable:
    """One scalar variable of the Python plant's modelDescription.xml."""

    name: str
    value_reference: int
    type: str
    causality: str
    start: str | None


def c_double(value: float) -> str:
    """A C literal of the double (``repr`` reads back to the same double)."""
    if math.isnan(value):
        raise TableError("NaN has no C literal")
    if math.isinf(value):
        return "INFINITY" if value > 0 else "(-INFINITY)"
    return repr(float(value))


def c_string(text: str) -> str:
    if not text.isascii():
        raise TableError(f"non-ASCII text {text!r}")
    return json.dumps(text)


def c_name(name: str) -> str:
    return name.upper()


class Predicate:
    """C of a check of ``_OTHER_PARAMETERS`` (``_finite`` or a one-argument lambda) on ``v``."""

    def __init__(self, name: str, node: ast.expr) -> None:
        self.name = name
        self.node = node
        self.arg = "v"

    def error(self, node: ast.AST, what: str) -> TableError:
        return TableError(f"check of {self.name} (bikefmu_bicycle_plant.py line "
                          f"{getattr(node, 'lineno', '?')}): {what} cannot be translated to C")

    def translate(self) -> str:
        node = self.node
        if isinstance(node, ast.Name) and node.id == "_finite":
            return "isfinite(v)"
        if not isinstance(node, ast.Lambda) or len(node.args.args) != 1 or node.args.defaults:
            raise self.error(node, "a check other than _finite or a one-argument lambda")
        self.arg = node.args.args[0].arg
        return self.condition(node.body)

    def condition(self, node: ast.expr) -> str:
        if isinstance(node, ast.BoolOp):
            return "(" + _BOOL[type(node.op)].join(self.condition(v) for v in node.values) + ")"
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return f"!{self.condition(node.operand)}"
        if isinstance(node, ast.Compare) and all(type(op) in _COMPARE for op in node.ops):
            operands = [node.left, *node.comparators]
            return "(" + " && ".join(
                f"{self.value(a)} {_COMPARE[type(op)]} {self.value(b)}"
                for a, op, b in zip(operands, node.ops, operands[1:])) + ")"
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id == "_finite" and len(node.args) == 1 and not node.keywords
                and self.is_arg(node.args[0])):
            return "isfinite(v)"
        raise self.error(node, ast.unparse(node))

    def is_arg(self, node: ast.expr) -> bool:
        return isinstance(node, ast.Name) and node.id == self.arg

    def value(self, node: ast.expr) -> str:
        return "v" if self.is_arg(node) else c_double(self.constant(node))

    def constant(self, node: ast.expr) -> float:
        """A constant operand evaluated as Python does: numbers, math.pi, math.inf, + - * /."""
        if isinstance(node, ast.Constant) and type(node.value) in (int, float):
            return float(node.value)
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id == "math" and node.attr in ("pi", "inf")):
            return getattr(math, node.attr)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -self.constant(node.operand)
        if isinstance(node, ast.BinOp) and type(node.op) in _ARITHMETIC:
            return _ARITHMETIC[type(node.op)](self.constant(node.left), self.constant(node.right))
        raise self.error(node, ast.unparse(node))


def _checks() -> dict[str, ast.expr]:
    """{parameter: the check's syntax tree} from the source of ``_OTHER_PARAMETERS``."""
    tree = ast.parse(inspect.getsource(slave))
    for node in tree.body:
        if isinstance(node, ast.AnnAssign | ast.Assign):
            targets = [node.target] if isinstance(node, ast.AnnAssign) else node.targets
            if any(isinstance(t, ast.Name) and t.id == "_OTHER_PARAMETERS" for t in targets):
                table = node.value
                break
    else:
        raise TableError("bikefmu_bicycle_plant.py defines no _OTHER_PARAMETERS")
    if not isinstance(table, ast.Dict):
        raise TableError("_OTHER_PARAMETERS is not a dict display")
    checks = {}
    for key, value in zip(table.keys, table.values):
        if not (isinstance(key, ast.Constant) and isinstance(value, ast.Tuple)
                and len(value.elts) == 5):
            raise TableError("_OTHER_PARAMETERS: an entry other than name: (5 items)")
        checks[key.value] = value.elts[3]
    if list(checks) != list(slave._OTHER_PARAMETERS):
        raise TableError("_OTHER_PARAMETERS: the source and the module differ")
    return checks


def variables(model_description: bytes) -> dict[str, Variable]:
    """{name: Variable} of a modelDescription.xml, in its order."""
    root = ET.fromstring(model_description)
    out = {}
    for sv in root.find("ModelVariables"):
        (typed,) = list(sv)
        out[sv.get("name")] = Variable(sv.get("name"), int(sv.get("valueReference")), typed.tag,
                                       sv.get("causality"), typed.get("start"))
    return out


def plant_variables(model_description: bytes, params: BicycleParameters) -> dict[str, str]:
    """{file name: text} of the generated C table (module doc)."""
    found = variables(model_description)
    defaults = params.to_dict()
    if tuple(slave.MODES) != PLANT_MODES:
        raise TableError(f"the plant's modes {slave.MODES} are not those of plant_model.h "
                         f"{PLANT_MODES}")
    if tuple(slave._INPUTS) != PLANT_INPUTS:
        raise TableError(f"the plant's inputs {tuple(slave._INPUTS)} are not those of "
                         f"plant_model.h {PLANT_INPUTS}")
    physical = [info.key for info in FIELD_INFO]
    units = {info.key: info.unit for info in FIELD_INFO}
    checks = _checks()
    others = list(slave._OTHER_PARAMETERS)
    expected = {*slave._INPUTS, *slave._OUTPUTS, "fallen", "mode", "integrator", "seed",
                *physical, *others}
    if set(found) != expected:
        raise TableError(f"modelDescription.xml variables differ from the plant's tables: "
                         f"{sorted(set(found) ^ expected)}")

    h = [f"/* {HEADER}: GENERATED by fmu_plant/native_table.py from the variables of the Python",
         " * plant FMU (modelDescription.xml) and the tables of fmu_plant/bikefmu_bicycle_plant.py;",
         " * do not edit. */", "#ifndef BIKEFMU_PLANT_VARIABLES_H",
         "#define BIKEFMU_PLANT_VARIABLES_H", "", "/* value references */"]
    h += [f"#define VR_{c_name(v.name)} {v.value_reference}u" for v in found.values()]
    h += ["", "typedef struct {", "    const char *name;", "    unsigned int value_reference;",
          "    double start;", "} RealVariable;", "",
          "/* the inputs, in the order of plant_model.h */",
          f"#define N_INPUTS {len(slave._INPUTS)}",
          "extern const RealVariable input_variables[N_INPUTS];", "",
          "/* the Real outputs; index: the state index (z), or -1 */",
          "typedef struct {", "    const char *name;", "    unsigned int value_reference;",
          "    int index;", "} RealOutput;", f"#define N_REAL_OUTPUTS {len(slave._OUTPUTS)}",
          "extern const RealOutput real_outputs[N_REAL_OUTPUTS];", "",
          "/* the Real parameters: the physical ones (BicycleParameters order), then the others;",
          " * unit: the unit of the messages; allowed and valid: the range (NULL for the physical",
          " * ones, validated as a set) */",
          f"#define N_PHYSICAL {len(physical)}",
          f"#define N_REAL_PARAMETERS {len(physical) + len(others)}"]
    h += [f"#define P_{c_name(name)} {i}" for i, name in enumerate(physical + others)]
    h += ["typedef struct {", "    const char *name;", "    unsigned int value_reference;",
          "    double start;", "    const char *unit;", "    const char *allowed;",
          "    int (*valid)(double v);", "} RealParameter;",
          "extern const RealParameter real_parameters[N_REAL_PARAMETERS];", "",
          "/* the String parameters mode and integrator: allowed values and start value */",
          f"#define N_MODES {len(slave.MODES)}", "extern const char *const mode_names[N_MODES];",
          f"#define MODE_START {c_string(found['mode'].start)}",
          f"#define N_INTEGRATORS {len(slave.INTEGRATORS)}",
          "extern const char *const integrator_names[N_INTEGRATORS];",
          f"#define INTEGRATOR_START {c_string(found['integrator'].start)}",
          f"#define INTEGRATOR_RK4 {slave.INTEGRATORS.index('rk4')}", "",
          "/* the Integer parameter seed */", f"#define SEED_START {int(found['seed'].start)}",
          f"#define SEED_MAX {slave.SEED_MAX}", "", "#endif", ""]

    c = [f"/* {SOURCE}: GENERATED by fmu_plant/native_table.py (see {HEADER}); do not edit. */",
         "#include <math.h>", "#include <stddef.h>", "", f'#include "{HEADER}"', ""]
    for name in others:
        c += [f"static int valid_{name}(double v)", "{",
              f"    return {Predicate(name, checks[name]).translate()};", "}", ""]
    c += ["const RealVariable input_variables[N_INPUTS] = {"]
    c += [f"    {{{c_string(n)}, VR_{c_name(n)}, {c_double(start)}}},"
          for n, (start, _, _) in slave._INPUTS.items()]
    c += ["};", "", "const RealOutput real_outputs[N_REAL_OUTPUTS] = {"]
    c += [f"    {{{c_string(n)}, VR_{c_name(n)}, {slave._STATE_INDEX.get(n, -1)}}},"
          for n in slave._OUTPUTS]
    c += ["};", "", "const RealParameter real_parameters[N_REAL_PARAMETERS] = {"]
    for name in physical:
        c.append(f"    {{{c_string(name)}, VR_{c_name(name)}, {c_double(defaults[name])}, "
                 f"{c_string(units[name])}, NULL, NULL}},")
    for name in others:
        start, unit, rule, _, _ = slave._OTHER_PARAMETERS[name]
        c.append(f"    {{{c_string(name)}, VR_{c_name(name)}, {c_double(start)}, "
                 f"{c_string(unit)}, {c_string(rule)}, valid_{name}}},")
    c += ["};", "",
          "const char *const mode_names[N_MODES] = {"
          + ", ".join(c_string(m) for m in slave.MODES) + "};",
          "const char *const integrator_names[N_INTEGRATORS] = {"
          + ", ".join(c_string(m) for m in slave.INTEGRATORS) + "};", ""]
    return {HEADER: "\n".join(h), SOURCE: "\n".join(c)}
