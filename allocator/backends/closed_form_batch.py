"""The closed form over k samples in one vectorised call (:func:`allocator.allocate_batch`).

The batch of eq. 16 with its checks; the kernel is
:func:`allocator.backends.closed_form.batch_currents`.
"""

from __future__ import annotations

import numpy as np

from ..arrays import FloatArray, as_float_array, check_weights
from ..errors import ProblemError
from .closed_form import batch_currents

__all__ = ["allocate_batch"]


def allocate_batch(effectiveness: object, wrench: object, weights: object = None) -> FloatArray:
    """Solve k closed-form problems in one vectorised call.

    .. math::

        i_j = D_j \\Gamma_j^\\top (\\Gamma_j D_j \\Gamma_j^\\top)^{-1} w_j, \\quad j = 1..k

    Parameters
    ----------
    effectiveness
        Γ of shape (k, m, n), or one shared (m, n).
    wrench
        Wrenches, shape (k, m).
    weights
        Weights of shape (k, n), one shared (n,), or ``None`` (all ones).

    Returns
    -------
    numpy.ndarray
        Currents, shape (k, n).

    Raises
    ------
    ProblemError
        Shapes, non-finite or out-of-range values (naming the field), a singular
        :math:`\\Gamma D \\Gamma^\\top` (:class:`~allocator.SingularProblem`, naming the
        sample), or currents that overflow (a wrench far beyond what Γ can produce,
        e.g. 1e300 N from 1e-10 N/A), naming the sample.
    """
    w = as_float_array(wrench, "wrench", shape=(None, None))
    k, m = w.shape
    gam = as_float_array(effectiveness, "effectiveness")
    if gam.ndim == 2:
        if gam.shape[0] != m:
            raise ProblemError(f"effectiveness: expected shape ({m}, n), got {gam.shape}")
        gam = np.broadcast_to(gam, (k, *gam.shape))
    elif gam.ndim != 3 or gam.shape[:2] != (k, m):
        raise ProblemError(
            f"effectiveness: expected shape ({k}, {m}, n) or ({m}, n), got {gam.shape}"
        )
    n = gam.shape[2]
    if weights is None:
        d = np.ones((k, n))
    else:
        d = as_float_array(weights, "weights")
        if d.shape == (n,):
            check_weights(d)
            d = np.broadcast_to(d, (k, n))
        elif d.shape == (k, n):
            check_weights(d)
        else:
            raise ProblemError(f"weights: expected shape ({k}, {n}) or ({n},), got {d.shape}")
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        out = batch_currents(gam, w, d)
    if not np.isfinite(float(np.add.reduce(out, None))) and not np.isfinite(out).all():
        j = int(np.argmax(~np.isfinite(out).all(axis=1)))
        raise ProblemError(
            f"wrench: eq. 16's currents of sample {j} overflow (wrench {w[j].tolist()}, "
            f"largest |Γ| {float(np.max(np.abs(gam[j]))):.3g}): not representable in float64"
        )
    return out
