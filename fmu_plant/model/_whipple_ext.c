/* Compiled evaluation of the Whipple bicycle equations (optional accelerator).
 *
 * The Python face of fmu_plant/fmu/native/plant_model.c, the plant's one C implementation (also
 * compiled into BicyclePlantNative.fmu): the pitch Newton iteration with the generated
 * kernels of generated/whipple.h, so that one call from Python returns the pitch and the
 * coefficients at r = (theta, delta); servo_field, servo_torque, servo_rk4 and
 * servo_rk4_steps: the servo-mode vector field, steer torque and RK4 steps; plant_model and
 * plant_advance: a whole communication step of Plant.advance with integrator 'rk4'.
 * K is a contiguous float64 buffer holding generated.whipple.constants(*parameters).
 * Over 400 lines as one module: its method table and the thin wrappers it lists, each entry
 * point parsing its arguments and calling plant_model.h or the kernels.
 * Only the stable ABI of Python 3.11 is used (Py_LIMITED_API, set by setup.py): one build runs
 * in every later CPython.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "plant_model.h"

#define N_LEAN_ROW 9
#define N_EQUATIONS 27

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

/* 0 if nargs is `expected`, else -1 with a TypeError "expected <signature>". */
static int check_nargs(Py_ssize_t nargs, Py_ssize_t expected, const char *signature)
{
    if (nargs == expected)
        return 0;
    PyErr_Format(PyExc_TypeError, "expected %s", signature);
    return -1;
}

/* The PitchError class of the whipple module that imported this copy (set_pitch_error): the
 * bundled copy inside the plant FMU is the package bikefmu_plant_model, not fmu_plant. */
static PyObject *pitch_error_type = NULL;

static PyObject *py_set_pitch_error(PyObject *Py_UNUSED(self), PyObject *cls)
{
    if (!PyExceptionClass_Check(cls)) {
        PyErr_SetString(PyExc_TypeError, "expected an exception class");
        return NULL;
    }
    PyObject *old = pitch_error_type;
    Py_INCREF(cls);
    pitch_error_type = cls;
    Py_XDECREF(old);
    Py_RETURN_NONE;
}

static PyObject *pitch_error(double theta, double delta)
{
    PyObject *exc = pitch_error_type;
    if (exc) {
        Py_INCREF(exc);
    } else {  /* not registered: fmu_plant.model.whipple, else ArithmeticError (its base class) */
        PyObject *mod = PyImport_ImportModule("fmu_plant.model.whipple");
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

typedef void (*kernel)(const double *K, const double *a, double *out);

/* Parse (theta, delta, mu_guess, K), solve the pitch and evaluate kernel f: 0 on success, -1
 * with a Python error set. */
static int evaluate_kernels(PyObject *const *args, Py_ssize_t nargs, kernel f, double *mu,
                            double *a, double *out)
{
    if (check_nargs(nargs, 4, "(theta, delta, mu_guess, K)") < 0)
        return -1;
    double theta = PyFloat_AsDouble(args[0]), delta = PyFloat_AsDouble(args[1]);
    *mu = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred())
        return -1;
    Py_buffer view;
    if (get_constants(args[3], &view) < 0)
        return -1;
    const double *K = view.buf;
    int failed = plant_configuration(K, theta, delta, mu, a);
    if (!failed)
        f(K, a, out);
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
        PyTuple_SetItem(tuple, start + i, PyFloat_FromDouble(x[i]));
}

/* (mu, x[0], ..., x[n - 1]): the pitch and n results. */
static PyObject *pitch_and_values(double mu, const double *x, int n)
{
    PyObject *result = PyTuple_New(n + 1);
    if (!result)
        return NULL;
    set_floats(result, 0, &mu, 1);
    set_floats(result, 1, x, n);
    return result;
}

/* (mu, outputs...) of a kernel at (theta, delta, mu_guess, K). */
static PyObject *evaluate(PyObject *const *args, Py_ssize_t nargs, kernel f, int n_out)
{
    double mu, a[PLANT_N_ARGS], out[N_EQUATIONS];
    if (evaluate_kernels(args, nargs, f, &mu, a, out) < 0)
        return NULL;
    return pitch_and_values(mu, out, n_out);
}

static PyObject *py_lean_row(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs)
{
    return evaluate(args, nargs, plant_lean_row, N_LEAN_ROW);
}

static PyObject *py_equations(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs)
{
    return evaluate(args, nargs, plant_equations, N_EQUATIONS);
}

/* Parse a sequence of n floats into x: 0, or -1 with a Python error set. */
static int parse_floats(PyObject *obj, int n, double *x, const char *what)
{
    if (!PySequence_Check(obj)) {
        PyErr_SetString(PyExc_TypeError, what);
        return -1;
    }
    if (PySequence_Size(obj) != n) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, what);
        return -1;
    }
    for (int i = 0; i < n; i++) {
        PyObject *item = PySequence_GetItem(obj, i);
        if (!item)
            return -1;
        x[i] = PyFloat_AsDouble(item);
        Py_DECREF(item);
    }
    return PyErr_Occurred() ? -1 : 0;
}

/* Parse the state z (a sequence of 8 floats) and the n floats args[0..n-1]: 0, or -1 with a
 * Python error set. */
static int servo_arguments(PyObject *state, PyObject *const *args, int n, double *z, double *x)
{
    for (int i = 0; i < n; i++)
        x[i] = PyFloat_AsDouble(args[i]);
    if (PyErr_Occurred())
        return -1;
    return parse_floats(state, PLANT_N_STATES, z, "z must be a sequence of 8 floats");
}

/* The arguments of a servo entry point (z, lead..., dc, ref_gain, rate_gain, rate_limit,
 * mu_guess, K): the state, up to 2 leading numbers, the servo, the pitch guess and the
 * constants' buffer (held: release it). */
typedef struct {
    double z[PLANT_N_STATES];
    double lead[2];
    PlantServo servo;
    double mu;
    Py_buffer view;
} ServoCall;

/* Parse a servo entry point's arguments with n_lead leading numbers into call: 0, or -1 with a
 * Python error set (signature: that of the entry point). */
static int servo_call(PyObject *const *args, Py_ssize_t nargs, int n_lead,
                      const char *signature, ServoCall *call)
{
    double x[7];
    const int n = n_lead + 5;
    if (check_nargs(nargs, n + 2, signature) < 0 ||
        servo_arguments(args[0], args + 1, n, call->z, x) < 0)
        return -1;
    for (int i = 0; i < n_lead; i++)
        call->lead[i] = x[i];
    call->servo.dc = x[n_lead];
    call->servo.ref_gain = x[n_lead + 1];
    call->servo.rate_gain = x[n_lead + 2];
    call->servo.rate_limit = x[n_lead + 3];
    call->mu = x[n_lead + 4];
    return get_constants(args[n + 1], &call->view);
}

/* (mu, values[0..n-1]) of a servo call, the constants released; if failed, the PitchError at
 * (theta, delta) = at[0], at[1]. */
static PyObject *servo_result(ServoCall *call, int failed, const double *at,
                              const double *values, int n)
{
    PyBuffer_Release(&call->view);
    if (failed)
        return pitch_error(at[0], at[1]);
    return pitch_and_values(call->mu, values, n);
}

/* servo_field(z, phi_r_ddot, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu,
 * z_dot (8)): the servo-mode vector field with the wheel acceleration phi_r_ddot. */
static PyObject *py_servo_field(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs)
{
    ServoCall c;
    double z_dot[PLANT_N_STATES];
    if (servo_call(args, nargs, 1, "(z, phi_r_ddot, dc, ref_gain, rate_gain, rate_limit, "
                   "mu_guess, K)", &c) < 0)
        return NULL;
    const int failed = plant_servo_derivative(c.view.buf, &c.servo, c.z, c.lead[0], &c.mu,
                                              z_dot);
    return servo_result(&c, failed, c.z, z_dot, PLANT_N_STATES);
}

/* torque_field(z, steer_torque, drive_torque, mu_guess, K) -> (mu, z_dot (8)): the
 * torque-mode vector field. */
static PyObject *py_torque_field(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs)
{
    double z[PLANT_N_STATES], x[3], z_dot[PLANT_N_STATES];
    Py_buffer view;
    if (check_nargs(nargs, 5, "(z, steer_torque, drive_torque, mu_guess, K)") < 0 ||
        servo_arguments(args[0], args + 1, 3, z, x) < 0 || get_constants(args[4], &view) < 0)
        return NULL;
    double mu = x[2];
    const int failed = plant_torque_derivative(view.buf, z, x[0], x[1], &mu, z_dot);
    PyBuffer_Release(&view);
    if (failed)
        return pitch_error(z[0], z[1]);
    return pitch_and_values(mu, z_dot, PLANT_N_STATES);
}

/* servo_torque(z, phi_r_ddot, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu,
 * steer torque): the generated servo_torque at the pitch solved from mu_guess. */
static PyObject *py_servo_torque(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs)
{
    ServoCall c;
    double torque;
    if (servo_call(args, nargs, 1, "(z, phi_r_ddot, dc, ref_gain, rate_gain, rate_limit, "
                   "mu_guess, K)", &c) < 0)
        return NULL;
    const int failed = plant_servo_torque(c.view.buf, &c.servo, c.z, c.lead[0], &c.mu, &torque);
    return servo_result(&c, failed, c.z, &torque, 1);
}

/* servo_rk4(z, dt, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, z(dt) (8)):
 * one RK4 step of the servo mode with the ideal wheel. */
static PyObject *py_servo_rk4(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs)
{
    ServoCall c;
    double y[PLANT_N_STATES];
    if (servo_call(args, nargs, 1, "(z, dt, dc, ref_gain, rate_gain, rate_limit, mu_guess, K)",
                   &c) < 0)
        return NULL;
    const int failed = plant_servo_rk4(c.view.buf, &c.servo, c.z, c.lead[0], &c.mu, y);
    return servo_result(&c, failed, y, y, PLANT_N_STATES);
}

/* servo_rk4_steps(z, dt, n, dc, ref_gain, rate_gain, rate_limit, mu_guess, K)
 * -> (mu, k, z (8)): up to n RK4 steps of length dt (servo_rk4 n times), stopping before a
 * step whose end lies in another rate-limit region than its start; k is the number of steps
 * taken (k < n: z is the start of the step that changes region). */
static PyObject *py_servo_rk4_steps(PyObject *Py_UNUSED(self),
                                    PyObject *const *args, Py_ssize_t nargs)
{
    ServoCall c;
    double y[PLANT_N_STATES];
    int failed;
    if (servo_call(args, nargs, 2, "(z, dt, n, dc, ref_gain, rate_gain, rate_limit, "
                   "mu_guess, K)", &c) < 0)
        return NULL;
    long k = plant_servo_rk4_steps(c.view.buf, &c.servo, c.z, c.lead[0], (long)c.lead[1],
                                   &c.mu, &failed, y);
    PyBuffer_Release(&c.view);
    if (failed)
        return pitch_error(y[0], y[1]);
    PyObject *result = PyTuple_New(10);
    if (!result)
        return NULL;
    set_floats(result, 0, &c.mu, 1);
    PyTuple_SetItem(result, 1, PyLong_FromLong(k));
    set_floats(result, 2, c.z, PLANT_N_STATES);
    return result;
}

/* constants(physical) -> K: the generated constant pool of the 26 physical parameters (in the
 * order of BicycleParameters), computed in C. */
static PyObject *py_constants(PyObject *Py_UNUSED(self), PyObject *physical)
{
    double p[PLANT_N_PHYSICAL], K[PLANT_N_CONSTANTS];
    if (parse_floats(physical, PLANT_N_PHYSICAL, p, "expected the 26 physical parameters") < 0)
        return NULL;
    plant_constants(p, K);
    PyObject *result = PyTuple_New(PLANT_N_CONSTANTS);
    if (!result)
        return NULL;
    set_floats(result, 0, K, PLANT_N_CONSTANTS);
    return result;
}

static const char MODEL_CAPSULE[] = "fmu_plant.PlantModel";

static void free_model(PyObject *capsule)
{
    PyMem_Free(PyCapsule_GetPointer(capsule, MODEL_CAPSULE));
}

/* plant_model(physical, mode, wn, zeta, rate_limit, travel, wheel_time_constant,
 * max_substep) -> a capsule holding the PlantModel (plant_model_init; mode 0 servo, 1
 * torque; the parameters validated by the caller). */
static PyObject *py_plant_model(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs)
{
    if (check_nargs(nargs, 8, "(physical, mode, wn, zeta, rate_limit, travel, "
                    "wheel_time_constant, max_substep)") < 0)
        return NULL;
    double p[PLANT_N_PHYSICAL], x[6];
    if (parse_floats(args[0], PLANT_N_PHYSICAL, p, "expected the 26 physical parameters") < 0)
        return NULL;
    long mode = PyLong_AsLong(args[1]);
    for (int i = 0; i < 6; i++)
        x[i] = PyFloat_AsDouble(args[2 + i]);
    if (PyErr_Occurred())
        return NULL;
    if (mode != PLANT_SERVO && mode != PLANT_TORQUE) {
        PyErr_SetString(PyExc_ValueError, "mode must be 0 (servo) or 1 (torque)");
        return NULL;
    }
    PlantSettings settings;
    memset(&settings, 0, sizeof settings);
    settings.mode = (int)mode;
    settings.actuator_frequency = x[0];
    settings.actuator_damping = x[1];
    settings.steer_rate_limit = x[2];
    settings.steer_travel = x[3];
    settings.wheel_speed_time_constant = x[4];
    settings.max_substep = x[5];
    PlantModel *model = PyMem_Malloc(sizeof *model);
    if (!model)
        return PyErr_NoMemory();
    plant_model_init(model, p, &settings);
    PyObject *capsule = PyCapsule_New(model, MODEL_CAPSULE, free_model);
    if (!capsule)
        PyMem_Free(model);
    return capsule;
}

/* plant_advance(model, z, h, inputs, mu_guess) -> (mu, z(t + h) (8)): plant_advance of the
 * capsule's model; PitchError or RuntimeError (messages of Plant) on failure. */
static PyObject *py_plant_advance(PyObject *Py_UNUSED(self),
                                  PyObject *const *args, Py_ssize_t nargs)
{
    if (check_nargs(nargs, 5, "(model, z, h, inputs, mu_guess)") < 0)
        return NULL;
    const PlantModel *model = PyCapsule_GetPointer(args[0], MODEL_CAPSULE);
    if (!model)
        return NULL;
    double z[PLANT_N_STATES], u[PLANT_N_INPUTS];
    double h = PyFloat_AsDouble(args[2]), mu = PyFloat_AsDouble(args[4]);
    if (PyErr_Occurred() ||
        parse_floats(args[1], PLANT_N_STATES, z, "z must be a sequence of 8 floats") < 0 ||
        parse_floats(args[3], PLANT_N_INPUTS, u, "inputs must be a sequence of 4 floats") < 0)
        return NULL;
    PlantFailure failure;
    switch (plant_advance(model, u, h, z, &mu, &failure)) {
    case PLANT_OK:
        return pitch_and_values(mu, z, PLANT_N_STATES);
    case PLANT_NO_PITCH:
        return pitch_error(failure.theta, failure.delta);
    case PLANT_TOO_MANY_SUBSTEPS: {  /* Plant.advance refuses such a step before */
        PyObject *step = PyFloat_FromDouble(failure.h);
        PyObject *substep = PyFloat_FromDouble(failure.max_substep);
        if (step && substep)
            PyErr_Format(PyExc_RuntimeError, "h = %R s with max_substep = %R s needs more than "
                         "%d RK4 substeps, the limit per communication step (max_substep >= h "
                         "/ %d)", step, substep, PLANT_MAX_SUBSTEPS, PLANT_MAX_SUBSTEPS);
        Py_XDECREF(step);
        Py_XDECREF(substep);
        return NULL;
    }
    case PLANT_NOT_FINITE: {
        PyObject *state = PyList_New(PLANT_N_STATES);
        if (state) {
            for (int i = 0; i < PLANT_N_STATES; i++)
                PyList_SetItem(state, i, PyFloat_FromDouble(failure.z[i]));
            PyErr_Format(PyExc_RuntimeError, "RK4 produced a non-finite state %R", state);
            Py_DECREF(state);
        }
        return NULL;
    }
    }
    return NULL;
}

/* lean_row_batch(theta, delta, K, out): out[i] = (mu, lean_row...) for float64 arrays. */
static PyObject *py_lean_row_batch(PyObject *Py_UNUSED(self),
                                   PyObject *const *args, Py_ssize_t nargs)
{
    if (check_nargs(nargs, 4, "(theta, delta, K, out)") < 0)
        return NULL;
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
        double *out = bo.buf, a[PLANT_N_ARGS], mu = 0.0;
        failed = 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n && !failed; i++) {
            double *row = out + i * (N_LEAN_ROW + 1);
            failed = plant_configuration(K, theta[i], delta[i], &mu, a) ? (int)(i + 1) : 0;
            if (!failed) {
                row[0] = mu;
                plant_lean_row(K, a, row + 1);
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

/* a METH_FASTCALL entry of the method table: py_NAME as NAME */
#define FASTCALL(name, doc) {#name, (PyCFunction)(void (*)(void))py_##name, METH_FASTCALL, doc}

static PyMethodDef methods[] = {
    FASTCALL(lean_row,
     "lean_row(theta, delta, mu_guess, K) -> (mu, m11, m12, P1, c111, ..., c133)"),
    FASTCALL(equations,
     "equations(theta, delta, mu_guess, K) -> (mu, M upper triangle, c_abg (b <= g), P)"),
    FASTCALL(torque_field,
     "torque_field(z, steer_torque, drive_torque, mu_guess, K) -> (mu, z_dot): the torque-mode "
     "vector field"),
    FASTCALL(servo_field,
     "servo_field(z, phi_r_ddot, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, "
     "z_dot): the servo-mode vector field with the rear wheel's acceleration phi_r_ddot"),
    FASTCALL(servo_torque,
     "servo_torque(z, phi_r_ddot, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, "
     "steer torque) of the servo mode"),
    FASTCALL(servo_rk4,
     "servo_rk4(z, dt, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, z(dt)): one "
     "RK4 step of the servo mode with the ideal rear wheel"),
    FASTCALL(servo_rk4_steps,
     "servo_rk4_steps(z, dt, n, dc, ref_gain, rate_gain, rate_limit, mu_guess, K) -> (mu, k, "
     "z (8)): up to n servo_rk4 steps, stopping before one that changes rate-limit region."),
    {"constants", py_constants, METH_O,
     "constants(physical) -> K: the generated constant pool of the 26 physical parameters"},
    FASTCALL(plant_model,
     "plant_model(physical, mode, wn, zeta, rate_limit, travel, wheel_time_constant, "
     "max_substep) -> the PlantModel of fmu_plant/fmu/native/plant_model.c (a capsule)"),
    FASTCALL(plant_advance,
     "plant_advance(model, z, h, inputs, mu_guess) -> (mu, z (8)): one communication step "
     "of Plant.advance with integrator 'rk4'"),
    {"set_pitch_error", py_set_pitch_error, METH_O,
     "set_pitch_error(cls): the exception class raised when no pitch is found"},
    FASTCALL(lean_row_batch,
     "lean_row_batch(theta, delta, K, out): out[i] = (mu, lean_row...) for float64 arrays"),
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_whipple_ext", NULL, -1, methods,
                                     NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__whipple_ext(void)
{
    return PyModule_Create(&module);
}
