"""Build of the optional compiled extensions: the plant's accelerator (fmu_plant.model._whipple_ext)
and the master's compiled loop (cosim.engine._loop); metadata is in pyproject.toml.

Both use only the stable ABI of CPython 3.11 (``Py_LIMITED_API``): the wheel is tagged
``cp311-abi3`` and its extensions load in every CPython >= 3.11.
"""

from setuptools import Extension, setup

#: the stable ABI of CPython 3.11
LIMITED_API = ("Py_LIMITED_API", "0x030B0000")

setup(
    ext_modules=[
        Extension(
            "fmu_plant.model._whipple_ext",
            # the plant's one C implementation (fmu_plant/fmu/native), also in BicyclePlantNative.fmu
            sources=["fmu_plant/model/_whipple_ext.c", "fmu_plant/fmu/native/plant_model.c",
                     "fmu_plant/fmu/native/noise.c"],
            include_dirs=["fmu_plant/model/generated", "fmu_plant/fmu/native", "fmukit/native"],
            depends=["fmu_plant/model/generated/whipple.h", "fmu_plant/fmu/native/plant_model.h",
                     "fmu_plant/fmu/native/noise.h", "fmukit/native/fmu_symbol.h"],
            extra_compile_args=["-O2", "-ffp-contract=off"],
            define_macros=[LIMITED_API],
            py_limited_api=True,
            optional=True,  # without a C compiler the pure-Python code is used
        ),
        Extension(
            "cosim.engine._loop",
            sources=["cosim/engine/_loop.c", "cosim/engine/_loop_point.c"],
            # it calls nothing of libc: linked explicitly so that its NEEDED entries name the C
            # library, from which auditwheel tells the wheel's manylinux policy
            extra_link_args=["-Wl,--no-as-needed", "-lc"],
            depends=["cosim/engine/_loop.h"],
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off"],
            define_macros=[LIMITED_API],
            py_limited_api=True,
            optional=True,  # without a C compiler the master runs its Python loop
        ),
    ],
    options={"bdist_wheel": {"py_limited_api": "cp311"}},
)
