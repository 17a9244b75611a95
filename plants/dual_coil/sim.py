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
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from allocator.errors import ProblemError

from .._checks import as_count, as_flag, as_name, as_real_array, as_scalar, check_instance
from ._loop import Controller, Drives, Plant, make_allocator
from ._loop import make_allocator as _make_allocator  # noqa: F401  (tests import these names)
from ._loop import split as _split  # noqa: F401
from ._loop import true_k_constants as _true_k_constants  # noqa: F401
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
        """Tracking error :math:`r - x` [m] (true or encoder position).

        Parameters
        ----------
        encoder : bool, optional
            Against the encoder reading instead of the true position.

        Returns
        -------
        ndarray
            [m].
        """
        y = self.measured if encoder else self.position
        return np.asarray(self.reference - y, dtype=np.float64)

    def metrics(
        self, start: float = 0.0, stop: float | None = None, encoder: bool = False
    ) -> dict[str, float]:
        """RMSE (eq. 22) and MAXE (eq. 23) in µm over a window.

        The window is ``start <= t < stop``; NaN for a failed run.

        Parameters
        ----------
        start : float, optional
            [s].
        stop : float, optional
            [s] (default: the end).
        encoder : bool, optional
            Against the encoder reading.

        Returns
        -------
        dict of str to float
            ``rmse_um`` and ``maxe_um``.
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

    Returns
    -------
    SimResult
        The sampled signals, the event counts and the failure, if any (a diverged run
        stops at the sample where it left the end stops).

    Raises
    ------
    ProblemError
        A malformed argument (named with its value): no ``force_input`` in
        ``"open_loop"`` mode or one of another shape than ``reference``, a
        ``micro_limit`` that is not finite and positive, an unknown ``mode``.

    Notes
    -----
    The stages of a sample are in :mod:`plants.dual_coil._loop`:
    :class:`~plants.dual_coil._loop.Controller`, :class:`~plants.dual_coil._loop.Drives`
    and :class:`~plants.dual_coil._loop.Plant`.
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
    p = stage.params
    stage.check_sample_rate()
    ref = as_real_array(reference, "reference")
    stage.check_reference(ref)
    g = ControllerGains() if gains is None else gains
    n = ref.size
    fin = [0.0] * n
    if mode == "open_loop":
        fin = _open_loop_input(force_input, ref, open_loop_coil)
    elif check_gains:
        check_stable(stage, g, "macro" if mode == "macro" else "macro_micro")
    imax_u = _micro_limit(stage, micro_limit)

    alloc, alloc_name = make_allocator(backend) if mode == "allocation" else (None, "none")
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((n, 3)) * np.array(
        [p.current_noise_macro, p.current_noise_micro, p.force_noise]
    )
    micro_on = mode in ("macro_micro", "allocation") or (
        mode == "open_loop" and open_loop_coil == "micro"
    )
    macro_on = not (mode == "open_loop" and open_loop_coil == "micro")
    ctrl = Controller(stage, g, mode, open_loop_coil, abl.p_inv_delay)
    drives = Drives(
        stage,
        mode=mode,
        force_compensation=force_compensation,
        quantise=(not abl.dac_macro, not abl.dac_micro),
        on=(macro_on, micro_on),
        alloc=alloc,
        imax_u=imax_u,
    )
    plant = Plant(stage, substeps, lag=not abl.drive_lag, vlimit=not abl.voltage_limit)
    out, ev, failure, last = _run(
        stage, ctrl, drives, plant, ref.tolist(), fin, noise, (macro_on, micro_on), abl.encoder
    )
    ev["allocator_backend"] = alloc_name
    return _result(ref, out, ev, failure, last, p.ts, mode)


def _micro_limit(stage: DualCoilStage, micro_limit: object) -> float:
    """The micro current limit [A] of the allocation split, checked finite and > 0."""
    imax_u = (
        stage.params.current_limit("micro")
        if micro_limit is None
        else as_scalar(micro_limit, "micro_limit", finite=False)
    )
    if not (math.isfinite(imax_u) and imax_u > 0.0):
        raise ProblemError(f"micro_limit: must be finite and > 0, got {micro_limit}")
    return imax_u


def _run(
    stage: DualCoilStage,
    ctrl: Controller,
    drives: Drives,
    plant: Plant,
    refl: list[float],
    fin: list[float],
    noise: FloatArray,
    on: tuple[bool, bool],
    no_encoder: bool,
) -> tuple[dict[str, list[float]], dict[str, Any], str | None, int]:
    """The sample loop: encoder, controller, drives, plant, until the end or a divergence.

    Returns the recorded signals, the event counts, the failure (or None) and the
    number of samples run.
    """
    p = stage.params
    n = len(refl)
    macro_on, micro_on = on
    n_im, n_iu, n_f = (noise[:, j].tolist() for j in range(3))
    gm, i0m = drives.gm, drives.i0m
    gu, i0u = drives.gu, drives.i0u
    quant_y, res, ts = not no_encoder, p.encoder_resolution, p.ts
    out = {k: [0.0] * n for k in ("x", "y", "f", "im", "iu", "vm", "vu")}
    ev: dict[str, Any] = dict.fromkeys(
        ("dac_macro", "dac_micro", "volt_macro", "volt_micro", "micro_limited"), 0
    )
    failure: str | None = None
    last = n
    for k in range(n):
        x = plant.x
        y = round(x / res) * res if quant_y else x
        fcmd, fu = ctrl.step(refl[k], y, fin[k])
        w, vm, vu = drives.command(y, fcmd, fu, ev)
        imc = gm * vm + i0m + n_im[k] if macro_on else 0.0
        iuc = gu * vu + i0u + n_iu[k] if micro_on else 0.0
        out["f"][k], out["vm"][k], out["vu"][k] = w, vm, vu
        out["x"][k], out["y"][k], out["im"][k], out["iu"][k] = x, y, plant.im, plant.iu
        plant.advance(imc, iuc, n_f[k], ev)
        if not abs(plant.x) < 2.0 * p.stroke:
            failure = (
                f"diverged at t = {(k + 1) * ts:.3f} s: |x| = {abs(plant.x) * 1e3:.3g} mm "
                "beyond the end stops"
            )
            last = k + 1
            break
    return out, ev, failure, last


def _open_loop_input(force_input: Any, ref: FloatArray, coil: str) -> list[float]:
    """The open-loop force sequence [N] as floats, checked against ``reference``."""
    if force_input is None:
        raise ProblemError("force_input: required in 'open_loop' mode")
    fin_arr = as_real_array(force_input, "force_input")
    if fin_arr.shape != ref.shape:
        raise ProblemError(f"force_input: expected finite shape {ref.shape}, got {fin_arr.shape}")
    as_name(coil, "open_loop_coil", ("macro", "micro"))
    return list(fin_arr.tolist())


def _result(
    ref: FloatArray,
    out: dict[str, list[float]],
    ev: dict[str, Any],
    failure: str | None,
    last: int,
    ts: float,
    mode: str,
) -> SimResult:
    """The :class:`SimResult` of the first ``last`` samples, with the saturation verdict."""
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
