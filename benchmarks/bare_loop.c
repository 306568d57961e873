/* bare_loop.c: the FMI calls of the master's planned exchange and nothing else (the floor of
 * benchmarks/bench_cosim.py, section "compiled"): for every communication point, each batch
 * (its inputs copied from their sources, then one fmi2GetReal or fmi2SetReal), the recorded
 * values into a row, then each component's fmi2DoStep and fallen check.  Real batches only;
 * no multi-rate, delays, row buffer or signals.
 *
 * Built by the benchmark: gcc -O2 -std=c99 -shared -fPIC -ffp-contract=off bare_loop.c
 */
#include <stddef.h>

typedef int (*GetReal)(void *, const unsigned *, size_t, double *);
typedef int (*SetReal)(void *, const unsigned *, size_t, const double *);
typedef int (*GetBoolean)(void *, const unsigned *, size_t, int *);
typedef int (*DoStep)(void *, double, double, int);

typedef struct {
    GetReal get;               /* NULL for a write */
    SetReal set;               /* NULL for a read */
    void *component;
    const unsigned *vrs;
    size_t n;
    double *values;
    size_t n_pairs;            /* a write's inputs: values[dst[i]] = *src[i] */
    const size_t *dst;
    const double *const *src;
} Batch;

typedef struct {
    DoStep do_step;
    void *component;
    GetBoolean get_fallen;     /* NULL without a fallen check */
    const unsigned *fallen_vr;
    int *fallen;
} Stepper;

/* Points 0 .. n; returns n + 1, or the point at which a call failed or a component fell. */
long bare_loop(const Batch *batches, size_t n_batches, const Stepper *steppers,
               size_t n_steppers, const double *const *recorded, size_t n_recorded,
               double *rows, double t0, double h, long n)
{
    for (long k = 0; k <= n; k++) {
        const double t = t0 + (double)k * h;
        for (size_t b = 0; b < n_batches; b++) {
            const Batch *x = &batches[b];
            for (size_t i = 0; i < x->n_pairs; i++)
                x->values[x->dst[i]] = *x->src[i];
            const int status = x->get ? x->get(x->component, x->vrs, x->n, x->values)
                                      : x->set(x->component, x->vrs, x->n, x->values);
            if (status > 1)
                return k;
        }
        double *row = rows + (size_t)k * (n_recorded + 1);
        row[0] = t;
        for (size_t j = 0; j < n_recorded; j++)
            row[1 + j] = *recorded[j];
        if (k == n)
            break;
        for (size_t s = 0; s < n_steppers; s++) {
            const Stepper *x = &steppers[s];
            if (x->do_step(x->component, t, h, 1) > 1)
                return k;
            if (x->get_fallen &&
                (x->get_fallen(x->component, x->fallen_vr, 1, x->fallen) > 1 || *x->fallen))
                return k;
        }
    }
    return n + 1;
}
