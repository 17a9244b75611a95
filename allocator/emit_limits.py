"""Constrained commutation as C: the peak box, the R-L slew window and the priority mode.

:func:`generate_constrained` writes, for a :class:`~allocator.Plan` on the ``"daqp"``
backend whose model and schedule can be emitted (:mod:`allocator.emit`'s contract), the
C of the same steps :meth:`allocator.Plan.step` takes on every sample:

    inputs finite? (CB_DOMAIN) → the model's domain → the schedule's active set (CB_OUTSIDE)
      → the box: |i_k| ≤ d_k i_peak,k met with the slew window a i_prev − g Γᵀν ± gV
        (coils the window keeps off 0 forced in with weight 1e-6; CB_DOMAIN where the
        window's width is lost to round-off)
      → the equality QP on DAQP in u = i/√d, accepted by the backend's tests (CB_OK)
      → else the scaled priority driver: the equality QP on equilibrated rows; where the
        demand cannot be met, stage 1 (least weighted wrench error, DAQP's lifted form,
        polished onto its exact active face) and stage 2 (least loss on the stage-1 face)
        (CB_WRENCH_LIMITED, with the shortfall Γi − w)
      → the judge's status (bounds within 1e-6 of the current scale, the demand within
        1e-7 relative).

Return codes (:data:`CONSTRAINED_CODES`): those of :data:`allocator.emit.RETURN_CODES`
(``CB_OK`` 0, ``CB_OUTSIDE`` 1, ``CB_DOMAIN`` 4) and ``CB_WRENCH_LIMITED`` 5 (the demand
cannot be met: the currents are the exact priority answer, ``err`` the shortfall),
``CB_SOLVER_FAILED`` 6 (DAQP did not solve stage 1, or the judge refused the currents),
``CB_UNREPRODUCED`` 7 (the Python driver would take a rescue branch the C does not carry:
the near-singular polish of the first equality QP, a stage-1 point that neither DAQP nor
the C's bounded least squares puts on a certified face, a stage-2 re-solve; treat it as
``solver_failed``; docs/export.md lists them with how often the Python path reaches them), ``CB_NOT_READY`` 8 (no :c:func:`cbl_init`). The currents
and the shortfall are written only for codes 0 and 5.

The QPs are DAQP's (Arnström, Bemporad, Axehill, IEEE TAC 2022), from its C sources
vendored with their licence in ``allocator/_vendor/daqp`` (version 0.11.0, the version the
Python backend runs). One DAQP workspace per problem size is set up once by
:c:func:`cbl_init` (the only call that allocates); :c:func:`cbl_step` updates and solves
them in place, allocation-free, with DAQP's working set reset on every update as the
Python backend does. docs/export.md has the wiring and the worst case.

The C template is :mod:`allocator._constrained_template`, the build and the allocation
counter :mod:`allocator._constrained_build`, the ctypes wrapper
:mod:`allocator._constrained_compiled`; every name is re-exported here.
"""

from __future__ import annotations

from ._constrained_build import build_constrained, count_allocations, write_sources
from ._constrained_compiled import CompiledConstrained
from ._constrained_template import (
    CONSTRAINED_CODES,
    DAQP_FLAGS,
    DAQP_VERSION,
    FLAGS,
    STATUS_OF,
    ConstrainedSource,
    DaqpSourcesMissing,
    daqp_sources,
    generate_constrained,
)

__all__ = [
    "CONSTRAINED_CODES",
    "DAQP_FLAGS",
    "DAQP_VERSION",
    "FLAGS",
    "STATUS_OF",
    "CompiledConstrained",
    "ConstrainedSource",
    "DaqpSourcesMissing",
    "build_constrained",
    "count_allocations",
    "daqp_sources",
    "generate_constrained",
    "write_sources",
]
