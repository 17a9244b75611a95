"""The compiled common path of the typed calls, or ``None``.

:mod:`allocator._native` (``allocator/_c/native.c`` with DAQP's vendored C sources) is
built by the install (``setup.py``). It is optional: where it could not be built (no C
compiler), or with the environment variable ``COILBENCH_NATIVE=0`` set before
``import allocator``, :data:`NATIVE` is ``None`` and every caller runs the same steps in
Python. :func:`allocator.native_available` says which.
"""

from __future__ import annotations

import os
from types import ModuleType

__all__ = ["NATIVE", "native_available"]


def _load() -> ModuleType | None:
    if os.environ.get("COILBENCH_NATIVE", "1").strip() == "0":
        return None
    try:
        from . import _native
    except ImportError:
        return None
    return _native


#: :mod:`allocator._native`, or ``None`` (not built, or switched off).
NATIVE: ModuleType | None = _load()


def native_available() -> bool:
    """Whether the typed calls take their compiled common path.

    Returns
    -------
    bool
        ``True`` when :mod:`allocator._native` was built and is not switched off
        (``COILBENCH_NATIVE=0``); ``False``: the same steps run in Python.
    """
    return NATIVE is not None
