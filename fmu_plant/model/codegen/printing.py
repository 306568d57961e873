"""Straight-line code from sympy expressions: Python and C printers, the constant pool.

Configuration-dependent intermediates are named assignments; parameter-only subexpressions are
hoisted into ``constants()`` (``ConstantPool``), evaluated once per parameter set.
"""

from __future__ import annotations

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import PRECEDENCE
from sympy.printing.pycode import PythonCodePrinter

from .derivation import PARAM_NAMES, PARAM_SET


def half_integer_power(printer, base, exp, one):
    """b**(n/2) for odd n as a correctly rounded sqrt times b**k, k = |n| // 2 (the same
    operations in C and Python, instead of a pow that may differ from sqrt in the last bit);
    None for other exponents."""
    if not (exp.is_Rational and exp.q == 2):
        return None
    b = printer.parenthesize(base, PRECEDENCE["Mul"])
    root = f"sqrt({printer._print(base)})"
    magnitude = "*".join([b] * (abs(exp.p) // 2) + [root])
    return f"({magnitude})" if exp > 0 else f"({one}/({magnitude}))"


class Printer(PythonCodePrinter):
    """Plain arithmetic only, so the functions accept floats and numpy arrays alike (``sqrt``:
    the generated module's own)."""

    def _print_Pow(self, expr, rational=False):
        base, exp = expr.args
        if (half := half_integer_power(self, base, exp, "1")) is not None:
            return half
        if exp == -1:
            return f"1/({self._print(base)})"
        if exp == 2:
            b = self.parenthesize(base, PRECEDENCE["Pow"])
            return f"({b}*{b})"  # parenthesised: it may stand in a denominator
        return super()._print_Pow(expr, rational=rational)


class CPrinter(C99CodePrinter):
    """C99 with small integer powers written as products."""

    def _print_Pow(self, expr):
        base, exp = expr.args
        if (half := half_integer_power(self, base, exp, "1.0")) is not None:
            return half
        b = self.parenthesize(base, PRECEDENCE["Pow"])
        if exp == 2:
            return f"({b}*{b})"  # parenthesised: it may stand in a denominator
        if exp == -1:
            return f"(1.0/{b})"
        if exp == -2:
            return f"1.0/({b}*{b})"
        return super()._print_Pow(expr)


class ConstantPool:
    """Parameter-only subexpressions, evaluated once per parameter set."""

    def __init__(self):
        self.symbols = {}

    def get(self, expr):
        if expr not in self.symbols:
            self.symbols[expr] = sp.Symbol(f"k{len(self.symbols)}", real=True)
        return self.symbols[expr]

    def hoist(self, expr):
        """Replace maximal parameter-only subtrees of expr by constants."""
        if expr in PARAM_SET:
            return self.get(expr)
        if expr.is_Atom:
            return expr
        if expr.free_symbols <= PARAM_SET:
            return self.get(expr)
        if expr.is_Add or expr.is_Mul:
            const = [a for a in expr.args if a.free_symbols <= PARAM_SET]
            rest = [self.hoist(a) for a in expr.args if not a.free_symbols <= PARAM_SET]
            if len(const) > 1 or (const and not const[0].is_Number):
                const = [self.get(expr.func(*const))]
            return expr.func(*const, *rest)
        return expr.func(*[self.hoist(a) for a in expr.args])


def topological(assignments):
    """Order (symbol, expr) pairs so that every symbol is assigned before it is used."""
    targets = {t for t, _ in assignments}
    done, ordered, pending = set(), [], list(assignments)
    while pending:
        ready = [(t, e) for t, e in pending if not (e.free_symbols & targets) - done]
        if not ready:
            raise RuntimeError(f"cyclic definitions: {[t for t, _ in pending][:5]}")
        ordered += ready
        done |= {t for t, _ in ready}
        pending = [a for a in pending if a[0] not in done]
    return ordered


def straight_line(pool, intermediates, outputs):
    """(assignments, constants used): the assignments computing ``outputs`` [(name, expr)],
    the ``intermediates`` {symbol: expr} they need first."""
    needed, stack = set(), [e for _, e in outputs]
    while stack:
        for s in stack.pop().free_symbols:
            if s in intermediates and s not in needed:
                needed.add(s)
                stack.append(intermediates[s])
    targets = [(s, e) for s, e in intermediates.items() if s in needed]
    targets += [(sp.Symbol(n, real=True), e) for n, e in outputs]
    exprs = [pool.hoist(e) for _, e in targets]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), optimizations="basic")
    assignments = topological(
        replacements + [(t, e) for (t, _), e in zip(targets, reduced) if t != e])
    used = set().union(*[e.free_symbols for _, e in assignments])
    ks = sorted((k for k in pool.symbols.values() if k in used), key=lambda k: int(k.name[1:]))
    return assignments, ks


def python_function(printer, name, args, outputs, doc, assignments, ks):
    lines = [f"def {name}({', '.join(args)}, K):", f'    """{doc}"""']
    if ks:
        lines.append(f"    {', '.join(k.name for k in ks)}, = "
                     f"{', '.join(f'K[{k.name[1:]}]' for k in ks)},")
    lines += [f"    {printer.doprint(t)} = {printer.doprint(e)}" for t, e in assignments]
    lines.append(f"    return ({', '.join(n for n, _ in outputs)},)")
    return lines


def c_function(printer, name, args, outputs, doc, assignments, ks):
    params = ", ".join(f"double {a}" for a in args)
    lines = [f"/* {doc} */", f"static WHIPPLE_KERNEL void {name}({params}, const double *K, double *out)",
             "{"]
    lines += [f"    const double {k.name} = K[{k.name[1:]}];" for k in ks] or ["    (void)K;"]
    lines += [f"    const double {printer.doprint(t)} = {printer.doprint(e)};"
              for t, e in assignments]
    lines += [f"    out[{i}] = {n};" for i, (n, _) in enumerate(outputs)]
    lines.append("}")
    return lines


def emit_constants(printer, pool):
    exprs = list(pool.symbols)
    lines = [f"def constants({', '.join(PARAM_NAMES)}):",
             '    """Parameter-only subexpressions; pass the tuple as K to the functions below."""',
             "    sin, cos = math.sin, math.cos"]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), optimizations="basic")
    lines += [f"    {printer.doprint(t)} = {printer.doprint(e)}" for t, e in replacements]
    lines += [f"    {pool.symbols[e].name} = {printer.doprint(r)}" for e, r in zip(exprs, reduced)]
    lines.append(f"    return ({', '.join(pool.symbols[e].name for e in exprs)},)")
    return lines


def emit_c_constants(printer, pool):
    """C of ``constants``: the same assignments as the Python one (``emit_constants``), into K."""
    exprs = list(pool.symbols)
    params = ", ".join(f"double {n}" for n in PARAM_NAMES)
    lines = ["", f"#define WHIPPLE_N_CONSTANTS {len(exprs)}", "",
             "/* Parameter-only subexpressions K[WHIPPLE_N_CONSTANTS] of the parameters (in the",
             " * order of BicycleParameters), the K argument of the functions below. */",
             f"static void constants({params}, double *K)", "{"]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), optimizations="basic")
    lines += [f"    const double {printer.doprint(t)} = {printer.doprint(e)};"
              for t, e in replacements]
    lines += [f"    K[{pool.symbols[e].name[1:]}] = {printer.doprint(r)};"
              for e, r in zip(exprs, reduced)]
    lines.append("}")
    return lines
