/* The model of the native steering controller FMU (SteeringControllerNative) on the shared FMI
 * layer fmi2_common.c.
 *
 * The same variables and semantics as the Python controller FMU
 * (fmu_controller/bikefmu_steering_controller.py); the law itself is controller_law.c,
 * generated from fmu_controller/laws.py by tools/gen_native_controller.py.
 *
 * - Outputs are direct feedthrough, computed when read: steer_command =
 *   clip(c1*theta_measured + c0~, +-steer_limit), wheel_speed_command = omega0, intercept = c0~
 *   (c0 until initialization mode is left).
 * - fmi2DoStep(t, h) advances c0~ exactly with theta_measured held (law_advanced_intercept); it
 *   returns fmi2Discard, logs an error and changes nothing for h <= 0, non-finite t or h or a
 *   non-finite input (fmi2_common.c refuses calls out of the life cycle or from another time).
 * - Parameters are validated in fmi2ExitInitializationMode (fmi2Error naming the variable, its
 *   value and the allowed range; the instance stays in initialization mode).  After it the
 *   tunable ones (real_parameters[].tunable) may be set between steps, checked the same way
 *   (refused with fmi2Error, the value kept) and used from then on; setting a fixed one (law,
 *   c0), or an output, is refused with fmi2Error and the value kept.
 * - FMU state: ControllerState (serialized by fmi2_common.c, valid on the platform that wrote
 *   it).
 *
 * Compile: gcc -shared -fPIC -O2 -ffp-contract=off -I<FMI 2 headers> *.c -lm
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_common.h"
#include "controller_law.h"

#define MESSAGE_CAPACITY 512

/* Everything an FMU state holds (no padding: doubles, then 32-bit ints in pairs). */
typedef struct {
    double time;
    double c0_tilde;
    double theta_measured;
    double delta_measured;
    double p[N_REAL_PARAMETERS];
    int32_t law; /* the Enumeration value (fmi2SetInteger): law_names[law - 1] */
    int32_t initialized;
} ControllerState;

/* 0 if the parameters are valid, else -1 with the reason in message. */
static int check_parameters(const ControllerState *s, char *message, size_t size)
{
    if (s->law < 1 || s->law > N_LAWS) {
        int n = snprintf(message, size, "law = %ld is not allowed; allowed: one of [",
                         (long)s->law);
        for (int i = 0; i < N_LAWS && n > 0 && (size_t)n < size; i++)
            n += snprintf(message + n, size - n, "%s'%s'", i ? ", " : "", law_names[i]);
        if (n > 0 && (size_t)n < size) snprintf(message + n, size - n, "]");
        return -1;
    }
    const int law = (int)s->law - 1;
    for (int i = 0; i < N_REAL_PARAMETERS; i++) {
        const RealParameter *rp = &real_parameters[i];
        if (!rp->valid[law](s->p[i])) {
            char value[32];
            fmu_format_real(value, sizeof value, s->p[i]);
            snprintf(message, size, "%s = %s is out of range; allowed: %s", rp->name, value,
                     rp->allowed[law]);
            return -1;
        }
    }
    return 0;
}

static const char *output_name(fmi2ValueReference vr)
{
    if (vr == VR_STEER_COMMAND) return "steer_command";
    if (vr == VR_WHEEL_SPEED_COMMAND) return "wheel_speed_command";
    if (vr == VR_INTERCEPT) return "intercept";
    return NULL;
}

static int parameter_at(fmi2ValueReference vr)
{
    for (int i = 0; i < N_REAL_PARAMETERS; i++)
        if (real_parameters[i].value_reference == vr) return i;
    return -1;
}

static double intercept(const ControllerState *s)
{
    return s->initialized ? s->c0_tilde : s->p[P_C0];
}

static double steer_command(ControllerState *s)
{
    char unused[MESSAGE_CAPACITY];
    if (!s->initialized && check_parameters(s, unused, sizeof unused) != 0) return NAN;
    return law_clipped_steer(s->p[P_C1], s->theta_measured, intercept(s), s->p[P_STEER_LIMIT]);
}

/* --- the callbacks of fmi2_common.c -------------------------------------------------------- */

static void reset(void *data)
{
    ControllerState *s = data;
    memset(s, 0, sizeof *s);
    for (int i = 0; i < N_REAL_PARAMETERS; i++) s->p[i] = real_parameters[i].start;
    s->law = LAW_START;
    s->c0_tilde = s->p[P_C0];
}

static void set_start_time(void *data, double start_time)
{
    ((ControllerState *)data)->time = start_time;
}

static double last_time(const void *data)
{
    return ((const ControllerState *)data)->time;
}

static int initialized(const void *data)
{
    return ((const ControllerState *)data)->initialized;
}

static fmi2Status exit_initialization(FmuInstance *fmu, void *data)
{
    ControllerState *s = data;
    char message[MESSAGE_CAPACITY];
    if (check_parameters(s, message, sizeof message) != 0)
        return fmu_report(fmu, fmi2Error, "SteeringControllerNative: invalid parameter: %s",
                          message);
    s->c0_tilde = s->p[P_C0];
    s->initialized = 1;
    return fmi2OK;
}

static fmi2Status do_step(FmuInstance *fmu, void *data, double t, double h)
{
    ControllerState *s = data;
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0))
        return fmu_report(fmu, fmi2Discard, "SteeringControllerNative: doStep refused: "
                          "communication step size h = %g at t = %g; allowed: finite t and "
                          "finite h > 0", h, t);
    if (!isfinite(s->theta_measured) || !isfinite(s->delta_measured))
        return fmu_report(fmu, fmi2Discard, "SteeringControllerNative: doStep refused at t = "
                          "%g: input %s = %g is not finite; state unchanged", t,
                          isfinite(s->theta_measured) ? "delta_measured" : "theta_measured",
                          isfinite(s->theta_measured) ? s->delta_measured : s->theta_measured);
    s->c0_tilde = law_advanced_intercept(s->law == LAW_MODIFIED, s->p[P_C1], s->p[P_EPS],
                                         s->p[P_DELTA1], s->p[P_DELTA_STAR], s->c0_tilde,
                                         s->theta_measured, h);
    s->time = t + h;
    return fmi2OK;
}

static fmi2Status get_real(FmuInstance *fmu, void *data, fmi2ValueReference vr, fmi2Real *v)
{
    ControllerState *s = data;
    int p = parameter_at(vr);
    if (p >= 0) *v = s->p[p];
    else if (vr == VR_THETA_MEASURED) *v = s->theta_measured;
    else if (vr == VR_DELTA_MEASURED) *v = s->delta_measured;
    else if (vr == VR_STEER_COMMAND) *v = steer_command(s);
    else if (vr == VR_WHEEL_SPEED_COMMAND) *v = s->p[P_OMEGA0];
    else if (vr == VR_INTERCEPT) *v = intercept(s);
    else return fmu_no_variable(fmu, vr);
    return fmi2OK;
}

/* The tunable parameter p set to v after initialization: checked as at initialization
 * (refused with the value kept), then used from the next output read and step on. */
static fmi2Status tune(FmuInstance *fmu, ControllerState *s, int p, double v)
{
    char message[MESSAGE_CAPACITY];
    const double kept = s->p[p];
    s->p[p] = v;
    if (check_parameters(s, message, sizeof message) == 0) return fmi2OK;
    s->p[p] = kept;
    return fmu_invalid_tuned(fmu, message, kept);
}

static fmi2Status set_real(FmuInstance *fmu, void *data, fmi2ValueReference vr, fmi2Real v)
{
    ControllerState *s = data;
    int p = parameter_at(vr);
    if (vr == VR_THETA_MEASURED) s->theta_measured = v;
    else if (vr == VR_DELTA_MEASURED) s->delta_measured = v;
    else if (p >= 0 && !s->initialized) s->p[p] = v;
    else if (p >= 0 && real_parameters[p].tunable) return tune(fmu, s, p, v);
    else if (p >= 0) return fmu_fixed_real(fmu, real_parameters[p].name, v, s->p[p]);
    else if (output_name(vr)) return fmu_not_settable_real(fmu, output_name(vr), v);
    else return fmu_no_variable(fmu, vr);
    return fmi2OK;
}

static const FmuField fields[] = {
    {VR_LAW, FMU_INTEGER, "law", 0, offsetof(ControllerState, law), 0},
};

const FmuModel fmu_model = {
    .name = "SteeringControllerNative",
    .magic = {'B', 'I', 'K', 'E', 'C', 'T', 'L', '1'},
    .version = 2,
    .state_size = sizeof(ControllerState),
    .data_size = sizeof(ControllerState),
    .reset = reset,
    .set_start_time = set_start_time,
    .time = last_time,
    .initialized = initialized,
    .exit_initialization = exit_initialization,
    .do_step = do_step,
    .get_real = get_real,
    .set_real = set_real,
    .fields = fields,
    .n_fields = sizeof fields / sizeof fields[0],
};
