/* closed_loop.h: the closed loop of the shipped scenario modified_straight_native through the
 * FMI functions of its two native FMUs, however the host got them: linked under their
 * prefixes (hil_image.c) or loaded from the FMUs' shared libraries (loaded_host.c).
 *
 * closed_loop.c is the master of bikefmu (cosim/engine) for this scenario, FMI call for FMI
 * call (see there); it needs hil_variables.h (the value references and GUIDs of both FMUs,
 * written from their modelDescription.xml: PLANT_VR_<NAME>, CONTROLLER_VR_<NAME>, PLANT_GUID,
 * CONTROLLER_GUID, and the Enumerations' item values, e.g. CONTROLLER_LAW_MODIFIED). */
#ifndef CLOSED_LOOP_H
#define CLOSED_LOOP_H

#include "fmi2FunctionTypes.h"

/* the FMI functions of one FMU */
typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_initialization;
    fmi2ExitInitializationModeTYPE *exit_initialization;
    fmi2TerminateTYPE *terminate;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2SetIntegerTYPE *set_integer;
    fmi2DoStepTYPE *do_step;
} FmuFunctions;

/* Run the loop, printing a line of the column names (time, then the scenario's [outputs]
 * order), then one line per communication point, every value as a C99 hexadecimal float (%a:
 * exact).  Returns 0; a failed call, a fall or a non-finite recorded value ends the run with
 * 1 (the rows so far printed, the reason on stderr). */
int closed_loop(const FmuFunctions *plant, const FmuFunctions *controller);

#endif
