/* noise.c: xoshiro256** seeded by SplitMix64 and the Box-Muller normal (see noise.h). */
#include <math.h>

#include "noise.h"

#define TWO_PI 6.283185307179586  /* 2 pi, the double 2 * math.pi */
#define TWO_POW_M53 (1.0 / 9007199254740992.0)  /* 2^-53 */

static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z = (*x += UINT64_C(0x9e3779b97f4a7c15));
    z = (z ^ (z >> 30)) * UINT64_C(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94d049bb133111eb);
    return z ^ (z >> 31);
}

static uint64_t rotl(uint64_t x, int k)
{
    return (x << k) | (x >> (64 - k));
}

void noise_seed(NoiseGenerator *g, uint64_t seed)
{
    for (int i = 0; i < 4; i++)
        g->s[i] = splitmix64(&seed);
}

uint64_t noise_next(NoiseGenerator *g)
{
    uint64_t *s = g->s;
    const uint64_t result = rotl(s[1] * 5, 7) * 9;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return result;
}

double noise_normal(NoiseGenerator *g)
{
    const double u1 = (double)((noise_next(g) >> 11) + 1) * TWO_POW_M53;
    const double u2 = (double)(noise_next(g) >> 11) * TWO_POW_M53;
    return sqrt(-2.0 * log(u1)) * cos(TWO_PI * u2);
}
