/* FMI 2.0 co-simulation interface of the native steering controller (SteeringControllerNative).
 *
 * The same variables and semantics as the Python controller FMU
 * (fmu_controller/bikefmu_steering_controller.py); the law itself is controller_law.c,
 * generated from fmu_controller/laws.py by tools/gen_native_controller.py.
 *
 * - Outputs are direct feedthrough, computed when read: steer_command =
 *   clip(c1*theta_measured + c0~, +-steer_limit), wheel_speed_command = omega0, intercept = c0~
 *   (c0 until initialization mode is left).
 * - fmi2DoStep(t, h) advances c0~ exactly with theta_measured held (law_advanced_intercept); it
 *   returns fmi2Discard, logs an error and changes nothing for h <= 0, non-finite t or h, a
 *   non-finite input, or a call before initialization.
 * - Parameters are validated in fmi2ExitInitializationMode (fmi2Error naming the variable, its
 *   value and the allowed range; the instance stays in initialization mode) and are fixed after
 *   it: setting one, or an output, is refused with fmi2Error and the value kept.
 * - FMU state: a copy of ControllerState; serialized as MAGIC followed by its bytes (valid on
 *   the platform that wrote it).
 * - Messages reach the logger only while logging is on (loggingOn of fmi2Instantiate, or
 *   fmi2SetDebugLogging), as with the Python controller FMU; the categories are not filtered.
 *
 * Compile: gcc -shared -fPIC -O2 -ffp-contract=off -I<FMI 2 headers> *.c -lm
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "controller_law.h"

#define LAW_CAPACITY 64
#define MESSAGE_CAPACITY 512
static const char MAGIC[8] = {'B', 'I', 'K', 'E', 'C', 'T', 'L', '1'};

/* Everything an FMU state holds (no padding: doubles, then chars, then 32-bit ints). */
typedef struct {
    double time;
    double c0_tilde;
    double theta_measured;
    double delta_measured;
    double p[N_REAL_PARAMETERS];
    char law[LAW_CAPACITY];
    int initialized;
    int law_index; /* index in law_names, valid once initialized */
} ControllerState;

typedef struct {
    ControllerState s;
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    fmi2Boolean logging_on;
} Instance;

static fmi2Status report(Instance *inst, fmi2Status status, const char *format, ...)
{
    char message[MESSAGE_CAPACITY];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    if (inst->logger && inst->logging_on) {
        const char *category = status == fmi2Discard ? "logStatusDiscard" : "logStatusError";
        inst->logger(inst->environment, inst->name, status, category, "%s", message);
    }
    return status;
}

/* The shortest text that reads back as v, like Python's repr (0.1, -0.5, 0.0, nan, inf). */
static void format_real(char *text, size_t size, double v)
{
    for (int digits = 1; digits <= 17; digits++) {
        snprintf(text, size, "%.*g", digits, v);
        if (!isfinite(v) || strtod(text, NULL) == v) break;
    }
    if (isfinite(v) && strspn(text, "-0123456789") == strlen(text))
        strncat(text, ".0", size - strlen(text) - 1);
}

static int law_index(const char *law)
{
    for (int i = 0; i < N_LAWS; i++)
        if (strcmp(law, law_names[i]) == 0) return i;
    return -1;
}

/* 0 if the parameters are valid (law_index set), else -1 with the reason in message. */
static int check_parameters(ControllerState *s, char *message, size_t size)
{
    int law = law_index(s->law);
    if (law < 0) {
        int n = snprintf(message, size, "law = '%s' is not allowed; allowed: one of [", s->law);
        for (int i = 0; i < N_LAWS && n > 0 && (size_t)n < size; i++)
            n += snprintf(message + n, size - n, "%s'%s'", i ? ", " : "", law_names[i]);
        if (n > 0 && (size_t)n < size) snprintf(message + n, size - n, "]");
        return -1;
    }
    for (int i = 0; i < N_REAL_PARAMETERS; i++) {
        const RealParameter *rp = &real_parameters[i];
        if (!rp->valid[law](s->p[i])) {
            char value[32];
            format_real(value, sizeof value, s->p[i]);
            snprintf(message, size, "%s = %s is out of range; allowed: %s", rp->name, value,
                     rp->allowed[law]);
            return -1;
        }
    }
    s->law_index = law;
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

static void reset(ControllerState *s)
{
    memset(s, 0, sizeof *s);
    for (int i = 0; i < N_REAL_PARAMETERS; i++) s->p[i] = real_parameters[i].start;
    strcpy(s->law, LAW_START);
    s->c0_tilde = s->p[P_C0];
    s->law_index = -1;
}

/* --- life cycle ------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)fmuGUID;
    (void)fmuResourceLocation;
    (void)visible;
    Instance *inst = calloc(1, sizeof *inst);
    const char *name = instanceName ? instanceName : "";
    if (!inst || !(inst->name = malloc(strlen(name) + 1))) {
        free(inst);
        return NULL;
    }
    strcpy(inst->name, name);
    inst->logger = functions ? functions->logger : NULL;
    inst->environment = functions ? functions->componentEnvironment : NULL;
    inst->logging_on = loggingOn;
    reset(&inst->s);
    if (fmuType != fmi2CoSimulation) {
        report(inst, fmi2Error, "SteeringControllerNative supports co-simulation only");
        free(inst->name);
        free(inst);
        return NULL;
    }
    return inst;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *inst = c;
    if (!inst) return;
    free(inst->name);
    free(inst);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    (void)nCategories;
    (void)categories;
    ((Instance *)c)->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    ((Instance *)c)->s.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *inst = c;
    char message[MESSAGE_CAPACITY];
    if (check_parameters(&inst->s, message, sizeof message) != 0)
        return report(inst, fmi2Error, "SteeringControllerNative: invalid parameter: %s",
                      message);
    inst->s.c0_tilde = inst->s.p[P_C0];
    inst->s.initialized = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c)
{
    reset(&((Instance *)c)->s);
    return fmi2OK;
}

/* --- variables -------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Instance *inst = c;
    ControllerState *s = &inst->s;
    for (size_t i = 0; i < nvr; i++) {
        int p = parameter_at(vr[i]);
        if (p >= 0) value[i] = s->p[p];
        else if (vr[i] == VR_THETA_MEASURED) value[i] = s->theta_measured;
        else if (vr[i] == VR_DELTA_MEASURED) value[i] = s->delta_measured;
        else if (vr[i] == VR_STEER_COMMAND) value[i] = steer_command(s);
        else if (vr[i] == VR_WHEEL_SPEED_COMMAND) value[i] = s->p[P_OMEGA0];
        else if (vr[i] == VR_INTERCEPT) value[i] = intercept(s);
        else return report(inst, fmi2Error, "fmi2GetReal: no Real variable has value "
                           "reference %u", vr[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Instance *inst = c;
    ControllerState *s = &inst->s;
    fmi2Status status = fmi2OK;
    for (size_t i = 0; i < nvr; i++) {
        int p = parameter_at(vr[i]);
        if (vr[i] == VR_THETA_MEASURED) s->theta_measured = value[i];
        else if (vr[i] == VR_DELTA_MEASURED) s->delta_measured = value[i];
        else if (p >= 0 && !s->initialized) s->p[p] = value[i];
        else if (p >= 0)
            status = report(inst, fmi2Error, "Parameter %s is fixed: setting it to %g after "
                            "initialization is refused (value kept: %g).",
                            real_parameters[p].name, value[i], s->p[p]);
        else if (output_name(vr[i]))
            status = report(inst, fmi2Error, "Output %s cannot be set (value %g ignored).",
                            output_name(vr[i]), value[i]);
        else status = report(inst, fmi2Error, "fmi2SetReal: no Real variable has value "
                             "reference %u", vr[i]);
    }
    return status;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    Instance *inst = c;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_LAW)
            return report(inst, fmi2Error, "fmi2GetString: no String variable has value "
                          "reference %u", vr[i]);
        value[i] = inst->s.law;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    Instance *inst = c;
    fmi2Status status = fmi2OK;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_LAW)
            status = report(inst, fmi2Error, "fmi2SetString: no String variable has value "
                            "reference %u", vr[i]);
        else if (inst->s.initialized)
            status = report(inst, fmi2Error, "Parameter law is fixed: setting it to '%s' after "
                            "initialization is refused (value kept: '%s').", value[i],
                            inst->s.law);
        else if (!value[i] || strlen(value[i]) >= LAW_CAPACITY)
            status = report(inst, fmi2Error, "law: a value of at most %d characters is "
                            "allowed", LAW_CAPACITY - 1);
        else strcpy(inst->s.law, value[i]);
    }
    return status;
}

static fmi2Status no_variables(fmi2Component c, const char *function, size_t nvr)
{
    if (nvr == 0) return fmi2OK;
    return report(c, fmi2Error, "%s: the FMU has no variable of this type", function);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2GetInteger", nvr);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2GetBoolean", nvr);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2SetInteger", nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2SetBoolean", nvr);
}

/* --- stepping --------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *inst = c;
    ControllerState *s = &inst->s;
    if (!s->initialized)
        return report(inst, fmi2Discard, "SteeringControllerNative: doStep called before "
                      "initialization was completed");
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0))
        return report(inst, fmi2Discard, "SteeringControllerNative: doStep refused: "
                      "communication step size h = %g at t = %g; allowed: finite t and finite "
                      "h > 0", h, t);
    if (!isfinite(s->theta_measured) || !isfinite(s->delta_measured))
        return report(inst, fmi2Discard, "SteeringControllerNative: doStep refused at t = %g: "
                      "input %s = %g is not finite; state unchanged", t,
                      isfinite(s->theta_measured) ? "delta_measured" : "theta_measured",
                      isfinite(s->theta_measured) ? s->delta_measured : s->theta_measured);
    s->c0_tilde = law_advanced_intercept(s->law_index == LAW_MODIFIED, s->p[P_C1], s->p[P_EPS],
                                         s->p[P_DELTA1], s->p[P_DELTA_STAR], s->c0_tilde,
                                         s->theta_measured, h);
    s->time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return report(c, fmi2Error, "fmi2CancelStep: doStep never runs asynchronously");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    return report(c, fmi2Discard, "fmi2GetStatus: doStep never runs asynchronously");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    if (s != fmi2LastSuccessfulTime)
        return report(c, fmi2Discard, "fmi2GetRealStatus: only fmi2LastSuccessfulTime");
    *value = ((Instance *)c)->s.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    return report(c, fmi2Discard, "fmi2GetIntegerStatus: no status of this type");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    (void)s;
    (void)value;
    return report(c, fmi2Discard, "fmi2GetBooleanStatus: no status of this type");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    return report(c, fmi2Discard, "fmi2GetStringStatus: no status of this type");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return report(c, fmi2Error, "fmi2SetRealInputDerivatives: canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return report(c, fmi2Error, "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown;
    (void)nUnknown;
    (void)vKnown;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return report(c, fmi2Error, "fmi2GetDirectionalDerivative: providesDirectionalDerivative "
                  "is false");
}

/* --- FMU state -------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    if (!*state && !(*state = malloc(sizeof(ControllerState))))
        return report(c, fmi2Error, "fmi2GetFMUstate: out of memory");
    memcpy(*state, &((Instance *)c)->s, sizeof(ControllerState));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    if (!state) return report(c, fmi2Error, "fmi2SetFMUstate: no state given");
    memcpy(&((Instance *)c)->s, state, sizeof(ControllerState));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    (void)c;
    free(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    (void)c;
    (void)state;
    *size = sizeof MAGIC + sizeof(ControllerState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size)
{
    if (size != sizeof MAGIC + sizeof(ControllerState))
        return report(c, fmi2Error, "fmi2SerializeFMUstate: %zu bytes given, %zu needed", size,
                      sizeof MAGIC + sizeof(ControllerState));
    memcpy(bytes, MAGIC, sizeof MAGIC);
    memcpy(bytes + sizeof MAGIC, state, sizeof(ControllerState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state)
{
    if (size != sizeof MAGIC + sizeof(ControllerState) || memcmp(bytes, MAGIC, sizeof MAGIC))
        return report(c, fmi2Error, "fmi2DeSerializeFMUstate: not a state of this FMU "
                      "(%zu bytes)", size);
    if (!(*state = malloc(sizeof(ControllerState))))
        return report(c, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(*state, bytes + sizeof MAGIC, sizeof(ControllerState));
    return fmi2OK;
}
