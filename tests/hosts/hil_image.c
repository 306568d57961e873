/* hil_image.c: a static HIL image: both native FMUs linked into one program, the closed loop
 * of the shipped scenario modified_straight_native run through their prefixed FMI functions.
 *
 * Build (tests/test_hil_image.py): each FMU's <SourceFiles> compiled with the standard FMI 2.0
 * headers and -DFMI2_FUNCTION_PREFIX=<model identifier>_, this file and closed_loop.c with
 * -I<dir of hil_variables.h> (closed_loop.h), all linked into one executable with -lm.
 *
 * The loop is closed_loop.c's (this file gives it the linked functions).
 *
 * Output: that of closed_loop (closed_loop.h).
 */
#include "closed_loop.h"

#define DECLARE_FMU(prefix)                                                                \
    fmi2InstantiateTYPE prefix##fmi2Instantiate;                                           \
    fmi2FreeInstanceTYPE prefix##fmi2FreeInstance;                                         \
    fmi2SetupExperimentTYPE prefix##fmi2SetupExperiment;                                   \
    fmi2EnterInitializationModeTYPE prefix##fmi2EnterInitializationMode;                   \
    fmi2ExitInitializationModeTYPE prefix##fmi2ExitInitializationMode;                     \
    fmi2TerminateTYPE prefix##fmi2Terminate;                                               \
    fmi2GetRealTYPE prefix##fmi2GetReal;                                                   \
    fmi2SetRealTYPE prefix##fmi2SetReal;                                                   \
    fmi2GetBooleanTYPE prefix##fmi2GetBoolean;                                             \
    fmi2SetIntegerTYPE prefix##fmi2SetInteger;                                             \
    fmi2DoStepTYPE prefix##fmi2DoStep;

#define FMU_FUNCTIONS(prefix)                                                              \
    {prefix##fmi2Instantiate, prefix##fmi2FreeInstance, prefix##fmi2SetupExperiment,      \
     prefix##fmi2EnterInitializationMode, prefix##fmi2ExitInitializationMode,             \
     prefix##fmi2Terminate, prefix##fmi2GetReal, prefix##fmi2SetReal,                     \
     prefix##fmi2GetBoolean, prefix##fmi2SetInteger, prefix##fmi2DoStep}

DECLARE_FMU(BicyclePlantNative_)
DECLARE_FMU(SteeringControllerNative_)

int main(void)
{
    static const FmuFunctions plant = FMU_FUNCTIONS(BicyclePlantNative_);
    static const FmuFunctions controller = FMU_FUNCTIONS(SteeringControllerNative_);
    return closed_loop(&plant, &controller);
}
