/* plant_model.c: the plant's stepping (see plant_model.h), the arithmetic of Plant in
 * fmu_plant/fmu/plant.py with the compiled kernels, in the same order.
 *
 * One file of some 520 lines on purpose: the whole stepping is one translation unit with
 * plant_model.h as its only interface (its vector fields, RK4 and crossing search are static),
 * compiled alike into BicyclePlantNative.fmu (sources/) and the accelerator _whipple_ext. */
#include <limits.h>
#include <math.h>
#include <string.h>

#include "plant_model.h"

/* On x86-64 GNU/Linux with GCC or Clang each kernel is compiled twice, for AVX2 and for the
 * baseline, and the loader picks the one the CPU runs (ifunc).  Both perform the same IEEE
 * operations in the same order (no contraction into fused multiply-adds: -ffp-contract=off),
 * so they give the same bits; the AVX2 clone needs fewer instructions (three-operand forms).
 * -DWHIPPLE_KERNEL= compiles one version. */
#if !defined(WHIPPLE_KERNEL) && defined(__x86_64__) && defined(__linux__) && \
    defined(__GLIBC__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define WHIPPLE_KERNEL __attribute__((target_clones("avx2", "default")))
#endif
#endif

#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-function" /* the kernels this file does not call */
#endif
#include "whipple.h" /* fmu_plant/model/generated/whipple.h */
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

typedef char constant_pool_size_check[PLANT_N_CONSTANTS == WHIPPLE_N_CONSTANTS ? 1 : -1];

#define PITCH_TOL 1e-14      /* rad, Newton step at which the pitch is converged */
#define PITCH_MAX_ITER 50
#define MAX_SWITCHES 8       /* rate-limit boundary crossings handled within one substep */
#define CROSSING_TOL 1e-14   /* s, bracket width at which a crossing time is accepted */
#define CROSSING_MAX_ITER 60

void plant_constants(const double physical[PLANT_N_PHYSICAL], double K[PLANT_N_CONSTANTS])
{
    const double *p = physical;
    constants(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12],
              p[13], p[14], p[15], p[16], p[17], p[18], p[19], p[20], p[21], p[22], p[23],
              p[24], p[25], K);
}

void plant_model_init(PlantModel *m, const double physical[PLANT_N_PHYSICAL],
                      const PlantSettings *settings)
{
    memset(m, 0, sizeof *m);
    plant_constants(physical, m->K);
    m->settings = *settings;
    m->ref_gain = settings->actuator_frequency / (2.0 * settings->actuator_damping);
    m->rate_gain = 2.0 * settings->actuator_damping * settings->actuator_frequency;
}

long plant_substeps(double h, double max_substep)
{
    const double n = ceil(h / max_substep * (1.0 - 1e-12));
    if (!(n > 1.0))
        return 1;
    return n < (double)LONG_MAX ? (long)n : LONG_MAX;
}

int plant_substep_refused(double h, double max_substep)
{
    return h / max_substep * (1.0 - 1e-12) > PLANT_MAX_SUBSTEPS;
}

/* min(max(x, -limit), limit) as Python evaluates it (the first of equal values). */
static double clip(double x, double limit)
{
    const double low = -limit > x ? -limit : x;
    return limit < low ? limit : low;
}

PlantServo plant_servo(const PlantModel *m, double steer_command)
{
    PlantServo servo;
    servo.dc = clip(steer_command, m->settings.steer_travel);
    servo.ref_gain = m->ref_gain;
    servo.rate_gain = m->rate_gain;
    servo.rate_limit = m->settings.steer_rate_limit;
    return servo;
}

/* --- the pitch and the kernels ----------------------------------------------------------- */

/* Newton's method on the front-contact height f(theta, mu, delta) = 0; 0 on success. */
static int solve_pitch(double st, double ct, double sd, double cd, double *mu, const double *K)
{
    double r[2], m = *mu;
    for (int i = 0; i < PITCH_MAX_ITER; i++) {
        pitch_residual(st, ct, sd, cd, sin(m), cos(m), K, r);
        const double step = r[0] / r[1];
        m -= step;
        if (!isfinite(m))
            return -1;
        if (fabs(step) < PITCH_TOL) {
            *mu = m;
            return 0;
        }
    }
    return -1;
}

/* The pitch by Newton from *mu and the trig a[0..5] of (theta, delta, mu): 0, or -1 (*mu
 * unchanged). */
static int configuration_trig(const double *K, double theta, double delta, double *mu,
                              double a[6])
{
    const double st = sin(theta), ct = cos(theta), sd = sin(delta), cd = cos(delta);
    if (solve_pitch(st, ct, sd, cd, mu, K))
        return -1;
    a[0] = st; a[1] = ct; a[2] = sd; a[3] = cd; a[4] = sin(*mu); a[5] = cos(*mu);
    return 0;
}

int plant_configuration(const double *K, double theta, double delta, double *mu,
                        double a[PLANT_N_ARGS])
{
    if (configuration_trig(K, theta, delta, mu, a))
        return -1;
    pitch_partials(a[0], a[1], a[2], a[3], a[4], a[5], K, a + 6);
    return 0;
}

void plant_lean_row(const double *K, const double a[PLANT_N_ARGS], double out[9])
{
    lean_row(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], K, out);
}

void plant_equations(const double *K, const double a[PLANT_N_ARGS], double out[27])
{
    equations(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], K, out);
}

/* --- the vector fields ------------------------------------------------------------------- */

typedef struct FieldArgs FieldArgs;

/* z_dot at z of one mode; 0, or -1 if no pitch is found (*mu unchanged). */
typedef int (*Field)(const FieldArgs *f, const double *z, double *mu, double *dz);

/* A vector field with the inputs held over a step. */
struct FieldArgs {
    Field field;
    const double *K;
    PlantServo servo;
    double wheel_speed;          /* wheel_speed_command, rad/s */
    double wheel_time_constant;  /* s */
    double steer_torque;         /* N m */
    double drive_torque;         /* N m */
};

int plant_servo_derivative(const double *K, const PlantServo *servo,
                           const double z[PLANT_N_STATES], double phi_r_ddot, double *mu,
                           double dz[PLANT_N_STATES])
{
    double a[6];
    if (configuration_trig(K, z[0], z[1], mu, a))
        return -1;
    servo_field(a[0], a[1], a[2], a[3], a[4], a[5], z[1], z[2], z[3], z[4], phi_r_ddot,
                sin(z[7]), cos(z[7]), servo->dc, servo->ref_gain, servo->rate_gain,
                servo->rate_limit, K, dz);
    return 0;
}

/* The servo mode with the ideal wheel (Plant.servo_field with the accelerator). */
static int ideal_servo_field(const FieldArgs *f, const double *z, double *mu, double *dz)
{
    return plant_servo_derivative(f->K, &f->servo, z, 0.0, mu, dz);
}

/* The servo mode with the wheel lag phi_r_ddot = (command - phi_r_dot) / T. */
static int lagged_servo_field(const FieldArgs *f, const double *z, double *mu, double *dz)
{
    return plant_servo_derivative(f->K, &f->servo, z,
                                  (f->wheel_speed - z[4]) / f->wheel_time_constant, mu, dz);
}

int plant_torque_derivative(const double *K, const double z[PLANT_N_STATES],
                            double steer_torque, double drive_torque, double *mu,
                            double dz[PLANT_N_STATES])
{
    double a[6];
    if (configuration_trig(K, z[0], z[1], mu, a))
        return -1;
    torque_field(a[0], a[1], a[2], a[3], a[4], a[5], z[2], z[3], z[4], steer_torque,
                 drive_torque, sin(z[7]), cos(z[7]), K, dz);
    return 0;
}

/* The torque mode (Plant.torque_field with the accelerator). */
static int torque_mode_field(const FieldArgs *f, const double *z, double *mu, double *dz)
{
    return plant_torque_derivative(f->K, z, f->steer_torque, f->drive_torque, mu, dz);
}

/* --- RK4 and the rate-limit splitting ---------------------------------------------------- */

/* One classical RK4 step (Plant._rk4_step) of the field from z to y: 0, or -1 if no pitch is
 * found (y then holds the stage where it failed, *mu the last pitch found). */
static int rk4_step(const FieldArgs *f, const double *z, double dt, double *mu, double *y)
{
    const double half = 0.5 * dt, sixth = dt / 6.0;
    const double to_stage[4] = {0.0, half, half, dt};  /* stage s at z + to_stage[s] k_(s-1) */
    double k[4][PLANT_N_STATES];
    for (int i = 0; i < PLANT_N_STATES; i++)
        y[i] = z[i];
    for (int s = 0; s < 4; s++) {
        for (int i = 0; s > 0 && i < PLANT_N_STATES; i++)
            y[i] = z[i] + to_stage[s] * k[s - 1][i];
        if (f->field(f, y, mu, k[s]))
            return -1;
    }
    for (int i = 0; i < PLANT_N_STATES; i++)
        y[i] = z[i] + sixth * (k[0][i] + 2.0 * (k[1][i] + k[2][i]) + k[3][i]);
    return 0;
}

static FieldArgs ideal_servo_args(const double *K, const PlantServo *servo)
{
    FieldArgs f;
    memset(&f, 0, sizeof f);
    f.field = ideal_servo_field;
    f.K = K;
    f.servo = *servo;
    return f;
}

int plant_servo_rk4(const double *K, const PlantServo *servo, const double z[PLANT_N_STATES],
                    double dt, double *mu, double y[PLANT_N_STATES])
{
    const FieldArgs f = ideal_servo_args(K, servo);
    return rk4_step(&f, z, dt, mu, y);
}

/* Rate-limit region at steer delta: +1 (reference clipped at +L), -1 (at -L), 0 (unsaturated;
 * region() of Plant._split_substep, band = L / ref_gain). */
static int rate_region(double delta, double dc, double band)
{
    const double e = dc - delta;
    return e > band ? 1 : (e < -band ? -1 : 0);
}

long plant_servo_rk4_steps(const double *K, const PlantServo *servo, double z[PLANT_N_STATES],
                           double dt, long n, double *mu, int *failed,
                           double y[PLANT_N_STATES])
{
    const FieldArgs f = ideal_servo_args(K, servo);
    const double band = servo->rate_limit / servo->ref_gain;
    long k = 0;
    *failed = 0;
    for (; k < n; k++) {
        double m = *mu;
        *failed = rk4_step(&f, z, dt, &m, y);
        if (*failed || rate_region(y[1], servo->dc, band) != rate_region(z[1], servo->dc, band))
            break;
        *mu = m;
        memcpy(z, y, sizeof(double) * PLANT_N_STATES);
    }
    return k;
}

/* (tau, z(tau)) where the RK4 step of length tau from z puts delta on the boundary, given
 * g0 = delta(0) - boundary and g1 = delta(dt) - boundary of opposite signs: Illinois on
 * tau -> delta(tau) - boundary (Plant._crossing).  0, or -1 if no pitch is found (zt then
 * the stage where). */
static int crossing(const FieldArgs *f, const double *z, double dt, double g0,
                    const double *z1, double g1, double boundary, double *mu, double *tau_out,
                    double *z_out)
{
    double a = 0.0, ga = g0, b = dt, gb = g1, zb[PLANT_N_STATES], zt[PLANT_N_STATES];
    int side = 0;
    memcpy(zb, z1, sizeof zb);
    for (int i = 0; i < CROSSING_MAX_ITER; i++) {
        if (gb == 0.0 || b - a <= CROSSING_TOL)
            break;
        double tau = gb != ga ? b - gb * (b - a) / (gb - ga) : 0.5 * (a + b);
        if (!(a < tau && tau < b))
            tau = 0.5 * (a + b);
        if (rk4_step(f, z, tau, mu, zt)) {
            memcpy(z_out, zt, sizeof zt);
            return -1;
        }
        const double gt = zt[1] - boundary;
        if (gt == 0.0) {
            *tau_out = tau;
            memcpy(z_out, zt, sizeof zt);
            return 0;
        }
        if ((gt > 0.0) == (gb > 0.0)) {  /* tau replaces b (the crossing lies in [a, tau]) */
            b = tau;
            gb = gt;
            memcpy(zb, zt, sizeof zt);
            if (side == 1)
                ga *= 0.5;
            side = 1;
        } else {  /* tau replaces a */
            a = tau;
            ga = gt;
            if (side == -1)
                gb *= 0.5;
            side = -1;
        }
        if (fabs(gt) < 1e-15) {
            *tau_out = tau;
            memcpy(z_out, zt, sizeof zt);
            return 0;
        }
    }
    *tau_out = b;
    memcpy(z_out, zb, sizeof zb);
    return 0;
}

/* One RK4 substep of z (in place) of length dt, split where the rate limit engages or
 * releases (Plant._split_substep).  0, or -1 if no pitch is found (y the stage where). */
static int split_substep(const FieldArgs *f, double *z, double dt, double band, double *mu,
                         double *y)
{
    const double dc = f->servo.dc;
    int r0 = rate_region(z[1], dc, band);
    for (int i = 0; i < MAX_SWITCHES; i++) {
        double z1[PLANT_N_STATES], tau;
        if (rk4_step(f, z, dt, mu, z1)) {
            memcpy(y, z1, sizeof z1);
            return -1;
        }
        const int r1 = rate_region(z1[1], dc, band);
        if (r1 == r0) {
            memcpy(z, z1, sizeof z1);
            return 0;
        }
        /* the boundary next to the region at the start of the piece */
        const double boundary = dc - band * (double)(r0 != 0 ? r0 : r1);
        if (crossing(f, z, dt, z[1] - boundary, z1, z1[1] - boundary, boundary, mu, &tau, y))
            return -1;
        memcpy(z, y, sizeof(double) * PLANT_N_STATES);
        dt -= tau;
        r0 = r0 == 0 ? r1 : 0;  /* the region entered at the boundary */
        if (dt <= 0.0)
            return 0;
    }
    if (rk4_step(f, z, dt, mu, y))
        return -1;
    memcpy(z, y, sizeof(double) * PLANT_N_STATES);
    return 0;
}

/* The field of the model's mode with the inputs u held (Plant._field). */
static FieldArgs field_args(const PlantModel *m, const double *u)
{
    FieldArgs f;
    memset(&f, 0, sizeof f);
    f.K = m->K;
    f.servo = plant_servo(m, u[0]);
    f.wheel_speed = u[1];
    f.wheel_time_constant = m->settings.wheel_speed_time_constant;
    f.steer_torque = u[2];
    f.drive_torque = u[3];
    if (m->settings.mode == PLANT_TORQUE)
        f.field = torque_mode_field;
    else
        f.field = f.wheel_time_constant > 0.0 ? lagged_servo_field : ideal_servo_field;
    return f;
}

static PlantStatus no_pitch(PlantFailure *failure, const double *y)
{
    failure->theta = y[0];
    failure->delta = y[1];
    return PLANT_NO_PITCH;
}

/* RK4 over n substeps of dt from z (in place, *mu the warm start): Plant._rk4. */
static PlantStatus integrate(const PlantModel *m, const FieldArgs *f, long n, double dt,
                             double *z, double *mu, PlantFailure *failure)
{
    double y[PLANT_N_STATES];
    const int servo = m->settings.mode == PLANT_SERVO;
    const double band = m->settings.steer_rate_limit / m->ref_gain;
    if (servo && f->field == ideal_servo_field) {
        /* the substeps that stay in one rate-limit region in one loop, the others split */
        long done = 0;
        int failed;
        while (done < n) {
            done += plant_servo_rk4_steps(f->K, &f->servo, z, dt, n - done, mu, &failed, y);
            if (failed)
                return no_pitch(failure, y);
            if (done < n) {
                if (split_substep(f, z, dt, band, mu, y))
                    return no_pitch(failure, y);
                done++;
            }
        }
    } else if (servo && isfinite(m->settings.steer_rate_limit)) {
        for (long k = 0; k < n; k++)
            if (split_substep(f, z, dt, band, mu, y))
                return no_pitch(failure, y);
    } else {
        for (long k = 0; k < n; k++) {
            if (rk4_step(f, z, dt, mu, y))
                return no_pitch(failure, y);
            memcpy(z, y, sizeof y);
        }
    }
    return PLANT_OK;
}

PlantStatus plant_advance(const PlantModel *m, const double u[PLANT_N_INPUTS], double h,
                          double z[PLANT_N_STATES], double *mu, PlantFailure *failure)
{
    if (plant_substep_refused(h, m->settings.max_substep)) {
        failure->h = h;
        failure->max_substep = m->settings.max_substep;
        return PLANT_TOO_MANY_SUBSTEPS;
    }
    const FieldArgs f = field_args(m, u);
    const long n = plant_substeps(h, m->settings.max_substep);
    double y[PLANT_N_STATES], pitch = *mu;
    memcpy(y, z, sizeof y);
    if (m->settings.mode == PLANT_SERVO && m->settings.wheel_speed_time_constant == 0.0)
        y[4] = u[1];
    PlantStatus status = integrate(m, &f, n, h / (double)n, y, &pitch, failure);
    if (status != PLANT_OK)
        return status;
    for (int i = 0; i < PLANT_N_STATES; i++) {
        if (!isfinite(y[i])) {
            memcpy(failure->z, y, sizeof y);
            return PLANT_NOT_FINITE;
        }
    }
    memcpy(z, y, sizeof y);
    *mu = pitch;
    return PLANT_OK;
}

int plant_servo_torque(const double *K, const PlantServo *servo,
                       const double z[PLANT_N_STATES], double phi_r_ddot, double *mu,
                       double *torque)
{
    double a[6];
    if (configuration_trig(K, z[0], z[1], mu, a))
        return -1;
    servo_torque(a[0], a[1], a[2], a[3], a[4], a[5], z[1], z[2], z[3], z[4], phi_r_ddot,
                 servo->dc, servo->ref_gain, servo->rate_gain, servo->rate_limit, K, torque);
    return 0;
}

PlantStatus plant_steer_torque(const PlantModel *m, const double z[PLANT_N_STATES],
                               const double u[PLANT_N_INPUTS], double mu, double *torque,
                               PlantFailure *failure)
{
    if (m->settings.mode == PLANT_TORQUE) {
        *torque = u[2];
        return PLANT_OK;
    }
    const double T = m->settings.wheel_speed_time_constant;
    const double w_dot = T > 0.0 ? (u[1] - z[4]) / T : 0.0;
    const PlantServo servo = plant_servo(m, u[0]);
    if (plant_servo_torque(m->K, &servo, z, w_dot, &mu, torque))
        return no_pitch(failure, z);
    return PLANT_OK;
}

/* --- the sensor and the communication step ----------------------------------------------- */

/* Three standard normals n: theta noise noise_std n1, steer noise steer_noise_std n2 and the
 * bias walk b += bias_walk_std sqrt(h) n3 (BicyclePlant._draw_noise); none if all are 0. */
static void draw_noise(const PlantModel *m, PlantState *s, double h)
{
    const PlantSettings *p = &m->settings;
    if (p->noise_std == 0.0 && p->steer_noise_std == 0.0 && p->bias_walk_std == 0.0)
        return;
    const double n1 = noise_normal(&s->rng);
    const double n2 = noise_normal(&s->rng);
    const double n3 = noise_normal(&s->rng);
    s->bias += p->bias_walk_std * sqrt(h) * n3;
    s->noise[0] = p->noise_std * n1;
    s->noise[1] = p->steer_noise_std * n2;
}

void plant_state_init(const PlantModel *m, PlantState *s, double t0,
                      const double z0[PLANT_N_STATES], const double u[PLANT_N_INPUTS],
                      uint64_t seed)
{
    memset(s, 0, sizeof *s);
    s->time = t0;
    memcpy(s->z, z0, sizeof s->z);
    if (m->settings.mode == PLANT_SERVO && m->settings.wheel_speed_time_constant == 0.0)
        s->z[4] = u[1];
    memcpy(s->held, u, sizeof s->held);
    noise_seed(&s->rng, seed);
    draw_noise(m, s, 0.0);
}

PlantStatus plant_step(const PlantModel *m, PlantState *s, double t, double h,
                       const double u[PLANT_N_INPUTS], int *fell, double *fall_theta,
                       PlantFailure *failure)
{
    double z[PLANT_N_STATES], mu = s->last_pitch;
    memcpy(z, s->z, sizeof z);
    const PlantStatus status = plant_advance(m, u, h, z, &mu, failure);
    if (status != PLANT_OK)
        return status;
    *fell = fabs(z[0]) > m->settings.fall_angle;
    if (*fell) {
        *fall_theta = z[0];
        return PLANT_OK;
    }
    memcpy(s->z, z, sizeof s->z);
    s->last_pitch = mu;
    memcpy(s->held, u, sizeof s->held);
    s->time = t + h;
    draw_noise(m, s, h);
    return PLANT_OK;
}
