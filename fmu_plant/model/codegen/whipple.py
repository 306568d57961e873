"""Generate fmu_plant/model/generated/whipple.{py,h}: the Whipple equations as straight-line code.

``python -m fmu_plant.model.codegen.whipple [--check]`` (or ``python -m fmu_plant.model.codegen`` for every
plant generator).  The same functions are written as Python (plain arithmetic: floats, numpy
arrays and complex numbers) and as C (``static`` functions writing to an ``out`` array).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import sympy as sp

from fmukit import codegen as command

from .derivation import (
    PITCH_PARTIALS,
    PITCH_PARTIALS_3,
    SYM_PAIRS,
    TRIG_ARGS,
    derive,
    names,
    servo_kernels,
    torque_kernel,
)
from .printing import (
    ConstantPool,
    CPrinter,
    Printer,
    c_function,
    emit_c_constants,
    emit_constants,
    python_function,
    straight_line,
)

GENERATED = Path(__file__).resolve().parents[1] / "generated"
PY_OUTPUT = GENERATED / "whipple.py"
C_OUTPUT = GENERATED / "whipple.h"
COMMAND = "python -m fmu_plant.model.codegen"


def generator_stamp() -> str:
    """The generator's files and a SHA-256 of their content, for the generated headers."""
    files = sorted(Path(__file__).parent.glob("*.py"))
    digest = hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()[:16]
    return f"fmu_plant/model/codegen (sha256 {digest})"


def docstring_header(title: str) -> list[str]:
    """The first lines of a generated module's docstring: what, how to regenerate, the
    generator's stamp (continued by the caller, which closes the docstring)."""
    return [f'"""{title}: GENERATED CODE, do not edit.', "",
            "Regenerate from the repository root with::", "", f"    {COMMAND}", "",
            f"Generator: {generator_stamp()}, sympy {sp.__version__}."]


def _functions(d) -> list[tuple]:
    """(name, arguments, [(output, expression)], doc) of every generated function."""
    trig = names(TRIG_ARGS)
    pitch = d["pitch"]
    row_names = ["m11", "m12", "P1"] + [f"c1{a + 1}{b + 1}" for a, b in SYM_PAIRS]
    return [
        ("pitch_residual", trig, [("f", d["constraint"]), ("f_mu", d["f_mu"])],
         "Front-contact height f (m) and df/dmu (m/rad)."),
        ("pitch_partials", trig, [(s.name, pitch[s]) for s in PITCH_PARTIALS],
         "First and second partials of the pitch mu(theta, delta) (implicit function theorem)."),
        ("pitch_partials_3", trig + names(PITCH_PARTIALS),
         [(s.name, pitch[s]) for s in PITCH_PARTIALS_3],
         "Third partials of the pitch mu(theta, delta)."),
        ("lean_row", trig + names(PITCH_PARTIALS), list(zip(row_names, d["lean_row"])),
         "Lean equation: m11, m12, P1 and c_1bg (b <= g) at r = (theta, delta)."),
        ("lean_row_partials", trig + names(PITCH_PARTIALS + PITCH_PARTIALS_3),
         list(zip([f"{n}_{v}" for v in "td" for n in row_names], d["lean_row_partials"])),
         "Partials along theta (_t) then delta (_d) of the lean_row outputs."),
        ("equations", trig + names(PITCH_PARTIALS),
         [(f"m{a + 1}{b + 1}", d["M"][a, b]) for a, b in SYM_PAIRS]
         + [(f"c{k + 1}{a + 1}{b + 1}", d["C"][k][a][b]) for k in range(3) for a, b in SYM_PAIRS]
         + [(f"P{k + 1}", d["P"][k]) for k in range(3)],
         "M (upper triangle), c_abg (b <= g) and P of M u_dot + c(u, u) = P + tau."),
        ("kinematics", trig + ["mu_t", "mu_d"],
         [(f"Psi{k + 1}", e) for k, e in enumerate(d["yaw_coeffs"])]
         + [(f"Phi_f{k + 1}", e) for k, e in enumerate(d["spin_coeffs"])]
         + [("x_front", d["contact"][0]), ("y_front", d["contact"][1])],
         ("psi_dot = Psi.u, phi_f_dot = Phi_f.u (rad/s per unit speed); "
         "front contact (m) in heading axes.")),
        ("potential", trig, [("V", d["potential"])],
         "Gravitational potential energy (J) relative to the ground."),
        *servo_kernels(d),
        torque_kernel(d),
    ]


def generate(d=None):
    """{path: text} of fmu_plant/model/generated/whipple.{py,h} (``d``: a ``derive()`` result)."""
    d = derive() if d is None else d
    it = d["it"]
    printer = Printer({"fully_qualified_modules": False})
    c_printer = CPrinter()
    pool = ConstantPool()
    functions = _functions(d)
    body, c_body = [], []
    pitch = {s: d["pitch"][s] for s in PITCH_PARTIALS}
    for name, args, outputs, doc in functions:
        # a kernel computes the pitch partials it needs but neither takes nor returns
        given = set(args) | {n for n, _ in outputs}
        code = straight_line(pool, it.expr | {s: e for s, e in pitch.items() if s.name not in given},
                             outputs)
        body += [""] + python_function(printer, name, args, outputs, doc, *code) + [""]
        c_body += [""] + c_function(c_printer, name, args, outputs, doc, *code)
    constants = emit_constants(printer, pool)
    header = [
        *docstring_header("Whipple bicycle equations of motion"),
        "Arguments: sines and cosines of lean, steer and pitch (s_theta, c_theta, ...), the",
        "pitch partials mu_t = dmu/dtheta, ..., and K = constants(*parameters).  The",
        "functions use plain arithmetic and accept floats or numpy arrays, except servo_field",
        "and servo_torque (the servo mode; floats only).",
        '"""',
        "",
        "import math",
        "",
        "import numpy as np",
        "",
        "",
        "def sqrt(x):",
        '    """The square root as C computes it: correctly rounded, NaN below 0 (floats); numpy\'s',
        '    for arrays and complex numbers."""',
        "    if isinstance(x, float):",
        "        return math.sqrt(x) if x >= 0.0 else math.nan",
        "    return np.sqrt(x)",
        "",
        "",
    ]
    c_header = [
        "/* Whipple bicycle equations of motion: GENERATED CODE, do not edit.",
        " *",
        f" * Regenerate from the repository root with: {COMMAND}",
        f" * Generator: {generator_stamp()}, sympy {sp.__version__}.",
        " * The same straight-line code as whipple.py; constants(parameters..., K).",
        " */",
        "#include <math.h>",
        "",
        "/* An attribute of the kernels (none unless the includer defines it). */",
        "#ifndef WHIPPLE_KERNEL",
        "#define WHIPPLE_KERNEL",
        "#endif",
    ]
    output_names = ["", "#: the names of each function's outputs, in order", "OUTPUTS = {"]
    output_names += [f"    {name!r}: ({''.join(f'{n!r}, ' for n, _ in outputs).rstrip()}),"
                     for name, _, outputs, _ in functions]
    output_names.append("}")
    return {
        PY_OUTPUT: "\n".join(header + constants + [""] + body + output_names).rstrip() + "\n",
        C_OUTPUT: "\n".join(c_header + emit_c_constants(c_printer, pool) + c_body) + "\n",
    }


def main(argv=None) -> int:
    return command.run(generate, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    raise SystemExit(main())
