/* _loop.c: the compiled stepping loop of the co-simulation master (cosim/engine/compiled.py).
 *
 * A Loop runs the communication points of a planned exchange (cosim/engine/exchange.py) with
 * the coupling of cosim/engine/coupling.py, calling the FMUs' FMI functions through their
 * addresses, on the master's own tables (ctypes arrays) and into a row buffer, for as many
 * points as it can before Python must act: the end, a failure, a full row buffer, a SIGINT.
 * The FMI calls, their order and arguments, the delay lines and the rows are those of the
 * Python loop, bit for bit.
 *
 * The program is a Loop and its tables (_loop.h), built by compiled.py as ctypes structures
 * whose layout it checks against layout() (every record's size, every field's offset and
 * size) at import.  run(loop, k, buffer, stop) checks the
 * program's indices, runs points k, k + 1, ... of the Loop at address `loop` into the writable
 * float64 buffer (rows of 1 + n_columns values: time, the recorded columns), fills the Stop at
 * address `stop` (why it stopped, STOP_*, the point, the rows written and the failure's
 * details) and returns the Python exception of a signal handler (STOP_RAISED) or None.
 * fatal[j] is set when component j is left in fmi2Fatal as Instance.fatal would be: by its
 * doStep, or by a failed call of its ops.  The enums of _loop.h are the module's constants.
 *
 * The Python thread state (the GIL) is held, as Python-based FMUs and the FMUs' logger
 * callbacks run Python code in this thread, and given up for a moment every YIELD_POINTS
 * points so that other Python threads run.  Nothing is allocated in run(); no global mutable
 * state.
 */
#include "_loop.h"

#include <stddef.h>

/* --- the program's checks ----------------------------------------------------------------- */

static int in_range(Py_ssize_t first, Py_ssize_t count, Py_ssize_t n)
{
    return first >= 0 && count >= 0 && first + count <= n;
}

/* Why the program L cannot run (a Python ValueError is set), or 0 if it can. */
static int invalid(const Loop *L)
{
    if (L->scheme != SCHEME_SEQUENCED && L->scheme != SCHEME_GAUSS_SEIDEL) {
        PyErr_SetString(PyExc_ValueError, "unknown scheme");
        return -1;
    }
    for (Py_ssize_t j = 0; j < L->n_components; j++)
        if (L->components[j].N < 1) {
            PyErr_Format(PyExc_ValueError, "component %zd: a step multiple is < 1", j);
            return -1;
        }
    for (Py_ssize_t i = 0; i < L->n_lines; i++)
        if (L->lines[i].length < 1 || L->lines[i].head < 0 ||
            L->lines[i].head >= L->lines[i].length) {
            PyErr_Format(PyExc_ValueError, "delay line %zd is empty or its head is out of range",
                         i);
            return -1;
        }
    for (Py_ssize_t i = 0; i < L->n_entries; i++) {
        const Entry *e = &L->entries[i];
        const int lined = e->kind == ENTRY_PEEK || e->kind == ENTRY_SHIFT;
        if (e->kind < ENTRY_COPY || e->kind > ENTRY_GET || e->index < 0 ||
            e->line >= L->n_lines || (lined && e->line < 0)) {
            PyErr_Format(PyExc_ValueError, "entry %zd is out of range", i);
            return -1;
        }
    }
    for (Py_ssize_t i = 0; i < L->n_ops; i++) {
        const Op *op = &L->ops[i];
        if (op->kind < OP_READ || op->kind > OP_ADVANCE || op->owner < 0 ||
            op->owner >= L->n_components || !in_range(op->first, op->count, L->n_entries) ||
            (op->kind == OP_ADVANCE && (op->line < 0 || op->line >= L->n_lines))) {
            PyErr_Format(PyExc_ValueError, "op %zd is out of range", i);
            return -1;
        }
    }
    for (Py_ssize_t i = 0; i < L->n_visits; i++) {
        const Visit *v = &L->visits[i];
        if (v->component < 0 || v->component >= L->n_components ||
            !in_range(v->first, v->count, L->n_ops)) {
            PyErr_Format(PyExc_ValueError, "visit %zd is out of range", i);
            return -1;
        }
    }
    return 0;
}

/* --- the layout of the records ------------------------------------------------------------ */

typedef struct {
    const char *name;
    size_t offset, size;
} Field;

#define FIELD(T, f) {#f, offsetof(T, f), sizeof(((T *)0)->f)}

static const Field COMPONENT_FIELDS[] = {
    FIELD(Component, do_step), FIELD(Component, component), FIELD(Component, N),
    FIELD(Component, get_stop), FIELD(Component, stop_vrs), FIELD(Component, n_stop),
    FIELD(Component, stop), FIELD(Component, get_status), FIELD(Component, messages)};
static const Field OP_FIELDS[] = {
    FIELD(Op, kind), FIELD(Op, owner), FIELD(Op, real), FIELD(Op, call), FIELD(Op, component),
    FIELD(Op, vrs), FIELD(Op, n), FIELD(Op, values), FIELD(Op, first), FIELD(Op, count),
    FIELD(Op, line), FIELD(Op, source)};
static const Field ENTRY_FIELDS[] = {
    FIELD(Entry, kind), FIELD(Entry, index), FIELD(Entry, source), FIELD(Entry, line),
    FIELD(Entry, get), FIELD(Entry, component), FIELD(Entry, vr)};
static const Field LINE_FIELDS[] = {FIELD(Line, values), FIELD(Line, length),
                                    FIELD(Line, head)};
static const Field COLUMN_FIELDS[] = {FIELD(Column, address), FIELD(Column, real)};
static const Field VISIT_FIELDS[] = {FIELD(Visit, component), FIELD(Visit, first),
                                     FIELD(Visit, count)};
static const Field STOP_FIELDS[] = {
    FIELD(Stop, code), FIELD(Stop, component), FIELD(Stop, status), FIELD(Stop, rule),
    FIELD(Stop, mark), FIELD(Stop, k), FIELD(Stop, rows)};
static const Field LOOP_FIELDS[] = {
    FIELD(Loop, scheme), FIELD(Loop, t0), FIELD(Loop, h), FIELD(Loop, n), FIELD(Loop, sigint),
    FIELD(Loop, fatal), FIELD(Loop, components), FIELD(Loop, ops), FIELD(Loop, entries),
    FIELD(Loop, lines), FIELD(Loop, columns), FIELD(Loop, visits),
    FIELD(Loop, n_components), FIELD(Loop, n_ops), FIELD(Loop, n_entries),
    FIELD(Loop, n_lines), FIELD(Loop, n_columns), FIELD(Loop, n_visits)};

typedef struct {
    const char *name;
    size_t size;
    const Field *fields;
    size_t n_fields;
} Record;

#define RECORD(T, fields) {#T, sizeof(T), fields, sizeof fields / sizeof fields[0]}

static const Record RECORDS[] = {
    RECORD(Component, COMPONENT_FIELDS), RECORD(Op, OP_FIELDS), RECORD(Entry, ENTRY_FIELDS),
    RECORD(Line, LINE_FIELDS), RECORD(Column, COLUMN_FIELDS), RECORD(Visit, VISIT_FIELDS),
    RECORD(Stop, STOP_FIELDS), RECORD(Loop, LOOP_FIELDS)};

/* The fields of one record as {name: (offset, size)} (a new reference), or NULL. */
static PyObject *offsets(const Record *r)
{
    PyObject *fields = PyDict_New();
    for (size_t i = 0; fields && i < r->n_fields; i++) {
        PyObject *field = Py_BuildValue("(nn)", (Py_ssize_t)r->fields[i].offset,
                                        (Py_ssize_t)r->fields[i].size);
        if (!field || PyDict_SetItemString(fields, r->fields[i].name, field) < 0)
            Py_CLEAR(fields);
        Py_XDECREF(field);
    }
    return fields;
}

static PyObject *py_layout(PyObject *module, PyObject *args)
{
    (void)module;
    (void)args;
    PyObject *layout = PyDict_New();
    for (size_t i = 0; layout && i < sizeof RECORDS / sizeof RECORDS[0]; i++) {
        PyObject *fields = offsets(&RECORDS[i]);
        PyObject *record = fields ? Py_BuildValue("(nN)", (Py_ssize_t)RECORDS[i].size, fields)
                                  : NULL;
        if (!record || PyDict_SetItemString(layout, RECORDS[i].name, record) < 0)
            Py_CLEAR(layout);
        Py_XDECREF(record);
    }
    return layout;
}

/* --- running ------------------------------------------------------------------------------ */

static void *address_of(PyObject *item)
{
    return (void *)(uintptr_t)PyLong_AsUnsignedLongLong(item);
}

/* *s with the point and the rows into *out; returns exception (a new reference). */
static PyObject *stopped(Stop *out, const Stop *s, long k, Py_ssize_t rows, PyObject *exception)
{
    *out = *s;
    out->k = k;
    out->rows = rows;
    return exception;
}

static PyObject *py_run(PyObject *module, PyObject *args)
{
    PyObject *loop, *stop;
    long k;
    Py_buffer buffer;
    (void)module;
    if (!PyArg_ParseTuple(args, "Olw*O", &loop, &k, &buffer, &stop))
        return NULL;
    Loop *L = address_of(loop);
    Stop *out = address_of(stop);
    if (PyErr_Occurred() || !L || !out || invalid(L)) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "a NULL loop or stop");
        PyBuffer_Release(&buffer);
        return NULL;
    }
    const Py_ssize_t width = 1 + L->n_columns;
    const Py_ssize_t capacity = buffer.len / (Py_ssize_t)sizeof(double) / width;
    double *rows = buffer.buf;
    Py_ssize_t n_rows = 0;
    Stop s;
    memset(&s, 0, sizeof s);
    s.rule = -1;
    s.code = STOP_DONE;
    for (; k <= L->n; k++) {
        if (n_rows == capacity) {
            s.code = STOP_FULL;
            break;
        }
        const int last = k == L->n;
        int recorded = 0;
        const int failed = L->scheme == SCHEME_SEQUENCED
            ? loop_sequenced_point(L, k, last, rows + n_rows * width, &recorded, &s)
            : loop_gauss_seidel_point(L, k, last, rows + n_rows * width, &recorded, &s);
        n_rows += recorded;
        if (failed)
            break;
        if (last)
            break;
        if (PyErr_CheckSignals() < 0) {
            PyObject *type, *value, *traceback;
            PyErr_Fetch(&type, &value, &traceback);
            PyErr_NormalizeException(&type, &value, &traceback);
            if (traceback)
                PyException_SetTraceback(value, traceback);
            Py_XDECREF(type);
            Py_XDECREF(traceback);
            s.code = STOP_RAISED;
            PyBuffer_Release(&buffer);
            return stopped(out, &s, k, n_rows, value);
        }
        if (*L->sigint) {
            s.code = STOP_INTERRUPTED;
            break;
        }
        if (k % YIELD_POINTS == YIELD_POINTS - 1) {
            Py_BEGIN_ALLOW_THREADS
            Py_END_ALLOW_THREADS
        }
    }
    PyBuffer_Release(&buffer);
    Py_INCREF(Py_None);
    return stopped(out, &s, k, n_rows, Py_None);
}

static PyMethodDef methods[] = {
    {"layout", py_layout, METH_NOARGS,
     "layout() -> {record: (sizeof, {field: (offsetof, sizeof)})} of the records of "
     "_loop.h"},
    {"run", py_run, METH_VARARGS,
     "run(loop, k, buffer, stop) -> the exception of a signal handler or None: the points "
     "from k into the rows of buffer, why they stopped into the Stop at address stop "
     "(module docstring)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "_loop", "The compiled stepping loop of the co-simulation master.",
    -1, methods, NULL, NULL, NULL, NULL};

#define CONSTANT(m, name) PyModule_AddIntConstant((m), #name, (name))

PyMODINIT_FUNC PyInit__loop(void)
{
    PyObject *m = PyModule_Create(&module_def);
    if (!m)
        return NULL;
    if (CONSTANT(m, SCHEME_SEQUENCED) || CONSTANT(m, SCHEME_GAUSS_SEIDEL) ||
        CONSTANT(m, OP_READ) || CONSTANT(m, OP_WRITE) || CONSTANT(m, OP_ADVANCE) ||
        CONSTANT(m, ENTRY_COPY) || CONSTANT(m, ENTRY_PEEK) || CONSTANT(m, ENTRY_SHIFT) ||
        CONSTANT(m, ENTRY_GET) || CONSTANT(m, STOP_DONE) || CONSTANT(m, STOP_FULL) ||
        CONSTANT(m, STOP_INTERRUPTED) || CONSTANT(m, STOP_CALL) || CONSTANT(m, STOP_STEP) ||
        CONSTANT(m, STOP_RULE) || CONSTANT(m, STOP_NONFINITE) || CONSTANT(m, STOP_CHECK_READ) ||
        CONSTANT(m, STOP_RAISED) || CONSTANT(m, STOP_TERMINATED)) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
