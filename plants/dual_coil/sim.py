"""Sampled simulation of the dual-coil stage in closed loop.

Per 1 kHz sample: encoder → controller → Force-to-Current → Current-to-Voltage → DAC
(quantised, saturation counted) → drives (eqs. 15-16 plus current noise) → plant. The
plant is integrated exactly per sub-step :math:`h = T_s/n_{sub}`: the drive current relaxes
as :math:`i(t) = i_c + (i_0 - i_c)e^{-\\omega_d t}` and the mass-spring-damper response to a
constant plus an exponential force comes from one matrix exponential (computed once). The
force constants are re-evaluated at each sub-step's position. When the drive would need
more than its supply minus the internal drop (:math:`R i + L\\,di/dt + K\\dot x`) the current
slews at the voltage limit instead and the event is counted.

Modes: ``"macro"`` (micro drive disabled), ``"macro_micro"`` (the paper's micro PI force
loop), ``"allocation"`` (the project's split: the demand ``F_cmd + F_PI`` on Γ = [K_M, K_µ];
the macro current is fixed on its DAC grid, the micro coil carries the rest within its
current limit, solved by :mod:`allocator`), ``"open_loop"`` (a force sequence through the
inverse blocks of one coil, for identification).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from allocator.errors import ProblemError

from .._checks import as_count, as_flag, as_name, as_real_array, as_scalar, check_instance
from .ablation import Ablation, ablated_stage
from .control import ControllerGains, check_stable
from .stage import DualCoilStage

__all__ = ["MODES", "SATURATION_FAILURE", "SimMode", "SimResult", "simulate"]

SimMode = Literal["macro", "macro_micro", "allocation", "open_loop"]
MODES = ("macro", "macro_micro", "allocation", "open_loop")
#: Fraction of samples with a saturated DAC above which a run is reported as failed.
SATURATION_FAILURE = 0.05
FloatArray = NDArray[np.float64]


@dataclass
class SimResult:
    """Sampled signals and event counts of one run.

    SI units; index k is the time k·Ts.

    Parameters
    ----------
    t, reference, position, measured
        Time [s], reference [m], true position [m] and encoder reading [m].
    force_cmd, current_macro, current_micro, volts_macro, volts_micro
        Commanded force [N], true drive currents at the sample instants [A] and the DAC
        voltages [V].
    mode
        Controller mode.
    events
        Counts: ``dac_macro``, ``dac_micro`` (DAC saturation), ``volt_macro``,
        ``volt_micro`` (drive voltage limit), ``micro_limited`` (allocation: the micro
        current limit prevented the demand), ``allocator_backend``.
    failure
        ``None``, or why the run failed: divergence beyond the end stops (the run stops
        there), or a DAC saturated in more than 5 % of the samples.
    """

    t: FloatArray
    reference: FloatArray
    position: FloatArray
    measured: FloatArray
    force_cmd: FloatArray
    current_macro: FloatArray
    current_micro: FloatArray
    volts_macro: FloatArray
    volts_micro: FloatArray
    mode: str
    events: dict[str, Any] = field(default_factory=dict)
    failure: str | None = None

    def error(self, encoder: bool = False) -> FloatArray:
        """Tracking error :math:`r - x` [m] (true or encoder position)."""
        y = self.measured if encoder else self.position
        return np.asarray(self.reference - y, dtype=np.float64)

    def metrics(
        self, start: float = 0.0, stop: float | None = None, encoder: bool = False
    ) -> dict[str, float]:
        """RMSE (eq. 22) and MAXE (eq. 23) in µm over a window.

        The window is ``start <= t < stop``; NaN for a failed run.
        """
        sel = self.t >= start - 1e-12
        if stop is not None:
            sel &= self.t < stop - 1e-12
        e = self.error(encoder)[sel]
        if e.size == 0 or self.failure is not None:
            return {"rmse_um": float("nan"), "maxe_um": float("nan")}
        return {
            "rmse_um": float(np.sqrt(np.mean(e**2)) * 1e6),
            "maxe_um": float(np.max(np.abs(e)) * 1e6),
        }


def _substep_matrices(stage: DualCoilStage, h: float) -> tuple[float, ...]:
    from scipy.linalg import expm

    p = stage.params
    wd = 2.0 * math.pi * p.drive_bandwidth
    a = np.zeros((4, 4))
    a[0, 1] = 1.0
    a[1, 0], a[1, 1], a[1, 2], a[1, 3] = (
        -p.stiffness / p.mass,
        -p.damping / p.mass,
        1 / p.mass,
        1 / p.mass,
    )
    a[2, 2] = -wd
    e = expm(a * h)
    # state [x, v, q (exponential force part), u (constant force)]
    return (e[0, 0], e[0, 1], e[1, 0], e[1, 1], e[0, 2], e[1, 2], e[0, 3], e[1, 3], e[2, 2])


def simulate(
    stage: DualCoilStage,
    reference: FloatArray,
    *,
    mode: SimMode = "macro_micro",
    gains: ControllerGains | None = None,
    seed: int = 1,
    force_compensation: bool = True,
    force_input: FloatArray | None = None,
    open_loop_coil: str = "macro",
    backend: str | None = None,
    micro_limit: float | None = None,
    substeps: int = 5,
    check_gains: bool = True,
    ablation: Ablation | None = None,
) -> SimResult:
    """Run the stage for ``len(reference)`` samples from rest.

    Parameters
    ----------
    stage
        The plant.
    reference
        Position reference [m] per sample; beyond the stroke raises
        :class:`~plants.dual_coil.stage.ReferenceOutOfRange`.
    mode
        See the module docstring.
    gains
        Controller gains (default :class:`ControllerGains`); checked with
        :func:`~plants.dual_coil.control.check_stable` unless ``check_gains`` is False
        (then an unstable loop shows up as a reported ``failure``).
    seed
        Seed of the per-sample noise (d2, d4, d6).
    force_compensation
        False replaces the Force-to-Current curves by the averaged constants (Fig. 6).
    force_input, open_loop_coil
        ``"open_loop"`` mode: the force sequence [N] and the coil that produces it.
    backend
        Allocator backend of ``"allocation"`` mode (default: ``"daqp"`` when available,
        else the explicit residual, counted in ``events["allocator_backend"]``).
    micro_limit
        Micro current limit [A] of the allocation split (default: the hardware limit
        :meth:`~plants.dual_coil.params.StageParameters.current_limit`).
    substeps
        Plant sub-steps per sample (≥ 1).
    check_gains
        Check the linearised loop's stability first (raises
        :class:`~plants.dual_coil.stage.UnstableLoop`).
    ablation
        Error sources to switch off (:class:`~plants.dual_coil.ablation.Ablation`; default
        none).
    """
    check_instance(stage, DualCoilStage, "stage")
    mode = as_name(mode, "mode", MODES)  # type: ignore[assignment]
    substeps = as_count(substeps, "substeps", 1)
    seed = as_count(seed, "seed", 0)
    force_compensation = as_flag(force_compensation, "force_compensation")
    check_gains = as_flag(check_gains, "check_gains")
    if gains is not None:
        check_instance(gains, ControllerGains, "gains")
    if backend is not None:
        as_name(backend, "backend")
    abl = Ablation() if ablation is None else ablation
    check_instance(abl, Ablation, "ablation")
    if abl.active:
        stage = ablated_stage(stage, abl)
    quant_m, quant_u = not abl.dac_macro, not abl.dac_micro
    quant_y, lag, vlimit, align = (
        not abl.encoder,
        not abl.drive_lag,
        not abl.voltage_limit,
        abl.p_inv_delay,
    )
    p = stage.params
    stage.check_sample_rate()
    ref = as_real_array(reference, "reference")
    stage.check_reference(ref)
    g = ControllerGains() if gains is None else gains
    n = ref.size
    fin: list[float] = []
    if mode == "open_loop":
        if force_input is None:
            raise ProblemError("force_input: required in 'open_loop' mode")
        fin_arr = as_real_array(force_input, "force_input")
        if fin_arr.shape != ref.shape:
            raise ProblemError(
                f"force_input: expected finite shape {ref.shape}, got {fin_arr.shape}"
            )
        as_name(open_loop_coil, "open_loop_coil", ("macro", "micro"))
        fin = fin_arr.tolist()
    elif check_gains:
        check_stable(stage, g, "macro" if mode == "macro" else "macro_micro")

    alloc: Any = None
    alloc_name = "none"
    if mode == "allocation":
        alloc, alloc_name = _make_allocator(backend)

    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((n, 3)) * np.array(
        [p.current_noise_macro, p.current_noise_micro, p.force_noise]
    )
    n_im, n_iu, n_f = (noise[:, j].tolist() for j in range(3))

    ts, h = p.ts, p.ts / substeps
    p00, p01, p10, p11, e0, e1, c0, c1, ew = _substep_matrices(stage, h)
    wd = 2.0 * math.pi * p.drive_bandwidth
    m, c, ks = p.mass, p.damping, p.stiffness
    gm, i0m = stage.drive("macro")
    gu, i0u = stage.drive("micro")
    km_avg, ku_avg = p.k_macro, p.k_micro
    vam, vau = p.supply_macro - p.drive_drop, p.supply_micro - p.drive_drop
    rm, lm, ru, lu = p.r_macro, p.l_macro, p.r_micro, p.l_micro
    imax_u = (
        p.current_limit("micro")
        if micro_limit is None
        else as_scalar(micro_limit, "micro_limit", finite=False)
    )
    if not (math.isfinite(imax_u) and imax_u > 0.0):
        raise ProblemError(f"micro_limit: must be finite and > 0, got {micro_limit}")
    res = p.encoder_resolution
    kp, ki, kd, nf, sc = g.kp, g.ki, g.kd, g.n, g.error_scale
    kpu, kiu = g.kp_micro, g.ki_micro
    fd = 1.0 - nf * ts
    k_model, dac = stage.k_model, stage.dac
    tm, tu = _true_k_constants(stage, "macro"), _true_k_constants(stage, "micro")
    inv_stroke, wr = 1.0 / p.stroke, 2.0 * math.pi / p.k_ripple_period
    refl = ref.tolist()

    out = {k: [0.0] * n for k in ("x", "y", "f", "im", "iu", "vm", "vu")}
    ev: dict[str, Any] = {
        "dac_macro": 0,
        "dac_micro": 0,
        "volt_macro": 0,
        "volt_micro": 0,
        "micro_limited": 0,
    }
    x = v = im = iu = 0.0
    r1 = r2 = y1 = y2 = 0.0
    fc1 = fc2 = 0.0
    v_top = p.dac_range * (1.0 - 2.0 ** (1 - p.dac_bits))
    e_prev = integ = deriv = 0.0
    ef_prev = integ_u = 0.0
    failure: str | None = None
    micro_on = mode in ("macro_micro", "allocation") or (
        mode == "open_loop" and open_loop_coil == "micro"
    )
    macro_on = not (mode == "open_loop" and open_loop_coil == "micro")
    last = n
    for k in range(n):
        y = round(x / res) * res if quant_y else x
        r = refl[k]
        fu = 0.0
        if mode == "open_loop":
            fcmd = fin[k]
            if open_loop_coil == "micro":
                fu, fcmd = fcmd, 0.0
        else:
            e = (r - y) * sc
            integ += ts * e_prev
            deriv = fd * deriv + nf * (e - e_prev)
            e_prev = e
            fcmd = m * (r - 2.0 * r1 + r2) / ts**2 + c * (r - r1) / ts + ks * r
            fcmd += kp * (e + ki * integ + kd * deriv)
            if mode != "macro":
                finf = m * (y - 2.0 * y1 + y2) / ts**2 + c * (y - y1) / ts + ks * y
                ef = (0.5 * (fc1 + fc2) if align else fcmd) - finf
                fc2, fc1 = fc1, fcmd
                integ_u += ts * ef_prev
                ef_prev = ef
                fu = kpu * (ef + kiu * integ_u)
        r2, r1, y2, y1 = r1, r, y1, y
        # macro coil: Force-to-Current, Current-to-Voltage, DAC
        w = fcmd + fu if mode == "allocation" else fcmd
        kmm = k_model("macro", y, w) if force_compensation else km_avg
        vm, sat = _dac(dac, (w / kmm - i0m) / gm, quant_m, v_top) if macro_on else (0.0, False)
        ev["dac_macro"] += sat
        if mode == "allocation":
            iq = gm * vm + i0m
            kmq = k_model("macro", y, iq) if force_compensation else km_avg
            kuq = k_model("micro", y, w - kmq * iq) if force_compensation else ku_avg
            iu_des, limited = _split(alloc, kmq, kuq, iq, w, imax_u)
            ev["micro_limited"] += limited
        else:
            kum = k_model("micro", y, fu) if force_compensation else ku_avg
            iu_des = fu / kum
        vu, sat = _dac(dac, (iu_des - i0u) / gu, quant_u, v_top) if micro_on else (0.0, False)
        ev["dac_micro"] += sat
        imc = gm * vm + i0m + n_im[k] if macro_on else 0.0
        iuc = gu * vu + i0u + n_iu[k] if micro_on else 0.0
        out["f"][k], out["vm"][k], out["vu"][k] = w, vm, vu
        out["x"][k], out["y"][k], out["im"][k], out["iu"][k] = x, y, im, iu
        dist = n_f[k]
        if not lag:
            im, iu = imc, iuc
        for _ in range(substeps):
            # k_true inlined (the hot path): model curve times the seeded mismatch
            uu = x * inv_stroke
            kt_m = (
                tm[0]
                * (1.0 - tm[1] * uu * uu)
                * (tm[2] if imc >= 0.0 else tm[3])
                * (1.0 + tm[4] + tm[7] * uu + tm[5] * math.sin(wr * x + tm[6]))
                * (1.0 - tm[8] * im * im)
            )
            kt_u = (
                tu[0]
                * (1.0 - tu[1] * uu * uu)
                * (tu[2] if iuc >= 0.0 else tu[3])
                * (1.0 + tu[4] + tu[7] * uu + tu[5] * math.sin(wr * x + tu[6]))
                * (1.0 - tu[8] * iu * iu)
            )
            f0m = fcm = 0.0
            vreq = rm * im + lm * wd * (imc - im) + kt_m * v
            if vlimit and abs(vreq) > vam:
                ev["volt_macro"] += 1
                i1 = _slew(im, imc, vreq, vam, rm, lm, kt_m * v, h)
                f0m = fcm = 0.5 * kt_m * (im + i1)
                im = i1
            else:
                f0m, fcm = kt_m * im, kt_m * imc
                im = imc + (im - imc) * ew
            vreq = ru * iu + lu * wd * (iuc - iu) + kt_u * v
            if vlimit and abs(vreq) > vau:
                ev["volt_micro"] += 1
                i1 = _slew(iu, iuc, vreq, vau, ru, lu, kt_u * v, h)
                f0u = fcu = 0.5 * kt_u * (iu + i1)
                iu = i1
            else:
                f0u, fcu = kt_u * iu, kt_u * iuc
                iu = iuc + (iu - iuc) * ew
            fc = fcm + fcu + dist
            fe = f0m - fcm + f0u - fcu
            x, v = p00 * x + p01 * v + e0 * fe + c0 * fc, p10 * x + p11 * v + e1 * fe + c1 * fc
        if not abs(x) < 2.0 * p.stroke:
            failure = f"diverged at t = {(k + 1) * ts:.3f} s: |x| = {abs(x) * 1e3:.3g} mm beyond the end stops"
            last = k + 1
            break
    ev["allocator_backend"] = alloc_name
    sat_frac = max(ev["dac_macro"], ev["dac_micro"]) / last
    if failure is None and sat_frac > SATURATION_FAILURE:
        failure = (
            f"DAC saturated in {max(ev['dac_macro'], ev['dac_micro'])} of {last} samples "
            f"(macro {ev['dac_macro']}, micro {ev['dac_micro']}): an unstable or infeasible loop"
        )
    sl = slice(0, last)
    arr = {key: np.asarray(val[sl], dtype=np.float64) for key, val in out.items()}
    return SimResult(
        t=np.arange(last, dtype=np.float64) * ts,
        reference=ref[sl].copy(),
        position=arr["x"],
        measured=arr["y"],
        force_cmd=arr["f"],
        current_macro=arr["im"],
        current_micro=arr["iu"],
        volts_macro=arr["vm"],
        volts_micro=arr["vu"],
        mode=mode,
        events=ev,
        failure=failure,
    )


def _true_k_constants(stage: DualCoilStage, coil: str) -> tuple[float, ...]:
    """Constants of :meth:`DualCoilStage.k_true` for the hot loop.

    (K̄/(1 − a/3), a, 1 + s, 1 − s, δ0 + δ0', δ1', φ, δ1, σ).
    """
    p = stage.params
    if coil == "macro":
        kbar, a, s = p.k_macro, p.k_macro_curvature, p.k_macro_asymmetry
        off, slope, sat = p.k_macro_offset, p.k_macro_slope, p.k_macro_saturation
    else:
        kbar, a, s = p.k_micro, p.k_micro_curvature, p.k_micro_asymmetry
        off, slope, sat = p.k_micro_offset, p.k_micro_slope, p.k_micro_saturation
    d0, d1, ph = stage.mismatch(coil)
    return (kbar / (1.0 - a / 3.0), a, 1.0 + s, 1.0 - s, off + d0, d1, ph, slope, sat)


def _dac(
    dac: Callable[[float], tuple[float, bool]], volts: float, quantise: bool, top: float
) -> tuple[float, bool]:
    """The DAC, or (``quantise`` False) the same range without the quantisation."""
    if quantise:
        return dac(volts)
    if abs(volts) > top:
        return math.copysign(top, volts), True
    return volts, False


def _slew(
    i: float, ic: float, vreq: float, va: float, r: float, ell: float, emf: float, h: float
) -> float:
    """Current after one sub-step at the drive's voltage limit.

    It does not pass the set-point.
    """
    vlim = math.copysign(va, vreq)
    i1 = i + h * (vlim - r * i - emf) / ell
    return min(i1, ic) if ic >= i else max(i1, ic)


def _make_allocator(backend: str | None) -> tuple[Any, str]:
    import allocator

    names = allocator.available_backends()
    choice = backend if backend is not None else ("daqp" if "daqp" in names else "explicit")
    if choice == "explicit":
        return None, "explicit"
    try:
        obj = allocator.Allocator(choice)
        probe = allocator.AllocationProblem(
            [[1.0, 1.0]], [0.5], limits=allocator.Limits([0.0, -1.0], [0.0, 1.0])
        )
        obj.solve(probe)
    except (allocator.BackendNotFound, ImportError):
        if backend is not None:
            raise
        return None, "explicit"
    return obj, choice


def _split(
    alloc: Any, km: float, ku: float, iq: float, w: float, imax: float
) -> tuple[float, bool]:
    """Micro current of the split Γ = [K_M, K_µ], i_M fixed at ``iq``.

    .. math::

        \\min_{i}\\; i_M^2 + i_\\mu^2 \\;\\text{s.t.}\\; K_M i_M + K_\\mu i_\\mu = w,
        \\quad i_M = i_q,\\; |i_\\mu| \\le I_{\\mu,max}

    Returns the micro current and whether the limit prevented the demand (never a
    silent clip: the caller counts it). A typed one-problem call, not an
    :class:`allocator.Plan`: ``i_M = i_q`` is a bound the macro loop sets anew each
    sample, and the force constants depend on the current, not on a pose alone
    (docs/stage.md, "Why the split is not an allocator.Plan").
    """
    if alloc is None:
        iu = (w - km * iq) / ku
        if abs(iu) > imax:
            return math.copysign(imax, iu), True
        return iu, False
    import allocator

    prob = allocator.AllocationProblem(
        [[km, ku]], [w], limits=allocator.Limits([iq, -imax], [iq, imax])
    )
    res = alloc.solve(prob)
    return float(res.currents[1]), res.status != "optimal"
