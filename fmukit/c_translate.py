"""Translate a restricted subset of Python into C99, statement by statement.

``Translator`` turns the syntax tree (``ast``) of one function into C: float arguments and
locals become ``double``, bool ones ``int``, every assignment a ``const double`` (one assignment
per name), ``if``/``else`` and ``return`` stay what they are, ``and``/``or``/``not`` become
``&&``/``||``/``!``, ``math.f`` becomes the C99 ``f`` of ``<math.h>``, and a call of one of the
``callees`` its C name (``prefix`` + name).  Anything else is refused with a
``TranslationError`` naming the function and line.  Floating-point constants are written with
``repr``, which C reads back to the same double, so the C computes what the Python computes,
bit for bit (compiled with ``-ffp-contract=off``).
"""

from __future__ import annotations

import ast
import inspect
import json
import math

from .errors import BikefmuError


class TranslationError(BikefmuError, ValueError):
    """Python outside the translatable subset (the message names the function and line)."""


def c_double(value: float) -> str:
    """A C literal of the double ``value`` (exact: ``repr`` round-trips through strtod)."""
    if math.isinf(value):
        return "INFINITY" if value > 0 else "(-INFINITY)"
    text = repr(float(value))
    if text == "nan":
        raise TranslationError("NaN has no C literal")
    return text


def c_string(text: str) -> str:
    """A C string literal of the ASCII ``text``."""
    if not text.isascii():
        raise TranslationError(f"non-ASCII text {text!r}")
    return json.dumps(text)


C_TYPES = {"float": "double", "bool": "int"}
MATH_FUNCTIONS = ("isfinite", "fabs", "copysign", "expm1", "log")
BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
           ast.NotEq: "!="}
BOOL = {ast.And: " && ", ast.Or: " || "}


class Translator:
    """C text of one function of the restricted subset (module docstring).

    ``prefix``: of the C names of the function and of the functions in ``callees`` it may
    call; ``static``: a file-local C function.
    """

    def __init__(self, function: ast.FunctionDef, prefix: str, callees: tuple[str, ...],
                 static: bool = False) -> None:
        self.fn = function
        self.prefix, self.callees, self.static = prefix, callees, static
        self.names: set[str] = set()

    def error(self, node: ast.AST, what: str) -> TranslationError:
        return TranslationError(f"{self.fn.name}, line {getattr(node, 'lineno', '?')}: {what} "
                                "is outside the translatable subset")

    def c_type(self, annotation: ast.expr | None) -> str:
        if not isinstance(annotation, ast.Name) or annotation.id not in C_TYPES:
            raise self.error(self.fn, "an argument or return annotation other than float/bool")
        return C_TYPES[annotation.id]

    def signature(self) -> str:
        args = self.fn.args
        if args.posonlyargs or args.kwonlyargs or args.vararg or args.kwarg or args.defaults:
            raise self.error(self.fn, "an argument list with defaults, * or **")
        params = []
        for arg in args.args:
            params.append(f"{self.c_type(arg.annotation)} {arg.arg}")
            self.names.add(arg.arg)
        storage = "static " if self.static else ""
        return (f"{storage}{self.c_type(self.fn.returns)} {self.prefix}{self.fn.name}"
                f"({', '.join(params)})")

    def translate(self) -> str:
        body = list(self.fn.body)
        doc = ""
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            doc = f"/* {body.pop(0).value.value.strip().splitlines()[0]} */\n"
        head = self.signature()
        lines = self.block(body, 1)
        return f"{doc}{head}\n{{\n" + "\n".join(lines) + "\n}\n"

    def block(self, statements: list[ast.stmt], depth: int) -> list[str]:
        pad = "    " * depth
        lines: list[str] = []
        for node in statements:
            if isinstance(node, ast.Return) and node.value is not None:
                lines.append(f"{pad}return {self.top(node.value)};")
            elif (isinstance(node, ast.Assign) and len(node.targets) == 1
                  and isinstance(node.targets[0], ast.Name)):
                name = node.targets[0].id
                if name in self.names:
                    raise self.error(node, f"a second assignment of {name!r}")
                value = self.top(node.value)
                self.names.add(name)
                lines.append(f"{pad}const double {name} = {value};")
            elif isinstance(node, ast.If):
                lines.append(f"{pad}if ({self.top(node.test)}) {{")
                lines += self.block(node.body, depth + 1)
                if node.orelse:
                    lines.append(f"{pad}}} else {{")
                    lines += self.block(node.orelse, depth + 1)
                lines.append(f"{pad}}}")
            else:
                raise self.error(node, f"the statement {type(node).__name__}")
        return lines

    def top(self, node: ast.expr) -> str:
        """An expression without its outermost parentheses."""
        text = self.expr(node)
        if isinstance(node, ast.BinOp | ast.UnaryOp | ast.Compare | ast.BoolOp | ast.IfExp):
            return text[1:-1]
        return text

    def expr(self, node: ast.expr) -> str:
        """A fully parenthesized C expression (Python's evaluation order, hence its result)."""
        if isinstance(node, ast.BinOp) and type(node.op) in BINARY:
            return f"({self.expr(node.left)} {BINARY[type(node.op)]} {self.expr(node.right)})"
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return f"(-{self.expr(node.operand)})"
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return f"(!{self.expr(node.operand)})"
        if (isinstance(node, ast.Compare) and len(node.ops) == 1
                and type(node.ops[0]) in COMPARE):
            op = COMPARE[type(node.ops[0])]
            return f"({self.expr(node.left)} {op} {self.expr(node.comparators[0])})"
        if isinstance(node, ast.BoolOp) and type(node.op) in BOOL:
            return "(" + BOOL[type(node.op)].join(self.expr(v) for v in node.values) + ")"
        if isinstance(node, ast.IfExp):
            return (f"({self.expr(node.test)} ? {self.expr(node.body)} : "
                    f"{self.expr(node.orelse)})")
        if isinstance(node, ast.Call) and not node.keywords:
            return f"{self.callee(node.func)}({', '.join(self.top(a) for a in node.args)})"
        if isinstance(node, ast.Name) and node.id in self.names:
            return node.id
        if isinstance(node, ast.Constant) and type(node.value) is bool:
            return "1" if node.value else "0"
        if isinstance(node, ast.Constant) and type(node.value) is float:
            return c_double(node.value)
        raise self.error(node, f"the expression {ast.unparse(node)!r}")

    def callee(self, func: ast.expr) -> str:
        if (isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name)
                and func.value.id == "math" and func.attr in MATH_FUNCTIONS):
            return func.attr
        if isinstance(func, ast.Name) and func.id in self.callees:
            return self.prefix + func.id
        raise self.error(func, f"a call of {ast.unparse(func)!r}")


def translate(function, prefix: str, callees: tuple[str, ...], static: bool = False) -> str:
    """C definition of ``function`` (Python of the subset; :class:`Translator`'s options)."""
    tree = ast.parse(inspect.getsource(function))
    return Translator(tree.body[0], prefix, callees, static).translate()


def c_prototype(function, prefix: str, callees: tuple[str, ...]) -> str:
    """C declaration of ``function`` (``translate``'s options)."""
    tree = ast.parse(inspect.getsource(function))
    return Translator(tree.body[0], prefix, callees).signature() + ";"
