/* Compiled evaluation of the Whipple bicycle equations (optional accelerator).
 *
 * Wraps the generated kernels of generated/whipple.h (the same straight-line code as
 * generated/whipple.py) with the pitch Newton iteration of fmu_plant.whipple, so that one
 * call from Python returns the pitch and the coefficients at r = (theta, delta); and
 * servo_field, servo_torque and servo_rk4: the generated servo-mode vector field and steer
 * torque, and an RK4 step of the field.
 * K is a contiguous float64 buffer holding generated.whipple.constants(*parameters).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "generated/whipple.h"

#define PITCH_TOL 1e-14
#define PITCH_MAX_ITER 50
#define N_LEAN_ROW 9
#define N_EQUATIONS 27
#define N_KINEMATICS 8  /* Psi1..3, Phi_f1..3, front contact (2) */
#define N_RATES 6       /* the rate coefficients Psi1..3, Phi_f1..3 of the kinematics */

/* Newton's method on the front-contact height f(theta, mu, delta) = 0; 0 on success. */
static int solve_pitch(double st, double ct, double sd, double cd, double *mu, const double *K)
{
    double r[2], m = *mu;
    for (int i = 0; i < PITCH_MAX_ITER; i++) {
        pitch_residual(st, ct, sd, cd, sin(m), cos(m), K, r);
        double step = r[0] / r[1];
        m -= step;
        if (!isfinite(m))
            return -1;
        if (fabs(step) < PITCH_TOL) {
            *mu = m;
            return 0;
        }
    }
    return -1;
}

/* Pitch, trig arguments and pitch partials at (theta, delta): args = (6 trig, 5 partials). */
static int configuration(double theta, double delta, double *mu, double *args, const double *K)
{
    double st = sin(theta), ct = cos(theta), sd = sin(delta), cd = cos(delta);
    if (solve_pitch(st, ct, sd, cd, mu, K))
        return -1;
    args[0] = st; args[1] = ct; args[2] = sd; args[3] = cd; args[4] = sin(*mu); args[5] = cos(*mu);
    pitch_partials(st, ct, sd, cd, args[4], args[5], K, args + 6);
    return 0;
}

static int get_constants(PyObject *obj, Py_buffer *view)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    if (view->itemsize != sizeof(double) || (view->format && strcmp(view->format, "d"))) {
        PyBuffer_Release(view);
        PyErr_SetString(PyExc_TypeError, "K must be a contiguous float64 buffer");
        return -1;
    }
    return 0;
}

/* The PitchError class of the whipple module that imported this copy (set_pitch_error): the
 * bundled copy inside the plant FMU is the package bikefmu_plant_model, not fmu_plant. */
static PyObject *pitch_error_type = NULL;

static PyObject *py_set_pitch_error(PyObject *self, PyObject *cls)
{
    if (!PyExceptionClass_Check(cls)) {
        PyErr_SetString(PyExc_TypeError, "expected an exception class");
        return NULL;
    }
    Py_INCREF(cls);
    Py_XSETREF(pitch_error_type, cls);
    Py_RETURN_NONE;
}

static PyObject *pitch_error(double theta, double delta)
{
    PyObject *exc = pitch_error_type;
    if (exc) {
        Py_INCREF(exc);
    } else {  /* not registered: fmu_plant.whipple, else ArithmeticError (its base class) */
        PyObject *mod = PyImport_ImportModule("fmu_plant.whipple");
        exc = mod ? PyObject_GetAttrString(mod, "PitchError") : NULL;
        Py_XDECREF(mod);
        if (!exc) {
            PyErr_Clear();
            exc = PyExc_ArithmeticError;
            Py_INCREF(exc);
        }
    }
    if (exc) {
        char message[128];
        snprintf(message, sizeof message, "no pitch found at theta = %.17g, delta = %.17g rad",
                 theta, delta);
        PyErr_SetString(exc, message);
        Py_DECREF(exc);
    }
    return NULL;
}

typedef void (*kernel)(double, double, double, double, double, double, double, double, double,
                       double, double, const double *, double *);

/* Parse (theta, delta, mu_guess, K), solve the pitch and evaluate kernel f (and, if kin is
 * not NULL, the kinematics kernel): 0 on success, -1 with a Python error set. */
static int evaluate_kernels(PyObject *const *args, Py_ssize_t nargs, kernel f, double *mu,
                            double *a, double *out, double *kin)
{
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "expected (theta, delta, mu_guess, K)");
        return -1;
    }
    double theta = PyFloat_AsDouble(args[0]), delta = PyFloat_AsDouble(args[1]);
    *mu = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred())
        return -1;
    Py_buffer view;
    if (get_constants(args[3], &view) < 0)
        return -1;
    const double *K = view.buf;
    int failed = configuration(theta, delta, mu, a, K);
    if (!failed) {
        f(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], K, out);
        if (kin)
            kinematics(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], K, kin);
    }
    PyBuffer_Release(&view);
    if (failed) {
        pitch_error(theta, delta);
        return -1;
    }
    return 0;
}

/* Set items start.. of a tuple from n doubles. */
static void set_floats(PyObject *tuple, Py_ssize_t start, const double *x, int n)
{
    for (int i = 0; i < n; i++)
        PyTuple_SET_ITEM(tuple, start + i, PyFloat_FromDouble(x[i]));
}

/* (mu, outputs...) of a kernel at (theta, delta, mu_guess, K). */
static PyObject *evaluate(PyObject *const *args, Py_ssize_t nargs, kernel f, int n_out)
{
    double mu, a[11], out[N_EQUATIONS];
    if (evaluate_kernels(args, nargs, f, &mu, a, out, NULL) < 0)
        return NULL;
    PyObject *result = PyTuple_New(n_out + 1);
    if (!result)
        return NULL;
    set_floats(result, 0, &mu, 1);
    set_floats(result, 1, out, n_out);
    return result;
}

static PyObject *py_lean_row(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return evaluate(args, nargs, lean_row, N_LEAN_ROW);
}

static PyObject *py_equations(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return evaluate(args, nargs, equations, N_EQUATIONS);
}

/* (mu, mu_t, mu_d, outputs of f..., Psi1..3, Phi_f1..3) at (theta, delta, mu_guess, K): what
 * a right-hand side needs besides the state, from one pitch solve. */
static PyObject *evaluate_state(PyObject *const *args, Py_ssize_t nargs, kernel f, int n_out)
{
    double mu, a[11], out[N_EQUATIONS], kin[N_KINEMATICS];
    if (evaluate_kernels(args, nargs, f, &mu, a, out, kin) < 0)
        return NULL;
    PyObject *result = PyTuple_New(3 + n_out + N_RATES);
    if (!result)
        return NULL;
    set_floats(result, 0, &mu, 1);
    set_floats(result, 1, a + 6, 2);  /* mu_t, mu_d */
    set_floats(result, 3, out, n_out);
    set_floats(result, 3 + n_out, kin, N_RATES);
    return result;
}

static PyObject *py_lean_state(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return evaluate_state(args, nargs, lean_row, N_LEAN_ROW);
}

static PyObject *py_dynamics_state(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return evaluate_state(args, nargs, equations, N_EQUATIONS);
}

/* Servo-mode z_dot with the ideal rear wheel (phi_r_ddot = 0) at z (8 states): the generated
 * servo_field kernel on the lean row, yaw coefficients and pitch partials at (theta, delta);
 * servo = (dc, ref_gain, rate_gain, rate_limit).  0 on success, -1 if the pitch is not found
 * (then *mu is unchanged). */
static int servo_derivative(const double *z, const double *servo, double *mu, const double *K,
                            double *dz)
{
    double a[11], row[N_LEAN_ROW], kin[N_KINEMATICS], m = *mu;
    if (configuration(z[0], z[1], &m, a, K))
        return -1;
    *mu = m;
    lean_row(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], K, row);
    kinematics(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], K, kin);
    /* m11, m12, m13 (unused: phi_r_ddot = 0), P1, c111..c133, Psi1..3, mu_t, mu_d */
    servo_field(row[0], row[1], 0.0, row[2], row[3], row[4], row[5], row[6], row[7], row[8],
                kin[0], kin[1], kin[2], a[6], a[7], z[1], z[2], z[3], z[4], 0.0, sin(z[7]),
                cos(z[7]), servo[0], servo[1], servo[2], servo[3], K, dz);
    return 0;
}

/* Parse the state z (a sequence of 8 floats) and the n floats args[0..n-1]: 0, or -1 with a
 * Python error set. */
static int servo_arguments(PyObject *state, PyObject *const *args, int n, double *z, double *x)
{
    for (int i = 0; i < n; i++)
        x[i] = PyFloat_AsDouble(args[i]);
    if (PyErr_Occurred())
        return -1;
    PyObject *seq = PySequence_Fast(state, "z must be a sequence of 8 floats");
    if (!seq)
        return -1;
    if (PySequence_Fast_GET_SIZE(seq) != 8) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "z must have 8 elements");
        return -1;
    }
    for (int i = 0; i < 8; i++)
        z[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
    Py_DECREF(seq);
    return PyErr_Occurred() ? -1 : 0;
}

/* (mu, x[0], ..., x[n - 1]): the pitch and n results. */
static PyObject *servo_result(double mu, const double *x, int n)
{
    PyObject *result = PyTuple_New(n + 1);
    if (!result)
        return NULL;
    set_floats(result, 0, &mu, 1);
    set_floats(result, 1, x, n);
    return result;
}

/* servo_field(z, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, z_dot (8)): the
 * servo-mode vector field with the ideal wheel. */
static PyObject *py_servo_field(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError,
                        "expected (z, dc, ref_gain, rate_gain, rate_limit, mu_guess, K)");
        return NULL;
    }
    double z[8], x[5], z_dot[8];  /* x = (servo (4), mu) */
    if (servo_arguments(args[0], args + 1, 5, z, x) < 0)
        return NULL;
    Py_buffer view;
    if (get_constants(args[6], &view) < 0)
        return NULL;
    int failed = servo_derivative(z, x, &x[4], view.buf, z_dot);
    PyBuffer_Release(&view);
    if (failed)
        return pitch_error(z[0], z[1]);
    return servo_result(x[4], z_dot, 8);
}

/* servo_torque(z, phi_r_ddot, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu,
 * steer torque): the generated servo_torque kernel on the equations at (theta, delta). */
static PyObject *py_servo_torque(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "expected (z, phi_r_ddot, dc, ref_gain, rate_gain, "
                                         "rate_limit, mu_guess, K)");
        return NULL;
    }
    double z[8], x[6], a[11], e[N_EQUATIONS], torque;  /* x = (phi_r_ddot, servo (4), mu) */
    if (servo_arguments(args[0], args + 1, 6, z, x) < 0)
        return NULL;
    Py_buffer view;
    if (get_constants(args[7], &view) < 0)
        return NULL;
    const double *K = view.buf;
    int failed = configuration(z[0], z[1], &x[5], a, K);
    if (!failed) {
        equations(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], K, e);
        /* row 1 (m11, m12, m13, P1, c1..), row 2 (m22, m23, P2, c2..): the flat layout of
         * equations (M upper triangle, c_abg for b <= g, P) */
        servo_torque(e[0], e[1], e[2], e[24], e[6], e[7], e[8], e[9], e[10], e[11],
                     e[3], e[4], e[25], e[12], e[13], e[14], e[15], e[16], e[17],
                     z[1], z[2], z[3], z[4], x[0], x[1], x[2], x[3], x[4], K, &torque);
    }
    PyBuffer_Release(&view);
    if (failed)
        return pitch_error(z[0], z[1]);
    return servo_result(x[5], &torque, 1);
}

/* One classical RK4 step (the tableau of _rk4_step in bikefmu_bicycle_plant.py) of the servo
 * mode with the ideal wheel from z to y: 0, or -1 if the pitch is not found (y then holds the
 * stage where it failed, *mu the last pitch found). */
static int servo_rk4_step(const double *z, double dt, const double *servo, double *mu,
                          const double *K, double *y)
{
    double half = 0.5 * dt, sixth = dt / 6.0;
    double k1[8], k2[8], k3[8], k4[8];
    for (int i = 0; i < 8; i++)
        y[i] = z[i];
    if (servo_derivative(z, servo, mu, K, k1))
        return -1;
    for (int i = 0; i < 8; i++)
        y[i] = z[i] + half * k1[i];
    if (servo_derivative(y, servo, mu, K, k2))
        return -1;
    for (int i = 0; i < 8; i++)
        y[i] = z[i] + half * k2[i];
    if (servo_derivative(y, servo, mu, K, k3))
        return -1;
    for (int i = 0; i < 8; i++)
        y[i] = z[i] + dt * k3[i];
    if (servo_derivative(y, servo, mu, K, k4))
        return -1;
    for (int i = 0; i < 8; i++)
        y[i] = z[i] + sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    return 0;
}

/* servo_rk4(z, dt, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, z(dt) (8)):
 * one RK4 step of the servo mode with the ideal wheel. */
static PyObject *py_servo_rk4(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError,
                        "expected (z, dt, dc, ref_gain, rate_gain, rate_limit, mu_guess, K)");
        return NULL;
    }
    double z[8], x[6], y[8];  /* x = (dt, servo (4), mu) */
    if (servo_arguments(args[0], args + 1, 6, z, x) < 0)
        return NULL;
    Py_buffer view;
    if (get_constants(args[7], &view) < 0)
        return NULL;
    double mu = x[5];
    int failed = servo_rk4_step(z, x[0], x + 1, &mu, view.buf, y);
    PyBuffer_Release(&view);
    if (failed)
        return pitch_error(y[0], y[1]);
    return servo_result(mu, y, 8);
}

/* Rate-limit region of the servo at steer delta: +1 (reference clipped at +L), -1 (at -L), 0
 * (unsaturated); the test of region() in Plant._split_substep. */
static int rate_region(double delta, const double *servo)
{
    double e = servo[0] - delta, band = servo[3] / servo[1];
    return e > band ? 1 : (e < -band ? -1 : 0);
}

/* servo_rk4_steps(z, dt, n, dc, ref_gain, rate_gain, rate_limit, mu_guess, K)
 * -> (mu, k, z (8)): up to n RK4 steps of length dt (servo_rk4 n times), stopping before a
 * step whose end lies in another rate-limit region than its start; k is the number of steps
 * taken (k < n: z is the start of the step that changes region, which the caller splits). */
static PyObject *py_servo_rk4_steps(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "expected (z, dt, n, dc, ref_gain, rate_gain, "
                                         "rate_limit, mu_guess, K)");
        return NULL;
    }
    double z[8], x[7], y[8];  /* x = (dt, n, servo (4), mu) */
    if (servo_arguments(args[0], args + 1, 7, z, x) < 0)
        return NULL;
    Py_buffer view;
    if (get_constants(args[8], &view) < 0)
        return NULL;
    const double *servo = x + 2;
    double mu = x[6];
    long n = (long)x[1], k = 0;
    int failed = 0;
    for (; k < n; k++) {
        double m = mu;
        failed = servo_rk4_step(z, x[0], servo, &m, view.buf, y);
        if (failed || rate_region(y[1], servo) != rate_region(z[1], servo))
            break;
        mu = m;
        for (int i = 0; i < 8; i++)
            z[i] = y[i];
    }
    PyBuffer_Release(&view);
    if (failed)
        return pitch_error(y[0], y[1]);
    PyObject *result = PyTuple_New(10);
    if (!result)
        return NULL;
    set_floats(result, 0, &mu, 1);
    PyTuple_SET_ITEM(result, 1, PyLong_FromLong(k));
    set_floats(result, 2, z, 8);
    return result;
}

/* lean_row_batch(theta, delta, K, out): out[i] = (mu, lean_row...) for float64 arrays. */
static PyObject *py_lean_row_batch(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "expected (theta, delta, K, out)");
        return NULL;
    }
    Py_buffer bt, bd, bk, bo;
    if (get_constants(args[0], &bt) < 0)
        return NULL;
    if (get_constants(args[1], &bd) < 0) {
        PyBuffer_Release(&bt);
        return NULL;
    }
    if (get_constants(args[2], &bk) < 0) {
        PyBuffer_Release(&bt); PyBuffer_Release(&bd);
        return NULL;
    }
    if (PyObject_GetBuffer(args[3], &bo, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&bt); PyBuffer_Release(&bd); PyBuffer_Release(&bk);
        return NULL;
    }
    Py_ssize_t n = bt.len / (Py_ssize_t)sizeof(double);
    int failed = -1;
    if (bd.len != bt.len || bo.len != n * (N_LEAN_ROW + 1) * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "theta, delta and out (n, 10) sizes differ");
    } else {
        const double *theta = bt.buf, *delta = bd.buf, *K = bk.buf;
        double *out = bo.buf, a[11], mu = 0.0;
        failed = 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n && !failed; i++) {
            double *row = out + i * (N_LEAN_ROW + 1);
            failed = configuration(theta[i], delta[i], &mu, a, K) ? (int)(i + 1) : 0;
            if (!failed) {
                row[0] = mu;
                lean_row(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], K, row + 1);
            }
        }
        Py_END_ALLOW_THREADS
        if (failed > 0)
            pitch_error(theta[failed - 1], delta[failed - 1]);
    }
    PyBuffer_Release(&bt); PyBuffer_Release(&bd); PyBuffer_Release(&bk); PyBuffer_Release(&bo);
    if (failed)
        return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"lean_row", (PyCFunction)(void (*)(void))py_lean_row, METH_FASTCALL,
     "lean_row(theta, delta, mu_guess, K) -> (mu, m11, m12, P1, c111, ..., c133)"},
    {"equations", (PyCFunction)(void (*)(void))py_equations, METH_FASTCALL,
     "equations(theta, delta, mu_guess, K) -> (mu, M upper triangle, c_abg (b <= g), P)"},
    {"lean_state", (PyCFunction)(void (*)(void))py_lean_state, METH_FASTCALL,
     "lean_state(theta, delta, mu_guess, K) -> (mu, mu_t, mu_d, lean_row (9), Psi1..3, "
     "Phi_f1..3)"},
    {"dynamics_state", (PyCFunction)(void (*)(void))py_dynamics_state, METH_FASTCALL,
     "dynamics_state(theta, delta, mu_guess, K) -> (mu, mu_t, mu_d, equations (27), Psi1..3, "
     "Phi_f1..3)"},
    {"servo_field", (PyCFunction)(void (*)(void))py_servo_field, METH_FASTCALL,
     "servo_field(z, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, z_dot): the "
     "servo-mode vector field with the ideal rear wheel"},
    {"servo_torque", (PyCFunction)(void (*)(void))py_servo_torque, METH_FASTCALL,
     "servo_torque(z, phi_r_ddot, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, "
     "steer torque) of the servo mode"},
    {"servo_rk4", (PyCFunction)(void (*)(void))py_servo_rk4, METH_FASTCALL,
     "servo_rk4(z, dt, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, z(dt)): one "
     "RK4 step of the servo mode with the ideal rear wheel"},
    {"servo_rk4_steps", (PyCFunction)(void (*)(void))py_servo_rk4_steps, METH_FASTCALL,
     "servo_rk4_steps(z, dt, n, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, k, "
     "z (8)): up to n servo_rk4 steps, stopping before one that changes rate-limit region."},
    {"set_pitch_error", py_set_pitch_error, METH_O,
     "set_pitch_error(cls): the exception class raised when no pitch is found"},
    {"lean_row_batch", (PyCFunction)(void (*)(void))py_lean_row_batch, METH_FASTCALL,
     "lean_row_batch(theta, delta, K, out): out[i] = (mu, lean_row...) for float64 arrays"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_whipple_ext", NULL, -1, methods};

PyMODINIT_FUNC PyInit__whipple_ext(void)
{
    return PyModule_Create(&module);
}
