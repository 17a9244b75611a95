"""Reference allocation problems with known answers, shared by every backend's tests.

The expected currents come from solving the KKT system of

.. math::  \\min_i \\tfrac12 i^\\top D^{-1} i \\quad\\text{s.t.}\\quad \\Gamma i = w

directly (a different computation from eq. 16): over the coils with :math:`d_k > 0`,
:math:`\\begin{bmatrix} D^{-1} & \\Gamma^\\top \\\\ \\Gamma & 0 \\end{bmatrix}
\\begin{bmatrix} i \\\\ -\\lambda \\end{bmatrix} = \\begin{bmatrix} 0 \\\\ w \\end{bmatrix}`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from allocator import AllocationProblem
from plants.maglev.actuator import LinearMaglevActuator

__all__ = ["ReferenceProblem", "kkt_solution", "reference_problems"]


@dataclass(frozen=True)
class ReferenceProblem:
    """A named problem and its expected currents."""

    name: str
    problem: AllocationProblem
    expected: NDArray[np.float64]


def kkt_solution(
    gam: NDArray[np.float64], w: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Minimum weighted-norm currents from the full KKT system (independent of eq. 16)."""
    on = d > 0
    g = gam[:, on]
    m, n = g.shape
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = np.diag(1.0 / d[on])
    kkt[:n, n:] = g.T
    kkt[n:, :n] = g
    rhs = np.concatenate([np.zeros(n), w])
    sol = np.linalg.solve(kkt, rhs)
    i = np.zeros(gam.shape[1])
    i[on] = sol[:n]
    return i


def reference_problems() -> list[ReferenceProblem]:
    """Random, aircraft-like and maglev problems with their KKT answers."""
    rng = np.random.default_rng(20091982)
    out: list[ReferenceProblem] = []
    for j, (m, n) in enumerate(((1, 2), (2, 4), (3, 5), (3, 8), (6, 12))):
        gam = rng.normal(size=(m, n))
        w = rng.normal(size=m) * 5
        d = rng.uniform(0.05, 1.0, size=n)
        out.append(
            ReferenceProblem(
                f"random_{j}_{m}x{n}", AllocationProblem(gam, w, d), kkt_solution(gam, w, d)
            )
        )
    # one weight exactly zero: that coil must carry nothing
    gam = rng.normal(size=(3, 6))
    w = np.array([1.0, -2.0, 0.5])
    d = np.array([1.0, 0.0, 0.7, 1.0, 0.3, 1.0])
    out.append(
        ReferenceProblem(
            "random_zero_weight", AllocationProblem(gam, w, d), kkt_solution(gam, w, d)
        )
    )
    act = LinearMaglevActuator()
    for n_active, px in ((5, -0.0903), (5, 0.0), (6, 0.0412), (7, -0.0211), (7, 0.0633)):
        sch = act.scheme(n_active)
        d = sch.full_weights(px)
        gam = act.effectiveness(px, 2e-3)
        w = np.array([10.0, 10.0, 0.0])
        out.append(
            ReferenceProblem(
                f"maglev_{n_active}_{px * 1e3:+.1f}mm",
                AllocationProblem(gam, w, d),
                kkt_solution(gam, w, d),
            )
        )
    return out
