"""The sensor-noise generator of the plant FMUs: fmu_plant/fmu/noise.py against its C copy
fmu_plant/fmu/native/noise.c (compiled here and called with ctypes), sample for sample; reference
outputs of SplitMix64 and xoshiro256**; the statistics of the normal samples."""

from __future__ import annotations

import ctypes
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import require_tool

from fmu_plant.fmu.noise import SEED_MAX, NoiseGenerator
from fmukit.source_fmu import NATIVE as FMI_LAYER

NATIVE = Path(__file__).resolve().parents[1] / "fmu_plant" / "fmu" / "native"
SEEDS = (0, 1, 12345, 2**31 - 1, 2**64 - 1)
N = 100_000


class CState(ctypes.Structure):
    _fields_ = [("s", ctypes.c_uint64 * 4)]


@pytest.fixture(scope="module")
def c_noise(tmp_path_factory):
    """noise.c compiled as the FMU compiles it (C99, -O2, no fused multiply-adds; the FMI
    layer's folder for fmu_symbol.h)."""
    gcc = require_tool("gcc", "apt-get install gcc")
    lib_path = tmp_path_factory.mktemp("noise") / "noise.so"
    subprocess.run([gcc, "-std=c99", "-O2", "-ffp-contract=off", "-shared", "-fPIC", "-I",
                    str(FMI_LAYER), "-o", str(lib_path), str(NATIVE / "noise.c"), "-lm"],
                   check=True)
    lib = ctypes.CDLL(str(lib_path))
    lib.noise_seed.argtypes = [ctypes.POINTER(CState), ctypes.c_uint64]
    lib.noise_next.argtypes = [ctypes.POINTER(CState)]
    lib.noise_next.restype = ctypes.c_uint64
    lib.noise_normal.argtypes = [ctypes.POINTER(CState)]
    lib.noise_normal.restype = ctypes.c_double
    return lib


def c_normals(lib, seed: int, n: int) -> np.ndarray:
    state = CState()
    lib.noise_seed(ctypes.byref(state), seed)
    return np.array([lib.noise_normal(ctypes.byref(state)) for _ in range(n)])


def test_reference_outputs():
    # SplitMix64 from 0 (Steele, Lea & Flood 2014): its first output is the state's first word
    assert NoiseGenerator.from_seed(0).s[0] == 0xE220A8397B1DCDAF
    # xoshiro256** from the state (1, 2, 3, 4): the reference implementation's outputs
    g = NoiseGenerator([1, 2, 3, 4])
    assert [g.next_u64() for _ in range(6)] == [
        11520, 0, 1509978240, 1215971899390074240, 1216172134540287360, 607988272756665600]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.compiler
def test_python_and_c_draw_the_same_samples(c_noise, seed):
    state = CState()
    c_noise.noise_seed(ctypes.byref(state), seed)
    python = NoiseGenerator.from_seed(seed)
    assert list(state.s) == python.s
    assert [c_noise.noise_next(ctypes.byref(state)) for _ in range(1000)] == \
        [python.next_u64() for _ in range(1000)]
    c = c_normals(c_noise, seed, N)
    python = NoiseGenerator.from_seed(seed)
    py = np.array([python.normal() for _ in range(N)])
    assert np.array_equal(c, py)  # bit for bit


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_samples_are_standard_normal(seed):
    """Mean, variance and the one-sigma fraction within 5 standard errors of N(0, 1)."""
    g = NoiseGenerator.from_seed(seed)
    x = np.array([g.normal() for _ in range(N)])
    assert np.all(np.isfinite(x))
    assert abs(x.mean()) < 5.0 / math.sqrt(N)
    assert abs(x.var() - 1.0) < 5.0 * math.sqrt(2.0 / N)
    p = math.erf(1.0 / math.sqrt(2.0))
    assert abs(np.mean(np.abs(x) < 1.0) - p) < 5.0 * math.sqrt(p * (1.0 - p) / N)
    # the fourth moment (3 for a normal distribution; standard error sqrt(96 / N))
    assert abs(np.mean(x**4) - 3.0) < 5.0 * math.sqrt(96.0 / N)


def test_seeds_give_different_streams():
    first = {seed: NoiseGenerator.from_seed(seed).normal() for seed in SEEDS}
    assert len(set(first.values())) == len(SEEDS)


@pytest.mark.parametrize("seed", [-1, SEED_MAX + 1, 1.0, True])
def test_seed_out_of_range_is_refused(seed):
    with pytest.raises(ValueError, match=r"seed = .* is out of range: must be an integer in "
                                         r"\[0, 18446744073709551615\]"):
        NoiseGenerator.from_seed(seed)
