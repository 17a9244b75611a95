"""The stages of one sample of :func:`plants.dual_coil.sim.simulate` (internal).

Per 1 kHz sample, in the order the loop runs them:

1. :class:`Controller`: the macro ISA PID with feedforward (eq. 17) and the micro PI
   force loop on the inverse-model force estimate (section III-C), or the open-loop
   force sequence;
2. :class:`Drives`: Force-to-Current (the model curve :math:`K(x, \\mathrm{sign}\\,i)`),
   Current-to-Voltage (:math:`V = (i - i_0)/g`, eqs. 15-16), the DAC (eq. 10,
   saturation counted) and, in ``"allocation"`` mode, the split on Γ = [K_M, K_µ]
   (:func:`split`);
3. :class:`Plant`: ``substeps`` exact sub-steps of the drives' first-order current
   response and the mass-spring-damper (one matrix exponential,
   :func:`substep_matrices`), the force constants re-evaluated at each sub-step's
   position, and the drive's voltage limit (:func:`slew`).

Each stage keeps its state in plain float attributes and does its arithmetic in the
order the single loop did, so a run is bit-identical to it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .control import ControllerGains
from .stage import DualCoilStage

__all__: list[str] = []


class Controller:
    """The per-sample controller: macro PID plus feedforward, micro PI, or open loop.

    .. math::

        F_{cmd} = m\\ddot r + c\\dot r + k r + K_p\\,(e + K_i \\textstyle\\int e
        + K_d\\,\\dot e_f), \\qquad e = s\\,(r - y)

    with backward differences at :math:`T_s` and a first-order derivative filter
    :math:`N`; the micro PI acts on :math:`F_{cmd} - \\hat F(y)`, the force the inverse
    model infers from the measured motion (delayed by one and a half samples when
    ``align``, the Pinv delay of the paper's Fig. 5).
    """

    __slots__ = (
        "align", "c", "deriv", "e_prev", "ef_prev", "fc1", "fc2", "fd", "integ", "integ_u",
        "kd", "ki", "kiu", "kp", "kpu", "ks", "m", "micro_pi", "nf", "open_loop",
        "open_micro", "r1", "r2", "sc", "ts", "y1", "y2"
    )  # fmt: skip

    def __init__(
        self, stage: DualCoilStage, g: ControllerGains, mode: str, coil: str, align: bool
    ) -> None:
        p = stage.params
        self.ts, self.m, self.c, self.ks = p.ts, p.mass, p.damping, p.stiffness
        self.kp, self.ki, self.kd, self.nf, self.sc = g.kp, g.ki, g.kd, g.n, g.error_scale
        self.kpu, self.kiu = g.kp_micro, g.ki_micro
        self.fd = 1.0 - g.n * p.ts
        self.open_loop, self.open_micro = mode == "open_loop", coil == "micro"
        self.micro_pi, self.align = mode != "macro", align
        self.r1 = self.r2 = self.y1 = self.y2 = 0.0
        self.fc1 = self.fc2 = 0.0
        self.e_prev = self.integ = self.deriv = 0.0
        self.ef_prev = self.integ_u = 0.0

    def step(self, r: float, y: float, f_open: float) -> tuple[float, float]:
        """``(F_cmd, F_µ)`` [N] of one sample.

        Parameters
        ----------
        r, y
            Reference and encoder reading [m] of this sample.
        f_open
            The open-loop force [N] of this sample (read in ``"open_loop"`` mode only).

        Returns
        -------
        fcmd, fu : float
            The macro force command and the micro PI's force [N] (open loop: the
            sequence on the chosen coil, 0 on the other).
        """
        fu = 0.0
        if self.open_loop:
            fcmd = f_open
            if self.open_micro:
                fu, fcmd = fcmd, 0.0
        else:
            ts, m, c, ks = self.ts, self.m, self.c, self.ks
            r1, r2, y1, y2 = self.r1, self.r2, self.y1, self.y2
            e = (r - y) * self.sc
            self.integ += ts * self.e_prev
            self.deriv = self.fd * self.deriv + self.nf * (e - self.e_prev)
            self.e_prev = e
            fcmd = m * (r - 2.0 * r1 + r2) / ts**2 + c * (r - r1) / ts + ks * r
            fcmd += self.kp * (e + self.ki * self.integ + self.kd * self.deriv)
            if self.micro_pi:
                finf = m * (y - 2.0 * y1 + y2) / ts**2 + c * (y - y1) / ts + ks * y
                ef = (0.5 * (self.fc1 + self.fc2) if self.align else fcmd) - finf
                self.fc2, self.fc1 = self.fc1, fcmd
                self.integ_u += ts * self.ef_prev
                self.ef_prev = ef
                fu = self.kpu * (ef + self.kiu * self.integ_u)
        self.r2, self.r1, self.y2, self.y1 = self.r1, r, self.y1, y
        return fcmd, fu


class Drives:
    """Force-to-Current, Current-to-Voltage and the DAC of both coils (eqs. 10, 15-16).

    In ``"allocation"`` mode the demand :math:`w = F_{cmd} + F_\\mu` goes to the macro
    coil on its DAC grid first, and the micro coil carries the rest within
    :math:`|i_\\mu| \\le I_{\\mu,max}` (:func:`split`).
    """

    __slots__ = (
        "alloc", "allocation", "comp", "dac", "gm", "gu", "i0m", "i0u", "imax_u", "k_model",
        "km_avg", "ku_avg", "macro_on", "micro_on", "quant_m", "quant_u", "v_top"
    )  # fmt: skip

    def __init__(
        self,
        stage: DualCoilStage,
        *,
        mode: str,
        force_compensation: bool,
        quantise: tuple[bool, bool],
        on: tuple[bool, bool],
        alloc: Any,
        imax_u: float,
    ) -> None:
        p = stage.params
        self.allocation, self.comp = mode == "allocation", force_compensation
        self.k_model, self.dac = stage.k_model, stage.dac
        self.km_avg, self.ku_avg = p.k_macro, p.k_micro
        self.gm, self.i0m = stage.drive("macro")
        self.gu, self.i0u = stage.drive("micro")
        self.quant_m, self.quant_u = quantise
        self.macro_on, self.micro_on = on
        self.v_top = p.dac_range * (1.0 - 2.0 ** (1 - p.dac_bits))
        self.alloc, self.imax_u = alloc, imax_u

    def command(
        self, y: float, fcmd: float, fu: float, ev: dict[str, Any]
    ) -> tuple[float, float, float]:
        """The demand and the two DAC voltages of one sample; counts the events in ``ev``.

        Parameters
        ----------
        y
            Encoder reading [m] (the Force-to-Current curves' position).
        fcmd, fu
            The controller's macro and micro forces [N] (:meth:`Controller.step`).
        ev
            The run's event counts: ``dac_macro``, ``dac_micro`` and ``micro_limited``
            are incremented here.

        Returns
        -------
        w, vm, vu : float
            The force demand [N] (``fcmd + fu`` in ``"allocation"`` mode, else ``fcmd``)
            and the macro and micro DAC voltages [V].
        """
        k_model, comp, dac, v_top = self.k_model, self.comp, self.dac, self.v_top
        gm, i0m = self.gm, self.i0m
        w = fcmd + fu if self.allocation else fcmd
        kmm = k_model("macro", y, w) if comp else self.km_avg
        if self.macro_on:
            vm, sat = dac_or_range(dac, (w / kmm - i0m) / gm, self.quant_m, v_top)
        else:
            vm, sat = 0.0, False
        ev["dac_macro"] += sat
        if self.allocation:
            iq = gm * vm + i0m
            kmq = k_model("macro", y, iq) if comp else self.km_avg
            kuq = k_model("micro", y, w - kmq * iq) if comp else self.ku_avg
            iu_des, limited = split(self.alloc, kmq, kuq, iq, w, self.imax_u)
            ev["micro_limited"] += limited
        else:
            kum = k_model("micro", y, fu) if comp else self.ku_avg
            iu_des = fu / kum
        if self.micro_on:
            vu, sat = dac_or_range(dac, (iu_des - self.i0u) / self.gu, self.quant_u, v_top)
        else:
            vu, sat = 0.0, False
        ev["dac_micro"] += sat
        return w, vm, vu


class Plant:
    """The stage between two samples: drive currents and the mass-spring-damper.

    Each of the ``substeps`` sub-steps :math:`h = T_s/n_{sub}` relaxes the drive current
    as :math:`i(t) = i_c + (i_0 - i_c)e^{-\\omega_d t}` (or slews at the voltage limit
    when :math:`|R i + L\\,di/dt + K\\dot x|` exceeds the supply minus the drop, the
    event counted) and advances :math:`m\\ddot x + c\\dot x + kx = F` exactly for a
    constant plus an exponential force, with the true force constants
    :meth:`~plants.dual_coil.stage.DualCoilStage.k_true` at the sub-step's position.
    """

    __slots__ = (
        "h", "im", "inv_stroke", "iu", "lag", "lm", "lu", "mats", "rm", "ru", "substeps",
        "tm", "tu", "v", "vam", "vau", "vlimit", "wd", "wr", "x"
    )  # fmt: skip

    def __init__(self, stage: DualCoilStage, substeps: int, *, lag: bool, vlimit: bool) -> None:
        p = stage.params
        self.x = self.v = self.im = self.iu = 0.0
        self.substeps, self.h = substeps, p.ts / substeps
        self.mats = substep_matrices(stage, self.h)
        self.wd = 2.0 * math.pi * p.drive_bandwidth
        self.lag, self.vlimit = lag, vlimit
        self.vam, self.vau = p.supply_macro - p.drive_drop, p.supply_micro - p.drive_drop
        self.rm, self.lm, self.ru, self.lu = p.r_macro, p.l_macro, p.r_micro, p.l_micro
        self.tm, self.tu = true_k_constants(stage, "macro"), true_k_constants(stage, "micro")
        self.inv_stroke, self.wr = 1.0 / p.stroke, 2.0 * math.pi / p.k_ripple_period

    def advance(self, imc: float, iuc: float, dist: float, ev: dict[str, Any]) -> None:
        """Integrate one sample period with the drives commanding ``imc, iuc``.

        Parameters
        ----------
        imc, iuc
            The macro and micro drive set-points [A] (DAC voltage through eqs. 15-16,
            current noise included).
        dist
            The force disturbance [N] held over the sample.
        ev
            The run's event counts: ``volt_macro`` and ``volt_micro`` are incremented
            here, once per sub-step at the voltage limit.
        """
        p00, p01, p10, p11, e0, e1, c0, c1, ew = self.mats
        tm, tu, inv_stroke, wr = self.tm, self.tu, self.inv_stroke, self.wr
        rm, lm, ru, lu, wd, h = self.rm, self.lm, self.ru, self.lu, self.wd, self.h
        vlimit, vam, vau = self.vlimit, self.vam, self.vau
        x, v, im, iu = self.x, self.v, self.im, self.iu
        if not self.lag:
            im, iu = imc, iuc
        for _ in range(self.substeps):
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
                i1 = slew(im, imc, vreq, vam, rm, lm, kt_m * v, h)
                f0m = fcm = 0.5 * kt_m * (im + i1)
                im = i1
            else:
                f0m, fcm = kt_m * im, kt_m * imc
                im = imc + (im - imc) * ew
            vreq = ru * iu + lu * wd * (iuc - iu) + kt_u * v
            if vlimit and abs(vreq) > vau:
                ev["volt_micro"] += 1
                i1 = slew(iu, iuc, vreq, vau, ru, lu, kt_u * v, h)
                f0u = fcu = 0.5 * kt_u * (iu + i1)
                iu = i1
            else:
                f0u, fcu = kt_u * iu, kt_u * iuc
                iu = iuc + (iu - iuc) * ew
            fc = fcm + fcu + dist
            fe = f0m - fcm + f0u - fcu
            x, v = p00 * x + p01 * v + e0 * fe + c0 * fc, p10 * x + p11 * v + e1 * fe + c1 * fc
        self.x, self.v, self.im, self.iu = x, v, im, iu


def substep_matrices(stage: DualCoilStage, h: float) -> tuple[float, ...]:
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


def true_k_constants(stage: DualCoilStage, coil: str) -> tuple[float, ...]:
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


def dac_or_range(
    dac: Callable[[float], tuple[float, bool]], volts: float, quantise: bool, top: float
) -> tuple[float, bool]:
    """The DAC, or (``quantise`` False) the same range without the quantisation."""
    if quantise:
        return dac(volts)
    if abs(volts) > top:
        return math.copysign(top, volts), True
    return volts, False


def slew(
    i: float, ic: float, vreq: float, va: float, r: float, ell: float, emf: float, h: float
) -> float:
    """Current after one sub-step at the drive's voltage limit.

    It does not pass the set-point.
    """
    vlim = math.copysign(va, vreq)
    i1 = i + h * (vlim - r * i - emf) / ell
    return min(i1, ic) if ic >= i else max(i1, ic)


def make_allocator(backend: str | None) -> tuple[Any, str]:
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


def split(alloc: Any, km: float, ku: float, iq: float, w: float, imax: float) -> tuple[float, bool]:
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
