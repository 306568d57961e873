/* controller_law.c: GENERATED CODE, do not edit.
 *
 * Regenerate from the repository root with: python -m fmu_controller.codegen.native_law
 * Generated from fmu_controller/laws.py, variables.py and fmukit/table.py
 * (sha256 d4bea4955a909765).
 */

#include <math.h>

#include "controller_law.h"

const char *const law_names[N_LAWS] = {"linear", "modified"};

const RealParameter real_parameters[N_REAL_PARAMETERS] = {
    {"c1", 6u, -4.0, {"a finite real number", "a finite real number"}, {law_is_finite, law_is_finite}, 1},
    {"c0", 7u, -0.1, {"a finite real number", "a finite real number"}, {law_is_finite, law_is_finite}, 0},
    {"omega0", 8u, 7.0, {"finite and > 0", "finite and > 0"}, {law_is_finite_positive, law_is_finite_positive}, 1},
    {"eps", 9u, 0.01, {"finite and >= 0", "finite and > 0 for law 'modified'"}, {law_is_finite_nonnegative, law_is_finite_positive}, 1},
    {"delta1", 10u, 0.05, {"finite and > 0", "finite and > 0"}, {law_is_finite_positive, law_is_finite_positive}, 1},
    {"delta_star", 11u, 0.0, {"a finite real number", "a finite real number"}, {law_is_finite, law_is_finite}, 1},
    {"steer_limit", 12u, 1.5, {"> 0 (inf allowed)", "> 0 (inf allowed)"}, {law_is_positive, law_is_positive}, 1},
};

/* ``v`` is a finite real number. */
int law_is_finite(double v)
{
    return isfinite(v);
}

/* ``v`` is finite and > 0. */
int law_is_finite_positive(double v)
{
    return isfinite(v) && (v > 0.0);
}

/* ``v`` is finite and >= 0. */
int law_is_finite_nonnegative(double v)
{
    return isfinite(v) && (v >= 0.0);
}

/* ``v > 0`` (``inf`` allowed, NaN fails). */
int law_is_positive(double v)
{
    return v > 0.0;
}

/* ``clip(c1*theta_measured + c0_tilde, -steer_limit, steer_limit)`` (rad); NaN propagates. */
double law_clipped_steer(double c1, double theta_measured, double c0_tilde, double steer_limit)
{
    const double raw = (c1 * theta_measured) + c0_tilde;
    if (raw > steer_limit) {
        return steer_limit;
    }
    if (raw < (-steer_limit)) {
        return -steer_limit;
    }
    return raw;
}

/* ``c0~`` after a step ``h`` with ``theta_measured`` held (see :func:`advance_intercept`). */
double law_advanced_intercept(int modified, double c1, double eps, double delta1, double delta_star, double c0_tilde, double theta_measured, double h)
{
    if ((!modified) || (eps == 0.0) || (h == 0.0)) {
        return c0_tilde;
    }
    const double e0 = ((c1 * theta_measured) + c0_tilde) - delta_star;
    const double a = fabs(e0);
    if (a >= delta1) {
        return c0_tilde + copysign(eps * h, e0);
    }
    if (e0 == 0.0) {
        return c0_tilde;
    }
    const double k = eps / delta1;
    const double growth = expm1(k * h);
    if ((a * (1.0 + growth)) <= delta1) {
        return c0_tilde + (e0 * growth);
    }
    const double t_star = log(delta1 / a) / k;
    return c0_tilde + copysign((delta1 - a) + (eps * (h - t_star)), e0);
}
