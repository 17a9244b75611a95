"""Build of allocator._native, the typed calls' common path in C (allocator/_c/native.c).

Everything else is in pyproject.toml. The extension is optional: where it cannot be built
(no C compiler), the install goes on and allocator runs the same steps in Python
(``allocator.native_available()`` says which).
"""

from pathlib import Path

import numpy
from setuptools import Extension, setup

DAQP = Path("allocator/_vendor/daqp")
# DAQP's own build flags (allocator.emit_limits.DAQP_FLAGS), for its sources and ours
FLAGS = ["-O3", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math"]

setup(
    ext_modules=[
        Extension(
            "allocator._native",
            sources=[
                "allocator/_c/native.c",
                *sorted(str(p) for p in (DAQP / "src").glob("*.c")),
            ],
            include_dirs=[numpy.get_include(), str(DAQP / "include")],
            extra_compile_args=FLAGS,
            optional=True,
        )
    ]
)
