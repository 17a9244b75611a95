"""Build of allocator._native, the typed calls' common path in C (allocator/_c/native.c).

Everything else is in pyproject.toml. The extension is optional: where it cannot be built
(no C compiler), the install goes on and allocator runs the same steps in Python
(``allocator.native_available()`` says which).

Two sets of flags: DAQP's sources get DAQP's own (allocator.emit_limits.DAQP_FLAGS, so
that the solver rounds as the ``daqp`` package does); ``native.c`` gets neither
reassociation nor contraction (``-ffp-contract=off``), so that its arithmetic on doubles
equals the Python floats' it replaces, to the last bit.
"""

from pathlib import Path

import numpy
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

DAQP = Path("allocator/_vendor/daqp")
DAQP_FLAGS = ["-O3", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math"]
OWN_FLAGS = ["-O2", "-ffp-contract=off"]


class BuildExt(build_ext):
    """build_ext with the flags chosen per source file (see the module docstring)."""

    def build_extension(self, ext: Extension) -> None:
        compiler = self.compiler
        original = getattr(compiler, "_compile", None)
        if original is None:  # (not a Unix-style compiler: one set of flags, DAQP's)
            ext.extra_compile_args = DAQP_FLAGS
            super().build_extension(ext)
            return

        def _compile(obj, src, ext_, cc_args, extra_postargs, pp_opts):  # type: ignore[no-untyped-def]
            daqp = "_vendor/daqp/" in Path(src).as_posix()
            flags = DAQP_FLAGS if daqp else OWN_FLAGS
            return original(obj, src, ext_, cc_args, [*extra_postargs, *flags], pp_opts)

        compiler._compile = _compile
        try:
            super().build_extension(ext)
        finally:
            compiler._compile = original


setup(
    cmdclass={"build_ext": BuildExt},
    ext_modules=[
        Extension(
            "allocator._native",
            sources=[
                "allocator/_c/native.c",
                *sorted(str(p) for p in (DAQP / "src").glob("*.c")),
            ],
            include_dirs=[numpy.get_include(), str(DAQP / "include")],
            optional=True,
        )
    ],
)
