/* fmi2_variables.c: the get and set functions of a native FMU and their refusals (see
 * fmi2_common.h): Real variables through the model's callbacks, the others as its fields. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_instance.h"

/* room for a String value quoted in a message (longer values are cut) */
#define STRING_TEXT_CAPACITY 128

fmi2Status fmu_no_variable(FmuInstance *fmu, fmi2ValueReference vr)
{
    return fmu_report(fmu, fmi2Error, "%s: no %s variable has value reference %u",
                      fmu->function_name, fmu->type, vr);
}

fmi2Status fmu_fixed(FmuInstance *fmu, const char *name, const char *value, const char *kept)
{
    return fmu_report(fmu, fmi2Error, "Parameter %s is fixed: setting it to %s after "
                      "initialization is refused (value kept: %s).", name, value, kept);
}

fmi2Status fmu_fixed_real(FmuInstance *fmu, const char *name, double value, double kept)
{
    char v[32], k[32];
    fmu_format_real(v, sizeof v, value);
    fmu_format_real(k, sizeof k, kept);
    return fmu_fixed(fmu, name, v, k);
}

fmi2Status fmu_invalid_tuned(FmuInstance *fmu, const char *message, double kept)
{
    char k[32];
    fmu_format_real(k, sizeof k, kept);
    return fmu_report(fmu, fmi2Error, "%s: invalid parameter: %s (value kept: %s)",
                      fmu_model.name, message, k);
}

fmi2Status fmu_not_settable(FmuInstance *fmu, const char *name, const char *value)
{
    return fmu_report(fmu, fmi2Error, "Output %s cannot be set (value %s ignored).", name,
                      value);
}

fmi2Status fmu_not_settable_real(FmuInstance *fmu, const char *name, double value)
{
    char v[32];
    fmu_format_real(v, sizeof v, value);
    return fmu_not_settable(fmu, name, v);
}

/* The field of `type` at vr, or NULL. */
static const FmuField *field_at(FmuFieldType type, fmi2ValueReference vr)
{
    for (size_t i = 0; i < fmu_model.n_fields; i++)
        if (fmu_model.fields[i].type == type && fmu_model.fields[i].vr == vr)
            return &fmu_model.fields[i];
    return NULL;
}

static int32_t *int_field(void *data, const FmuField *f)
{
    return (int32_t *)((char *)data + f->offset);
}

static char *text_field(void *data, const FmuField *f)
{
    return (char *)data + f->offset;
}

/* Whether f may be set to the value `value` (kept: its value, both as text): fmi2OK, or the
 * refusal (fmi2Error) of setting an output or a parameter after initialization. */
static fmi2Status settable(FmuInstance *fmu, const FmuField *f, const char *value,
                           const char *kept)
{
    if (f->output) return fmu_not_settable(fmu, f->name, value);
    if (fmu_model.initialized(fmu->data)) return fmu_fixed(fmu, f->name, value, kept);
    return fmi2OK;
}

/* The get function of the fields of `field_type`: *v = `value` (of the field f in data). */
#define FIELD_GETTER(name, value_type, field_type, value)                                 \
    static fmi2Status name(FmuInstance *fmu, void *data, fmi2ValueReference vr,           \
                           value_type *v)                                                 \
    {                                                                                     \
        const FmuField *f = field_at(field_type, vr);                                     \
        if (!f) return fmu_no_variable(fmu, vr);                                          \
        *v = value;                                                                       \
        return fmi2OK;                                                                    \
    }

FIELD_GETTER(get_integer, fmi2Integer, FMU_INTEGER, *int_field(data, f))
FIELD_GETTER(get_boolean, fmi2Boolean, FMU_BOOLEAN, *int_field(data, f) ? fmi2True : fmi2False)
FIELD_GETTER(get_string, fmi2String, FMU_STRING, text_field(data, f))

#define INT_TEXT_CAPACITY 24

/* Set the Integer or Boolean field at vr (of `type`) to v; `text` writes a value for the
 * messages. */
static fmi2Status set_int(FmuInstance *fmu, void *data, FmuFieldType type,
                          fmi2ValueReference vr, int32_t v,
                          void (*text)(char out[INT_TEXT_CAPACITY], int32_t v))
{
    const FmuField *f = field_at(type, vr);
    if (!f) return fmu_no_variable(fmu, vr);
    char value[INT_TEXT_CAPACITY], kept[INT_TEXT_CAPACITY];
    text(value, v);
    text(kept, *int_field(data, f));
    const fmi2Status status = settable(fmu, f, value, kept);
    if (status == fmi2OK) *int_field(data, f) = v;
    return status;
}

static void integer_text(char out[INT_TEXT_CAPACITY], int32_t v)
{
    snprintf(out, INT_TEXT_CAPACITY, "%ld", (long)v);
}

static void boolean_text(char out[INT_TEXT_CAPACITY], int32_t v)
{
    strcpy(out, v ? "True" : "False");
}

static fmi2Status set_integer(FmuInstance *fmu, void *data, fmi2ValueReference vr,
                              fmi2Integer v)
{
    return set_int(fmu, data, FMU_INTEGER, vr, v, integer_text);
}

static fmi2Status set_boolean(FmuInstance *fmu, void *data, fmi2ValueReference vr,
                              fmi2Boolean v)
{
    return set_int(fmu, data, FMU_BOOLEAN, vr, v != fmi2False, boolean_text);
}

/* A String is refused (fmi2Error, kept) also if v is NULL or has capacity characters or more. */
static fmi2Status set_string(FmuInstance *fmu, void *data, fmi2ValueReference vr,
                             fmi2String v)
{
    const FmuField *f = field_at(FMU_STRING, vr);
    if (!f) return fmu_no_variable(fmu, vr);
    char *text = text_field(data, f);
    char value[STRING_TEXT_CAPACITY], kept[STRING_TEXT_CAPACITY];
    snprintf(value, sizeof value, "'%s'", v ? v : "");
    snprintf(kept, sizeof kept, "'%s'", text);
    const fmi2Status status = settable(fmu, f, value, kept);
    if (status != fmi2OK) return status;
    if (!v || strlen(v) >= f->capacity)
        return fmu_report(fmu, fmi2Error, "%s: a value of at most %zu characters is allowed",
                          f->name, f->capacity - 1);
    strcpy(text, v);
    return fmi2OK;
}

/* fmi2Get<type> / fmi2Set<type> (`function`, values of `value_type`): `callback` for each
 * value reference; `more` decides whether to go on after a status (a get stops at the first
 * error, a set tries every value) and `value_arg` is what the callback is given of value[i];
 * the worst status is returned. */
#define VALUE_FUNCTION(function, value_type, callback, type_name, more, value_arg)         \
    fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,       \
                        value_type value[])                                               \
    {                                                                                     \
        FmuInstance *fmu = c;                                                             \
        fmu->function_name = #function;                                                   \
        fmu->type = type_name;                                                            \
        fmi2Status status = fmi2OK;                                                       \
        for (size_t i = 0; i < nvr && (more); i++) {                                      \
            fmi2Status s = callback(fmu, fmu->data, vr[i], value_arg);                    \
            if (s > status) status = s;                                                   \
        }                                                                                 \
        return status;                                                                    \
    }

#define UNTIL_ERROR status <= fmi2Warning
VALUE_FUNCTION(fmi2GetReal, fmi2Real, fmu_model.get_real, "Real", UNTIL_ERROR, &value[i])
VALUE_FUNCTION(fmi2GetInteger, fmi2Integer, get_integer, "Integer", UNTIL_ERROR, &value[i])
VALUE_FUNCTION(fmi2GetBoolean, fmi2Boolean, get_boolean, "Boolean", UNTIL_ERROR, &value[i])
VALUE_FUNCTION(fmi2GetString, fmi2String, get_string, "String", UNTIL_ERROR, &value[i])
VALUE_FUNCTION(fmi2SetReal, const fmi2Real, fmu_model.set_real, "Real", 1, value[i])
VALUE_FUNCTION(fmi2SetInteger, const fmi2Integer, set_integer, "Integer", 1, value[i])
VALUE_FUNCTION(fmi2SetBoolean, const fmi2Boolean, set_boolean, "Boolean", 1, value[i])
VALUE_FUNCTION(fmi2SetString, const fmi2String, set_string, "String", 1, value[i])
