"""Symbolic derivation of the Whipple bicycle equations of motion (sympy, offline).

``derive()`` returns the expressions the generators print (``fmu_plant.model.codegen.whipple``,
``fmu_plant.model.codegen.modelica``); ``servo_kernels(derive())`` defines the plant's servo mode (vector field
and steer torque): the one definition that the Python plant, the compiled kernels and the
Modelica export evaluate.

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

import sympy as sp

# -- parameters (order of fmu_plant.model.params.BicycleParameters) -----------------
PARAM_NAMES = ["w", "c", "lambda_", "R_r", "m_r", "I_r_xx", "I_r_yy", "x_s", "z_s", "m_s", "I_s_xx", "I_s_yy", "I_s_zz", "I_s_xz", "x_h", "z_h", "m_h", "I_h_xx", "I_h_yy", "I_h_zz", "I_h_xz", "R_f", "m_f", "I_f_xx", "I_f_yy", "g"]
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
#: d/dt of each configuration symbol at the speeds u (the pitch rate mu_t u1 + mu_d u2)
RATES = {
    st: ct * u[0], ct: -st * u[0], sd: cd * u[1], cd: -sd * u[1],
    sm: cm * (mt * u[0] + md * u[1]), cm: -sm * (mt * u[0] + md * u[1]),
    mt: mtt * u[0] + mtd * u[1], md: mtd * u[0] + mdd * u[1],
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
        # sorted: the output must not depend on hashing
        for s in sorted(expr.free_symbols, key=str):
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

    def rate(self, expr):
        """The same time derivative at the speeds u, forward mode: one rate intermediate
        (X_dot) per intermediate X instead of its two partials (for expressions at given u)."""
        if isinstance(expr, sp.MatrixBase):
            return expr.applyfunc(self.rate)
        terms = []
        for s in sorted(expr.free_symbols, key=str):
            if s in RATES:
                terms.append(sp.diff(expr, s) * RATES[s])
            elif s in self.expr:
                terms.append(sp.diff(expr, s) * self._rate_symbol(s))
            elif s in CHAIN["t"]:
                raise ValueError(f"no rate of {s} (a higher pitch partial)")
        return sp.Add(*terms)

    def _rate_symbol(self, s):
        key = (s, "rate")
        if key not in self._partial:
            self._partial[key] = self.define(f"{s.name}_dot", self.rate(self.expr[s]))
        return self._partial[key]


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


def _geometry(it):
    """Frames, the bodies' points relative to the rear contact (components in A) and the
    front-contact condition f(theta, mu, delta) = 0."""
    R_B = rot_x(st, ct)
    R_C = it.matrix("RC", R_B * rot_y(sm, cm))
    R_E = it.matrix("RE", R_C * rot_y(-sl, cl) * rot_z(sd, cd))
    r_rear = Rr * R_B[:, 2]
    r_axis = r_rear + R_C * sp.Matrix([w + c, 0, -Rr])  # the steer axis meets the ground upright
    hx = (xh - w - c) * cl + zh * sl
    hz = -(xh - w - c) * sl + zh * cl
    r_saddle = it.matrix("rS", r_rear + R_C * sp.Matrix([xs, 0, zs - Rr]))
    r_head = it.matrix("rH", r_axis + R_E * sp.Matrix([hx, 0, hz]))
    r_front = it.matrix("rF", r_axis + R_E * sp.Matrix([Rf * sl - c * cl, 0, c * sl + Rf * cl]))
    # front wheel: unit vector from contact to centre g = (z - s E_y)/sqrt(1 - s^2), s = E_y . z
    s_ey = R_E[2, 1]
    inv_root = it.define("inv_root", 1 / sp.sqrt(1 - s_ey**2))
    g_hat = it.matrix("gF", (EZ - s_ey * R_E[:, 1]) * inv_root)
    # front contact height (= 0), written without intermediates, whose partials hide mu_t
    R_E_raw = R_B * rot_y(sm, cm) * rot_y(-sl, cl) * rot_z(sd, cd)
    front_raw = (r_rear + R_B * rot_y(sm, cm) * sp.Matrix([w + c, 0, -Rr])
                 + R_E_raw * sp.Matrix([Rf * sl - c * cl, 0, c * sl + Rf * cl]))
    return {
        "R_B": R_B, "R_C": R_C, "R_E": R_E, "inv_root": inv_root, "g_hat": g_hat,
        "r_rear": r_rear, "r_front": r_front, "r_contact": r_front - Rf * g_hat,
        "r_saddle": r_saddle, "r_head": r_head,
        "constraint": front_raw[2] - Rf * sp.sqrt(1 - R_E_raw[2, 1]**2),
    }


def _rates(it, geo):
    """The dependent speeds as coefficients of u: yaw rate, front-wheel spin; the velocity
    and angular-velocity functions of the bodies."""
    By, Ey, Ez = geo["R_B"][:, 1], geo["R_E"][:, 1], geo["R_E"][:, 2]
    mu_dot = mt * u[0] + md * u[1]
    v_rear_contact = Rr * (u[2] + mu_dot) * EX
    psi_dot = sp.Symbol("psi_dot")

    def velocity(r, yaw_rate):
        return v_rear_contact + it.ddt(r) + (yaw_rate * EZ).cross(r)

    def omegas(yaw_rate):
        w_C = yaw_rate * EZ + u[0] * EX + mu_dot * By
        return w_C, w_C + u[1] * Ez

    def front_slip(yaw_rate):
        return velocity(geo["r_front"], yaw_rate) + omegas(yaw_rate)[1].cross(
            -Rf * geo["g_hat"])

    # yaw rate: the front contact has no velocity along n = E_y - s z (horizontal, normal to
    # the rolling direction); the front-wheel spin gives none along n.
    s_ey = Ey[2]
    lateral = dot(Ey - s_ey * EZ, front_slip(psi_dot))
    yaw_denominator = it.define("yaw_den", sp.diff(lateral, psi_dot))
    yaw_numerator = lateral.xreplace({psi_dot: 0})
    yaw_coeffs = [it.define(f"Psi{k + 1}", -sp.diff(yaw_numerator, u[k]) / yaw_denominator)
                  for k in range(3)]
    yaw_rate = sum(yc * uk for yc, uk in zip(yaw_coeffs, u))
    # front-wheel spin: contact velocity along t = (E_y x z)/root is R_f phi_f_dot
    spin = dot(Ey.cross(EZ), front_slip(yaw_rate)) * geo["inv_root"] / Rf
    spin_coeffs = [it.define(f"Phi_f{k + 1}", sp.diff(spin, u[k])) for k in range(3)]
    w_C, w_E = omegas(yaw_rate)
    return {"yaw_coeffs": yaw_coeffs, "spin_coeffs": spin_coeffs, "yaw_rate": yaw_rate,
            "phi_f_dot": sum(sc * uk for sc, uk in zip(spin_coeffs, u)),
            "velocity": velocity, "w_C": w_C, "w_E": w_E}


def _remainders(rate_of, V, W, inertia, yaw):
    """(acceleration, torque) remainders of a body, the terms without u_dot, with the rates of
    its partial velocities V and W by ``rate_of`` (``Intermediates.ddt`` or ``.rate``)."""
    v, omega = V * u, W * u
    accel = rate_of(V) * u + yaw.cross(v)
    torque = inertia * (rate_of(W) * u + yaw.cross(omega)) + omega.cross(inertia * omega)
    return accel, torque


def _dynamics(it, geo, rates):
    """M, c_abg, P (Kane's method with the speeds u) and the potential energy; c_u = c(u, u)
    as an expression in u itself, for evaluation at given speeds: the rates of the partial
    velocities V and W in forward mode (``Intermediates.rate``) instead of the six
    coefficients c_abg from their partials along theta and delta."""
    By, Ey, R_C, R_E = geo["R_B"][:, 1], geo["R_E"][:, 1], geo["R_C"], geo["R_E"]
    w_C, w_E, yaw_rate = rates["w_C"], rates["w_E"], rates["yaw_rate"]
    bodies = [
        ("R", mr, geo["r_rear"], w_C + u[2] * By, wheel_inertia(Irxx, Iryy, By)),
        ("S", ms, geo["r_saddle"], w_C,
         R_C * sp.Matrix([[Isxx, 0, Isxz], [0, Isyy, 0], [Isxz, 0, Iszz]]) * R_C.T),
        ("H", mh, geo["r_head"], w_E,
         R_E * sp.Matrix([[Ihxx, 0, Ihxz], [0, Ihyy, 0], [Ihxz, 0, Ihzz]]) * R_E.T),
        ("F", mf, geo["r_front"], w_E + rates["phi_f_dot"] * Ey, wheel_inertia(Ifxx, Ifyy, Ey)),
    ]
    M, quad, gravity, potential = sp.zeros(3, 3), sp.zeros(3, 1), sp.zeros(3, 1), 0
    quad_at_u = sp.zeros(3, 1)
    yaw = yaw_rate * EZ
    for name, mass, r, omega, inertia in bodies:
        V = it.matrix(f"V{name}", rates["velocity"](r, yaw_rate).jacobian(u))
        W = it.matrix(f"W{name}", omega.jacobian(u))
        inertia = it.matrix(f"I{name}", inertia)
        M += mass * V.T * V + W.T * inertia * W
        accel, torque = _remainders(it.ddt, V, W, inertia, yaw)
        quad += (mass * V.T * it.quadratic(f"a{name}", accel)
                 + W.T * it.quadratic(f"T{name}", torque))
        # the same terms at given u, forward mode
        accel, torque = _remainders(it.rate, V, W, inertia, yaw)
        quad_at_u += mass * V.T * accel + W.T * torque
        gravity += -g * mass * V[2, :].T
        potential += g * mass * r[2]
    C = [[[sp.diff(quad[k], u[a], u[b]) / 2 for b in range(3)] for a in range(3)] for k in range(3)]
    return {"M": M, "C": C, "c_u": quad_at_u, "P": gravity, "potential": potential}


def _pitch_partials(it, constraint):
    """{mu_t: expr, ...}: the implicit-function partials of the pitch up to third order, from
    d^n f(theta, mu(theta, delta), delta) = 0."""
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
    return pitch


def derive():
    """Return the intermediates and every output expression of the model."""
    it = Intermediates()
    geo = _geometry(it)
    rates = _rates(it, geo)
    dyn = _dynamics(it, geo, rates)
    constraint = geo["constraint"]
    M, C, gravity = dyn["M"], dyn["C"], dyn["P"]
    lean_row = [M[0, 0], M[0, 1], gravity[0]] + [C[0][a][b] for a, b in SYM_PAIRS]
    return {
        "it": it,
        "constraint": constraint,
        "f_mu": sp.diff(constraint, sm) * cm - sp.diff(constraint, cm) * sm,
        "pitch": _pitch_partials(it, constraint),
        "M": M, "C": C, "P": gravity, "potential": dyn["potential"],
        "lean_row": lean_row,
        "lean_equation": [M[0, 0], M[0, 1], M[0, 2], gravity[0], dyn["c_u"][0]],
        "steer_equation": [M[1, 0], M[1, 1], M[1, 2], gravity[1], dyn["c_u"][1]],
        "c_u": dyn["c_u"],
        "lean_row_partials": [it.partial(e, var) for var in "td" for e in lean_row],
        "yaw_coeffs": rates["yaw_coeffs"], "spin_coeffs": rates["spin_coeffs"],
        "contact": geo["r_contact"], "rear_centre": geo["r_rear"],
    }


SYM_PAIRS = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


def names(symbols):
    """The names of sympy symbols."""
    return [s.name for s in symbols]


# -- the steer servo of the plant's mode 'servo': the one definition -----------------------
steer_command, delta_c, ref_gain, rate_gain = sp.symbols(
    "steer_command delta_c ref_gain rate_gain", real=True)
steer_travel, rate_limit = sp.symbols("steer_travel rate_limit", positive=True)
actuator_frequency, actuator_damping = sp.symbols("actuator_frequency actuator_damping",
                                                  positive=True)
servo_delta, servo_delta_dot = sp.symbols("delta delta_dot", real=True)

#: the command clipped to the steer travel, and the gains of the servo from wn and zeta
STEER_CLIP = [("delta_c", sp.Min(sp.Max(steer_command, -steer_travel), steer_travel))]
SERVO_GAINS = [("ref_gain", actuator_frequency / (2 * actuator_damping)),
               ("rate_gain", 2 * actuator_damping * actuator_frequency)]
#: the rate-limited second-order servo: steer rate reference and steer acceleration
SERVO_RATE_REFERENCE = sp.Min(sp.Max(ref_gain * (delta_c - servo_delta), -rate_limit), rate_limit)
SERVO_ACCELERATION = rate_gain * (sp.Symbol("delta_dot_ref", real=True) - servo_delta_dot)


def servo_equations():
    """[(name, expression)] of the servo in dependency order: the clip, the gains, the rate
    reference ``delta_dot_ref`` and the steer acceleration ``delta_ddot`` (for the Modelica
    export, which names the variables alike)."""
    return [*STEER_CLIP, *SERVO_GAINS, ("delta_dot_ref", SERVO_RATE_REFERENCE),
            ("delta_ddot", SERVO_ACCELERATION)]


def _path_rates(d, s_psi, c_psi):
    """[(name, expression)] of x_dot, y_dot and psi_dot: the rear contact moving along the
    heading psi at v = R_r (phi_r_dot + mu_t theta_dot + mu_d delta_dot), psi_dot = Psi . u."""
    v = Rr * (u[2] + mt * u[0] + md * u[1])
    return [("d_x", v * c_psi), ("d_y", v * s_psi),
            ("d_psi", sum(k * s for k, s in zip(d["yaw_coeffs"], u)))]


def servo_kernels(d):
    """(name, arguments, outputs, doc) of the plant's servo mode: steer_clip, servo_gains,
    servo_field and servo_torque (``d``: a ``derive()`` result).

    State z = (theta, delta, theta_dot, delta_dot, phi_r_dot, x, y, psi), the speeds
    (theta_dot, delta_dot, phi_r_dot) the arguments u1, u2, u3.  The rate-limited
    second-order steer servo with the command clipped to the travel,
    delta_c = clip(steer_command, +-steer_travel),

        delta_dot_ref = clip(ref_gain (delta_c - delta), +-rate_limit),  ref_gain = wn / (2 zeta)
        delta_ddot    = rate_gain (delta_dot_ref - delta_dot),          rate_gain = 2 zeta wn,

    the lean equation (a = 1) solved for theta_ddot with the wheel acceleration phi_r_ddot
    given, theta_ddot = (P1 - c1 - m12 delta_ddot - m13 phi_r_ddot) / m11 with
    c1 = c_1bg s^b s^g, s = (theta_dot, delta_dot, phi_r_dot), and the rear contact moving
    along the heading at v = R_r (phi_r_dot + mu_t theta_dot + mu_d delta_dot),
    psi_dot = Psi . s.

    The steer torque the servo applies is the residual of the steer equation (a = 2),
    m2b s_dot^b + c2 - P2 with c2 = c_2bg s^b s^g.  servo_field and servo_torque take the sines
    and cosines of (theta, delta, mu) and the state: M, P, Psi and the pitch partials are the
    derivation's expressions, and c1, c2 the velocity terms derived at the speeds s
    (``d["lean_equation"]``, ``d["steer_equation"]``), so one straight-line function goes from
    the configuration to z_dot, and one to the torque.
    """
    w_dot, s_psi, c_psi = sp.symbols("phi_r_ddot s_psi c_psi", real=True)
    delta = servo_delta
    thd, dd, w = u  # u1, u2, u3: the intermediates' speeds
    servo = [delta_c, ref_gain, rate_gain, rate_limit]
    m11, m12, m13, P1, c1 = d["lean_equation"]
    m21, m22, m23, P2, c2 = d["steer_equation"]
    dd_dot = SERVO_ACCELERATION.xreplace({sp.Symbol("delta_dot_ref", real=True):
                                          SERVO_RATE_REFERENCE, servo_delta_dot: dd})
    thdd = (P1 - c1 - m12 * dd_dot - m13 * w_dot) / m11
    torque = m21 * thdd + m22 * dd_dot + m23 * w_dot + c2 - P2
    state = [delta, thd, dd, w, w_dot]
    field = [("d_theta", thd), ("d_delta", dd), ("d_theta_dot", thdd), ("d_delta_dot", dd_dot),
             ("d_phi_r_dot", w_dot), *_path_rates(d, s_psi, c_psi)]
    where = "(fmu_plant/model/codegen/derivation.py servo_kernels)"
    return [
        ("steer_clip", names([steer_command, steer_travel]), STEER_CLIP,
         f"Steer command clipped to the travel (rad) {where}; floats only (min, max)."),
        ("servo_gains", names([actuator_frequency, actuator_damping]), SERVO_GAINS,
         f"Gains ref_gain (1/s) and rate_gain (1/s) of the servo {where}."),
        ("servo_field", names([*TRIG_ARGS, *state, s_psi, c_psi, *servo]), field,
         f"Servo-mode z_dot at the trig of (theta, delta, mu) {where}; floats only (min, max)."),
        ("servo_torque", names([*TRIG_ARGS, *state, *servo]), [("steer_torque", torque)],
         f"Steer torque (N m) of the servo mode at the trig of (theta, delta, mu) {where}."),
    ]


def torque_kernel(d):
    """(name, arguments, outputs, doc) of the plant's mode 'torque' (``d``: a ``derive()``
    result): z_dot at the trig of (theta, delta, mu), the speeds u1, u2, u3 = theta_dot,
    delta_dot, phi_r_dot, the steer and drive torques and the heading psi, with
    u_dot = M^-1 (P + tau - c(u, u)), tau = (0, steer_torque, drive_torque), by Cramer's rule
    on the symmetric M (its entries and the right-hand side b named intermediates M11..M33,
    b1..b3), c(u, u) the velocity terms derived at the speeds (``d["c_u"]``)."""
    it = d["it"]
    steer_torque, drive_torque, s_psi, c_psi = sp.symbols(
        "steer_torque drive_torque s_psi c_psi", real=True)
    m11, m12, m13, m22, m23, m33 = (it.define(f"M{a + 1}{b + 1}", d["M"][a, b])
                                    for a, b in SYM_PAIRS)
    tau = (0, steer_torque, drive_torque)
    b = [it.define(f"b{k + 1}", d["P"][k] + tau[k] - d["c_u"][k]) for k in range(3)]
    A11, A12, A13 = m22 * m33 - m23 * m23, m13 * m23 - m12 * m33, m12 * m23 - m13 * m22
    A22, A23, A33 = m11 * m33 - m13 * m13, m12 * m13 - m11 * m23, m11 * m22 - m12 * m12
    det = it.define("det_M", m11 * A11 + m12 * A12 + m13 * A13)
    accel = [(A11 * b[0] + A12 * b[1] + A13 * b[2]) / det,
             (A12 * b[0] + A22 * b[1] + A23 * b[2]) / det,
             (A13 * b[0] + A23 * b[1] + A33 * b[2]) / det]
    field = [("d_theta", u[0]), ("d_delta", u[1]), ("d_theta_dot", accel[0]),
             ("d_delta_dot", accel[1]), ("d_phi_r_dot", accel[2]),
             *_path_rates(d, s_psi, c_psi)]
    return ("torque_field", names([*TRIG_ARGS, *u, steer_torque, drive_torque, s_psi, c_psi]),
            field, ("Torque-mode z_dot at the trig of (theta, delta, mu) "
                    "(fmu_plant/model/codegen/derivation.py torque_kernel)."))


#: the parameter symbols (constant over a simulation)
PARAM_SET = frozenset(P.values())
