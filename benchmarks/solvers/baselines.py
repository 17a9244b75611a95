"""The baselines every speed benchmark compares against, written once, as a user would.

Each is what a user writes from the papers and the data sheet without this library:
plain numpy (or the raw solver call), reading only constants off the actuator once.
None calls the code under test (no schedule, model, plan or allocator of ours), so a
ratio against them measures ours against the alternative, not against itself.

The linear maglev actuator (seed 000, eqs. 3-6 at θ = 0 and eq. 16):

* :func:`maglev_sample`: the active coils' indices from the pitch, their Γ (3 × a) and
  raised-cosine weights, ``np.linalg.solve`` of the 3 × 3 system;
  :func:`maglev_batch` the same over k samples;
* :func:`maglev_all_coils`: Γ of *all* N coils and the full weight vector (zeros
  outside the window), then the same solve; :func:`maglev_all_coils_batch` over k
  samples.

The planar actuator (§3.2-3.3 of its source, zero rotation): :func:`planar_sample`
vectorised over the 84 coils (the weights of all, Γ of those with d > 0, the 6 × 6
solve) and :func:`planar_batch` over k samples with every coil.

The raw solvers, as documented by each package: :class:`RawDaqp` (one-shot
``daqp.solve``), :func:`raw_qpsolvers_daqp` (``qpsolvers.solve_qp``) and
:func:`raw_cvxpy` (cvxpy Parameters + Clarabel).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "MaglevSheet",
    "PlanarSheet",
    "RawDaqp",
    "maglev_all_coils",
    "maglev_all_coils_batch",
    "maglev_batch",
    "maglev_sample",
    "planar_batch",
    "planar_sample",
    "raw_cvxpy",
    "raw_qpsolvers_daqp",
]


# ---- the linear maglev actuator ----------------------------------------------------------
class MaglevSheet:
    """What the numpy user reads off the linear actuator once: coil centres, pitch of
    the switching windows, force constants and the torque arm.

    Parameters
    ----------
    act
        A :class:`plants.maglev.actuator.LinearMaglevActuator` (only its constants are
        read).
    n_active
        Coils of the raised-cosine window (5..10).
    """

    def __init__(self, act: Any, n_active: int) -> None:
        p, sch = act.params, act.scheme(n_active)
        self.n = n_active
        self.n_coils = int(act.n_coils)
        self.c = np.asarray(act.coil_centres, dtype=np.float64)
        self.tau, self.lam, self.kx, self.kz = p.tau_n, p.lam, p.k_x, p.k_z
        self.arm = p.force_depth + p.com_height  # [m] below the centre of mass
        self.pitch, self.rmin = sch.pitch, sch.r_min
        self.amin, self.amax = sch.alphas[0], sch.alphas[-1]
        self.first0 = sch.first_coil(0)
        self.offsets = np.arange(n_active)


def _maglev_rows(s: MaglevSheet, x: Any, c: Any, pz: float) -> list[Any]:
    """Eqs. 3-6 at θ = 0: the rows (Fx, Fz, Ty) of Γ per ampere of coils at centres ``c``
    (k samples against their coils, stacked by the caller)."""
    phi = np.pi * (x - c) / s.tau
    amp = math.exp(-s.lam * pz)
    fx = s.kx * amp * np.sin(phi)
    fz = s.kz * amp * np.cos(phi)
    return [fx, fz, (x - c) * fz - (s.arm + pz) * fx]


def _window(s: MaglevSheet, alpha: Any, px: Any) -> tuple[Any, Any]:
    """The raised-cosine weights of the window's first and last coil (k samples)."""
    cw = np.cos(np.pi * (px - alpha * s.pitch - s.rmin) / s.pitch)
    return 0.5 + 0.5 * cw, 0.5 - 0.5 * cw


def maglev_sample(s: MaglevSheet, w: np.ndarray, px: float, pz: float) -> tuple[np.ndarray, ...]:
    """Eq. 16 at one pose on the active coils: (coils, Γ (3, a), d (a,), i (a,)).

    Written out inline (no helper calls): a one-sample baseline's cost is what a user's
    loop body costs.
    """
    alpha = min(max(math.floor((px - s.rmin) / s.pitch), s.amin), s.amax)
    coils = alpha + s.first0 + s.offsets
    c = s.c[coils]
    phi = np.pi * (px - c) / s.tau
    amp = math.exp(-s.lam * pz)
    fx = s.kx * amp * np.sin(phi)
    fz = s.kz * amp * np.cos(phi)
    gam = np.array([fx, fz, (px - c) * fz - (s.arm + pz) * fx])
    cw = math.cos(math.pi * (px - alpha * s.pitch - s.rmin) / s.pitch)
    d = np.ones(s.n)
    d[0] = 0.5 + 0.5 * cw
    d[-1] = 0.5 - 0.5 * cw
    gd = gam * d
    return coils, gam, d, gd.T @ np.linalg.solve(gd @ gam.T, w)


def maglev_batch(s: MaglevSheet, w: np.ndarray, px: np.ndarray, pz: float) -> np.ndarray:
    """:func:`maglev_sample` over k samples: currents of the active coils (k, a)."""
    alpha = np.clip(np.floor((px - s.rmin) / s.pitch), s.amin, s.amax)
    coils = (alpha.astype(np.intp) + s.first0)[:, None] + s.offsets
    gam = np.stack(_maglev_rows(s, px[:, None], s.c[coils], pz), axis=1)
    d = np.ones((px.shape[0], s.n))
    d[:, 0], d[:, -1] = _window(s, alpha, px)
    gd = gam * d[:, None, :]
    lam = np.linalg.solve(np.einsum("kmn,kpn->kmp", gd, gam), w[..., None])
    return np.asarray(np.einsum("kmn,kmr->kn", gd, lam), dtype=np.float64)


def maglev_all_coils(s: MaglevSheet, w: np.ndarray, px: float, pz: float) -> np.ndarray:
    """Eq. 16 with Γ of all N coils and the full weights (0 outside the window): i (N,).

    Written out inline, as :func:`maglev_sample`.
    """
    c = s.c
    phi = np.pi * (px - c) / s.tau
    amp = math.exp(-s.lam * pz)
    fx = s.kx * amp * np.sin(phi)
    fz = s.kz * amp * np.cos(phi)
    gam = np.array([fx, fz, (px - c) * fz - (s.arm + pz) * fx])
    alpha = min(max(math.floor((px - s.rmin) / s.pitch), s.amin), s.amax)
    first = alpha + s.first0
    cw = math.cos(math.pi * (px - alpha * s.pitch - s.rmin) / s.pitch)
    d = np.zeros(s.n_coils)
    d[first : first + s.n] = 1.0
    d[first] = 0.5 + 0.5 * cw
    d[first + s.n - 1] = 0.5 - 0.5 * cw
    gd = gam * d
    return np.asarray(gd.T @ np.linalg.solve(gd @ gam.T, w), dtype=np.float64)


def maglev_all_coils_batch(s: MaglevSheet, w: np.ndarray, px: np.ndarray, pz: float) -> np.ndarray:
    """:func:`maglev_all_coils` over k samples: Γ (k, 3, N), einsum, batched solve (k, N)."""
    gam = np.stack(_maglev_rows(s, px[:, None], s.c[None, :], pz), axis=1)
    alpha = np.clip(np.floor((px - s.rmin) / s.pitch), s.amin, s.amax)
    cols = (alpha.astype(np.intp) + s.first0)[:, None] + s.offsets
    vals = np.ones((px.shape[0], s.n))
    vals[:, 0], vals[:, -1] = _window(s, alpha, px)
    d = np.zeros((px.shape[0], s.n_coils))
    np.put_along_axis(d, cols, vals, axis=1)
    gd = gam * d[:, None, :]
    gram = np.einsum("kmn,kpn->kmp", gd, gam)
    lam = np.linalg.solve(gram, w[..., None])[..., 0]
    return np.asarray(np.einsum("kmn,km->kn", gd, lam), dtype=np.float64)


# ---- the planar actuator -------------------------------------------------------------------
class PlanarSheet:
    """What the numpy user reads off the planar actuator's data sheet once: coil
    positions and orientations, coil sizes, force and torque constants.

    Parameters
    ----------
    act
        A :class:`plants.maglev.planar.actuator.PlanarMaglevActuator` (only its
        constants are read).
    """

    def __init__(self, act: Any) -> None:
        p = act.params
        self.c = np.asarray(act.coil_positions)
        o = np.asarray(act.coil_orientations)
        self.o = o.astype(np.float64)
        self.tn, self.lam, self.h = p.tau_n, p.lam, p.com_height
        self.k, self.kt = p.k, p.k_t
        self.hx = np.where(o == 0, 0.75 * p.tau_n, 2.25 * p.tau_n)
        self.hy = np.where(o == 0, 2.25 * p.tau_n, 0.75 * p.tau_n)
        self.inner, self.ramp = p.array_side / 2 - p.edge_margin, p.ramp


def planar_weights(s: PlanarSheet, x: Any, y: Any) -> Any:
    """§3.3 at zero rotation, elementwise over the coils: (d, dx, dy)."""
    dx, dy = x - s.c[:, 0], y - s.c[:, 1]
    r = np.maximum(np.abs(dx) + s.hx, np.abs(dy) + s.hy) - s.inner
    d = 0.5 + 0.5 * np.cos(np.pi * np.clip(r, 0.0, s.ramp) / s.ramp)
    return np.where(r <= 0.0, 1.0, np.where(r >= s.ramp, 0.0, d)), dx, dy


def planar_gamma(s: PlanarSheet, dx: Any, dy: Any, o: Any, pz: float) -> Any:
    """§3.2 at zero rotation, Γ (6, ...) of coils at offsets dx, dy (translator − coil)."""
    amp = math.exp(-s.lam * pz)
    phx, phy = (np.pi / s.tn) * dx, (np.pi / s.tn) * dy
    ph = phx + o * (phy - phx)  # the coil's wave: x (orientation 0) or y (1)
    f = s.k * amp * np.sin(ph)
    fz = s.k * amp * np.cos(ph)
    t = s.kt * amp * np.sin(phy + o * (phx - phy))
    fx, fy = f - o * f, o * f
    tx, ty = -(t - o * t), o * t
    arm = pz + s.h  # r = (−dx, −dy, −(pz + h))
    return np.stack(
        [fx, fy, fz, tx - dy * fz + arm * fy, ty - arm * fx + dx * fz, dy * fx - dx * fy]
    )


def planar_sample(
    s: PlanarSheet, w: np.ndarray, x: float, y: float, pz: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 16 at one pose on the coils with d > 0: (coils, Γ (6, a), d (a,), i (a,))."""
    d_all, dx, dy = planar_weights(s, x, y)
    on = np.flatnonzero(d_all > 0.0)
    d = d_all[on]
    gam = planar_gamma(s, dx[on], dy[on], s.o[on], pz)
    gd = gam * d
    return on, gam, d, gd.T @ np.linalg.solve(gd @ gam.T, w)


def planar_batch(
    s: PlanarSheet, w: np.ndarray, x: np.ndarray, y: np.ndarray, pz: float
) -> np.ndarray:
    """:func:`planar_sample` over k samples, all 84 coils (d = 0 drops the others): (k, 84)."""
    d, dx, dy = planar_weights(s, x[:, None], y[:, None])
    gam = planar_gamma(s, dx, dy, s.o, pz).transpose(1, 0, 2)  # (k, 6, 84)
    gd = gam * d[:, None, :]
    lam = np.linalg.solve(np.einsum("kmn,kpn->kmp", gd, gam), w[..., None])
    return np.asarray(np.einsum("kmn,kmr->kn", gd, lam), dtype=np.float64)


# ---- the raw solvers -----------------------------------------------------------------------
class RawDaqp:
    """One-shot ``daqp.solve`` of min i'D⁻¹i s.t. Γi = w, lo <= i <= hi (a user's call).

    H = 2·diag(1/d), f = 0, the constraint matrix Γ (DAQP takes the first n bounds as
    simple bounds) and ``sense`` (5: the equality rows) are built once; each call
    concatenates the two bound vectors and solves from an empty working set.
    """

    def __init__(self, gam: np.ndarray, d: np.ndarray) -> None:
        import daqp

        m, n = gam.shape
        self.solve_fn = daqp.solve
        self.h = np.ascontiguousarray(2.0 * np.diag(1.0 / d))
        self.f = np.zeros(n)
        self.a = np.ascontiguousarray(gam)
        self.sense = np.concatenate([np.zeros(n), np.full(m, 5)]).astype(np.int32)

    def __call__(self, w: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """The currents, or a RuntimeError for any exit flag but optimal."""
        x, _fval, flag, _info = self.solve_fn(
            self.h, self.f, self.a, np.concatenate([hi, w]), np.concatenate([lo, w]), self.sense
        )
        if flag < 1:
            raise RuntimeError(f"raw daqp failed: exit flag {flag}")
        return np.asarray(x)


def raw_qpsolvers_daqp() -> Any:
    """qpsolvers → DAQP as a user calls it: one ``solve_qp`` per sample (scaled QP)."""
    import qpsolvers

    def solve(gam: np.ndarray, w: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Any:
        sq = np.sqrt(d)
        n = d.shape[0]
        x = qpsolvers.solve_qp(
            np.eye(n), np.zeros(n), A=gam * sq, b=w, lb=lo / sq, ub=hi / sq, solver="daqp"
        )
        return x * sq

    return solve


def raw_cvxpy(m: int, n: int) -> Any:
    """cvxpy with Parameters (DPP) as a user writes it, solved by Clarabel."""
    import cvxpy as cp

    u = cp.Variable(n)
    a, b = cp.Parameter((m, n)), cp.Parameter(m)
    lb, ub = cp.Parameter(n), cp.Parameter(n)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(u)), [a @ u == b, u >= lb, u <= ub])

    def solve(gam: np.ndarray, w: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Any:
        sq = np.sqrt(d)
        a.value, b.value, lb.value, ub.value = gam * sq, w, lo / sq, hi / sq
        prob.solve(solver=cp.CLARABEL)
        return u.value * sq

    return solve
