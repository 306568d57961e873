/* fmi2_common.c: the FMI 2.0 co-simulation functions of a native FMU but the get and set
 * ones (fmi2_variables.c): see fmi2_common.h. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_instance.h"

#define MESSAGE_CAPACITY 1024
/* fmi2DoStep(t, h) must start at the instance's time to within this fraction of |time| + |h| */
#define TIME_TOLERANCE 1e-9

/* The header of a serialized FMU state, followed by the state's bytes. */
typedef struct {
    char magic[8];
    uint32_t version;
    uint32_t size;      /* bytes of the state */
    uint64_t checksum;  /* FNV-1a (64 bit) of magic, version, size and the state's bytes */
} StateHeader;

fmi2Status fmu_report(FmuInstance *fmu, fmi2Status status, const char *format, ...)
{
    if (fmu->logger && fmu->logging_on) {
        char message[MESSAGE_CAPACITY];
        va_list args;
        va_start(args, format);
        vsnprintf(message, sizeof message, format, args);
        va_end(args);
        const char *category = status == fmi2Discard ? "logStatusDiscard"
                               : status == fmi2Warning ? "logStatusWarning" : "logStatusError";
        fmu->logger(fmu->environment, fmu->name, status, category, "%s", message);
    }
    return status;
}

void fmu_format_real(char *text, size_t size, double v)
{
    char e[32];
    int digits = 1;
    if (!isfinite(v)) {
        snprintf(text, size, "%s", isnan(v) ? "nan" : v > 0 ? "inf" : "-inf");
        return;
    }
    for (; digits < 17; digits++) {  /* the fewest significant digits that read back as v */
        snprintf(e, sizeof e, "%.*e", digits - 1, v);
        if (strtod(e, NULL) == v) break;
    }
    snprintf(e, sizeof e, "%.*e", digits - 1, v);
    const int exponent = atoi(strchr(e, 'e') + 1);
    if (exponent < -4 || exponent >= 16) {  /* Python's exponent notation: 1e+16, 1.5e-05 */
        snprintf(text, size, "%s", e);
    } else {                                /* else fixed, with at least one decimal */
        const int decimals = digits - 1 - exponent;
        snprintf(text, size, "%.*f", decimals > 1 ? decimals : 1, v);
    }
}

static uint64_t fnv1a(uint64_t hash, const void *bytes, size_t n)
{
    const unsigned char *b = bytes;
    for (size_t i = 0; i < n; i++) {
        hash ^= b[i];
        hash *= UINT64_C(0x100000001b3);
    }
    return hash;
}

static uint64_t checksum(const StateHeader *header, const void *state)
{
    uint64_t hash = UINT64_C(0xcbf29ce484222325);
    hash = fnv1a(hash, header->magic, sizeof header->magic);
    hash = fnv1a(hash, &header->version, sizeof header->version);
    hash = fnv1a(hash, &header->size, sizeof header->size);
    return fnv1a(hash, state, fmu_model.state_size);
}

static fmi2Status not_in_phase(FmuInstance *fmu, const char *function)
{
    static const char *const phases[] = {"instantiated", "initialization mode", "step mode",
                                         "terminated"};
    return fmu_report(fmu, fmi2Error, "%s: %s not allowed when the instance is %s",
                      fmu_model.name, function, phases[fmu->phase]);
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
    FmuInstance *fmu = calloc(1, sizeof *fmu);
    const char *name = instanceName ? instanceName : "";
    if (!fmu || !(fmu->name = malloc(strlen(name) + 1)) ||
        !(fmu->data = calloc(1, fmu_model.data_size))) {
        if (fmu) free(fmu->name);
        free(fmu);
        return NULL;
    }
    strcpy(fmu->name, name);
    fmu->logger = functions ? functions->logger : NULL;
    fmu->environment = functions ? functions->componentEnvironment : NULL;
    fmu->logging_on = loggingOn;
    fmu->phase = INSTANTIATED;
    fmu_model.reset(fmu->data);
    if (fmuType != fmi2CoSimulation) {
        fmu_report(fmu, fmi2Error, "%s supports co-simulation only", fmu_model.name);
        fmi2FreeInstance(fmu);
        return NULL;
    }
    return fmu;
}

void fmi2FreeInstance(fmi2Component c)
{
    FmuInstance *fmu = c;
    if (!fmu) return;
    free(fmu->data);
    free(fmu->name);
    free(fmu);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    (void)nCategories;
    (void)categories;
    ((FmuInstance *)c)->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    FmuInstance *fmu = c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (fmu->phase != INSTANTIATED) return not_in_phase(fmu, "fmi2SetupExperiment");
    fmu_model.set_start_time(fmu->data, startTime);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    FmuInstance *fmu = c;
    if (fmu->phase != INSTANTIATED) return not_in_phase(fmu, "fmi2EnterInitializationMode");
    fmu->phase = INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    FmuInstance *fmu = c;
    if (fmu->phase != INITIALIZATION) return not_in_phase(fmu, "fmi2ExitInitializationMode");
    fmi2Status status = fmu_model.exit_initialization(fmu, fmu->data);
    if (status <= fmi2Warning) fmu->phase = STEP_MODE;
    return status;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    ((FmuInstance *)c)->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    FmuInstance *fmu = c;
    fmu_model.reset(fmu->data);
    fmu->phase = INSTANTIATED;
    return fmi2OK;
}

/* --- stepping --------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    FmuInstance *fmu = c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (fmu->phase != STEP_MODE) return not_in_phase(fmu, "fmi2DoStep");
    const double now = fmu_model.time(fmu->data);
    if (isfinite(t) && isfinite(h) && fabs(t - now) > TIME_TOLERANCE * (fabs(now) + fabs(h))) {
        char a[32], b[32];
        fmu_format_real(a, sizeof a, t);
        fmu_format_real(b, sizeof b, now);
        return fmu_report(fmu, fmi2Error, "%s: doStep refused: currentCommunicationPoint = %s "
                          "is not the time of the instance, %s", fmu_model.name, a, b);
    }
    return fmu_model.do_step(fmu, fmu->data, t, h);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return fmu_report(c, fmi2Error, "fmi2CancelStep: doStep never runs asynchronously");
}

/* A status query of a kind this FMU has no status of (fmi2Discard). */
#define NO_STATUS(function, value_type, message)                                          \
    fmi2Status function(fmi2Component c, const fmi2StatusKind s, value_type *value)        \
    {                                                                                     \
        (void)s;                                                                          \
        (void)value;                                                                      \
        return fmu_report(c, fmi2Discard, #function ": " message);                        \
    }

NO_STATUS(fmi2GetStatus, fmi2Status, "doStep never runs asynchronously")
NO_STATUS(fmi2GetIntegerStatus, fmi2Integer, "no status of this type")
NO_STATUS(fmi2GetStringStatus, fmi2String, "no status of this type")

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    FmuInstance *fmu = c;
    if (s != fmi2LastSuccessfulTime)
        return fmu_report(fmu, fmi2Discard, "fmi2GetRealStatus: only fmi2LastSuccessfulTime");
    *value = fmu_model.time(fmu->data);
    return fmi2OK;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    FmuInstance *fmu = c;
    if (s != fmi2Terminated)
        return fmu_report(fmu, fmi2Discard, "fmi2GetBooleanStatus: only fmi2Terminated");
    *value = fmu_model.terminated && fmu_model.terminated(fmu->data) ? fmi2True : fmi2False;
    return fmi2OK;
}

/* Input or output derivatives, which this FMU does not provide (fmi2Error). */
#define NO_DERIVATIVES(function, value_type, message)                                     \
    fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,       \
                        const fmi2Integer order[], value_type value[])                    \
    {                                                                                     \
        (void)vr;                                                                         \
        (void)nvr;                                                                        \
        (void)order;                                                                      \
        (void)value;                                                                      \
        return fmu_report(c, fmi2Error, #function ": " message);                          \
    }

NO_DERIVATIVES(fmi2SetRealInputDerivatives, const fmi2Real, "canInterpolateInputs is false")
NO_DERIVATIVES(fmi2GetRealOutputDerivatives, fmi2Real, "maxOutputDerivativeOrder is 0")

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
    return fmu_report(c, fmi2Error, "fmi2GetDirectionalDerivative: "
                      "providesDirectionalDerivative is false");
}

/* --- FMU state -------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FmuInstance *fmu = c;
    if (!state) return fmu_report(fmu, fmi2Error, "fmi2GetFMUstate: no state pointer given");
    if (!*state && !(*state = malloc(fmu_model.state_size)))
        return fmu_report(fmu, fmi2Error, "fmi2GetFMUstate: out of memory");
    memcpy(*state, fmu->data, fmu_model.state_size);
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    FmuInstance *fmu = c;
    if (!state) return fmu_report(fmu, fmi2Error, "fmi2SetFMUstate: no state given");
    memcpy(fmu->data, state, fmu_model.state_size);
    fmi2Status status = fmu_model.restored ? fmu_model.restored(fmu, fmu->data) : fmi2OK;
    if (fmu_model.initialized(fmu->data)) fmu->phase = STEP_MODE;
    else if (fmu->phase != INITIALIZATION) fmu->phase = INSTANTIATED;
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    (void)c;
    if (!state) return fmi2OK;  /* nothing to free */
    free(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    (void)state;
    if (!size)
        return fmu_report(c, fmi2Error, "fmi2SerializedFMUstateSize: no size pointer given");
    *size = sizeof(StateHeader) + fmu_model.state_size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size)
{
    const size_t needed = sizeof(StateHeader) + fmu_model.state_size;
    if (!state || !bytes)
        return fmu_report(c, fmi2Error, "fmi2SerializeFMUstate: no state or no buffer given");
    if (size != needed)
        return fmu_report(c, fmi2Error, "fmi2SerializeFMUstate: %zu bytes given, %zu needed",
                          size, needed);
    StateHeader header;
    memcpy(header.magic, fmu_model.magic, sizeof header.magic);
    header.version = fmu_model.version;
    header.size = (uint32_t)fmu_model.state_size;
    header.checksum = checksum(&header, state);
    memcpy(bytes, &header, sizeof header);
    memcpy(bytes + sizeof header, state, fmu_model.state_size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state)
{
    StateHeader header;
    if (!state)
        return fmu_report(c, fmi2Error, "fmi2DeSerializeFMUstate: no state pointer given");
    if (!bytes || size != sizeof header + fmu_model.state_size ||
        memcmp(bytes, fmu_model.magic, sizeof header.magic))
        return fmu_report(c, fmi2Error, "fmi2DeSerializeFMUstate: not a state of this FMU "
                          "(%zu bytes)", size);
    memcpy(&header, bytes, sizeof header);
    if (header.version != fmu_model.version || header.size != fmu_model.state_size)
        return fmu_report(c, fmi2Error, "fmi2DeSerializeFMUstate: a state of version %u "
                          "(%u bytes); this FMU reads version %u (%zu bytes)",
                          (unsigned int)header.version, (unsigned int)header.size,
                          fmu_model.version, fmu_model.state_size);
    const fmi2Byte *payload = bytes + sizeof header;
    if (header.checksum != checksum(&header, payload))
        return fmu_report(c, fmi2Error, "fmi2DeSerializeFMUstate: checksum mismatch: the "
                          "state is corrupted");
    if (!(*state = malloc(fmu_model.state_size)))
        return fmu_report(c, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(*state, payload, fmu_model.state_size);
    return fmi2OK;
}
