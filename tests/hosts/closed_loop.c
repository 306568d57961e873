/* closed_loop.c: the closed loop of closed_loop.h.
 *
 * The master is that of bikefmu (cosim/engine) for this scenario, FMI call for FMI call:
 * - each component (plant, then controller): fmi2Instantiate (loggingOn), fmi2SetupExperiment
 *   (start, stop defined), fmi2EnterInitializationMode, the start values of the scenario one
 *   by one in its order;
 * - the initial exchange (cosim/engine/master.py _initial_exchange): the connections in the
 *   order of direct feedthrough, each source value got and set on the receiver if it differs
 *   from the value given before, in passes until nothing changes (at most one per component);
 * - fmi2ExitInitializationMode of each, then every value read once (the reads of a point and
 *   the plant's fallen);
 * - coupling feedthrough (cosim/engine/coupling.py Feedthrough with the levels of
 *   cosim/engine/exchange.py; no delays): at t_k = start + k h, k = 0 .. n: read the plant's
 *   outputs (level 0), set the controller's inputs, read the controller's outputs (level 1),
 *   set the plant's inputs, print the row (cosim/engine/recorder.py: the time, the recorded
 *   columns, the connected inputs as set), then unless k = n: fmi2DoStep(t_k, h) of the plant,
 *   its fallen read, fmi2DoStep(t_k, h) of the controller.  A failed call, a fall or a
 *   non-finite recorded value ends the run (exit status 1, the rows so far printed).
 *
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "closed_loop.h"
#include "hil_variables.h"

/* the experiment of scenarios/modified_straight_native.toml */
#define START 0.0
#define STOP 60.0
#define STEP 0.01
#define N_STEPS 6000 /* (STOP - START) / STEP */

/* a start value: a Real, or if enumeration is set an Enumeration's item value (fmi2SetInteger;
 * the item macros are those of hil_variables.h) */
typedef struct {
    fmi2ValueReference vr;
    double real;
    int enumeration;
    fmi2Integer item;
} StartValue;

static const StartValue plant_start[] = {
    {PLANT_VR_THETA0, 0.02, 0, 0},
    {PLANT_VR_GYRO_DRIFT, 0.03, 0, 0},
    {PLANT_VR_INTEGRATOR, 0.0, 1, PLANT_INTEGRATOR_RK4},
    {PLANT_VR_MAX_SUBSTEP, 0.0025, 0, 0},
};

static const StartValue controller_start[] = {
    {CONTROLLER_VR_LAW, 0.0, 1, CONTROLLER_LAW_MODIFIED},
    {CONTROLLER_VR_C1, -4.0, 0, 0},
    {CONTROLLER_VR_C0, -0.1, 0, 0},
    {CONTROLLER_VR_OMEGA0, 7.0, 0, 0},
    {CONTROLLER_VR_EPS, 0.01, 0, 0},
    {CONTROLLER_VR_DELTA1, 0.05, 0, 0},
    {CONTROLLER_VR_DELTA_STAR, 0.0, 0, 0},
};

/* the plant's values read at a point (one batch), in this order */
enum {
    P_STEER_TORQUE_INPUT, P_DRIVE_TORQUE, P_THETA, P_THETA_DOT, P_DELTA, P_DELTA_DOT,
    P_PHI_R_DOT, P_X, P_Y, P_PSI, P_THETA_MEASURED, P_DELTA_MEASURED, P_STEER_TORQUE,
    N_PLANT_READS
};
static const fmi2ValueReference plant_reads[N_PLANT_READS] = {
    PLANT_VR_STEER_TORQUE_INPUT, PLANT_VR_DRIVE_TORQUE, PLANT_VR_THETA, PLANT_VR_THETA_DOT,
    PLANT_VR_DELTA, PLANT_VR_DELTA_DOT, PLANT_VR_PHI_R_DOT, PLANT_VR_X, PLANT_VR_Y,
    PLANT_VR_PSI, PLANT_VR_THETA_MEASURED, PLANT_VR_DELTA_MEASURED, PLANT_VR_STEER_TORQUE};
static const fmi2ValueReference plant_inputs[2] = {PLANT_VR_STEER_COMMAND,
                                                   PLANT_VR_WHEEL_SPEED_COMMAND};

/* the controller's values read at a point, in this order */
enum { C_STEER_COMMAND, C_WHEEL_SPEED_COMMAND, C_INTERCEPT, N_CONTROLLER_READS };
static const fmi2ValueReference controller_reads[N_CONTROLLER_READS] = {
    CONTROLLER_VR_STEER_COMMAND, CONTROLLER_VR_WHEEL_SPEED_COMMAND, CONTROLLER_VR_INTERCEPT};
static const fmi2ValueReference controller_inputs[2] = {CONTROLLER_VR_THETA_MEASURED,
                                                        CONTROLLER_VR_DELTA_MEASURED};
static const fmi2ValueReference plant_fallen = PLANT_VR_FALLEN;

/* the columns of a row after the time (the scenario's [outputs], its default: every variable) */
static const char *const columns[] = {
    "plant.steer_command", "plant.wheel_speed_command", "plant.steer_torque_input",
    "plant.drive_torque", "plant.theta", "plant.theta_dot", "plant.delta", "plant.delta_dot",
    "plant.phi_r_dot", "plant.x", "plant.y", "plant.psi", "plant.theta_measured",
    "plant.delta_measured", "plant.steer_torque", "plant.fallen", "controller.theta_measured",
    "controller.delta_measured", "controller.steer_command", "controller.wheel_speed_command",
    "controller.intercept"};
#define N_COLUMNS (sizeof columns / sizeof columns[0])

/* one component of the loop */
typedef struct {
    const char *name;
    const char *guid;
    const FmuFunctions *fmi;
    const StartValue *start;
    size_t n_start;
    fmi2Component c;
} Component;

/* a connection: source (component, value reference) -> receiver (component, value reference) */
typedef struct {
    Component *src;
    fmi2ValueReference src_vr;
    Component *dst;
    fmi2ValueReference dst_vr;
} Connection;

static void logger(fmi2ComponentEnvironment environment, fmi2String instance_name,
                   fmi2Status status, fmi2String category, fmi2String message, ...)
{
    va_list args;
    (void)environment;
    va_start(args, message);
    fprintf(stderr, "%s [%s, status %d]: ", instance_name, category, (int)status);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

/* exit(1) with a message unless status is fmi2OK or fmi2Warning */
static void check(fmi2Status status, const Component *component, const char *what)
{
    if (status > fmi2Warning) {
        fprintf(stderr, "%s: %s failed with status %d\n", component->name, what, (int)status);
        exit(1);
    }
}

static void enter_initialization(Component *m)
{
    m->c = m->fmi->instantiate(m->name, fmi2CoSimulation, m->guid, "", &callbacks, fmi2False,
                              fmi2True);
    if (!m->c) {
        fprintf(stderr, "%s: fmi2Instantiate failed\n", m->name);
        exit(1);
    }
    check(m->fmi->setup_experiment(m->c, fmi2False, 0.0, START, fmi2True, STOP), m,
          "fmi2SetupExperiment");
    check(m->fmi->enter_initialization(m->c), m, "fmi2EnterInitializationMode");
    for (size_t i = 0; i < m->n_start; i++) {
        const StartValue *v = &m->start[i];
        if (v->enumeration)
            check(m->fmi->set_integer(m->c, &v->vr, 1, &v->item), m, "fmi2SetInteger");
        else check(m->fmi->set_real(m->c, &v->vr, 1, &v->real), m, "fmi2SetReal");
    }
}

#define N_COMPONENTS 2
#define N_CONNECTIONS 4

/* cosim/engine/master.py _initial_exchange for Real connections without delay */
static void initial_exchange(const Connection connections[N_CONNECTIONS])
{
    double given[N_CONNECTIONS];
    int known[N_CONNECTIONS] = {0};
    for (int pass = 0; pass < N_COMPONENTS; pass++) {
        int changed = 0;
        for (size_t j = 0; j < N_CONNECTIONS; j++) {
            const Connection *k = &connections[j];
            double value;
            check(k->src->fmi->get_real(k->src->c, &k->src_vr, 1, &value), k->src, "fmi2GetReal");
            if (!known[j] || given[j] != value) {
                check(k->dst->fmi->set_real(k->dst->c, &k->dst_vr, 1, &value), k->dst,
                      "fmi2SetReal");
                given[j] = value;
                known[j] = 1;
                changed = 1;
            }
        }
        if (!changed) return;
    }
}

int closed_loop(const FmuFunctions *plant_fmi, const FmuFunctions *controller_fmi)
{
    Component plant = {"plant", PLANT_GUID, plant_fmi, plant_start,
                       sizeof plant_start / sizeof plant_start[0], NULL};
    Component controller = {"controller", CONTROLLER_GUID,
                            controller_fmi, controller_start,
                            sizeof controller_start / sizeof controller_start[0], NULL};
    /* in the order of direct feedthrough (cosim/engine/graph.py topological_connections) */
    const Connection connections[N_CONNECTIONS] = {
        {&plant, PLANT_VR_THETA_MEASURED, &controller, CONTROLLER_VR_THETA_MEASURED},
        {&plant, PLANT_VR_DELTA_MEASURED, &controller, CONTROLLER_VR_DELTA_MEASURED},
        {&controller, CONTROLLER_VR_STEER_COMMAND, &plant, PLANT_VR_STEER_COMMAND},
        {&controller, CONTROLLER_VR_WHEEL_SPEED_COMMAND, &plant, PLANT_VR_WHEEL_SPEED_COMMAND},
    };
    double p[N_PLANT_READS], c[N_CONTROLLER_READS], c_in[2], p_in[2];
    fmi2Boolean fallen = fmi2False;

    enter_initialization(&plant);
    enter_initialization(&controller);
    initial_exchange(connections);
    check(plant.fmi->exit_initialization(plant.c), &plant, "fmi2ExitInitializationMode");
    check(controller.fmi->exit_initialization(controller.c), &controller,
          "fmi2ExitInitializationMode");
    check(plant.fmi->get_real(plant.c, plant_reads, N_PLANT_READS, p), &plant, "fmi2GetReal");
    check(controller.fmi->get_real(controller.c, controller_reads, N_CONTROLLER_READS, c),
          &controller, "fmi2GetReal");
    check(plant.fmi->get_boolean(plant.c, &plant_fallen, 1, &fallen), &plant, "fmi2GetBoolean");

    printf("time");
    for (size_t i = 0; i < N_COLUMNS; i++) printf(" %s", columns[i]);
    printf("\n");
    for (long k = 0; k <= N_STEPS; k++) {
        const double t = START + (double)k * STEP;
        check(plant.fmi->get_real(plant.c, plant_reads, N_PLANT_READS, p), &plant, "fmi2GetReal");
        c_in[0] = p[P_THETA_MEASURED];
        c_in[1] = p[P_DELTA_MEASURED];
        check(controller.fmi->set_real(controller.c, controller_inputs, 2, c_in), &controller,
              "fmi2SetReal");
        check(controller.fmi->get_real(controller.c, controller_reads, N_CONTROLLER_READS, c),
              &controller, "fmi2GetReal");
        p_in[0] = c[C_STEER_COMMAND];
        p_in[1] = c[C_WHEEL_SPEED_COMMAND];
        check(plant.fmi->set_real(plant.c, plant_inputs, 2, p_in), &plant, "fmi2SetReal");

        const double row[N_COLUMNS] = {
            p_in[0], p_in[1], p[P_STEER_TORQUE_INPUT], p[P_DRIVE_TORQUE], p[P_THETA],
            p[P_THETA_DOT], p[P_DELTA], p[P_DELTA_DOT], p[P_PHI_R_DOT], p[P_X], p[P_Y],
            p[P_PSI], p[P_THETA_MEASURED], p[P_DELTA_MEASURED], p[P_STEER_TORQUE],
            (double)fallen, c_in[0], c_in[1], c[C_STEER_COMMAND], c[C_WHEEL_SPEED_COMMAND],
            c[C_INTERCEPT]};
        int finite = 1;
        printf("%a", t);
        for (size_t i = 0; i < N_COLUMNS; i++) {
            printf(" %a", row[i]);
            finite = finite && isfinite(row[i]);
        }
        printf("\n");
        if (!finite) {
            fprintf(stderr, "a recorded value is not finite at t = %.17g s\n", t);
            return 1;
        }
        if (k == N_STEPS) break;
        check(plant.fmi->do_step(plant.c, t, STEP, fmi2True), &plant, "fmi2DoStep");
        check(plant.fmi->get_boolean(plant.c, &plant_fallen, 1, &fallen), &plant,
              "fmi2GetBoolean");
        if (fallen) {
            fprintf(stderr, "plant fell in the step from t = %.17g s\n", t);
            return 1;
        }
        check(controller.fmi->do_step(controller.c, t, STEP, fmi2True), &controller,
              "fmi2DoStep");
    }
    plant.fmi->terminate(plant.c);
    controller.fmi->terminate(controller.c);
    plant.fmi->free_instance(plant.c);
    controller.fmi->free_instance(controller.c);
    return 0;
}
