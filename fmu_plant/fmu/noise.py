"""The sensor-noise generator of the plant FMUs, in pure Python (standard library only).

The same generator as ``fmu_plant/fmu/native/noise.c``, sample for sample: xoshiro256** 1.0
(Blackman & Vigna, ACM TOMS 47 (2021)) with its 256-bit state seeded from a 64-bit seed by
four SplitMix64 outputs, and standard normal samples by the Box-Muller transform (cosine
branch), one sample from two 64-bit outputs a, b:

    u1 = ((a >> 11) + 1) 2^-53 in (0, 1],   u2 = (b >> 11) 2^-53 in [0, 1),
    n  = sqrt(-2 log(u1)) cos(2 pi u2)

``math.log``, ``math.sqrt`` and ``math.cos`` call the C library's log, sqrt and cos with the
same doubles as the C code, so both draw the same samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MASK = (1 << 64) - 1
SEED_MAX = MASK  # seeds are the integers 0 .. 2^64 - 1
_TWO_PI = 2.0 * math.pi
_TWO_POW_M53 = 1.0 / 9007199254740992.0


def _splitmix64(x: int) -> tuple[int, int]:
    """(next SplitMix64 state, output) from state x."""
    x = (x + 0x9E3779B97F4A7C15) & MASK
    z = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return x, z ^ (z >> 31)


@dataclass
class NoiseGenerator:
    """xoshiro256** with its state ``s`` (four integers in [0, 2^64)); see the module doc."""

    s: list[int]

    @classmethod
    def from_seed(cls, seed: int) -> NoiseGenerator:
        """The generator for ``seed`` (an integer in [0, 2^64 - 1]; ValueError otherwise)."""
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= SEED_MAX:
            raise ValueError(f"seed = {seed!r} is out of range: must be an integer in "
                             f"[0, {SEED_MAX}]")
        s, x = [], seed
        for _ in range(4):
            x, out = _splitmix64(x)
            s.append(out)
        return cls(s)

    def next_u64(self) -> int:
        """The next 64-bit output (advances the state)."""
        s0, s1, s2, s3 = self.s
        r = (s1 * 5) & MASK
        result = ((((r << 7) | (r >> 57)) & MASK) * 9) & MASK
        t = (s1 << 17) & MASK
        s2 ^= s0
        s3 ^= s1
        s1 ^= s2
        s0 ^= s3
        s2 ^= t
        s3 = ((s3 << 45) | (s3 >> 19)) & MASK
        self.s = [s0, s1, s2, s3]
        return result

    def normal(self) -> float:
        """A standard normal sample (Box-Muller, module doc; two outputs)."""
        u1 = ((self.next_u64() >> 11) + 1) * _TWO_POW_M53
        u2 = (self.next_u64() >> 11) * _TWO_POW_M53
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)
