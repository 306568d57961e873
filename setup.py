"""Build of the optional compiled accelerator (fmu_plant._whipple_ext); metadata is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "fmu_plant._whipple_ext",
            sources=["fmu_plant/_whipple_ext.c"],
            depends=["fmu_plant/generated/whipple.h"],
            extra_compile_args=["-O2"],
            optional=True,  # without a C compiler the pure-Python code is used
        )
    ]
)
