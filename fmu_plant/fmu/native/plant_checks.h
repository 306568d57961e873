/* plant_checks.h: the parameter checks of the plant FMU with the Python plant's messages.
 *
 * The checks of BicyclePlant._check_settings (mode, integrator: an item's value, the other Real parameters
 * with the ranges of plant_variables.c, theta0 within fall_angle, delta0 within the steer
 * travel in mode servo, the seed) and then of BicycleParameters.validate (finite values,
 * positive values, |lambda| < pi/2, mass centres above the ground, positive-definite frame
 * inertias with the triangle inequality, wheel inertias), in that order.
 */
#ifndef BIKEFMU_PLANT_CHECKS_H
#define BIKEFMU_PLANT_CHECKS_H

#include <stddef.h>

#include "fmu_symbol.h"

/* the external names, prefixed in a source FMU build (fmu_symbol.h) */
#define plant_check_parameters FMU_SYMBOL(plant_check_parameters)
#define plant_check_tuned FMU_SYMBOL(plant_check_tuned)

/* The parameters as the FMU holds them: p in the order of real_parameters, mode and integrator
 * the values of their Enumerations (1, 2, ...). */
typedef struct {
    const double *p;
    long mode;
    long integrator;
    long seed;
} PlantParameters;

/* 0 if the parameters are valid (*mode_index and *integrator_index, the 0-based item indices,
 * then set), else -1 with the message of the first failing check in message (the Python
 * plant's text). */
int plant_check_parameters(const PlantParameters *parameters, int *mode_index,
                           int *integrator_index, char *message, size_t size);

/* 0 if p[i], a tunable parameter set after initialization, is in its range (variables.py
 * validate_tuned: the conditions between parameters apply at the start only), else -1 with
 * the message of the initialization's check. */
int plant_check_tuned(const double *p, int i, char *message, size_t size);

#endif
