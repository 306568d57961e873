/* fmi2_instance.h: the instance of a native FMU, internal to the FMI layer (fmi2_common.c,
 * fmi2_variables.c); a model file knows it only as FmuInstance. */
#ifndef BIKEFMU_FMI2_INSTANCE_H
#define BIKEFMU_FMI2_INSTANCE_H

#include "fmi2_common.h"

typedef enum { INSTANTIATED, INITIALIZATION, STEP_MODE, TERMINATED } Phase;

struct FmuInstance {
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    fmi2Boolean logging_on;
    Phase phase;
    const char *function_name;  /* the FMI function being called, for messages */
    const char *type;           /* its variable type (get/set) */
    void *data;                 /* the model's data (fmu_model.data_size bytes) */
};

#endif
