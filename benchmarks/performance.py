"""Real-time cost of commutation: our API against the plain numpy a user would write.

Measured interleaved (:mod:`benchmarks.timing`), one call per sample along the 5-coil
sweep of seed 000: the median, p99 and max per call, and ratios to the peers. The
trajectory figure is the batched throughput at 10⁵ samples per call, one thread.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from plants.maglev_linear import LinearMaglevActuator

from .timing import throughput, time_interleaved

__all__ = ["closed_form_performance", "numpy_batched_commutation", "numpy_commutation"]

WRENCH = np.array([10.0, 10.0, 0.0])
CLEARANCE = 2e-3


def numpy_commutation(
    act: LinearMaglevActuator, n_active: int, w: np.ndarray, px: float, pz: float
) -> np.ndarray:
    """Eq. 16 as a user would write it in numpy: Γ of all coils, D, a 3×3 solve."""
    p, sch = act.params, act.scheme(n_active)
    c = act.coil_centres
    phi = np.pi * (px - c) / p.tau_n
    amp = math.exp(-p.lam * pz)
    fx = p.k_x * amp * np.sin(phi)
    fz = p.k_z * amp * np.cos(phi)
    gam = np.array([fx, fz, (px - c) * fz - (p.force_depth + pz + p.com_height) * fx])
    alpha = min(max(math.floor((px - sch.r_min) / sch.pitch), sch.alphas[0]), sch.alphas[-1])
    first = sch.first_coil(alpha)
    cw = math.cos(math.pi * (px - alpha * sch.pitch - sch.r_min) / sch.pitch)
    d = np.zeros(act.n_coils)
    d[first : first + n_active] = 1.0
    d[first] = 0.5 + 0.5 * cw
    d[first + n_active - 1] = 0.5 - 0.5 * cw
    gd = gam * d
    return np.asarray(gd.T @ np.linalg.solve(gd @ gam.T, w), dtype=np.float64)


def numpy_batched_commutation(
    act: LinearMaglevActuator, n_active: int, w: np.ndarray, px: np.ndarray, pz: float
) -> np.ndarray:
    """Batched eq. 16 in plain numpy: Γ (k, 3, N), weights, einsum and a batched solve."""
    p, sch = act.params, act.scheme(n_active)
    c = act.coil_centres[None, :]
    x = px[:, None]
    phi = np.pi * (x - c) / p.tau_n
    amp = math.exp(-p.lam * pz)
    fx = p.k_x * amp * np.sin(phi)
    fz = p.k_z * amp * np.cos(phi)
    gam = np.stack([fx, fz, (x - c) * fz - (p.force_depth + pz + p.com_height) * fx], axis=1)
    d = sch.full_weights_many(px)
    gd = gam * d[:, None, :]
    gram = np.einsum("kmn,kpn->kmp", gd, gam)
    lam = np.linalg.solve(gram, w[..., None])[..., 0]
    return np.asarray(np.einsum("kmn,km->kn", gd, lam), dtype=np.float64)


def closed_form_performance(n_samples: int = 3000, batch: int = 100_000) -> dict[str, Any]:
    """Per-sample and trajectory figures of the closed-form commutation (5 active coils)."""
    act = LinearMaglevActuator()
    n = 5
    sch = act.scheme(n)
    com = act.commutator(n)
    x = np.linspace(*sch.stroke, n_samples)
    w_tuple = (float(WRENCH[0]), float(WRENCH[1]), float(WRENCH[2]))
    gams = act.effectiveness_many(x, CLEARANCE)
    ds = sch.full_weights_many(x)

    def ours(j: int) -> object:
        return com.currents(w_tuple, x[j], CLEARANCE)

    def ours_validated(j: int) -> object:
        return act.commutate(WRENCH, x[j], CLEARANCE, n_active=n)

    def raw_numpy(j: int) -> object:
        return numpy_commutation(act, n, WRENCH, float(x[j]), CLEARANCE)

    def raw_eq16_only(j: int) -> object:
        gd = gams[j] * ds[j]
        return gd.T @ np.linalg.solve(gd @ gams[j].T, WRENCH)

    times = time_interleaved(
        {
            "ours_commutator": ours,
            "ours_commutate_validated": ours_validated,
            "numpy_with_gamma_build": raw_numpy,
            "numpy_eq16_gamma_given": raw_eq16_only,
        },
        n_samples,
    )
    xb = np.linspace(*sch.stroke, batch)
    wb = np.broadcast_to(WRENCH, (batch, 3)).copy()
    ours_tp = throughput(lambda: act.commutate_trajectory(wb, xb, CLEARANCE, n_active=n), batch)
    raw_tp = throughput(lambda: numpy_batched_commutation(act, n, wb, xb, CLEARANCE), batch)
    base = times["numpy_with_gamma_build"].median_us
    return {
        "per_sample": {k: v.as_dict() for k, v in times.items()},
        "commutation_sample_us": times["ours_commutator"].median_us,
        "commutation_sample_p99_us": times["ours_commutator"].p99_us,
        "ratio_to_numpy": times["ours_commutator"].median_us / base,
        "trajectory_samples_per_s": ours_tp,
        "numpy_trajectory_samples_per_s": raw_tp,
        "trajectory_batch": batch,
        "n_active": n,
    }
