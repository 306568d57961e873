/* controller_law.h: GENERATED CODE, do not edit.
 *
 * Regenerate from the repository root with: python -m fmu_controller.codegen.native_law
 * Generated from fmu_controller/laws.py, variables.py and fmukit/table.py
 * (sha256 d4bea4955a909765).
 */

#ifndef BIKEFMU_CONTROLLER_LAW_H
#define BIKEFMU_CONTROLLER_LAW_H

#include "fmu_symbol.h"

/* the external names, prefixed in a source FMU build (fmukit/native/fmu_symbol.h) */
#define law_names FMU_SYMBOL(law_names)
#define real_parameters FMU_SYMBOL(real_parameters)
#define law_is_finite FMU_SYMBOL(law_is_finite)
#define law_is_finite_positive FMU_SYMBOL(law_is_finite_positive)
#define law_is_finite_nonnegative FMU_SYMBOL(law_is_finite_nonnegative)
#define law_is_positive FMU_SYMBOL(law_is_positive)
#define law_clipped_steer FMU_SYMBOL(law_clipped_steer)
#define law_advanced_intercept FMU_SYMBOL(law_advanced_intercept)

/* value references of the controller FMU's variables */
#define VR_THETA_MEASURED 0u
#define VR_DELTA_MEASURED 1u
#define VR_STEER_COMMAND 2u
#define VR_WHEEL_SPEED_COMMAND 3u
#define VR_INTERCEPT 4u
#define VR_LAW 5u
#define VR_C1 6u
#define VR_C0 7u
#define VR_OMEGA0 8u
#define VR_EPS 9u
#define VR_DELTA1 10u
#define VR_DELTA_STAR 11u
#define VR_STEER_LIMIT 12u

/* the Enumeration parameter law: the law of value v is law_names[v - 1]; LAW_START is
 * its start value */
#define N_LAWS 2
#define LAW_MODIFIED 2
#define LAW_START 2
extern const char *const law_names[N_LAWS];

/* the Real parameters, in the order of ControlLaw's fields */
#define N_REAL_PARAMETERS 7
#define P_C1 0
#define P_C0 1
#define P_OMEGA0 2
#define P_EPS 3
#define P_DELTA1 4
#define P_DELTA_STAR 5
#define P_STEER_LIMIT 6

typedef struct {
    const char *name;
    unsigned int value_reference;
    double start;
    const char *allowed[N_LAWS];     /* allowed range per law (index v - 1), as text */
    int (*valid[N_LAWS])(double v);  /* its predicate per law (index v - 1) */
    int tunable;                     /* may be set after initialization */
} RealParameter;

extern const RealParameter real_parameters[N_REAL_PARAMETERS];

int law_is_finite(double v);
int law_is_finite_positive(double v);
int law_is_finite_nonnegative(double v);
int law_is_positive(double v);
double law_clipped_steer(double c1, double theta_measured, double c0_tilde, double steer_limit);
double law_advanced_intercept(int modified, double c1, double eps, double delta1, double delta_star, double c0_tilde, double theta_measured, double h);

#endif
