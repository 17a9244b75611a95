"""Experiments of seed 001 on the simulated dual-coil stage.

Used by ``coilbench stage``.

References (sinusoids, a random path, the ramped 5 mm step, the resolution staircase),
the runs in each controller mode, the closed-loop resolution test with its criterion,
and the swept-sine identification of section 4.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plants.dual_coil.control import ControllerGains
from plants.dual_coil.sim import SimResult, simulate
from plants.dual_coil.stage import DualCoilStage

__all__ = [
    "EXPERIMENTS",
    "MODES",
    "PAPER_TABLE2",
    "Experiment",
    "identify",
    "paper_improvements",
    "reference",
    "resolution_test",
    "run_experiment",
]

FloatArray = NDArray[np.float64]
MODES = ("macro", "macro_micro", "allocation")
SETTLE = 0.5  # [s] raised-cosine fade-in of sinusoids and the random path, not scored


@dataclass(frozen=True)
class Experiment:
    """One tracking experiment.

    Parameters
    ----------
    name
        Key in ``results.json``.
    kind
        ``"sine"``, ``"random"`` or ``"step"``.
    amplitude
        Sine amplitude, random-path peak or step height [m].
    frequency
        Sine frequency [Hz] (0 otherwise).
    kp
        Macro :math:`K_p` (the paper raises it to 120 and 180 at 5 and 10 Hz).
    measure, measure_quick
        Scored duration [s] after the fade-in (default and ``--quick``).
    """

    name: str
    kind: str
    amplitude: float
    frequency: float
    kp: float
    measure: float
    measure_quick: float


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("sine_0.5mm_1Hz", "sine", 0.5e-3, 1.0, 15.0, 2.0, 1.0),
    Experiment("sine_0.5mm_5Hz", "sine", 0.5e-3, 5.0, 120.0, 1.0, 0.4),
    Experiment("sine_0.5mm_10Hz", "sine", 0.5e-3, 10.0, 180.0, 1.0, 0.4),
    Experiment("sine_1mm_1Hz", "sine", 1e-3, 1.0, 15.0, 2.0, 1.0),
    Experiment("sine_2.5mm_1Hz", "sine", 2.5e-3, 1.0, 15.0, 2.0, 1.0),
    Experiment("sine_5mm_1Hz", "sine", 5e-3, 1.0, 15.0, 2.0, 1.0),
    Experiment("random_path", "random", 1e-3, 0.0, 15.0, 4.0, 1.5),
    Experiment("step_5mm", "step", 5e-3, 0.0, 15.0, 0.8, 0.4),
)

#: Table 2 (µm) and section 4.3/4.4 of seed 001: (macro RMSE, MAXE, macro–micro RMSE, MAXE,
#: printed RMSE %, printed MAXE %). The step is the ±band of Fig. 12 (40 and 10 nm).
PAPER_TABLE2: dict[str, tuple[float, float, float, float, float | None, float | None]] = {
    "sine_0.5mm_1Hz": (0.091, 0.261, 0.021, 0.077, 76.5, 70.3),
    "sine_0.5mm_5Hz": (0.302, 0.510, 0.119, 0.298, 60.3, 52.1),
    "sine_0.5mm_10Hz": (1.354, 1.992, 0.647, 0.963, 52.2, 51.6),
    "sine_1mm_1Hz": (0.162, 0.384, 0.030, 0.105, 81.2, 63.3),
    "sine_2.5mm_1Hz": (0.390, 0.853, 0.066, 0.188, 83.2, 67.2),
    "sine_5mm_1Hz": (0.779, 1.768, 0.128, 0.349, 83.5, 69.1),
    "random_path": (0.1247, 0.6913, 0.0417, 0.2492, 66.0, 64.0),
}
STEP_RAMP_SPEED = 0.0625  # [m/s] encoder tracking limit (§4.4)
STEP_PRE = 0.2  # [s] hold at 0 before the ramp
STEP_SETTLE = 0.5  # [s] after the ramp before the hold is scored (micro PI recovery)


def _fade(t: NDArray[np.floating[Any]]) -> FloatArray:
    return np.where(t < SETTLE, 0.5 - 0.5 * np.cos(np.pi * t / SETTLE), 1.0)


def reference(exp: Experiment, ts: float, quick: bool, seed: int) -> tuple[FloatArray, float]:
    """Reference of one experiment and the time [s] it is scored from."""
    dur = exp.measure_quick if quick else exp.measure
    if exp.kind == "sine":
        t = np.arange(round((SETTLE + dur) / ts)) * ts
        return exp.amplitude * _fade(t) * np.sin(2 * np.pi * exp.frequency * t), SETTLE
    if exp.kind == "random":
        # band-limited random path: 8 tones in 0.2-2 Hz, random phases, scaled to the peak
        rng = np.random.default_rng(seed)
        t = np.arange(round((SETTLE + dur) / ts)) * ts
        f = rng.uniform(0.2, 2.0, 8)
        ph = rng.uniform(0, 2 * np.pi, 8)
        a = rng.uniform(0.3, 1.0, 8) / f
        path = np.sin(2 * np.pi * np.outer(t, f) + ph) @ a
        path -= path[0]
        path *= exp.amplitude / np.max(np.abs(path))
        return np.asarray(_fade(t) * path, dtype=np.float64), SETTLE
    if exp.kind == "step":
        t_ramp = exp.amplitude / STEP_RAMP_SPEED
        t = np.arange(round((STEP_PRE + t_ramp + STEP_SETTLE + dur) / ts)) * ts
        r = np.clip((t - STEP_PRE) * STEP_RAMP_SPEED, 0.0, exp.amplitude)
        return r, STEP_PRE + t_ramp + STEP_SETTLE
    raise ValueError(f"unknown experiment kind {exp.kind!r}")


def run_experiment(
    stage: DualCoilStage,
    exp: Experiment,
    *,
    quick: bool,
    seed: int,
    gains: ControllerGains | None = None,
    modes: tuple[str, ...] = MODES,
) -> tuple[dict[str, Any], dict[str, SimResult]]:
    """Run one experiment in each mode.

    Metrics (µm) on the true position and on the encoder reading.
    """
    g = (gains or ControllerGains()).with_(kp=exp.kp)
    ref, start = reference(exp, stage.params.ts, quick, seed)
    out: dict[str, Any] = {}
    sims: dict[str, SimResult] = {}
    for mode in modes:
        sim = simulate(stage, ref, mode=mode, gains=g, seed=seed)  # type: ignore[arg-type]
        met: dict[str, Any] = dict(sim.metrics(start))
        enc = sim.metrics(start, encoder=True)
        met.update(rmse_encoder_um=enc["rmse_um"], maxe_encoder_um=enc["maxe_um"])
        if exp.kind == "step":
            met["ramp_and_settling"] = sim.metrics(STEP_PRE, start)
        met["events"] = dict(sim.events)
        met["failure"] = sim.failure
        out[mode] = met
        sims[mode] = sim
    out["scored_from_s"] = start
    out["kp"] = exp.kp
    if "macro" in out and "macro_micro" in out:
        out["improvement_pct"] = _improvement(out["macro"], out["macro_micro"])
    if "macro" in out and "allocation" in out:
        out["allocation_improvement_pct"] = _improvement(out["macro"], out["allocation"])
    return out, sims


def _improvement(base: dict[str, Any], new: dict[str, Any]) -> dict[str, float]:
    return {key: 100.0 * (1.0 - new[f"{key}_um"] / base[f"{key}_um"]) for key in ("rmse", "maxe")}


def paper_improvements(name: str) -> dict[str, Any]:
    """Table 2 values, improvements from them, disagreeing prints.

    A printed percentage disagrees when it lies outside the range the improvement can
    take with both printed values anywhere inside their rounding interval (± half a
    unit of the last printed digit), widened by the rounding of the percentage itself
    (0.05; 0.5 for the whole percentages of §5.1).
    """
    if name == "step_5mm":
        return {
            "macro": {"band_nm": 40.0},
            "macro_micro": {"band_nm": 10.0, "filtered_band_nm": 5.0},
            "note": "Fig. 12: main band ±40 nm (macro), ±10 nm (macro–micro); no RMSE/MAXE given",
        }
    mr, mm, ur, um, pr, pm = PAPER_TABLE2[name]
    out: dict[str, Any] = {
        "macro": {"rmse_um": mr, "maxe_um": mm},
        "macro_micro": {"rmse_um": ur, "maxe_um": um},
        "printed_improvement_pct": {"rmse": pr, "maxe": pm},
    }
    computed: dict[str, float] = {}
    mismatch: list[str] = []
    pct_tol = 0.5 if name == "random_path" else 0.05  # §5.1 prints whole percentages
    for key, base, new, printed in (("rmse", mr, ur, pr), ("maxe", mm, um, pm)):
        computed[key] = 100.0 * (1.0 - new / base)
        hb, hn = _half_unit(base), _half_unit(new)
        lo = 100.0 * (1.0 - (new + hn) / (base - hb))
        hi = 100.0 * (1.0 - (new - hn) / (base + hb))
        if printed is not None and not (lo - pct_tol <= printed <= hi + pct_tol):
            mismatch.append(key)
    out["improvement_from_values_pct"] = computed
    out["printed_mismatch"] = mismatch
    if name == "random_path":
        out["note"] = (
            "§4.3 text; the percentages are those of §5.1 (66 % and 64 %); 66.6 % is "
            "printed as 66 % (truncated)"
        )
    return out


def _half_unit(value: float) -> float:
    text = f"{value}"
    decimals = len(text.split(".")[1]) if "." in text else 0
    return 0.5 * 10.0 ** (-decimals)


# ---- resolution ------------------------------------------------------------------------
RES_SIZES_NM = (5.0, 10.0, 20.0, 50.0, 100.0)
RES_STEPS = 4
RES_HOLD = 0.3  # [s] per stair
RES_PRE = 0.5  # [s] settling at 0 before the staircase, not scored
RES_CRITERION = (
    "after 0.5 s of settling at 0, each of the 4 stairs is resolved when the rise of the true position's plateau mean "
    "(last half of each 0.3 s hold) lies within ±50 % of the commanded step and exceeds "
    "twice the holding noise (the larger rms deviation of the true position about the two "
    "plateau means); the resolution is the smallest tested step (5, 10, 20, 50, 100 nm) "
    "whose stairs all resolve"
)


def resolution_test(
    stage: DualCoilStage,
    *,
    seed: int,
    modes: tuple[str, ...] = MODES,
    sizes_nm: tuple[float, ...] = RES_SIZES_NM,
    hold: float = RES_HOLD,
) -> dict[str, Any]:
    """Closed-loop resolution with the criterion ``RES_CRITERION``."""
    ts = stage.params.ts
    n_hold = round(hold / ts)
    n_pre = round(RES_PRE / ts)
    out: dict[str, Any] = {"criterion": RES_CRITERION, "modes": {}, "traces": {}}
    for mode in modes:
        per_size: dict[str, Any] = {}
        best: float | None = None
        for size in sorted(sizes_nm):
            stairs = np.repeat(np.arange(RES_STEPS + 1) * size * 1e-9, n_hold)
            stairs = np.concatenate([np.zeros(n_pre), stairs])
            sim = simulate(stage, stairs, mode=mode, seed=seed)  # type: ignore[arg-type]
            x = sim.position[n_pre:].reshape(RES_STEPS + 1, n_hold)[:, n_hold // 2 :]
            mu = x.mean(axis=1)
            sd = x.std(axis=1)
            rise = np.diff(mu)
            noise = np.maximum(sd[1:], sd[:-1])
            ok = (np.abs(rise - size * 1e-9) <= 0.5 * size * 1e-9) & (rise > 2.0 * noise)
            per_size[f"{size:g}"] = {
                "rise_nm": (rise * 1e9).tolist(),
                "noise_nm": (noise * 1e9).tolist(),
                "resolved": ok.tolist(),
            }
            out["traces"][f"{mode}:{size:g}"] = sim
            if ok.all() and best is None:
                best = size
        out["modes"][mode] = {"resolution_nm": best, "sizes": per_size}
    return out


# ---- identification --------------------------------------------------------------------
def identify(
    stage: DualCoilStage, *, quick: bool, seed: int, coil: str = "macro"
) -> dict[str, Any]:
    """Swept-sine identification of m, c, k (section 4.1).

    A 0.1 N logarithmic chirp (0.1-100 Hz, 20 s; ``--quick`` 0.5-100 Hz, 4 s) is applied
    open loop through the Force-to-Current and Current-to-Voltage blocks of ``coil``. The
    encoder record is fitted with the exact ZOH structure of a second-order plant,

    .. math::

        y_{k+1} = -a_1 y_k - a_2 y_{k-1} + b_1 F_k + b_2 F_{k-1}

    by least squares; the poles map to :math:`s = \\ln z / T_s`, so
    :math:`k = (1 + a_1 + a_2)/(b_1 + b_2)`, :math:`m = k/|s|^2`, :math:`c = -2 m\\,\\Re s`.
    """
    ts = stage.params.ts
    f0, f1, dur = (0.5, 100.0, 4.0) if quick else (0.1, 100.0, 20.0)
    t = np.arange(round(dur / ts)) * ts
    beta = math.log(f1 / f0)
    phase = 2 * np.pi * f0 * dur / beta * (np.exp(beta * t / dur) - 1.0)
    force = 0.1 * np.sin(phase)
    sim = simulate(
        stage, np.zeros_like(t), mode="open_loop", force_input=force, open_loop_coil=coil, seed=seed
    )
    y = sim.measured
    a_mat = np.column_stack([-y[1:-1], -y[:-2], force[1:-1], force[:-2]])
    theta, *_ = np.linalg.lstsq(a_mat, y[2:], rcond=None)
    a1, a2, b1, b2 = (float(v) for v in theta)
    z = np.roots([1.0, a1, a2]).astype(np.complex128)
    s = np.log(z) / ts
    wn2 = float(np.real(s[0] * s[1]))
    k = (1.0 + a1 + a2) / (b1 + b2)
    m = k / wn2
    c = -m * float(np.real(s[0] + s[1]))
    # fit in percent of the simulated identified model, as the paper's "fit"
    yh = np.zeros_like(y)
    yh[:2] = y[:2]
    for i in range(2, y.size):
        yh[i] = -a1 * yh[i - 1] - a2 * yh[i - 2] + b1 * force[i - 1] + b2 * force[i - 2]
    fit = 100.0 * (1.0 - np.linalg.norm(y - yh) / np.linalg.norm(y - y.mean()))
    p = stage.params
    true = {"m_kg": p.mass, "c_Ns_per_m": p.damping, "k_N_per_m": p.stiffness}
    ident = {"m_kg": m, "c_Ns_per_m": c, "k_N_per_m": k}
    return {
        **ident,
        "fit_pct": float(fit),
        "natural_frequency_Hz": math.sqrt(k / m) / (2 * math.pi),
        "true": true,
        "error_pct": {key: 100.0 * (ident[key] / true[key] - 1.0) for key in true},
        "coil": coil,
        "chirp": {"f0_Hz": f0, "f1_Hz": f1, "duration_s": dur, "amplitude_N": 0.1},
        "paper": {"m_kg": 0.090, "c_Ns_per_m": 9.98, "k_N_per_m": 1685.0, "fit_pct": 94.0}
        if coil == "macro"
        else {"m_kg": 0.091, "c_Ns_per_m": 10.053, "k_N_per_m": 1701.0, "fit_pct": 91.0},
        "_trace": (t, force, y),
    }
