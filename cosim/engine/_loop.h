/* _loop.h: the program of the compiled stepping loop and the communication point of each
 * coupling (_loop_point.c).
 *
 * The records below are the one definition of the program: cosim/engine/compiled.py builds
 * them as ctypes structures (arrays owned by Python) and checks at import that its layout is
 * this one (sizeof and offsetof of every field, exported by _loop.layout(), _loop.c); the
 * enums are exported as the module's integer constants. */
#ifndef BIKEFMU_LOOP_H
#define BIKEFMU_LOOP_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

typedef unsigned int ValueReference;              /* fmi2ValueReference */
typedef void (*Function)(void);                   /* an FMI function, cast at the call */
typedef int (*GetReal)(void *, const ValueReference *, size_t, double *);
typedef int (*GetInteger)(void *, const ValueReference *, size_t, int *); /* Boolean too */
typedef int (*SetReal)(void *, const ValueReference *, size_t, const double *);
typedef int (*SetInteger)(void *, const ValueReference *, size_t, const int *);
typedef int (*DoStep)(void *, double, double, int);
typedef int (*GetBooleanStatus)(void *, int, int *);

enum { FMI2_WARNING = 1, FMI2_DISCARD = 2, FMI2_FATAL = 4 }; /* above warning: a failure */
enum { FMI2_TERMINATED = 3 };                     /* the fmi2StatusKind fmi2Terminated */
enum { YIELD_POINTS = 256 };                      /* points between two yields of the GIL */
enum { SCHEME_SEQUENCED = 0, SCHEME_GAUSS_SEIDEL = 1 };
enum { OP_READ = 0, OP_WRITE = 1, OP_ADVANCE = 2 };
enum { ENTRY_COPY = 0, ENTRY_PEEK = 1, ENTRY_SHIFT = 2, ENTRY_GET = 3 };
enum {
    STOP_DONE = 0,        /* every point run */
    STOP_FULL = 1,        /* the row buffer is full before point k */
    STOP_INTERRUPTED = 2, /* SIGINT after point k */
    STOP_CALL = 3,        /* a get or set of component failed with status */
    STOP_STEP = 4,        /* doStep of component failed with status (rule: its check) */
    STOP_RULE = 5,        /* stop variable `rule` of component is true after its step */
    STOP_NONFINITE = 6,   /* a recorded value of the last row is not finite */
    STOP_CHECK_READ = 7,  /* the stop check of component failed with status */
    STOP_RAISED = 8,      /* a Python exception (of a signal handler): exception */
    STOP_TERMINATED = 9   /* doStep of component returned fmi2Discard, then fmi2Terminated */
};

typedef struct {
    DoStep do_step;
    void *component;
    long N;                    /* step multiple */
    Function get_stop;         /* fmi2GetBoolean, NULL without stop variables */
    const ValueReference *stop_vrs;
    size_t n_stop;
    int *stop;                 /* the slots the check reads into */
    GetBooleanStatus get_status; /* fmi2GetBooleanStatus, NULL if not asked (stop rules) */
    const long *messages;      /* the number of messages logged (Instance.message_count) */
} Component;

typedef struct {
    int kind, owner, real;
    Function call;             /* OP_READ: the getter; OP_WRITE: the setter */
    void *component;
    const ValueReference *vrs;
    size_t n;
    char *values;
    Py_ssize_t first, count;   /* OP_WRITE: its entries */
    Py_ssize_t line;           /* OP_ADVANCE */
    char *source;              /* OP_ADVANCE: the value entering the line */
} Op;

typedef struct {
    int kind;
    Py_ssize_t index;          /* element of the write's values */
    char *source;              /* ENTRY_COPY, ENTRY_SHIFT: the source element */
    Py_ssize_t line;           /* ENTRY_PEEK, ENTRY_SHIFT; ENTRY_GET: -1 if undelayed */
    Function get;              /* ENTRY_GET: the source component's getter of one value */
    void *component;
    const ValueReference *vr;
} Entry;

typedef struct {
    double *values;            /* the ring buffer (length values), oldest at head */
    Py_ssize_t length, head;
} Line;

typedef struct {
    char *address;
    int real;
} Column;

typedef struct {
    int component;             /* Gauss-Seidel: one component's writes, reads and step */
    Py_ssize_t first, count;
} Visit;

/* Why run() returned (STOP_*): the point k, the rows written, and the failure's details
 * (rule: the index of the stop variable found true, -1 if none). */
typedef struct {
    int code, component, status, rule;
    long mark;
    long k;
    Py_ssize_t rows;
} Stop;

typedef struct {
    int scheme;
    double t0, h;
    long n;
    const int *sigint;         /* set once SIGINT was seen (master._SigintFlag.raised) */
    int *fatal;                /* per component: left in fmi2Fatal */
    Component *components;
    Op *ops;
    Entry *entries;
    Line *lines;
    Column *columns;
    Visit *visits;
    Py_ssize_t n_components, n_ops, n_entries, n_lines, n_columns, n_visits;
} Loop;

/* One communication point k of the sequenced schemes (feedthrough, jacobi) or of
 * gauss-seidel: the ops, the row (*recorded set once written), the steps unless last; 0, or
 * -1 with the reason in s. */
int loop_sequenced_point(Loop *L, long k, int last, double *row, int *recorded, Stop *s);
int loop_gauss_seidel_point(Loop *L, long k, int last, double *row, int *recorded,
                            Stop *s);

#endif
