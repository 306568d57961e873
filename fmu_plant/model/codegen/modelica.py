"""Generate fmu_plant/model/generated/modelica.py: the Whipple equations as Modelica text.

``python -m fmu_plant.model.codegen.modelica [--check]`` (or ``python -m fmu_plant.model.codegen``).  The
expressions are those of ``derivation.derive``, printed as Modelica with the parameters kept
symbolic: the parameter-only subexpressions become protected final parameters k0, k1, ...
(``ConstantPool``), the configuration-dependent intermediates and common subexpressions e0,
e1, ... become protected Real variables defined by one equation each.  Given the trigonometric
functions of lean, steer and pitch (s_theta = sin(theta), ...), the straight-line equations
define

* ``front_height``: the front-contact height f(theta, mu, delta) (m), zero on the ground;
* ``mu_t``, ``mu_d``, ``mu_tt``, ``mu_td``, ``mu_dd``: the pitch partials (implicit functions);
* ``m11`` ... ``m33`` (upper triangle), ``c111`` ... ``c333`` (c_abg, b <= g) and ``P1``...``P3``
  of M u_dot + c(u, u) = P + tau;
* ``Psi1``, ``Psi2``, ``Psi3``: the yaw rate psi_dot = Psi . u.

``fmu_plant/fmu/modelica.py`` assembles the model around them.
"""

from __future__ import annotations

import re

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import PRECEDENCE

from fmukit import codegen as command

from . import derivation as dw
from .printing import ConstantPool, straight_line
from .whipple import GENERATED, docstring_header

OUTPUT = GENERATED / "modelica.py"

#: Modelica names of the derivation's symbols that differ ("lambda_" is a file key "lambda", the
#: servo's rate limit the FMU parameter "steer_rate_limit")
RENAMED = {"lambda_": "lambda", "rate_limit": "steer_rate_limit"}


class ModelicaPrinter(C99CodePrinter):
    """Modelica expression syntax: ``^`` powers, ``sqrt``, the parameters' Modelica names."""

    def _print_Symbol(self, expr):
        return RENAMED.get(expr.name, expr.name)

    def _print_Min(self, expr):
        return f"min({', '.join(self._print(a) for a in expr.args)})"

    def _print_Max(self, expr):
        return f"max({', '.join(self._print(a) for a in expr.args)})"

    def _print_Pow(self, expr):
        base, exp = expr.args
        b = self.parenthesize(base, PRECEDENCE["Pow"])
        if exp == sp.Rational(1, 2):
            return f"sqrt({self._print(base)})"
        if exp == -sp.Rational(1, 2):
            return f"(1/sqrt({self._print(base)}))"
        if exp.is_Integer and exp > 1:
            return f"{b}^{exp}"
        if exp.is_Integer and exp < 0:
            return f"(1/{b})" if exp == -1 else f"(1/{b}^{-exp})"
        if exp.is_Rational and exp.q == 2:  # half-integer powers from sqrt
            root = f"sqrt({self._print(base)})"
            return f"{root}^{exp.p}" if exp > 0 else f"(1/{root}^{-exp.p})"
        raise ValueError(f"no Modelica form for the power {expr}")


def renamed_temporaries(assignments, prefix):
    """The assignments with sympy's temporaries x0, x1, ... renamed prefix0, prefix1, ...

    (x0, x, y are names of the model's parameters and states).
    """
    mapping = {t: sp.Symbol(prefix + t.name[1:], real=True)
               for t, _ in assignments if re.fullmatch(r"x\d+", t.name)}
    return [(mapping.get(t, t), e.xreplace(mapping)) for t, e in assignments]


def without_aliases(constants, equations):
    """Constants that are another name (k3 = x_s, k0 = kt0) replaced by that name everywhere."""
    alias = {}
    for t, e in constants:  # in dependency order: e's aliases are resolved already
        if e.is_Symbol:
            alias[t] = alias.get(e, e)
    return ([(t, e.xreplace(alias)) for t, e in constants if t not in alias],
            [(t, e.xreplace(alias)) for t, e in equations])


def modelica_equations(d):
    """(constants, equations): [(name, Modelica expression)] in dependency order."""
    pitch = d["pitch"]
    outputs = (
        [("front_height", d["constraint"])]
        + [(s.name, pitch[s]) for s in dw.PITCH_PARTIALS]
        + [(f"m{a + 1}{b + 1}", d["M"][a, b]) for a, b in dw.SYM_PAIRS]
        + [(f"c{k + 1}{a + 1}{b + 1}", d["C"][k][a][b]) for k in range(3) for a, b in dw.SYM_PAIRS]
        + [(f"P{k + 1}", d["P"][k]) for k in range(3)]
        + [(f"Psi{k + 1}", e) for k, e in enumerate(d["yaw_coeffs"])]
    )
    pool = ConstantPool()
    assignments, _ = straight_line(pool, d["it"].expr, outputs)
    equations = renamed_temporaries(assignments, "e")
    exprs = list(pool.symbols)
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), optimizations="basic")
    constants = renamed_temporaries(
        replacements + [(pool.symbols[e], r) for e, r in zip(exprs, reduced)], "kt")
    constants, equations = without_aliases(constants, equations)
    printer = ModelicaPrinter()
    text = [[(printer.doprint(t), printer.doprint(e)) for t, e in group]
            for group in (constants, equations)]
    for _, expr in text[0] + text[1]:
        if re.search(r"\b(pow|fabs|M_\w+)\b", expr):
            raise ValueError(f"C syntax in a Modelica expression: {expr[:80]}")
    return tuple(text)


def generate(d=None):
    """{path: text} of fmu_plant/model/generated/modelica.py (``d``: a ``derive()`` result)."""
    constants, equations = modelica_equations(dw.derive() if d is None else d)
    lines = [
        *docstring_header("Whipple bicycle equations as Modelica text"),
        "CONSTANTS: (name, expression in the parameters) of the protected final parameters;",
        "EQUATIONS: (name, expression) of the protected variables, in dependency order, in the",
        "parameters, the constants and s_theta, c_theta, s_delta, c_delta, s_mu, c_mu;",
        "SERVO: (name, expression) of the steer servo of mode 'servo', in dependency order.",
        '"""',
        "",
        "CONSTANTS = (",
        *[f"    ({n!r}, {e!r})," for n, e in constants],
        ")",
        "",
        "EQUATIONS = (",
        *[f"    ({n!r}, {e!r})," for n, e in equations],
        ")",
        "",
        "SERVO = (",
        *[f"    ({n!r}, {ModelicaPrinter().doprint(e)!r})," for n, e in dw.servo_equations()],
        ")",
    ]
    return {OUTPUT: "\n".join(lines) + "\n"}


def main(argv=None) -> int:
    return command.run(generate, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    raise SystemExit(main())
