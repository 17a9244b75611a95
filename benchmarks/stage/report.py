"""``report.md`` of ``coilbench stage``: paper vs ours, one function per section.

The tables come from :mod:`~benchmarks.stage.report_tables`; :func:`report_md` joins the
sections in order.
"""

from __future__ import annotations

from typing import Any

from plants._params import markdown_table
from plants.dual_coil.stage import DualCoilStage

from ..report import md_figures
from . import report_causes as rc
from . import report_tables as tb

__all__ = ["report_md"]


def _intro(results: dict[str, Any], stage: DualCoilStage) -> str:
    """Title, the simulated stage, the run size, the modes and the split's backend."""
    exps = results["experiments"]
    mode = "`--quick` (short records, one resolution seed)" if results["quick"] else "default size"
    return f"""# Dual-coil (macro–micro) stage of seed 001

Simulated CEDAPS: mass-spring-damper m = {stage.params.mass} kg, c = {stage.params.damping} N·s/m,
k = {stage.params.stiffness} N/m (eq. 20), macro and micro coils with position- and direction-dependent
force constants (the family fitted to Table 2 and Fig. 6, `plants/dual_coil/k_fit.json`), 16-bit ±10 V DACs, drives of eqs. 15-16 with
5 kHz bandwidth and supply limits, 10 nm encoder, 1 kHz control. Run at {mode}. Errors are
`r − x` on the **true** position (the encoder-based figures, what the paper could measure, are
listed below). Modes: *macro only* (micro drive off), *macro + micro* = the paper's scheme
(micro PI force loop on F_cmd − P⁻¹y), *allocation* = the project's split (demand on Γ = [K_M, K_µ];
macro current on its DAC grid, micro coil the remainder within its current limit, solved by
`allocator` with backend `{exps["sine_0.5mm_1Hz"]["allocation"]["events"]["allocator_backend"]}`).
See docs/stage.md for the model and every choice."""


def _table2_section(results: dict[str, Any]) -> str:
    """Table 2 (random path): paper against ours, the printed-percentage note, encoder errors."""
    exps = results["experiments"]
    return f"""## Table 2, random path: paper vs ours (RMSE / MAXE in µm)

{tb.table2(exps)}

"printed % off": the printed percentage lies outside what the paper's own values allow after
rounding (each value ± half a unit of its last digit, the percentage ± 0.05). §5.1 quotes a
41-80 % MAXE reduction, which matches the values (41.6-80.3 %) rather than the printed
percentages (51.6-70.3 %). Fig. 6 gives 0.058 / 0.136 µm for the same experiment as Table 2's
2.5 mm row (0.066 / 0.188 µm).

Encoder-based errors (µm, RMSE / MAXE):

{tb.encoder_table(exps)}"""


def _step_section(results: dict[str, Any]) -> str:
    """The 5 mm step (Fig. 12), the hardware events, and the split's micro current limit."""
    exps = results["experiments"]
    return f"""## 5 mm step along the 0.0625 m/s ramp (Fig. 12)

Scored on the hold from 0.5 s after the ramp ends (the micro PI recovers from the ramp, where
its DAC saturates for a few samples); the ramp itself is dominated by the 1.5-sample lag of the
backward-difference feed-forward (≈ 0.0625 m/s × 1.5 ms ≈ 94 µm).

{tb.step_table(exps["step_5mm"])}

Hardware events per run (DAC saturation / drive voltage limit / micro limit in the split):

{tb.events_table(exps)}

The split's micro current limit at work (sine 0.5 mm 1 Hz; the allocator returns `wrench_limited`
when the residual of the macro DAC grid needs more micro current than allowed; those samples are
counted, and the commanded micro current stays inside the limit; the peak below is the true drive
current, which adds the micro DAC step of 61 µA and the drive noise):

{tb.micro_limit_table(results["micro_limit_demo"])}"""


def _no_force_compensation_section(results: dict[str, Any]) -> str:
    """Fig. 6: the Force-to-Current blocks removed, and the ratio without / with them."""
    nf = results["no_force_compensation"]
    return f"""## Removing the Force-to-Current blocks (Fig. 6)

{tb.no_force_compensation_table(nf)}

Ratio without / with the F-I blocks: RMSE {nf["ratio_rmse"]:.0f}×, MAXE {nf["ratio_maxe"]:.0f}× (paper 138× and 183×)."""


def _resolution_section(results: dict[str, Any]) -> str:
    """Fig. 13: the resolution criterion, per seed and mode, and the main seed's detail."""
    res = results["resolution"]
    return f"""## Closed-loop resolution (Fig. 13)

Criterion: {res["criterion"]}. Resolution [nm] (None: not even 100 nm):

{tb.resolution_table(res)}

Detail (seed of the main run):

{tb.resolution_detail_table(res)}"""


def _identification_section(results: dict[str, Any], stage: DualCoilStage) -> str:
    """Section 4.1 (eq. 20): the swept-sine identification against plant and paper."""
    return f"""## Identification (section 4.1, eq. 20)

0.1 N logarithmic swept sine through the F-I and C-V blocks, open loop; ARX fit of the exact ZOH
structure mapped to continuous m, c, k.

{tb.identification_table(results["identification"], stage)}"""


def _stability_section(results: dict[str, Any]) -> str:
    """Pole moduli of the paper's gains in our discrete loop, margins, micro gain, N."""
    stab = results["stability"]
    return f"""## Stability of the paper's gains in our discrete loop

Linearised loop (inverse blocks exact, quantisers removed), ZOH plant with the 5 kHz drive lag,
largest modulus of the closed-loop poles (stable below 1). N = 200 1/s:

{tb.stability_n200_table(stab)}

Derivative filter N (error in metres):

{tb.stability_n_table(stab)}

Micro PI loop alone:

{tb.micro_alone_table(stab)}

Macro loop margins (python-control, ours N = 200):

{tb.stability_margins_table(stab)}

Micro PI gain (paper scheme; Ki 18):

{tb.micro_gain_table(results.get("micro_gain_sensitivity") or {})}

Tracking sensitivity to N:

{tb.n_sensitivity_table(results["derivative_filter_sensitivity"])}"""


def _causes_section(results: dict[str, Any]) -> str:
    """The error budget of Table 2 (ablation), the micro gains, the fitted family, the split."""
    abl = results["ablation"]
    fit = results["force_constant_fit"]
    fam = results["force_constant_families"]["stand_in_x5"]
    exps = results["experiments"]
    return f"""## Against issue 29's criteria (encoder RMSE)

{rc.criteria_table(exps, results["no_force_compensation"])}

## Why Table 2 misses: the error budget

Encoder RMSE [µm] of each Table 2 row, macro / macro + micro, with one source removed at a time
(`plants.dual_coil.ablation`; the Fig. 6 column is macro + micro without the F-I blocks, RMSE /
MAXE). The last row removes every source at once: what remains is the linear loop's own tracking
error (the 1.5-sample lag of the backward-difference feed-forward through the ZOH, rejected by the
PID and, with the micro coil, by the micro loop), a floor no force-constant model can lower.
The P⁻¹ row delays F_cmd by the 1.5 samples P⁻¹y lags: the unaligned comparison is what makes the
micro loop a phase lead on the tracking error, so aligning it multiplies the macro + micro error.

{rc.ablation_table(abl)}

The micro PI gain, varied (ρ: largest closed-loop pole modulus; ≥ 1 unstable, the run fails):

{rc.micro_gain_ablation_table(abl)}

## The paper's micro gains (Kpµ = 2, Kiµ = 18) in a 1 kHz loop

With the mass alone and no lag, P⁻¹G(e^jθ) = cos(θ/2)·e^(−1.5jθ): its phase reaches −180° at
θ = 2π/3 (333 Hz) with modulus 1/2, so **Kpµ = 2 N/N is exactly the stability limit of the ideal
loop**, and every other term lowers the margin:

{rc.micro_margin_table(results["stability"])}

The paper's 1 Hz macro + micro rows sit near the linear floor of a micro gain close to the Kp 15
loop's limit (the same gain makes the Kp 180 loop of the 10 Hz row unstable, limit above):

{rc.floor_table(abl)}

No delay, unit or discretisation in the paper's text makes 2 N/N stable: P⁻¹ must be causal in
y (a backward second difference: 1 sample, plus the ZOH's half sample), §3.1 fixes the 1 kHz rate
and the 5 kHz drive. We keep Kpµ = 1 N/N = the paper's 2 read as A/N times K̄µ = 0.5 N/A.

## The force-constant family, fitted

Family and fit: `benchmarks/stage/fit.py` (record `plants/dual_coil/k_fit.json`, reproduced by
`python -m benchmarks.stage.fit`). Weighted least squares on ln(ours/paper) of Table 2 (encoder
RMSE weight 1, MAXE 0.5), Fig. 6 (8.01 / 24.88 µm) and the true K averages (13.5 / 0.5 N/A);
Figs. 2 and 5's text as the lower bounds a, s ≥ 0.02, σ ≥ 0. Cost {fit["cost"]:.4f}.

{rc.fit_table(fit)}

Each residual:

{rc.residual_table(fit)}

The cost with one parameter at a bound:

{rc.profile_table(fit)}

Encoder RMSE [µm] with the fitted family (the default) and the previous curves (`stand_in_x5`):

{rc.family_table(fam, exps, results["no_force_compensation"])}

## The allocation split against the paper's scheme (encoder RMSE / MAXE, µm)

{rc.split_table(exps)}"""


def _sensitivity_section(results: dict[str, Any]) -> str:
    """Tracking and resolution with the estimated parameters changed."""
    return f"""## Sensitivity to the estimated parameters

{tb.model_sensitivity_text(results.get("model_sensitivity") or {})}"""


def _input_checks_section(results: dict[str, Any]) -> str:
    """The bad inputs and how they are refused."""
    return f"""## Bad inputs

{tb.input_checks_table(results["input_checks"])}"""


def _parameters_section(stage: DualCoilStage) -> str:
    """The stage's parameter table."""
    return f"""## Parameters

{markdown_table(stage.table())}"""


def _plots_section(pngs: list[str]) -> str:
    """The PNGs."""
    return f"""## Plots

{md_figures(pngs)}"""


def report_md(results: dict[str, Any], stage: DualCoilStage, pngs: list[str]) -> str:
    """The Markdown report."""
    sections = [
        _intro(results, stage),
        _table2_section(results),
        _step_section(results),
        _no_force_compensation_section(results),
        _resolution_section(results),
        _identification_section(results, stage),
        _stability_section(results),
        _causes_section(results),
        _sensitivity_section(results),
        _input_checks_section(results),
        _parameters_section(stage),
        _plots_section(pngs),
    ]
    return "\n\n".join(sections) + "\n"
