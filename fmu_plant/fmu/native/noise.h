/* noise.h: the sensor-noise generator of the plant FMUs (one definition, also in fmu_plant/fmu/noise.py).
 *
 * xoshiro256** 1.0 (Blackman & Vigna, "Scrambled linear pseudorandom number generators",
 * ACM TOMS 47 (2021)), its 256-bit state seeded from a 64-bit seed by four SplitMix64 outputs.
 * Standard normal samples by the Box-Muller transform, one sample from two 64-bit outputs a, b:
 *
 *     u1 = ((a >> 11) + 1) 2^-53 in (0, 1],   u2 = (b >> 11) 2^-53 in [0, 1),
 *     n  = sqrt(-2 log(u1)) cos(2 pi u2)
 *
 * (only the cosine branch; log, sqrt and cos of <math.h>, which Python's math module calls
 * with the same arguments, so fmu_plant/fmu/noise.py draws the same doubles).
 */
#ifndef BIKEFMU_NOISE_H
#define BIKEFMU_NOISE_H

#include <stdint.h>

#include "fmu_symbol.h"

/* the external names, prefixed in a source FMU build (fmu_symbol.h) */
#define noise_seed FMU_SYMBOL(noise_seed)
#define noise_next FMU_SYMBOL(noise_next)
#define noise_normal FMU_SYMBOL(noise_normal)

typedef struct {
    uint64_t s[4];
} NoiseGenerator;

/* The state of the generator for seed: s[i] = the i-th SplitMix64 output from seed. */
void noise_seed(NoiseGenerator *g, uint64_t seed);

/* The next 64-bit output of xoshiro256** (advances the state). */
uint64_t noise_next(NoiseGenerator *g);

/* A standard normal sample (Box-Muller above; two outputs of noise_next). */
double noise_normal(NoiseGenerator *g);

#endif
