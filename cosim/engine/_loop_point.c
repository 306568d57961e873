/* _loop_point.c: a communication point of the compiled loop (_loop.c): the values, the ops,
 * the steps and the row of one point, as coupling.py's schemes make them. No allocation, no
 * Python calls. */
#include "_loop.h"

/* --- values ------------------------------------------------------------------------------ */

static size_t element_size(int real)
{
    return real ? sizeof(double) : sizeof(int);
}

static double load(const char *p, int real)
{
    if (real) {
        double v;
        memcpy(&v, p, sizeof v);
        return v;
    }
    int i;
    memcpy(&i, p, sizeof i);
    return (double)i;
}

static void put(char *p, int real, double v)
{
    if (real) {
        memcpy(p, &v, sizeof v);
    } else {
        const int i = (int)v;
        memcpy(p, &i, sizeof i);
    }
}

/* The oldest value of the line out, v in (deque.append(v); deque.popleft()). */
static double shift(Line *line, double v)
{
    const double out = line->values[line->head];
    line->values[line->head] = v;
    line->head = line->head + 1 == line->length ? 0 : line->head + 1;
    return out;
}

static int get_values(Function f, void *c, const ValueReference *vrs, size_t n, char *v,
                      int real)
{
    return real ? ((GetReal)f)(c, vrs, n, (double *)(void *)v)
                : ((GetInteger)f)(c, vrs, n, (int *)(void *)v);
}

static int set_values(Function f, void *c, const ValueReference *vrs, size_t n,
                      const char *v, int real)
{
    return real ? ((SetReal)f)(c, vrs, n, (const double *)(const void *)v)
                : ((SetInteger)f)(c, vrs, n, (const int *)(const void *)v);
}

/* --- a communication point --------------------------------------------------------------- */

static int active(const Loop *L, int owner, long k)
{
    return k % L->components[owner].N == 0;
}

/* The entries of a write, then the set call: 0, or the failing status. */
static int write_op(Loop *L, const Op *op)
{
    const size_t size = element_size(op->real);
    for (Py_ssize_t e = op->first; e < op->first + op->count; e++) {
        const Entry *en = &L->entries[e];
        char *dst = op->values + (size_t)en->index * size;
        switch (en->kind) {
        case ENTRY_COPY:
            memcpy(dst, en->source, size);
            break;
        case ENTRY_PEEK: {
            const Line *line = &L->lines[en->line];
            put(dst, op->real, line->values[line->head]);
            break;
        }
        case ENTRY_SHIFT:
            put(dst, op->real, shift(&L->lines[en->line], load(en->source, op->real)));
            break;
        default: { /* ENTRY_GET */
            double real_value;
            int int_value;
            char *value = op->real ? (char *)&real_value : (char *)&int_value;
            const int status = get_values(en->get, en->component, en->vr, 1, value, op->real);
            if (status > FMI2_WARNING)
                return status;
            if (en->line >= 0)
                put(value, op->real, shift(&L->lines[en->line], load(value, op->real)));
            memcpy(dst, value, size);
        }
        }
    }
    const int status = set_values(op->call, op->component, op->vrs, op->n, op->values,
                                  op->real);
    return status > FMI2_WARNING ? status : 0;
}

/* One op: 0, or the failing status. */
static int run_op(Loop *L, const Op *op)
{
    if (op->kind == OP_READ) {
        const int status = get_values(op->call, op->component, op->vrs, op->n, op->values,
                                      op->real);
        return status > FMI2_WARNING ? status : 0;
    }
    if (op->kind == OP_WRITE)
        return write_op(L, op);
    shift(&L->lines[op->line], load(op->source, op->real));
    return 0;
}

/* The stop check of c: 0 (*rule set to the first true stop variable, -1 if none), or the
 * failing status of its read. */
static int stop_check(const Component *c, int *rule)
{
    *rule = -1;
    if (!c->get_stop)
        return 0;
    const int status = ((GetInteger)c->get_stop)(c->component, c->stop_vrs, c->n_stop, c->stop);
    if (status > FMI2_WARNING)
        return status;
    for (size_t v = 0; v < c->n_stop && *rule < 0; v++)
        if (c->stop[v])
            *rule = (int)v;
    return 0;
}

/* After doStep returned fmi2Discard: the component asks to end the simulation. */
static int terminated(const Component *c)
{
    int value = 0;
    return c->get_status(c->component, FMI2_TERMINATED, &value) <= FMI2_WARNING && value;
}

/* A failed get or set of component j's ops (coupling.call_failure): -1 with s. */
static int call_failed(const Loop *L, int j, int status, Stop *s)
{
    s->code = STOP_CALL;
    s->component = j;
    s->status = status;
    s->rule = -1;
    s->mark = 0;
    if (status == FMI2_FATAL)
        L->fatal[j] = 1;
    return -1;
}

/* doStep of component j from t_k, then its stop check (coupling.step): 0, or -1 with s. */
static int step(const Loop *L, int j, long k, Stop *s)
{
    const Component *c = &L->components[j];
    const double t = L->t0 + (double)k * L->h;
    const long mark = *c->messages;
    const int status = c->do_step(c->component, t, L->h * (double)c->N, 1);
    int rule;
    const int read = stop_check(c, &rule);
    const int failed = status > FMI2_WARNING;
    if (!read && !failed && rule < 0)
        return 0;
    s->code = read ? STOP_CHECK_READ : !failed ? STOP_RULE
              : status == FMI2_DISCARD && rule < 0 && c->get_status && terminated(c)
              ? STOP_TERMINATED
              : STOP_STEP;
    s->component = j;
    s->status = read ? read : failed ? status : 0;
    s->rule = rule;
    s->mark = mark;
    if (failed && status == FMI2_FATAL)
        L->fatal[j] = 1;
    return -1;
}

/* The row at t_k: time and the recorded columns; 0, or -1 if one is not finite. */
static int record(const Loop *L, long k, double *row)
{
    int finite = 1;
    row[0] = L->t0 + (double)k * L->h;
    for (Py_ssize_t j = 0; j < L->n_columns; j++) {
        row[1 + j] = load(L->columns[j].address, L->columns[j].real);
        finite &= isfinite(row[1 + j]) != 0;
    }
    return finite ? 0 : -1;
}

/* feedthrough, jacobi (coupling._Sequenced.point): the ops in order, the row, the steps. */
int loop_sequenced_point(Loop *L, long k, int last, double *row, int *recorded, Stop *s)
{
    for (Py_ssize_t i = 0; i < L->n_ops; i++) {
        const Op *op = &L->ops[i];
        if (!active(L, op->owner, k))
            continue;
        const int status = run_op(L, op);
        if (status)
            return call_failed(L, op->owner, status, s);
    }
    *recorded = 1;
    if (record(L, k, row)) {
        s->code = STOP_NONFINITE;
        return -1;
    }
    if (last)
        return 0;
    for (int j = 0; j < (int)L->n_components; j++)
        if (active(L, j, k) && step(L, j, k, s))
            return -1;
    return 0;
}

/* gauss-seidel (coupling.GaussSeidel.point): each visit's writes and reads and its step (none
 * after a failure), the row, then the last failure of the point. */
int loop_gauss_seidel_point(Loop *L, long k, int last, double *row, int *recorded,
                             Stop *s)
{
    int failed = 0;
    for (Py_ssize_t v = 0; v < L->n_visits; v++) {
        const Visit *visit = &L->visits[v];
        if (!active(L, visit->component, k))
            continue;
        int status = 0;
        for (Py_ssize_t i = visit->first; i < visit->first + visit->count && !status; i++)
            status = run_op(L, &L->ops[i]);
        if (status) {
            failed = call_failed(L, visit->component, status, s);
        } else if (!last && !failed && step(L, visit->component, k, s)) {
            if (s->code == STOP_CHECK_READ) /* an FMI call failure of the visit */
                call_failed(L, visit->component, s->status, s);
            failed = 1;
        }
    }
    *recorded = 1;
    if (record(L, k, row)) {
        s->code = STOP_NONFINITE;
        return -1;
    }
    return failed ? -1 : 0;
}
