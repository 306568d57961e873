/* fmi2_common.h: the FMI 2.0 co-simulation layer shared by the project's native FMUs.
 *
 * fmi2_common.c and fmi2_variables.c define every function of the FMI 2.0 co-simulation
 * interface once: the instance (name, logger, logging flag, life-cycle phase; fmi2_instance.h),
 * the calls allowed in each phase, the loops over value references and the refusals of sets
 * (fmi2_variables.c), the status queries and the FMU state (copies of the model's state;
 * serialized with a header: magic, layout version, size and a checksum, so that a state of
 * another FMU, of another version or with corrupted bytes is refused).  An FMU's model file
 * supplies what is its own through `fmu_model` (the split of the Reference FMUs'
 * fmi2Functions.c and model.c).
 *
 * Life cycle: instantiated -> (fmi2EnterInitializationMode) initialization -> (a successful
 * fmi2ExitInitializationMode) step mode -> (fmi2Terminate, allowed in every phase)
 * terminated; fmi2Reset goes back to instantiated.  fmi2SetupExperiment is refused after
 * initialization mode was entered, fmi2EnterInitializationMode outside the instantiated
 * phase, fmi2ExitInitializationMode outside initialization mode and fmi2DoStep outside step
 * mode or from another time than the model's (fmi2Error, with a message).  Setting an FMU
 * state makes the phase that of the state's model (step mode if it is initialized).
 *
 * Status contract (that of the Python FMUs too): fmi2Error for a call that is refused and
 * leaves the instance usable (out of the life cycle, an unknown value reference, a fixed
 * parameter or an output set, invalid parameters, a tunable one set out of its range, bytes
 * that are not a state of this FMU);
 * fmi2Discard for a step that is not taken (the model's reasons), the state unchanged.
 *
 * Messages reach the host's logger only while logging is on (loggingOn of fmi2Instantiate,
 * or fmi2SetDebugLogging); categories are not filtered.  Nothing is allocated after
 * fmi2Instantiate except FMU states.
 *
 * Names: compiled with FMI2_FUNCTION_PREFIX (and the standard fmi2Functions.h) the FMI
 * functions and every external name of the layer and of the model carry the prefix
 * (fmu_symbol.h), so that several source FMUs link into one program; the shared library
 * exports the FMI functions only (-fvisibility=hidden), under their standard names.  The
 * layer has no global mutable state: everything lives in the instance.
 */
#ifndef BIKEFMU_FMI2_COMMON_H
#define BIKEFMU_FMI2_COMMON_H

#include <stddef.h>

#include "fmi2Functions.h"
#include "fmu_symbol.h"

/* the external names of the layer and of the model (fmu_symbol.h) */
#define fmu_model FMU_SYMBOL(fmu_model)
#define fmu_report FMU_SYMBOL(fmu_report)
#define fmu_no_variable FMU_SYMBOL(fmu_no_variable)
#define fmu_fixed FMU_SYMBOL(fmu_fixed)
#define fmu_fixed_real FMU_SYMBOL(fmu_fixed_real)
#define fmu_invalid_tuned FMU_SYMBOL(fmu_invalid_tuned)
#define fmu_not_settable FMU_SYMBOL(fmu_not_settable)
#define fmu_not_settable_real FMU_SYMBOL(fmu_not_settable_real)
#define fmu_format_real FMU_SYMBOL(fmu_format_real)

typedef struct FmuInstance FmuInstance;

/* The type of a variable held as a plain field of the model's data. */
typedef enum { FMU_INTEGER, FMU_BOOLEAN, FMU_STRING } FmuFieldType;

/* An Integer, Boolean or String variable held in the model's data at `offset`: an int32_t
 * (Integer, Boolean; an Enumeration is an FMU_INTEGER field holding its item's value) or a
 * char array of `capacity` bytes (String).  An output is never set; a
 * parameter is set until the model is initialized. */
typedef struct {
    fmi2ValueReference vr;
    FmuFieldType type;
    const char *name;
    int output;
    size_t offset;
    size_t capacity;
} FmuField;

/* What a model supplies.  `data` is the model's instance data: its state (the first
 * state_size bytes: plain data, copied for FMU states) followed by anything derived from it.
 * The Real get/set callbacks handle one value reference and return fmu_no_variable(...) for
 * one that is not a Real variable; the Integer, Boolean and String variables are `fields`. */
typedef struct {
    const char *name;           /* the model identifier, prefix of its messages */
    char magic[8];              /* the first bytes of a serialized FMU state */
    unsigned int version;       /* the layout version of the state */
    size_t state_size;
    size_t data_size;           /* >= state_size */
    void (*reset)(void *data);  /* the defaults (fmi2Instantiate, fmi2Reset) */
    void (*set_start_time)(void *data, double start_time);
    double (*time)(const void *data);      /* the last successful communication point */
    int (*initialized)(const void *data);  /* initialization completed */
    /* the slave cannot step any more (fmi2GetBooleanStatus(fmi2Terminated); NULL: never) */
    int (*terminated)(const void *data);
    /* validate the parameters, start the model; fmi2OK or the reported error status */
    fmi2Status (*exit_initialization)(FmuInstance *fmu, void *data);
    fmi2Status (*do_step)(FmuInstance *fmu, void *data, double t, double h);
    /* after an FMU state was copied into data (NULL: nothing to do) */
    fmi2Status (*restored)(FmuInstance *fmu, void *data);
    fmi2Status (*get_real)(FmuInstance *fmu, void *data, fmi2ValueReference vr, fmi2Real *v);
    fmi2Status (*set_real)(FmuInstance *fmu, void *data, fmi2ValueReference vr, fmi2Real v);
    const FmuField *fields;
    size_t n_fields;
} FmuModel;

/* The model of this FMU, defined by its model file. */
extern const FmuModel fmu_model;

#if defined(__GNUC__)
#define FMU_PRINTF(f, a) __attribute__((format(printf, f, a)))
#else
#define FMU_PRINTF(f, a)
#endif

/* Log a message (printf format) with the status if logging is on; returns status. */
fmi2Status fmu_report(FmuInstance *fmu, fmi2Status status, const char *format, ...)
    FMU_PRINTF(3, 4);

/* Report that vr is not a variable of the type of the FMI function being called (fmi2Error). */
fmi2Status fmu_no_variable(FmuInstance *fmu, fmi2ValueReference vr);

/* Refuse setting the parameter `name` after initialization (fmi2Error); value and kept as
 * text (fmu_fixed) or as numbers written by fmu_format_real (fmu_fixed_real). */
fmi2Status fmu_fixed(FmuInstance *fmu, const char *name, const char *value, const char *kept);
fmi2Status fmu_fixed_real(FmuInstance *fmu, const char *name, double value, double kept);

/* Refuse a tunable parameter set after initialization out of its range (fmi2Error): "NAME:
 * invalid parameter: <message> (value kept: <kept>)", message that of the initialization's
 * check (the Python FMUs' text). */
fmi2Status fmu_invalid_tuned(FmuInstance *fmu, const char *message, double kept);

/* Refuse setting the output `name` (fmi2Error); the value as text or as a number. */
fmi2Status fmu_not_settable(FmuInstance *fmu, const char *name, const char *value);
fmi2Status fmu_not_settable_real(FmuInstance *fmu, const char *name, double value);

/* The shortest text that reads back as v, like Python's repr (0.1, -0.5, 0.0, nan, inf). */
void fmu_format_real(char *text, size_t size, double v);

#endif
