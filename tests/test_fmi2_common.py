"""The shared FMI layer of the native FMUs (fmukit/native/fmi2_common.c): its number
format, which the messages use, reads like Python's repr (checked on random doubles with a
small C driver).  The rest of the layer runs in tests/test_native_controller.py and
tests/test_native_plant.py."""

from __future__ import annotations

import math
import random
import struct
import subprocess

import pytest
from conftest import require_tool

from fmukit.source_fmu import NATIVE, fmi2_headers

pytestmark = pytest.mark.compiler

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "fmi2_common.h"
const FmuModel fmu_model;
int main(int argc, char **argv)
{
    char text[64];
    for (int i = 1; i < argc; i++) {
        fmu_format_real(text, sizeof text, strtod(argv[i], NULL));
        printf("%s\n", text);
    }
    return 0;
}
"""


def test_format_real_is_pythons_repr(tmp_path):
    gcc = require_tool("gcc", "apt-get install gcc")
    (tmp_path / "driver.c").write_text(DRIVER)
    subprocess.run([gcc, "-std=c99", "-I", str(NATIVE), "-I", str(fmi2_headers()), "-o",
                    str(tmp_path / "driver"), "driver.c", str(NATIVE / "fmi2_common.c"), "-lm"],
                   cwd=tmp_path, check=True)
    rng = random.Random(1)
    values = [0.0, -0.0, 0.1, 50.0, 1.5e-05, 1e-4, 1e16, 1e15, 9999999999999998.0, 5e-324,
              1.7976931348623157e308, math.pi, math.inf, -math.inf, math.nan]
    for _ in range(1000):
        values += [struct.unpack("d", struct.pack("Q", rng.getrandbits(64)))[0],
                   rng.uniform(-100.0, 100.0), 10.0 ** rng.uniform(-8.0, 20.0)]
    values = [v for v in values if not math.isnan(v)] + [math.nan]
    out = subprocess.run([str(tmp_path / "driver"), *map(repr, values)], capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == [repr(v) for v in values]
