/* plant_checks.c: the parameter checks of the plant FMU (see plant_checks.h). */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>

#include "fmi2_common.h"
#include "plant_checks.h"
#include "plant_model.h"
#include "plant_variables.h"

#define TRIANGLE_RTOL 1e-12  /* relative tolerance of the triangle inequality */
#define HALF_PI 1.5707963267948966

/* "key = value unit is out of range: " and the rule (a printf format): the message of
 * BicycleParameters' and _check_settings' range errors; returns -1. */
static int out_of_range(char *message, size_t size, const double *p, int i,
                        const char *format, ...) FMU_PRINTF(5, 6);

static int out_of_range(char *message, size_t size, const double *p, int i,
                        const char *format, ...)
{
    char value[32];
    fmu_format_real(value, sizeof value, p[i]);
    int n = snprintf(message, size, "%s = %s %s is out of range: ", real_parameters[i].name,
                     value, real_parameters[i].unit);
    if (n > 0 && (size_t)n < size) {
        va_list args;
        va_start(args, format);
        vsnprintf(message + n, size - (size_t)n, format, args);
        va_end(args);
    }
    return -1;
}

/* "name = value is out of range: must be <allowed>" (an Enumeration's value that is no
 * item's); returns -1. */
static int not_an_item(char *message, size_t size, const char *name, long value,
                       const char *allowed)
{
    snprintf(message, size, "%s = %ld is out of range: must be %s", name, value, allowed);
    return -1;
}

/* _check_settings of the Python plant after mode and integrator. */
static int check_settings(const PlantParameters *pp, int servo, char *message, size_t size)
{
    const double *p = pp->p;
    char a[32], b[32];
    for (int i = N_PHYSICAL; i < N_REAL_PARAMETERS; i++)
        if (!real_parameters[i].valid(p[i]))
            return out_of_range(message, size, p, i, "must be %s", real_parameters[i].allowed);
    if (fabs(p[P_THETA0]) >= p[P_FALL_ANGLE]) {
        fmu_format_real(a, sizeof a, p[P_FALL_ANGLE]);
        return out_of_range(message, size, p, P_THETA0, "must satisfy |theta0| < fall_angle = "
                            "%s rad", a);
    }
    if (servo && fabs(p[P_DELTA0]) > p[P_STEER_TRAVEL]) {
        fmu_format_real(b, sizeof b, p[P_STEER_TRAVEL]);
        return out_of_range(message, size, p, P_DELTA0, "must satisfy |delta0| <= steer_travel "
                            "= %s rad", b);
    }
    if (pp->seed < 0 || pp->seed > SEED_MAX) {
        snprintf(message, size, "seed = %ld is out of range: must be an integer in [0, %ld]",
                 pp->seed, (long)SEED_MAX);
        return -1;
    }
    return 0;
}

/* Positive definiteness and triangle inequality of [[Ixx, 0, Ixz], [0, Iyy, 0], [Ixz, 0,
 * Izz]] (_check_frame_inertia); xx, yy, zz, xz: indices of the four parameters. */
static int check_frame_inertia(const double *p, int xx, int yy, int zz, int xz, char *message,
                               size_t size)
{
    const char *kxx = real_parameters[xx].name, *kzz = real_parameters[zz].name;
    const double ixx = p[xx], iyy = p[yy], izz = p[zz], ixz = p[xz];
    const double tol = TRIANGLE_RTOL * (ixx + iyy + izz);
    if (ixz * ixz >= ixx * izz)
        return out_of_range(message, size, p, xz, "must satisfy |%s| < sqrt(%s*%s) = %.6g "
                            "(positive definite)", real_parameters[xz].name, kxx, kzz,
                            sqrt(ixx * izz));
    if (iyy > ixx + izz + tol)
        return out_of_range(message, size, p, yy, "must be <= %s + %s = %.6g (triangle "
                            "inequality)", kxx, kzz, ixx + izz);
    if (hypot(ixx - izz, 2.0 * ixz) > iyy + tol) {
        if (fabs(ixx - izz) > iyy + tol)
            return out_of_range(message, size, p, yy, "must be >= |%s - %s| = %.6g (triangle "
                                "inequality)", kxx, kzz, fabs(ixx - izz));
        const double square = iyy * iyy - pow(ixx - izz, 2.0);
        return out_of_range(message, size, p, xz, "must satisfy |%s| <= %.6g (triangle "
                            "inequality)", real_parameters[xz].name,
                            0.5 * sqrt(square > 0.0 ? square : 0.0));
    }
    return 0;
}

/* Triangle inequality of diag(Ixx, Iyy, Ixx): Iyy <= 2 Ixx (_check_wheel_inertia). */
static int check_wheel_inertia(const double *p, int xx, int yy, char *message, size_t size)
{
    if (p[yy] > 2.0 * p[xx] * (1.0 + TRIANGLE_RTOL))
        return out_of_range(message, size, p, yy, "must be <= 2*%s = %.6g (triangle "
                            "inequality)", real_parameters[xx].name, 2.0 * p[xx]);
    return 0;
}

/* BicycleParameters.validate. */
static int check_physical(const double *p, char *message, size_t size)
{
    static const int positive[] = {P_W, P_R_R, P_M_R, P_I_R_XX, P_I_R_YY, P_M_S, P_I_S_XX,
                                   P_I_S_YY, P_I_S_ZZ, P_M_H, P_I_H_XX, P_I_H_YY, P_I_H_ZZ,
                                   P_R_F, P_M_F, P_I_F_XX, P_I_F_YY, P_G};
    for (int i = 0; i < N_PHYSICAL; i++)
        if (!isfinite(p[i])) return out_of_range(message, size, p, i, "must be finite");
    for (size_t k = 0; k < sizeof positive / sizeof positive[0]; k++)
        if (p[positive[k]] <= 0.0)
            return out_of_range(message, size, p, positive[k], "must be > 0");
    if (fabs(p[P_LAMBDA]) >= HALF_PI)
        return out_of_range(message, size, p, P_LAMBDA, "must satisfy |lambda| < pi/2 = %.6g",
                            HALF_PI);
    if (p[P_Z_S] <= 0.0)
        return out_of_range(message, size, p, P_Z_S, "must be > 0 (mass centre above the "
                            "ground)");
    if (p[P_Z_H] <= 0.0)
        return out_of_range(message, size, p, P_Z_H, "must be > 0 (mass centre above the "
                            "ground)");
    if (check_frame_inertia(p, P_I_S_XX, P_I_S_YY, P_I_S_ZZ, P_I_S_XZ, message, size) ||
        check_frame_inertia(p, P_I_H_XX, P_I_H_YY, P_I_H_ZZ, P_I_H_XZ, message, size) ||
        check_wheel_inertia(p, P_I_R_XX, P_I_R_YY, message, size) ||
        check_wheel_inertia(p, P_I_F_XX, P_I_F_YY, message, size))
        return -1;
    return 0;
}

int plant_check_tuned(const double *p, int i, char *message, size_t size)
{
    if (real_parameters[i].valid(p[i])) return 0;
    return out_of_range(message, size, p, i, "must be %s", real_parameters[i].allowed);
}

int plant_check_parameters(const PlantParameters *parameters, int *mode_index,
                           int *integrator_index, char *message, size_t size)
{
    if (parameters->mode < 1 || parameters->mode > N_MODES)
        return not_an_item(message, size, "mode", parameters->mode, MODE_ALLOWED);
    if (parameters->integrator < 1 || parameters->integrator > N_INTEGRATORS)
        return not_an_item(message, size, "integrator", parameters->integrator,
                           INTEGRATOR_ALLOWED);
    const int mode = (int)parameters->mode - 1, integrator = (int)parameters->integrator - 1;
    if (check_settings(parameters, mode == PLANT_SERVO, message, size) ||
        check_physical(parameters->p, message, size))
        return -1;
    *mode_index = mode;
    *integrator_index = integrator;
    return 0;
}
