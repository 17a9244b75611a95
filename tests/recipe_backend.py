"""docs/developing.md's "Add a backend", followed in the test folder: scipy's SLSQP.

SLSQP (Kraft 1988, in :func:`scipy.optimize.minimize`) is a general sequential
least-squares QP method, tolerance-based and without warm start here: exactly the kind
of solver whose answers the base class polishes to the exact active-set point and whose
statuses the judge decides. Registered only by the tests (``tests/test_recipes_backend.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from allocator.arrays import FloatArray
from allocator.backends._qp import FAILED, SOLVED, Power, QpBackend, RawSolve
from allocator.backends._settings import check_settings

#: The settings this backend accepts (recipe step 3), with their defaults.
DEFAULTS: dict[str, Any] = {"ftol": 1e-14, "maxiter": 500}


class SlsqpBackend(QpBackend):
    """Registry backend ``"recipe-slsqp"``: the three forms through SLSQP."""

    name = "recipe-slsqp"
    # capabilities (recipe step 3): bounds enforced, no cone, no warm start, a fresh
    # solve per call; tolerance-based, so the exact polishes run; "no solution" is not
    # a proof of infeasibility
    bounds = True
    cones = False
    warm_start = False
    updatable = False
    refine_wls = True
    detects_infeasibility = False
    polish_eq = True

    def __init__(self, **settings: Any) -> None:
        check_settings(self.name, settings, accepted=frozenset(DEFAULTS))
        self.settings = {**DEFAULTS, **settings}

    def _kernel(
        self,
        form: str,
        g: FloatArray,
        b: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        gamma: float | None,
        pw: Power | None,
    ) -> RawSolve:
        from scipy.optimize import minimize  # the solver package, imported on use only

        m, n = g.shape
        lifted = form != "E"
        h = np.ones(n) if form != "L" else np.zeros(n)
        a = g
        if lifted:  # variables (u, r): G u - r = b, r free
            h = np.concatenate([h, np.full(m, 1.0 if form == "L" else float(gamma or 0.0))])
            a = np.hstack([g, -np.eye(m)])
        nx = h.shape[0]
        bounds = [
            (lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None)
            for lo, hi in zip(lb.tolist(), ub.tolist(), strict=True)
        ]
        bounds += [(None, None)] * (nx - n)
        x0 = np.clip(
            np.zeros(nx),
            [lo if lo is not None else -np.inf for lo, _ in bounds],
            [hi if hi is not None else np.inf for _, hi in bounds],
        )
        res = minimize(
            lambda x: 0.5 * float(x @ (h * x)),
            x0,
            jac=lambda x: h * x,
            method="SLSQP",
            bounds=bounds,
            constraints=[{"type": "eq", "fun": lambda x: a @ x - b, "jac": lambda x: a}],
            options={"ftol": self.settings["ftol"], "maxiter": self.settings["maxiter"]},
        )
        state = SOLVED if res.success else FAILED
        return RawSolve(
            np.asarray(res.x[:n], dtype=np.float64), state, int(res.nit), str(res.message)
        )
