/* plant_model.h: the nonlinear Whipple bicycle plant stepped in C (one implementation).
 *
 * Used by BicyclePlantNative.fmu (fmi2_bicycle_plant.c) and by the Python plant's compiled
 * accelerator (fmu_plant/model/_whipple_ext.c), so that both step the same code.  It is the
 * integrator 'rk4' of Plant in fmu_plant/fmu/bikefmu_bicycle_plant.py, operation for operation:
 * the equations are the generated kernels of generated/whipple.h, the pitch mu is found by
 * Newton's method warm-started from the last solution, each communication step h is split
 * into plant_substeps(h, max_substep) equal RK4 substeps, and in mode servo a substep that
 * crosses a rate-limit switch is split at the crossing (Illinois method on the RK4 solution).
 *
 * State z = (theta, delta, theta_dot, delta_dot, phi_r_dot, x, y, psi) in rad, rad/s, m;
 * inputs u = (steer_command rad, wheel_speed_command rad/s, steer_torque_input N m,
 * drive_torque N m), held over the step.  No allocation, no I/O, no global state.
 */
#ifndef BIKEFMU_PLANT_MODEL_H
#define BIKEFMU_PLANT_MODEL_H

#include "fmu_symbol.h"
#include "noise.h"

/* the external names, prefixed in a source FMU build (fmu_symbol.h) */
#define plant_constants FMU_SYMBOL(plant_constants)
#define plant_model_init FMU_SYMBOL(plant_model_init)
#define plant_substeps FMU_SYMBOL(plant_substeps)
#define plant_substep_refused FMU_SYMBOL(plant_substep_refused)
#define plant_servo FMU_SYMBOL(plant_servo)
#define plant_configuration FMU_SYMBOL(plant_configuration)
#define plant_lean_row FMU_SYMBOL(plant_lean_row)
#define plant_equations FMU_SYMBOL(plant_equations)
#define plant_servo_derivative FMU_SYMBOL(plant_servo_derivative)
#define plant_torque_derivative FMU_SYMBOL(plant_torque_derivative)
#define plant_servo_torque FMU_SYMBOL(plant_servo_torque)
#define plant_servo_rk4 FMU_SYMBOL(plant_servo_rk4)
#define plant_servo_rk4_steps FMU_SYMBOL(plant_servo_rk4_steps)
#define plant_advance FMU_SYMBOL(plant_advance)
#define plant_steer_torque FMU_SYMBOL(plant_steer_torque)
#define plant_state_init FMU_SYMBOL(plant_state_init)
#define plant_step FMU_SYMBOL(plant_step)

#define PLANT_N_PHYSICAL 26   /* the fields of BicycleParameters, in their order */
#define PLANT_N_CONSTANTS 139 /* WHIPPLE_N_CONSTANTS of generated/whipple.h (checked there) */
#define PLANT_N_STATES 8
#define PLANT_N_INPUTS 4
#define PLANT_N_ARGS 11       /* trig (6) and pitch partials (5): the kernels' arguments */
#define PLANT_MAX_SUBSTEPS 1000000 /* the most RK4 substeps of one step (MAX_SUBSTEPS of plant.py) */

enum { PLANT_SERVO = 0, PLANT_TORQUE = 1 };

/* Outcome of a step or an evaluation. */
typedef enum {
    PLANT_OK = 0,
    PLANT_NO_PITCH,  /* Newton found no pitch at (theta, delta) of PlantFailure */
    PLANT_NOT_FINITE, /* RK4 ended in the non-finite state z of PlantFailure */
    PLANT_TOO_MANY_SUBSTEPS /* h / max_substep > PLANT_MAX_SUBSTEPS: nothing integrated */
} PlantStatus;

typedef struct {
    double theta, delta;        /* PLANT_NO_PITCH: where */
    double z[PLANT_N_STATES];   /* PLANT_NOT_FINITE: the state */
    double h, max_substep;      /* PLANT_TOO_MANY_SUBSTEPS: the step and the substep, s */
} PlantFailure;

/* The servo law's values over a step: delta_dot_ref = clip(ref_gain (dc - delta),
 * +-rate_limit), delta_ddot = rate_gain (delta_dot_ref - delta_dot). */
typedef struct {
    double dc;          /* steer command clipped to the travel, rad */
    double ref_gain;    /* wn / (2 zeta), 1/s */
    double rate_gain;   /* 2 zeta wn, 1/s */
    double rate_limit;  /* rad/s (inf: none) */
} PlantServo;

/* The settings of the plant besides the physical parameters (the FMU's parameters of the
 * same names, already validated). */
typedef struct {
    int mode;                         /* PLANT_SERVO or PLANT_TORQUE */
    double actuator_frequency;        /* wn, rad/s */
    double actuator_damping;          /* zeta */
    double steer_rate_limit;          /* rad/s, inf: none */
    double steer_travel;              /* rad */
    double wheel_speed_time_constant; /* s, 0: ideal wheel */
    double max_substep;               /* s */
    double fall_angle;                /* rad */
    double noise_std;                 /* rad */
    double bias_walk_std;             /* rad/sqrt(s) */
    double steer_noise_std;           /* rad */
} PlantSettings;

typedef struct {
    double K[PLANT_N_CONSTANTS];  /* the generated constant pool of the physical parameters */
    double ref_gain, rate_gain;   /* of PlantServo */
    PlantSettings settings;
} PlantModel;

/* What the plant carries from step to step (plain data; an FMU state copies it). */
typedef struct {
    double time;                   /* s */
    double z[PLANT_N_STATES];
    double held[PLANT_N_INPUTS];   /* the inputs held during the last step */
    double last_pitch;             /* rad, the warm start of the pitch solver */
    double bias;                   /* random-walk bias of theta_measured, rad */
    double noise[2];               /* white noise of theta_measured, delta_measured, rad */
    NoiseGenerator rng;
} PlantState;

/* K = constants(*physical) of generated/whipple.h (the same doubles as generated/whipple.py). */
void plant_constants(const double physical[PLANT_N_PHYSICAL], double K[PLANT_N_CONSTANTS]);

/* The model of validated physical parameters and settings (Plant.__init__). */
void plant_model_init(PlantModel *m, const double physical[PLANT_N_PHYSICAL],
                      const PlantSettings *settings);

/* Number of equal RK4 substeps of a step h: max(1, ceil(h / max_substep (1 - 1e-12))), at
 * most LONG_MAX. */
long plant_substeps(double h, double max_substep);

/* 1 if a step h needs more than PLANT_MAX_SUBSTEPS substeps (substep_refusal of plant.py). */
int plant_substep_refused(double h, double max_substep);

/* The servo values of the model for a steer command (clipped to +-steer_travel). */
PlantServo plant_servo(const PlantModel *m, double steer_command);

/* Newton's method for the pitch at (theta, delta) from *mu, then the kernels' arguments
 * a = (sin, cos of theta, delta, mu; mu_t, mu_d, mu_tt, mu_td, mu_dd).  0 on success (*mu
 * the pitch), -1 if Newton fails (*mu unchanged). */
int plant_configuration(const double *K, double theta, double delta, double *mu,
                        double a[PLANT_N_ARGS]);

/* The generated kernels at the arguments a of plant_configuration. */
void plant_lean_row(const double *K, const double a[PLANT_N_ARGS], double out[9]);
void plant_equations(const double *K, const double a[PLANT_N_ARGS], double out[27]);

/* Servo-mode z_dot at z with the wheel acceleration phi_r_ddot (rad/s^2; 0: the ideal wheel):
 * the generated servo_field at the pitch solved from *mu.  0, or -1 if no pitch is found
 * (*mu unchanged). */
int plant_servo_derivative(const double *K, const PlantServo *servo,
                           const double z[PLANT_N_STATES], double phi_r_ddot, double *mu,
                           double dz[PLANT_N_STATES]);

/* Torque-mode z_dot at z with the steer and drive torques (N m): the generated torque_field
 * at the pitch solved from *mu.  0, or -1 if no pitch is found (*mu unchanged). */
int plant_torque_derivative(const double *K, const double z[PLANT_N_STATES],
                            double steer_torque, double drive_torque, double *mu,
                            double dz[PLANT_N_STATES]);

/* Steer torque (N m) of the servo mode at z with the wheel acceleration phi_r_ddot: the
 * generated servo_torque at the pitch solved from *mu.  0, or -1 if no pitch is found. */
int plant_servo_torque(const double *K, const PlantServo *servo,
                       const double z[PLANT_N_STATES], double phi_r_ddot, double *mu,
                       double *torque);

/* One RK4 step of length dt of the servo mode with the ideal wheel from z to y.  0, or -1 if
 * no pitch is found (y then holds the stage where, *mu the last pitch found). */
int plant_servo_rk4(const double *K, const PlantServo *servo, const double z[PLANT_N_STATES],
                    double dt, double *mu, double y[PLANT_N_STATES]);

/* Up to n plant_servo_rk4 steps of z, stopping before a step that ends in another rate-limit
 * region than it starts; returns the number k of steps taken (z, *mu after them).  *failed
 * is set if a step found no pitch (y the stage where). */
long plant_servo_rk4_steps(const double *K, const PlantServo *servo, double z[PLANT_N_STATES],
                           double dt, long n, double *mu, int *failed,
                           double y[PLANT_N_STATES]);

/* z and *mu advanced over one communication step h with the inputs u held (Plant.advance
 * with integrator 'rk4').  On failure z and *mu are unchanged and failure says why; a step
 * of more than PLANT_MAX_SUBSTEPS substeps is refused (plant_substep_refused). */
PlantStatus plant_advance(const PlantModel *m, const double u[PLANT_N_INPUTS], double h,
                          double z[PLANT_N_STATES], double *mu, PlantFailure *failure);

/* The output steer_torque (N m) at z with the inputs u held in the last step, the pitch
 * solved from mu (Plant.steer_torque: it does not change any warm start). */
PlantStatus plant_steer_torque(const PlantModel *m, const double z[PLANT_N_STATES],
                               const double u[PLANT_N_INPUTS], double mu, double *torque,
                               PlantFailure *failure);

/* The state at initialization at time t0 from the initial state z0 and the current inputs
 * u: the ideal servo wheel at u's wheel speed, generator seeded, the first noise drawn. */
void plant_state_init(const PlantModel *m, PlantState *s, double t0,
                      const double z0[PLANT_N_STATES], const double u[PLANT_N_INPUTS],
                      uint64_t seed);

/* One communication step from t (plant_advance with u, then the sensor noise drawn for h);
 * on failure s is unchanged.  A step that would end with |theta| > fall_angle is not taken
 * either: *fell is set and *fall_theta is that lean. */
PlantStatus plant_step(const PlantModel *m, PlantState *s, double t, double h,
                       const double u[PLANT_N_INPUTS], int *fell, double *fall_theta,
                       PlantFailure *failure);

#endif
