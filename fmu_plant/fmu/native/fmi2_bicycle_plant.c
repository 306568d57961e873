/* The model of the native plant FMU (BicyclePlantNative) on the shared FMI layer fmi2_common.c.
 *
 * The same variables and behaviour as the Python plant FMU (fmu_plant/fmu/bikefmu_bicycle_plant.py,
 * class BicyclePlant) with integrator 'rk4'; the stepping is plant_model.c, which the Python
 * plant's compiled accelerator runs too, the variable table plant_variables.{h,c} is generated
 * from the Python plant's variables at build time (fmu_plant/fmu/native_table.py).
 *
 * - Inputs may be set at any time; parameters until initialization, then only the tunable
 *   ones (real_parameters[].tunable: the servo, the sensor's drift and noise, fall_angle; see
 *   tune), checked as at initialization; setting a fixed one, or an output, is refused with
 *   fmi2Error and the value kept.
 * - fmi2ExitInitializationMode checks the parameters (plant_checks.c, the Python plant's
 *   checks and messages; fmi2Error, the instance stays in initialization mode) and refuses
 *   integrator 'dop853' (only 'rk4', the default, is compiled); then the state starts from the initial
 *   values (the ideal servo wheel at wheel_speed_command) and the first noise is drawn.
 * - fmi2DoStep(t, h) refuses with fmi2Discard, a logged error and the state unchanged: a step
 *   after a fall, h <= 0, non-finite t or h, a non-finite input, an integration failure (no
 *   pitch, a non-finite state), and a step that would end with |theta| > fall_angle: that one
 *   sets fallen (fmi2GetBooleanStatus(fmi2Terminated) is then true), the state and time stay
 *   those of its start.
 * - steer_torque is computed at its first read after a step (plant_steer_torque; it does not
 *   change the trajectory), nan with an error logged if the pitch cannot be solved.  Before
 *   initialization the outputs are those of the state the plant would start from with the
 *   current parameters and inputs (starting_state: the ideal wheel at wheel_speed_command;
 *   with invalid parameters the sensor outputs and steer_torque are nan).
 * - FMU state: PlantFmuState (serialized by fmi2_common.c); setting one recomputes the model
 *   from its parameters.
 *
 * No allocation and no I/O in a step; messages only through the logger.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_common.h"
#include "plant_checks.h"
#include "plant_model.h"
#include "plant_variables.h"

#define NAME "BicyclePlantNative"
#define MESSAGE_CAPACITY 512

typedef char input_count_check[N_INPUTS == PLANT_N_INPUTS ? 1 : -1];
typedef char physical_count_check[N_PHYSICAL == PLANT_N_PHYSICAL ? 1 : -1];

/* Everything an FMU state holds (no padding: doubles, then 32-bit ints in pairs). */
typedef struct {
    PlantState plant;                  /* time, z, held inputs, pitch, sensor */
    double inputs[N_INPUTS];           /* the inputs as set, in the order of plant_model.h */
    double p[N_REAL_PARAMETERS];       /* the Real parameters, in the order of real_parameters */
    double steer_torque;               /* the output, if steer_torque_known */
    int32_t mode;                      /* the Enumeration values (fmi2SetInteger) */
    int32_t integrator;
    int32_t seed;
    int32_t initialized;
    int32_t fallen;
    int32_t steer_torque_known;
    int32_t mode_index;                /* valid once initialized */
    int32_t integrator_index;          /* valid once initialized */
} PlantFmuState;

typedef struct {
    PlantFmuState s;
    PlantModel model;  /* of s.p, valid once initialized */
} PlantData;

/* The initial state (theta0, delta0, theta_dot0, delta_dot0, phi_r_dot0, x0, y0, psi0). */
static void initial_state(const double *p, double z[PLANT_N_STATES])
{
    const int index[PLANT_N_STATES] = {P_THETA0, P_DELTA0, P_THETA_DOT0, P_DELTA_DOT0,
                                       P_PHI_R_DOT0, P_X0, P_Y0, P_PSI0};
    for (int i = 0; i < PLANT_N_STATES; i++) z[i] = p[index[i]];
}

static PlantSettings settings(const PlantFmuState *s, int mode)
{
    const double *p = s->p;
    PlantSettings settings;
    settings.mode = mode;
    settings.actuator_frequency = p[P_ACTUATOR_FREQUENCY];
    settings.actuator_damping = p[P_ACTUATOR_DAMPING];
    settings.steer_rate_limit = p[P_STEER_RATE_LIMIT];
    settings.steer_travel = p[P_STEER_TRAVEL];
    settings.wheel_speed_time_constant = p[P_WHEEL_SPEED_TIME_CONSTANT];
    settings.max_substep = p[P_MAX_SUBSTEP];
    settings.fall_angle = p[P_FALL_ANGLE];
    settings.noise_std = p[P_NOISE_STD];
    settings.bias_walk_std = p[P_BIAS_WALK_STD];
    settings.steer_noise_std = p[P_STEER_NOISE_STD];
    return settings;
}

/* 0 if the parameters are valid and the integrator is 'rk4' (indices set), else -1 with the
 * reason in message. */
static int check(PlantFmuState *s, char *message, size_t size)
{
    const PlantParameters parameters = {s->p, s->mode, s->integrator, s->seed};
    int mode, integrator;
    if (plant_check_parameters(&parameters, &mode, &integrator, message, size)) return -1;
    if (s->integrator != INTEGRATOR_RK4) {
        snprintf(message, size, "integrator = '%s' is not available in " NAME ": set "
                 "integrator = '%s' (classical RK4, substeps <= max_substep)",
                 integrator_names[s->integrator - 1], integrator_names[INTEGRATOR_RK4 - 1]);
        return -1;
    }
    s->mode_index = mode;
    s->integrator_index = integrator;
    return 0;
}

static int parameter_at(fmi2ValueReference vr)
{
    for (int i = 0; i < N_REAL_PARAMETERS; i++)
        if (real_parameters[i].value_reference == vr) return i;
    return -1;
}

static int input_at(fmi2ValueReference vr)
{
    for (int i = 0; i < N_INPUTS; i++)
        if (input_variables[i].value_reference == vr) return i;
    return -1;
}

static int output_at(fmi2ValueReference vr)
{
    for (int i = 0; i < N_REAL_OUTPUTS; i++)
        if (real_outputs[i].value_reference == vr) return i;
    return -1;
}

static const char *failure_text(PlantStatus status, const PlantFailure *f, char *text,
                                size_t size)
{
    if (status == PLANT_NO_PITCH) {
        snprintf(text, size, "no pitch found at theta = %.17g, delta = %.17g rad", f->theta,
                 f->delta);
    } else if (status == PLANT_TOO_MANY_SUBSTEPS) {
        char h[32], max_substep[32];
        fmu_format_real(h, sizeof h, f->h);
        fmu_format_real(max_substep, sizeof max_substep, f->max_substep);
        snprintf(text, size, "h = %s s with max_substep = %s s needs more than %d RK4 substeps, "
                 "the limit per communication step (max_substep >= h / %d)", h, max_substep,
                 PLANT_MAX_SUBSTEPS, PLANT_MAX_SUBSTEPS);
    } else {
        int n = snprintf(text, size, "RK4 produced a non-finite state [");
        for (int i = 0; i < PLANT_N_STATES && n > 0 && (size_t)n < size; i++) {
            char value[32];
            fmu_format_real(value, sizeof value, f->z[i]);
            n += snprintf(text + n, size - (size_t)n, "%s%s", i ? ", " : "", value);
        }
        if (n > 0 && (size_t)n < size) snprintf(text + n, size - (size_t)n, "]");
    }
    return text;
}

/* The steer torque of the model at the plant state (nan, with an error logged, if the pitch
 * cannot be solved). */
static double torque_at(FmuInstance *fmu, const PlantModel *model, const PlantState *state)
{
    PlantFailure failure;
    double torque;
    const PlantStatus status = plant_steer_torque(model, state->z, state->held,
                                                  state->last_pitch, &torque, &failure);
    if (status != PLANT_OK) {
        char text[MESSAGE_CAPACITY], t[32];
        fmu_format_real(t, sizeof t, state->time);
        fmu_report(fmu, fmi2Error, NAME ": steer_torque at t = %s could not be evaluated (%s); "
                   "nan returned", t, failure_text(status, &failure, text, sizeof text));
        return NAN;
    }
    return torque;
}

/* The output steer_torque, computed at the first read after a step. */
static double steer_torque(FmuInstance *fmu, PlantData *d)
{
    PlantFmuState *s = &d->s;
    if (s->steer_torque_known) return s->steer_torque;
    const double torque = torque_at(fmu, &d->model, &s->plant);
    if (isnan(torque)) return torque;
    s->steer_torque = torque;
    s->steer_torque_known = 1;
    return torque;
}

/* The model and the state the plant starts from with the current parameters and inputs (what
 * fmi2ExitInitializationMode sets up): 0, or -1 if the parameters are invalid (only
 * start->z is set then, to the initial values). */
static int starting_state(const PlantFmuState *s, PlantModel *model, PlantState *start)
{
    const PlantParameters parameters = {s->p, s->mode, s->integrator, s->seed};
    char message[MESSAGE_CAPACITY];
    double z0[PLANT_N_STATES];
    int mode, integrator;
    initial_state(s->p, z0);
    if (plant_check_parameters(&parameters, &mode, &integrator, message, sizeof message)) {
        memset(start, 0, sizeof *start);
        memcpy(start->z, z0, sizeof start->z);
        return -1;
    }
    const PlantSettings plant_settings = settings(s, mode);
    plant_model_init(model, s->p, &plant_settings);
    plant_state_init(model, start, s->plant.time, z0, s->inputs, (uint64_t)s->seed);
    return 0;
}

/* The Real output at vr (not the cached steer torque) of the plant state of the model; valid = 0: invalid parameters, the sensor outputs and
 * steer_torque are nan. */
static double output_value(FmuInstance *fmu, const PlantFmuState *s, const PlantModel *model,
                           const PlantState *state, int valid, fmi2ValueReference vr)
{
    const int out = output_at(vr);
    if (real_outputs[out].index >= 0) return state->z[real_outputs[out].index];
    if (!valid) return NAN;
    if (vr == VR_THETA_MEASURED)
        return state->z[0] + s->p[P_GYRO_DRIFT] + state->bias + state->noise[0];
    if (vr == VR_DELTA_MEASURED) return state->z[1] + state->noise[1];
    return torque_at(fmu, model, state);
}

/* --- the callbacks of fmi2_common.c -------------------------------------------------------- */

static void reset(void *data)
{
    PlantData *d = data;
    PlantFmuState *s = &d->s;
    memset(d, 0, sizeof *d);
    for (int i = 0; i < N_REAL_PARAMETERS; i++) s->p[i] = real_parameters[i].start;
    for (int i = 0; i < N_INPUTS; i++) s->inputs[i] = input_variables[i].start;
    memcpy(s->plant.held, s->inputs, sizeof s->plant.held);
    s->mode = MODE_START;
    s->integrator = INTEGRATOR_START;
    s->seed = SEED_START;
    initial_state(s->p, s->plant.z);
}

static void set_start_time(void *data, double start_time)
{
    ((PlantData *)data)->s.plant.time = start_time;
}

static double last_time(const void *data)
{
    return ((const PlantData *)data)->s.plant.time;
}

static int initialized(const void *data)
{
    return ((const PlantData *)data)->s.initialized;
}

static int fallen(const void *data)
{
    return ((const PlantData *)data)->s.fallen;
}

static fmi2Status exit_initialization(FmuInstance *fmu, void *data)
{
    PlantData *d = data;
    PlantFmuState *s = &d->s;
    char message[MESSAGE_CAPACITY];
    double z0[PLANT_N_STATES];
    if (check(s, message, sizeof message))
        return fmu_report(fmu, fmi2Error, NAME ": invalid parameter: %s", message);
    const PlantSettings plant_settings = settings(s, s->mode_index);
    plant_model_init(&d->model, s->p, &plant_settings);
    initial_state(s->p, z0);
    plant_state_init(&d->model, &s->plant, s->plant.time, z0, s->inputs, (uint64_t)s->seed);
    s->fallen = 0;
    s->steer_torque_known = 0;
    s->initialized = 1;
    return fmi2OK;
}

/* fmi2Discard with the message "BicyclePlantNative: doStep refused at t = T" (t as repr),
 * then the rest (printf format). */
static fmi2Status refuse(FmuInstance *fmu, double t, const char *format, ...) FMU_PRINTF(3, 4);

static fmi2Status refuse(FmuInstance *fmu, double t, const char *format, ...)
{
    char message[MESSAGE_CAPACITY], time[32];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    fmu_format_real(time, sizeof time, t);
    return fmu_report(fmu, fmi2Discard, NAME ": doStep refused at t = %s%s", time, message);
}

static fmi2Status do_step(FmuInstance *fmu, void *data, double t, double h)
{
    PlantData *d = data;
    PlantFmuState *s = &d->s;
    char a[32], b[32], text[MESSAGE_CAPACITY];
    if (s->fallen) return refuse(fmu, t, ": the bicycle has fallen");
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0)) {
        fmu_format_real(a, sizeof a, h);
        fmu_format_real(b, sizeof b, t);
        return fmu_report(fmu, fmi2Discard, NAME ": doStep refused: communication step size h "
                          "= %s at t = %s; allowed: finite t and finite h > 0", a, b);
    }
    for (int i = 0; i < N_INPUTS; i++) {
        if (!isfinite(s->inputs[i])) {
            fmu_format_real(a, sizeof a, s->inputs[i]);
            return refuse(fmu, t, ": input %s = %s is not finite; state unchanged",
                          input_variables[i].name, a);
        }
    }
    PlantFailure failure;
    int fell = 0;
    double fall_theta = 0.0;
    const PlantStatus status = plant_step(&d->model, &s->plant, t, h, s->inputs, &fell,
                                          &fall_theta, &failure);
    if (status != PLANT_OK) {
        fmu_format_real(a, sizeof a, h);
        return refuse(fmu, t, ", h = %s: integration failed (%s); state unchanged", a,
                      failure_text(status, &failure, text, sizeof text));
    }
    if (fell) {
        s->fallen = 1;
        return fmu_report(fmu, fmi2Discard, NAME ": the bicycle fell: |theta| = %.6g rad > "
                          "fall_angle = %.6g rad at t = %.6g s; the state stays at t = %.6g s",
                          fabs(fall_theta), s->p[P_FALL_ANGLE], t + h, t);
    }
    s->steer_torque_known = 0;
    return fmi2OK;
}

static fmi2Status restored(FmuInstance *fmu, void *data)
{
    PlantData *d = data;
    PlantFmuState *s = &d->s;
    char message[MESSAGE_CAPACITY];
    if (!s->initialized) return fmi2OK;
    if (check(s, message, sizeof message)) {
        s->initialized = 0;
        return fmu_report(fmu, fmi2Error, NAME ": fmi2SetFMUstate: the state's parameters are "
                          "invalid: %s", message);
    }
    const PlantSettings plant_settings = settings(s, s->mode_index);
    plant_model_init(&d->model, s->p, &plant_settings);
    return fmi2OK;
}

static fmi2Status get_real(FmuInstance *fmu, void *data, fmi2ValueReference vr, fmi2Real *v)
{
    PlantData *d = data;
    const PlantFmuState *s = &d->s;
    int i;
    if ((i = input_at(vr)) >= 0) *v = s->inputs[i];
    else if ((i = parameter_at(vr)) >= 0) *v = s->p[i];
    else if (output_at(vr) < 0) return fmu_no_variable(fmu, vr);
    else if (vr == VR_STEER_TORQUE && s->initialized) *v = steer_torque(fmu, d);
    else if (s->initialized) *v = output_value(fmu, s, &d->model, &s->plant, 1, vr);
    else {
        PlantModel model;
        PlantState start;
        const int valid = starting_state(s, &model, &start) == 0;
        *v = output_value(fmu, s, &model, &start, valid, vr);
    }
    return fmi2OK;
}

/* The tunable parameter i set to v after initialization: checked as at initialization
 * (refused with the value kept), then the model's settings are those of the new value (the
 * next step, the fall check and the noise draw use it; theta_measured and steer_torque show
 * it at their next read). */
static fmi2Status tune(FmuInstance *fmu, PlantData *d, int i, double v)
{
    PlantFmuState *s = &d->s;
    char message[MESSAGE_CAPACITY];
    const double kept = s->p[i];
    s->p[i] = v;
    if (plant_check_tuned(s->p, i, message, sizeof message)) {
        s->p[i] = kept;
        return fmu_invalid_tuned(fmu, message, kept);
    }
    const PlantSettings plant_settings = settings(s, s->mode_index);
    plant_model_init(&d->model, s->p, &plant_settings);
    s->steer_torque_known = 0;
    return fmi2OK;
}

static fmi2Status set_real(FmuInstance *fmu, void *data, fmi2ValueReference vr, fmi2Real v)
{
    PlantFmuState *s = &((PlantData *)data)->s;
    int i;
    if ((i = input_at(vr)) >= 0) {
        s->inputs[i] = v;
        return fmi2OK;
    }
    if ((i = parameter_at(vr)) >= 0 && !s->initialized) {
        s->p[i] = v;
        return fmi2OK;
    }
    if (i >= 0 && real_parameters[i].tunable) return tune(fmu, data, i, v);
    if (i >= 0) return fmu_fixed_real(fmu, real_parameters[i].name, v, s->p[i]);
    if ((i = output_at(vr)) >= 0) return fmu_not_settable_real(fmu, real_outputs[i].name, v);
    return fmu_no_variable(fmu, vr);
}

static const FmuField fields[] = {
    {VR_SEED, FMU_INTEGER, "seed", 0, offsetof(PlantData, s.seed), 0},
    {VR_FALLEN, FMU_BOOLEAN, "fallen", 1, offsetof(PlantData, s.fallen), 0},
    {VR_MODE, FMU_INTEGER, "mode", 0, offsetof(PlantData, s.mode), 0},
    {VR_INTEGRATOR, FMU_INTEGER, "integrator", 0, offsetof(PlantData, s.integrator), 0},
};

const FmuModel fmu_model = {
    .name = NAME,
    .magic = {'B', 'I', 'K', 'E', 'P', 'L', 'N', 'T'},
    .version = 2,
    .state_size = sizeof(PlantFmuState),
    .data_size = sizeof(PlantData),
    .reset = reset,
    .set_start_time = set_start_time,
    .time = last_time,
    .initialized = initialized,
    .terminated = fallen,
    .exit_initialization = exit_initialization,
    .do_step = do_step,
    .restored = restored,
    .get_real = get_real,
    .set_real = set_real,
    .fields = fields,
    .n_fields = sizeof fields / sizeof fields[0],
};
