"""Error sources of the dual-coil stage that can be switched off one at a time.

An :class:`Ablation` names the sources to remove from one run of
:func:`plants.dual_coil.sim.simulate`. Each switch removes exactly one source; the
parameter-level switches act through :func:`ablated_stage` (a copy of the stage with the
named parameters changed), the signal-level ones inside the simulation loop:

==========================  ===================================================================
switch                      what is removed
==========================  ===================================================================
``k_offset``                the offset δ0 of the true K against the F-I curve (both coils, and
                            the seeded offset of the stand-in family)
``k_position_mismatch``     the position-dependent part of that mismatch (δ1 and the seeded
                            ripple)
``k_curvature``             the position dependence of the curves themselves (a = 0 in plant and
                            F-I block)
``k_asymmetry``             push/pull asymmetry, the paper's force "hysteresis" (s = 0 in plant
                            and F-I block)
``k_saturation``            saturation of the true K with the current (σ = 0)
``drive_nonlinearity``      eqs. 15-16 replaced by the ideal 0.4 / 0.2 A/V drives without offset
                            (in the drives and in the C-V blocks)
``drive_lag``               the first-order 5 kHz current loop (the current steps at the sample)
``voltage_limit``           the supply limit of the drives
``dac_macro``, ``dac_micro``  the DAC quantisation of one coil (d1, d5)
``encoder``                 the 10 nm encoder quantisation
``noise_macro``,            the drive current noise d2, d6 and the mechanical force noise d4
``noise_micro``,
``noise_force``
``p_inv_delay``             the 1.5-sample lag between F_cmd and P⁻¹y in the micro comparison
                            (F_cmd is delayed to (F_cmd,k−1 + F_cmd,k−2)/2, the force P⁻¹y_k
                            estimates)
==========================  ===================================================================
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, fields

from allocator.errors import ProblemError

from .stage import COILS, DualCoilStage, _Mismatch

__all__ = ["PARAM_SWITCHES", "SIGNAL_SWITCHES", "SWITCHES", "Ablation", "ablated_stage"]

#: Switches that act on parameters, and the StageParameters fields each one may change.
PARAM_SWITCHES: dict[str, tuple[str, ...]] = {
    "k_offset": ("k_macro_offset", "k_micro_offset"),
    "k_position_mismatch": ("k_macro_slope", "k_micro_slope"),
    "k_curvature": ("k_macro_curvature", "k_micro_curvature"),
    "k_asymmetry": ("k_macro_asymmetry", "k_micro_asymmetry"),
    "k_saturation": ("k_macro_saturation", "k_micro_saturation"),
    "drive_nonlinearity": ("g_macro", "i0_macro", "g_micro", "i0_micro"),
    "noise_macro": ("current_noise_macro",),
    "noise_micro": ("current_noise_micro",),
    "noise_force": ("force_noise",),
}
#: Switches that act inside the simulation loop.
SIGNAL_SWITCHES = ("drive_lag", "voltage_limit", "dac_macro", "dac_micro", "encoder", "p_inv_delay")
SWITCHES = tuple(PARAM_SWITCHES) + SIGNAL_SWITCHES
#: Ideal drives of §3.2: 0.4 A/V (macro) and 0.2 A/V (micro), no zero offset.
_IDEAL_DRIVES = {"g_macro": 0.4, "i0_macro": 0.0, "g_micro": 0.2, "i0_micro": 0.0}


@dataclass(frozen=True)
class Ablation:
    """Error sources to switch off (``True`` removes the source); see the module table.

    Attributes
    ----------
    k_offset, k_position_mismatch, k_curvature, k_asymmetry, k_saturation : bool
        Force-constant error sources (the module's table).
    drive_nonlinearity, noise_macro, noise_micro, noise_force : bool
        Drive and noise sources.
    drive_lag, voltage_limit, dac_macro, dac_micro, encoder, p_inv_delay : bool
        Signal-chain sources, switched in :func:`plants.dual_coil.sim.simulate`.
    """

    k_offset: bool = False
    k_position_mismatch: bool = False
    k_curvature: bool = False
    k_asymmetry: bool = False
    k_saturation: bool = False
    drive_nonlinearity: bool = False
    noise_macro: bool = False
    noise_micro: bool = False
    noise_force: bool = False
    drive_lag: bool = False
    voltage_limit: bool = False
    dac_macro: bool = False
    dac_micro: bool = False
    encoder: bool = False
    p_inv_delay: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            if not isinstance(getattr(self, f.name), bool):
                raise ProblemError(
                    f"Ablation.{f.name}: expected a bool, got {getattr(self, f.name)!r}"
                )

    @classmethod
    def only(cls, *names: str) -> Ablation:
        """An ablation with the named switches on; unknown names raise ProblemError.

        Parameters
        ----------
        *names : str
            Switch names (:data:`SWITCHES`).

        Returns
        -------
        Ablation

        Raises
        ------
        ProblemError
            An unknown name.
        """
        for name in names:
            if name not in SWITCHES:
                raise ProblemError(
                    f"Ablation: unknown switch {name!r}; known: {', '.join(SWITCHES)}"
                )
        return cls(**{name: True for name in names})

    @property
    def active(self) -> tuple[str, ...]:
        """Names of the switches that are on."""
        return tuple(f.name for f in fields(self) if getattr(self, f.name))


def ablated_stage(stage: DualCoilStage, ablation: Ablation) -> DualCoilStage:
    """A copy of ``stage`` with the parameter-level sources of ``ablation`` removed.

    The seeded mismatch of the stand-in family is kept, except its offset (``k_offset``)
    or its ripple (``k_position_mismatch``).

    Parameters
    ----------
    stage : DualCoilStage
    ablation : Ablation

    Returns
    -------
    DualCoilStage

    Raises
    ------
    ProblemError
        ``stage`` or ``ablation`` of the wrong type.
    """
    if not isinstance(stage, DualCoilStage):
        raise ProblemError(f"stage: expected DualCoilStage, got {type(stage).__name__}")
    if not isinstance(ablation, Ablation):
        raise ProblemError(f"ablation: expected Ablation, got {type(ablation).__name__}")
    changes: dict[str, float] = {}
    for name in ablation.active:
        for field in PARAM_SWITCHES.get(name, ()):
            changes[field] = _IDEAL_DRIVES.get(field, 0.0)
    out = copy.copy(stage)
    if changes:
        out.params = stage.params.with_(**changes)
    mism = dict(stage._mismatch)
    for coil in COILS:
        mm = mism[coil]
        mism[coil] = _Mismatch(
            0.0 if ablation.k_offset else mm.offset,
            0.0 if ablation.k_position_mismatch else mm.ripple,
            mm.phase,
        )
    out._mismatch = mism
    return out
