/* _loop.c: the compiled stepping loop of the co-simulation master (cosim/engine/compiled.py).
 *
 * A Loop runs the communication points of a planned exchange (cosim/engine/exchange.py) with
 * the coupling of cosim/engine/coupling.py, calling the FMUs' FMI functions through their
 * addresses, on the master's own tables (ctypes arrays) and into a row buffer, for as many
 * points as it can before Python must act: the end, a failure, a full row buffer, a SIGINT.
 * The FMI calls, their order and arguments, the delay lines and the rows are those of the
 * Python loop, bit for bit.
 *
 * loop(scheme, t0, h, n, sigint, fatal, components, ops, entries, lines, columns, visits) -> a
 * capsule holding the Loop: the program as Python sequences of tuples of integers (addresses)
 * and floats (compiled.py documents every field); run(loop, k, buffer) runs points k, k + 1,
 * ... into the writable float64 buffer (rows of 1 + len(columns) values: time, the recorded
 * columns) and returns (code, k, rows, component, status, rule, mark, exception): why it
 * stopped (STOP_*), the point, the rows written, and the failure's details.  fatal[j] (the
 * address of C ints) is set when component j is left in fmi2Fatal as Instance.fatal would be:
 * by its doStep, or by a failed call of its ops.
 *
 * The Python thread state (the GIL) is held, as Python-based FMUs and the FMUs' logger
 * callbacks run Python code in this thread, and given up for a moment every YIELD_POINTS
 * points so that other Python threads run.  Nothing is allocated after the constructor; no
 * global mutable state.
 */
#include "_loop.h"

/* --- the Python functions ----------------------------------------------------------------- */

static void *address_of(PyObject *item)
{
    return (void *)(uintptr_t)PyLong_AsUnsignedLongLong(item);
}

static Function function_at(PyObject *item)
{
    return (Function)(uintptr_t)PyLong_AsUnsignedLongLong(item);
}

/* The sequence obj as a list of tuples of `width` items each (a new reference), or NULL. */
static PyObject *records(PyObject *obj, Py_ssize_t width, const char *what)
{
    PyObject *seq = PySequence_Fast(obj, what);
    if (!seq)
        return NULL;
    for (Py_ssize_t i = 0; i < PySequence_Fast_GET_SIZE(seq); i++) {
        PyObject *item = PySequence_Fast_GET_ITEM(seq, i);
        if (!PyTuple_Check(item) || PyTuple_GET_SIZE(item) != width) {
            PyErr_Format(PyExc_TypeError, "%s: item %zd is not a tuple of %zd", what, i, width);
            Py_DECREF(seq);
            return NULL;
        }
    }
    return seq;
}

#define ITEM(t, i) PyTuple_GET_ITEM((t), (i))

/* A zeroed array of an element of `size` bytes per item of seq (one more: never empty); *n
 * is set to the number of items. */
static void *array_for(PyObject *seq, Py_ssize_t *n, size_t size)
{
    *n = PySequence_Fast_GET_SIZE(seq);
    return PyMem_Calloc((size_t)*n + 1, size);
}

/* Fills one element (`item`) from tuple t, the i-th of its table; sets a Python error if the
 * row is invalid. */
typedef void (*RowParser)(const Loop *L, PyObject *t, void *item, Py_ssize_t i);

/* The array of a table seq (array_for), its elements filled by `row` until the first error:
 * NULL if out of memory; a Python error is set if a row was invalid. */
static void *parse_rows(const Loop *L, PyObject *seq, Py_ssize_t *n, size_t size,
                        RowParser row)
{
    char *array = array_for(seq, n, size);
    for (Py_ssize_t i = 0; array && i < *n && !PyErr_Occurred(); i++)
        row(L, PySequence_Fast_GET_ITEM(seq, i), array + (size_t)i * size, i);
    return array;
}

/* Parse table seq into L->field (L->count elements) with `row`: 0, or -1 (out of memory or
 * an invalid row). */
#define PARSE_TABLE(L, field, count, seq, row)                                           \
    (((L)->field = parse_rows((L), (seq), &(L)->count, sizeof *(L)->field, (row))) &&    \
     !PyErr_Occurred() ? 0 : -1)

static void parse_component(const Loop *L, PyObject *t, void *item, Py_ssize_t i)
{
    Component *c = item;
    (void)L;
    (void)i;
    c->do_step = (DoStep)function_at(ITEM(t, 0));
    c->component = address_of(ITEM(t, 1));
    c->N = PyLong_AsLong(ITEM(t, 2));
    c->get_stop = function_at(ITEM(t, 3));
    c->stop_vrs = address_of(ITEM(t, 4));
    c->stop = address_of(ITEM(t, 5));
    c->n_stop = (size_t)PyLong_AsSsize_t(ITEM(t, 6));
    c->get_status = (GetBooleanStatus)function_at(ITEM(t, 7));
    c->messages = address_of(ITEM(t, 8));
    if (!PyErr_Occurred() && c->N < 1)
        PyErr_SetString(PyExc_ValueError, "a step multiple is < 1");
}

static void parse_op(const Loop *L, PyObject *t, void *item, Py_ssize_t i)
{
    Op *op = item;
    op->kind = (int)PyLong_AsLong(ITEM(t, 0));
    op->owner = (int)PyLong_AsLong(ITEM(t, 1));
    op->real = PyObject_IsTrue(ITEM(t, 2));
    op->call = function_at(ITEM(t, 3));
    op->component = address_of(ITEM(t, 4));
    op->vrs = address_of(ITEM(t, 5));
    op->n = (size_t)PyLong_AsSsize_t(ITEM(t, 6));
    op->values = address_of(ITEM(t, 7));
    op->first = PyLong_AsSsize_t(ITEM(t, 8));
    op->count = PyLong_AsSsize_t(ITEM(t, 9));
    op->line = PyLong_AsSsize_t(ITEM(t, 10));
    op->source = address_of(ITEM(t, 11));
    if (PyErr_Occurred())
        return;
    if (op->kind < OP_READ || op->kind > OP_ADVANCE || op->owner < 0 ||
        op->owner >= L->n_components || op->first < 0 || op->count < 0 ||
        op->first + op->count > L->n_entries ||
        (op->kind == OP_ADVANCE && (op->line < 0 || op->line >= L->n_lines)))
        PyErr_Format(PyExc_ValueError, "op %zd is out of range", i);
}

static void parse_entry(const Loop *L, PyObject *t, void *item, Py_ssize_t i)
{
    Entry *e = item;
    e->kind = (int)PyLong_AsLong(ITEM(t, 0));
    e->index = PyLong_AsSsize_t(ITEM(t, 1));
    e->source = address_of(ITEM(t, 2));
    e->line = PyLong_AsSsize_t(ITEM(t, 3));
    e->get = function_at(ITEM(t, 4));
    e->component = address_of(ITEM(t, 5));
    e->vr = address_of(ITEM(t, 6));
    if (PyErr_Occurred())
        return;
    const int lined = e->kind == ENTRY_PEEK || e->kind == ENTRY_SHIFT;
    if (e->kind < ENTRY_COPY || e->kind > ENTRY_GET || e->index < 0 ||
        e->line >= L->n_lines || (lined && e->line < 0))
        PyErr_Format(PyExc_ValueError, "entry %zd is out of range", i);
}

/* lines: (initial values, oldest first) per delay line. */
static int parse_lines(Loop *L, PyObject *seq)
{
    Py_ssize_t total = 0;
    L->n_lines = PySequence_Fast_GET_SIZE(seq);
    for (Py_ssize_t i = 0; i < L->n_lines; i++) {
        const Py_ssize_t n = PySequence_Size(ITEM(PySequence_Fast_GET_ITEM(seq, i), 0));
        if (n < 1) {
            if (!PyErr_Occurred())
                PyErr_Format(PyExc_ValueError, "delay line %zd is empty", i);
            return -1;
        }
        total += n;
    }
    L->lines = PyMem_Calloc((size_t)L->n_lines + 1, sizeof *L->lines);
    L->line_values = PyMem_Calloc((size_t)total + 1, sizeof *L->line_values);
    if (!L->lines || !L->line_values)
        return -1;
    double *next = L->line_values;
    for (Py_ssize_t i = 0; i < L->n_lines; i++) {
        PyObject *values = PySequence_Fast(ITEM(PySequence_Fast_GET_ITEM(seq, i), 0),
                                           "a delay line");
        if (!values)
            return -1;
        L->lines[i].values = next;
        L->lines[i].length = PySequence_Fast_GET_SIZE(values);
        for (Py_ssize_t j = 0; j < L->lines[i].length; j++)
            *next++ = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(values, j));
        Py_DECREF(values);
    }
    return PyErr_Occurred() ? -1 : 0;
}

static void parse_column(const Loop *L, PyObject *t, void *item, Py_ssize_t i)
{
    Column *column = item;
    (void)L;
    (void)i;
    column->address = address_of(ITEM(t, 0));
    column->real = PyObject_IsTrue(ITEM(t, 1));
}

static void parse_visit(const Loop *L, PyObject *t, void *item, Py_ssize_t i)
{
    Visit *v = item;
    v->component = (int)PyLong_AsLong(ITEM(t, 0));
    v->first = PyLong_AsSsize_t(ITEM(t, 1));
    v->count = PyLong_AsSsize_t(ITEM(t, 2));
    if (!PyErr_Occurred() && (v->component < 0 || v->component >= L->n_components ||
                              v->first < 0 || v->count < 0 ||
                              v->first + v->count > L->n_ops))
        PyErr_Format(PyExc_ValueError, "visit %zd is out of range", i);
}

static const char LOOP_CAPSULE[] = "cosim.engine._loop.Loop";

static void free_loop(Loop *L)
{
    PyMem_Free(L->components);
    PyMem_Free(L->ops);
    PyMem_Free(L->entries);
    PyMem_Free(L->lines);
    PyMem_Free(L->line_values);
    PyMem_Free(L->columns);
    PyMem_Free(L->visits);
    PyMem_Free(L);
}

static void free_capsule(PyObject *capsule)
{
    free_loop(PyCapsule_GetPointer(capsule, LOOP_CAPSULE));
}

static PyObject *py_loop(PyObject *module, PyObject *args)
{
    int scheme;
    double t0, h;
    long n;
    PyObject *sigint, *fatal, *objs[6], *seqs[6] = {NULL, NULL, NULL, NULL, NULL, NULL};
    static const Py_ssize_t widths[6] = {9, 12, 7, 1, 2, 3};
    static const char *const what[6] = {"components", "ops", "entries", "lines", "columns",
                                        "visits"};
    (void)module;
    if (!PyArg_ParseTuple(args, "iddlOOOOOOOO", &scheme, &t0, &h, &n, &sigint, &fatal,
                          &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &objs[5]))
        return NULL;
    Loop *L = PyMem_Calloc(1, sizeof *L);
    if (!L)
        return PyErr_NoMemory();
    int failed = 0;
    for (int i = 0; i < 6 && !failed; i++)
        failed = !(seqs[i] = records(objs[i], widths[i], what[i]));
    if (!failed) {
        L->scheme = scheme;
        L->t0 = t0;
        L->h = h;
        L->n = n;
        L->sigint = address_of(sigint);
        L->fatal = address_of(fatal);
        /* lines and entries before the ops that refer to them */
        failed = PARSE_TABLE(L, components, n_components, seqs[0], parse_component) ||
                 parse_lines(L, seqs[3]) ||
                 PARSE_TABLE(L, entries, n_entries, seqs[2], parse_entry) ||
                 PARSE_TABLE(L, ops, n_ops, seqs[1], parse_op) ||
                 PARSE_TABLE(L, columns, n_columns, seqs[4], parse_column) ||
                 PARSE_TABLE(L, visits, n_visits, seqs[5], parse_visit);
        if (!failed && scheme != SCHEME_SEQUENCED && scheme != SCHEME_GAUSS_SEIDEL) {
            PyErr_SetString(PyExc_ValueError, "unknown scheme");
            failed = 1;
        }
    }
    for (int i = 0; i < 6; i++)
        Py_XDECREF(seqs[i]);
    PyObject *capsule = failed ? NULL : PyCapsule_New(L, LOOP_CAPSULE, free_capsule);
    if (!capsule) {
        if (!PyErr_Occurred())
            PyErr_NoMemory();
        free_loop(L);
    }
    return capsule;
}

static PyObject *stopped(const Stop *s, long k, Py_ssize_t rows, PyObject *exception)
{
    return Py_BuildValue("(ilniiilN)", s->code, k, rows, s->component, s->status, s->rule,
                         s->mark, exception);
}

static PyObject *py_run(PyObject *module, PyObject *args)
{
    PyObject *capsule;
    long k;
    Py_buffer buffer;
    (void)module;
    if (!PyArg_ParseTuple(args, "Olw*", &capsule, &k, &buffer))
        return NULL;
    Loop *L = PyCapsule_GetPointer(capsule, LOOP_CAPSULE);
    if (!L) {
        PyBuffer_Release(&buffer);
        return NULL;
    }
    const Py_ssize_t width = 1 + L->n_columns;
    const Py_ssize_t capacity = buffer.len / (Py_ssize_t)sizeof(double) / width;
    double *rows = buffer.buf;
    Py_ssize_t n_rows = 0;
    Stop s;
    memset(&s, 0, sizeof s);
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
            return stopped(&s, k, n_rows, value);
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
    return stopped(&s, k, n_rows, Py_None);
}

static PyMethodDef methods[] = {
    {"loop", py_loop, METH_VARARGS,
     "loop(scheme, t0, h, n, sigint, fatal, components, ops, entries, lines, columns, "
     "visits) -> a "
     "capsule holding the Loop (module docstring)"},
    {"run", py_run, METH_VARARGS,
     "run(loop, k, buffer) -> (code, k, rows, component, status, rule, mark, "
     "exception): the points from k into the rows of buffer (module docstring)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "_loop", "The compiled stepping loop of the co-simulation master.",
    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__loop(void)
{
    return PyModule_Create(&module_def);
}
