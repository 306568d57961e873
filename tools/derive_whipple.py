"""Symbolic derivation of the Whipple bicycle equations of motion (offline generator).

Run from the repository root::

    python tools/derive_whipple.py            # rewrites fmu_plant/whipple_generated.{py,h}
    python tools/derive_whipple.py --check    # exit 1 if a committed file is stale

Besides the equations below it emits ``servo_field`` and ``servo_torque``, the plant's
servo-mode vector field and steer torque (``servo_kernels``): the one definition that both the
Python plant and the compiled accelerator evaluate.

Kane's method with the independent speeds u = (theta_dot, delta_dot, phi_r_dot)
(equivalently the Voronets equations) gives, for a = 1..3,

    m_ab(r) u_dot^b + c_abg(r) u^b u^g = P_a(r) + tau_a,   r = (theta, delta).

Frames (coordinates in the heading frame A: x forward, y left, z up):
B = A rotated by the lean theta about x (positive = lean right),
C = B rotated by the pitch mu about y (positive = nose down, the rear frame),
E = C rotated by -lambda about y, then by the steer delta about z (the head;
its z axis is the steering axis, pointing up and tilted back).

The pitch mu(theta, delta) is fixed by the holonomic front-contact condition
f(theta, mu, delta) = 0; its partial derivatives mu_t, mu_d, mu_tt, ... enter
the generated expressions as symbols and are computed from the implicit-function
theorem.  The dependent speeds are eliminated explicitly, never by a symbolic
LU solve: the rear contact moves along the heading at R_r (phi_r_dot + mu_dot);
the lateral component of the front-contact velocity is free of the front-wheel
spin and fixes the yaw rate, its component along the rolling direction fixes
the front-wheel spin.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import sympy as sp
from sympy.printing.precedence import PRECEDENCE
from sympy.printing.c import C99CodePrinter
from sympy.printing.pycode import PythonCodePrinter

ROOT = Path(__file__).resolve().parents[1]
PY_OUTPUT = ROOT / "fmu_plant" / "whipple_generated.py"
C_OUTPUT = ROOT / "fmu_plant" / "whipple_generated.h"

# -- parameters (order of fmu_plant.params.BicycleParameters) -----------------
PARAM_NAMES = (
    "w c lambda_ R_r m_r I_r_xx I_r_yy x_s z_s m_s I_s_xx I_s_yy I_s_zz I_s_xz "
    "x_h z_h m_h I_h_xx I_h_yy I_h_zz I_h_xz R_f m_f I_f_xx I_f_yy g"
).split()
P = {name: sp.Symbol(name, real=True) for name in PARAM_NAMES}
(w, c, lam, Rr, mr, Irxx, Iryy, xs, zs, ms, Isxx, Isyy, Iszz, Isxz,
 xh, zh, mh, Ihxx, Ihyy, Ihzz, Ihxz, Rf, mf, Ifxx, Ifyy, g) = (P[n] for n in PARAM_NAMES)
sl, cl = sp.sin(lam), sp.cos(lam)

# -- configuration: trig of lean, steer, pitch and pitch partials -------------
st, ct, sd, cd, sm, cm = sp.symbols("s_theta c_theta s_delta c_delta s_mu c_mu", real=True)
mt, md = sp.symbols("mu_t mu_d", real=True)
mtt, mtd, mdd = sp.symbols("mu_tt mu_td mu_dd", real=True)
mttt, mttd, mtdd, mddd = sp.symbols("mu_ttt mu_ttd mu_tdd mu_ddd", real=True)
u = sp.Matrix(sp.symbols("u1 u2 u3", real=True))  # theta_dot, delta_dot, phi_r_dot
ud = sp.Matrix(sp.symbols("ud1 ud2 ud3", real=True))

# partial derivative of each configuration symbol along theta ("t") and delta ("d")
CHAIN = {
    "t": {st: ct, ct: -st, sm: cm * mt, cm: -sm * mt,
          mt: mtt, md: mtd, mtt: mttt, mtd: mttd, mdd: mtdd},
    "d": {sd: cd, cd: -sd, sm: cm * md, cm: -sm * md,
          mt: mtd, md: mdd, mtt: mttd, mtd: mtdd, mdd: mddd},
}
TRIG_ARGS = (st, ct, sd, cd, sm, cm)
PITCH_PARTIALS = (mt, md, mtt, mtd, mdd)
PITCH_PARTIALS_3 = (mttt, mttd, mtdd, mddd)


class Intermediates:
    """Named configuration-dependent subexpressions whose partials are taken lazily."""

    def __init__(self):
        self.expr = {}
        self._partial = {}

    def define(self, name, expr):
        symbol = sp.Symbol(name, real=True)
        self.expr[symbol] = expr
        return symbol

    def partial(self, expr, var):
        """Total partial derivative along theta (var='t') or delta (var='d'), pitch following."""
        if isinstance(expr, sp.MatrixBase):
            return expr.applyfunc(lambda e: self.partial(e, var))
        terms = []
        for s in sorted(expr.free_symbols, key=str):  # sorted: the output must not depend on hashing
            if s in CHAIN[var]:
                terms.append(sp.diff(expr, s) * CHAIN[var][s])
            elif s in self.expr:
                terms.append(sp.diff(expr, s) * self._partial_symbol(s, var))
        return sp.Add(*terms)

    def matrix(self, name, m):
        """m with each configuration-dependent entry replaced by a new intermediate."""
        return sp.Matrix(m.rows, m.cols, [
            e if e.free_symbols <= PARAM_SET else self.define(f"{name}_{k}", e)
            for k, e in enumerate(m)])

    def quadratic(self, name, m):
        """A vector of quadratic forms in u with intermediates as coefficients."""
        entries = []
        for k, e in enumerate(m):
            terms = []
            for a, b in SYM_PAIRS:
                coeff = sp.diff(e, u[a], u[b]) / (2 if a == b else 1)
                if coeff != 0:
                    terms.append(self.define(f"{name}_{k}_{a}{b}", coeff) * u[a] * u[b])
            entries.append(sp.Add(*terms))
        return sp.Matrix(entries)

    def _partial_symbol(self, s, var):
        key = (s, var)
        if key not in self._partial:
            self._partial[key] = self.define(f"{s.name}_{var}", self.partial(self.expr[s], var))
        return self._partial[key]

    def ddt(self, expr):
        """Time derivative of a configuration-dependent quantity (components in frame A)."""
        return self.partial(expr, "t") * u[0] + self.partial(expr, "d") * u[1]


def rot_x(s, c_):
    return sp.Matrix([[1, 0, 0], [0, c_, -s], [0, s, c_]])


def rot_y(s, c_):
    return sp.Matrix([[c_, 0, s], [0, 1, 0], [-s, 0, c_]])


def rot_z(s, c_):
    return sp.Matrix([[c_, -s, 0], [s, c_, 0], [0, 0, 1]])


EX, EY, EZ = sp.Matrix([1, 0, 0]), sp.Matrix([0, 1, 0]), sp.Matrix([0, 0, 1])


def dot(a, b):
    return (a.T * b)[0, 0]


def solve_linear(expr, x):
    """The root of expr, which is linear in x (no simplification)."""
    return -expr.xreplace({x: 0}) / sp.diff(expr, x)


def wheel_inertia(i_xx, i_yy, axle):
    """Axisymmetric wheel: I = I_xx (1 - a a^T) + I_yy a a^T for the axle direction a."""
    return i_xx * (sp.eye(3) - axle * axle.T) + i_yy * axle * axle.T


def derive():
    """Return the intermediates and every output expression of the model."""
    it = Intermediates()
    R_B = rot_x(st, ct)
    R_C = it.matrix("RC", R_B * rot_y(sm, cm))
    R_E = it.matrix("RE", R_C * rot_y(-sl, cl) * rot_z(sd, cd))
    By, Ey, Ez = R_B[:, 1], R_E[:, 1], R_E[:, 2]

    # points relative to the rear contact, components in A
    r_rear = Rr * R_B[:, 2]
    r_saddle = it.matrix("rS", r_rear + R_C * sp.Matrix([xs, 0, zs - Rr]))
    r_axis = r_rear + R_C * sp.Matrix([w + c, 0, -Rr])  # where the steer axis meets the ground upright
    hx = (xh - w - c) * cl + zh * sl
    hz = -(xh - w - c) * sl + zh * cl
    r_head = it.matrix("rH", r_axis + R_E * sp.Matrix([hx, 0, hz]))
    r_front = it.matrix("rF", r_axis + R_E * sp.Matrix([Rf * sl - c * cl, 0, c * sl + Rf * cl]))
    # front wheel: unit vector from contact to centre g = (z - s E_y)/sqrt(1 - s^2), s = E_y . z
    s_ey = Ey[2]
    root = sp.sqrt(1 - s_ey**2)
    inv_root = it.define("inv_root", 1 / root)
    g_hat = it.matrix("gF", (EZ - s_ey * Ey) * inv_root)
    r_contact = r_front - Rf * g_hat
    # front contact height (= 0), written without intermediates, whose partials hide mu_t
    R_E_raw = R_B * rot_y(sm, cm) * rot_y(-sl, cl) * rot_z(sd, cd)
    front_raw = (r_rear + R_B * rot_y(sm, cm) * sp.Matrix([w + c, 0, -Rr])
                 + R_E_raw * sp.Matrix([Rf * sl - c * cl, 0, c * sl + Rf * cl]))
    constraint = front_raw[2] - Rf * sp.sqrt(1 - R_E_raw[2, 1]**2)

    mu_dot = mt * u[0] + md * u[1]
    v_rear_contact = Rr * (u[2] + mu_dot) * EX
    psi_dot = sp.Symbol("psi_dot")

    def velocity(r, yaw_rate):
        return v_rear_contact + it.ddt(r) + (yaw_rate * EZ).cross(r)

    def omegas(yaw_rate):
        w_C = yaw_rate * EZ + u[0] * EX + mu_dot * By
        return w_C, w_C + u[1] * Ez

    # yaw rate: the front contact has no velocity along n = E_y - s z (horizontal, normal to
    # the rolling direction); the front-wheel spin gives none along n.
    w_C, w_E = omegas(psi_dot)
    v_slip = velocity(r_front, psi_dot) + w_E.cross(-Rf * g_hat)
    lateral = dot(Ey - s_ey * EZ, v_slip)
    yaw_denominator = it.define("yaw_den", sp.diff(lateral, psi_dot))
    yaw_numerator = lateral.xreplace({psi_dot: 0})
    yaw_coeffs = [it.define(f"Psi{k + 1}", -sp.diff(yaw_numerator, u[k]) / yaw_denominator)
                  for k in range(3)]
    yaw_rate = sum(yc * uk for yc, uk in zip(yaw_coeffs, u))
    # front-wheel spin: contact velocity along t = (E_y x z)/root is R_f phi_f_dot
    w_C, w_E = omegas(yaw_rate)
    v_slip = velocity(r_front, yaw_rate) + w_E.cross(-Rf * g_hat)
    spin = dot(Ey.cross(EZ), v_slip) * inv_root / Rf
    spin_coeffs = [it.define(f"Phi_f{k + 1}", sp.diff(spin, u[k])) for k in range(3)]
    phi_f_dot = sum(sc * uk for sc, uk in zip(spin_coeffs, u))

    bodies = [
        ("R", mr, r_rear, w_C + u[2] * By, wheel_inertia(Irxx, Iryy, By)),
        ("S", ms, r_saddle, w_C, R_C * sp.Matrix([[Isxx, 0, Isxz], [0, Isyy, 0], [Isxz, 0, Iszz]]) * R_C.T),
        ("H", mh, r_head, w_E, R_E * sp.Matrix([[Ihxx, 0, Ihxz], [0, Ihyy, 0], [Ihxz, 0, Ihzz]]) * R_E.T),
        ("F", mf, r_front, w_E + phi_f_dot * Ey, wheel_inertia(Ifxx, Ifyy, Ey)),
    ]
    M = sp.zeros(3, 3)
    quad = sp.zeros(3, 1)
    gravity = sp.zeros(3, 1)
    potential = 0
    yaw = yaw_rate * EZ
    for name, mass, r, omega, inertia in bodies:
        V = it.matrix(f"V{name}", velocity(r, yaw_rate).jacobian(u))
        W = it.matrix(f"W{name}", omega.jacobian(u))
        inertia = it.matrix(f"I{name}", inertia)
        v, omega = V * u, W * u
        a_rem = it.quadratic(f"a{name}", it.ddt(V) * u + yaw.cross(v))
        alpha_rem = it.ddt(W) * u + yaw.cross(omega)
        torque_rem = it.quadratic(f"T{name}", inertia * alpha_rem + omega.cross(inertia * omega))
        M += mass * V.T * V + W.T * inertia * W
        quad += mass * V.T * a_rem + W.T * torque_rem
        gravity += -g * mass * V[2, :].T
        potential += g * mass * r[2]
    C = [[[sp.diff(quad[k], u[a], u[b]) / 2 for b in range(3)] for a in range(3)] for k in range(3)]

    # implicit-function partials of the pitch: d^n f(theta, mu(theta, delta), delta) = 0
    pitch = {}
    g_t = it.partial(constraint, "t")
    g_d = it.partial(constraint, "d")
    pitch[mt] = solve_linear(g_t, mt)
    pitch[md] = solve_linear(g_d, md)
    g_tt, g_td, g_dd = it.partial(g_t, "t"), it.partial(g_t, "d"), it.partial(g_d, "d")
    pitch[mtt] = solve_linear(g_tt, mtt)
    pitch[mtd] = solve_linear(g_td, mtd)
    pitch[mdd] = solve_linear(g_dd, mdd)
    pitch[mttt] = solve_linear(it.partial(g_tt, "t"), mttt)
    pitch[mttd] = solve_linear(it.partial(g_tt, "d"), mttd)
    pitch[mtdd] = solve_linear(it.partial(g_dd, "t"), mtdd)
    pitch[mddd] = solve_linear(it.partial(g_dd, "d"), mddd)
    f_mu = sp.diff(constraint, sm) * cm - sp.diff(constraint, cm) * sm

    lean_row = [M[0, 0], M[0, 1], gravity[0]] + [C[0][a][b] for a, b in SYM_PAIRS]
    lean_row_partials = [it.partial(e, var) for var in "td" for e in lean_row]
    return {
        "it": it,
        "constraint": constraint, "f_mu": f_mu, "pitch": pitch,
        "M": M, "C": C, "P": gravity, "potential": potential,
        "lean_row": lean_row, "lean_row_partials": lean_row_partials,
        "yaw_coeffs": yaw_coeffs, "spin_coeffs": spin_coeffs,
        "contact": r_contact, "rear_centre": r_rear,
    }


SYM_PAIRS = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


def servo_kernels():
    """(name, arguments, outputs, doc) of the plant FMU's servo mode: servo_field and servo_torque.

    State z = (theta, delta, theta_dot, delta_dot, phi_r_dot, x, y, psi).  The rate-limited
    second-order steer servo with the clipped command delta_c,

        delta_dot_ref = clip(ref_gain (delta_c - delta), +-rate_limit),  ref_gain = wn / (2 zeta)
        delta_ddot    = rate_gain (delta_dot_ref - delta_dot),          rate_gain = 2 zeta wn,

    the lean equation (a = 1) solved for theta_ddot with the wheel acceleration phi_r_ddot
    given, theta_ddot = (P1 - c_1bg s^b s^g - m12 delta_ddot - m13 phi_r_ddot) / m11 with
    s = (theta_dot, delta_dot, phi_r_dot), and the rear contact moving along the heading at
    v = R_r (phi_r_dot + mu_t theta_dot + mu_d delta_dot), psi_dot = Psi . s.  The steer torque
    the servo applies is the residual of the steer equation (a = 2),
    m2b s_dot^b + c_2bg s^b s^g - P2.  The arguments are the coefficients at r = (theta, delta)
    (from the kernels lean_row, equations and kinematics), the state and the servo settings.
    """
    def coefficients(names):
        return dict(zip(names.split(), sp.symbols(names, real=True)))

    row = coefficients("m11 m12 m13 P1 c111 c112 c113 c122 c123 c133")
    row2 = coefficients("m22 m23 P2 c211 c212 c213 c222 c223 c233")
    yaw = sp.symbols("yaw1 yaw2 yaw3", real=True)  # Psi1..3 (not the intermediates' names)
    delta, thd, dd, w, w_dot, s_psi, c_psi = sp.symbols(
        "delta theta_dot delta_dot phi_r_dot phi_r_ddot s_psi c_psi", real=True)
    servo = [*sp.symbols("delta_c ref_gain rate_gain", real=True),
             sp.Symbol("rate_limit", positive=True)]
    delta_c, ref_gain, rate_gain, limit = servo
    speeds = (thd, dd, w)

    def quadratic(c, a):
        return sum((1 if b == g else 2) * c[f"c{a}{b + 1}{g + 1}"] * speeds[b] * speeds[g]
                   for b, g in SYM_PAIRS)

    rate_ref = sp.Min(sp.Max(ref_gain * (delta_c - delta), -limit), limit)
    dd_dot = rate_gain * (rate_ref - dd)
    thdd = (row["P1"] - quadratic(row, 1) - row["m12"] * dd_dot - row["m13"] * w_dot) / row["m11"]
    torque = (row["m12"] * thdd + row2["m22"] * dd_dot + row2["m23"] * w_dot + quadratic(row2, 2)
              - row2["P2"])
    v = Rr * (w + mt * thd + md * dd)
    state = [delta, thd, dd, w, w_dot]
    field = [("d_theta", thd), ("d_delta", dd), ("d_theta_dot", thdd), ("d_delta_dot", dd_dot),
             ("d_phi_r_dot", w_dot), ("d_x", v * c_psi), ("d_y", v * s_psi),
             ("d_psi", sum(k * s for k, s in zip(yaw, speeds)))]
    return [
        ("servo_field", names([*row.values(), *yaw, mt, md, *state, s_psi, c_psi, *servo]), field,
         "Servo-mode z_dot (tools/derive_whipple.py servo_kernels); floats only (min, max)."),
        ("servo_torque", names([*row.values(), *row2.values(), *state, *servo]),
         [("steer_torque", torque)],
         "Steer torque (N m) of the servo mode (tools/derive_whipple.py servo_kernels)."),
    ]


# -- code generation -----------------------------------------------------------
PARAM_SET = frozenset(P.values())


class Printer(PythonCodePrinter):
    """Plain arithmetic only, so the functions accept floats and numpy arrays alike."""

    def _print_Pow(self, expr, rational=False):
        base, exp = expr.args
        if exp == sp.Rational(1, 2):
            return f"({self._print(base)})**0.5"
        if exp == -sp.Rational(1, 2):
            return f"({self._print(base)})**-0.5"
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


def straight_line(pool, it, outputs):
    """Assignments computing outputs [(name, expr)], needed intermediates first, and the constants used."""
    needed, stack = set(), [e for _, e in outputs]
    while stack:
        for s in stack.pop().free_symbols:
            if s in it.expr and s not in needed:
                needed.add(s)
                stack.append(it.expr[s])
    targets = [(s, e) for s, e in it.expr.items() if s in needed]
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
    lines = [f"/* {doc} */", f"static void {name}({params}, const double *K, double *out)", "{"]
    lines += [f"    const double {k.name} = K[{k.name[1:]}];" for k in ks] or ["    (void)K;"]
    lines += [f"    const double {printer.doprint(t)} = {printer.doprint(e)};" for t, e in assignments]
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


def names(symbols):
    return [s.name for s in symbols]


def generate(d=None):
    """{path: text} of fmu_plant/whipple_generated.{py,h} (``d``: a ``derive()`` result)."""
    d = derive() if d is None else d
    it = d["it"]
    printer = Printer({"fully_qualified_modules": False})
    c_printer = CPrinter()
    pool = ConstantPool()
    trig = names(TRIG_ARGS)
    pitch = d["pitch"]
    row_names = ["m11", "m12", "P1"] + [f"c1{a + 1}{b + 1}" for a, b in SYM_PAIRS]
    functions = [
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
         "psi_dot = Psi.u, phi_f_dot = Phi_f.u (rad/s per unit speed); front contact (m) in heading axes."),
        ("potential", trig, [("V", d["potential"])],
         "Gravitational potential energy (J) relative to the ground."),
        *servo_kernels(),
    ]
    body, c_body = [], []
    for name, args, outputs, doc in functions:
        code = straight_line(pool, it, outputs)
        body += [""] + python_function(printer, name, args, outputs, doc, *code) + [""]
        c_body += [""] + c_function(c_printer, name, args, outputs, doc, *code)
    constants = emit_constants(printer, pool)
    generator_hash = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]
    header = [
        '"""Whipple bicycle equations of motion: GENERATED CODE, do not edit.',
        "",
        "Regenerate from the repository root with::",
        "",
        "    python tools/derive_whipple.py",
        "",
        f"Generator: tools/derive_whipple.py (sha256 {generator_hash}), sympy {sp.__version__}.",
        "Arguments: sines and cosines of lean, steer and pitch (s_theta, c_theta, ...), the",
        "pitch partials mu_t = dmu/dtheta, ..., and K = constants(*parameters).  The",
        "functions use plain arithmetic and accept floats or numpy arrays, except servo_field",
        "and servo_torque (the servo mode from those coefficients; floats only).",
        '"""',
        "",
        "import math",
        "",
    ]
    c_header = [
        "/* Whipple bicycle equations of motion: GENERATED CODE, do not edit.",
        " *",
        " * Regenerate from the repository root with: python tools/derive_whipple.py",
        f" * Generator: tools/derive_whipple.py (sha256 {generator_hash}), sympy {sp.__version__}.",
        " * The same straight-line code as whipple_generated.py; constants(parameters..., K).",
        " */",
        "#include <math.h>",
    ]
    return {
        PY_OUTPUT: "\n".join(header + constants + [""] + body).rstrip() + "\n",
        C_OUTPUT: "\n".join(c_header + emit_c_constants(c_printer, pool) + c_body) + "\n",
    }


def main(argv=None, doc=__doc__, outputs=generate):
    """Command line of a generator: write the files of outputs() or, with --check, compare."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a committed file is stale")
    args = parser.parse_args(argv)
    stale = 0
    for path, text in outputs().items():
        name = path.relative_to(ROOT)
        if args.check:
            fresh = path.exists() and path.read_text() == text
            stale += not fresh
            print(f"{name}: {'fresh' if fresh else 'STALE'}")
        else:
            path.write_text(text)
            print(f"wrote {name} ({len(text.splitlines())} lines)")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
