"""Ablation switches of the dual-coil stage: each removes its own source and nothing else."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants.dual_coil.ablation import (
    PARAM_SWITCHES,
    SIGNAL_SWITCHES,
    SWITCHES,
    Ablation,
    ablated_stage,
)
from plants.dual_coil.params import StageParameters
from plants.dual_coil.sim import simulate
from plants.dual_coil.stage import DualCoilStage

# every source present: the stand-in family has a seeded mismatch, the fitted one δ0, δ1, σ
BASE = StageParameters(
    k_macro_offset=0.01,
    k_macro_slope=-0.005,
    k_macro_saturation=0.01,
    k_micro_offset=0.02,
    k_micro_slope=0.01,
    k_micro_saturation=0.01,
    k_uncertainty=0.001,
)
STAGE = DualCoilStage(BASE, seed=0)
N = 300


def _ref() -> np.ndarray:
    t = np.arange(N) * 1e-3
    return 0.5e-3 * np.sin(2 * np.pi * 5 * t) * np.minimum(1.0, t / 0.1)


def _changed_fields(a: StageParameters, b: StageParameters) -> set[str]:
    return {f.name for f in fields(a) if getattr(a, f.name) != getattr(b, f.name)}


def test_switch_lists_cover_the_dataclass() -> None:
    assert set(SWITCHES) == {f.name for f in fields(Ablation)}
    assert set(PARAM_SWITCHES).isdisjoint(SIGNAL_SWITCHES)


@pytest.mark.parametrize("name", SWITCHES)
def test_each_switch_changes_only_its_own_parameters(name: str) -> None:
    out = ablated_stage(STAGE, Ablation.only(name))
    assert _changed_fields(BASE, out.params) == set(PARAM_SWITCHES.get(name, ()))
    for coil in ("macro", "micro"):
        d0, d1, ph = STAGE.mismatch(coil)
        e0, e1, eph = out.mismatch(coil)
        assert eph == ph
        assert e0 == (0.0 if name == "k_offset" else d0)
        assert e1 == (0.0 if name == "k_position_mismatch" else d1)
    assert STAGE.params == BASE  # the original is untouched


def test_param_switches_zero_their_fields() -> None:
    for name, names in PARAM_SWITCHES.items():
        p = ablated_stage(STAGE, Ablation.only(name)).params
        for f in names:
            expected = {"g_macro": 0.4, "g_micro": 0.2}.get(f, 0.0)
            assert getattr(p, f) == expected, (name, f)


def _run(ablation: Ablation | None, mode: str = "macro_micro"):  # type: ignore[no-untyped-def]
    return simulate(STAGE, _ref(), mode=mode, seed=3, ablation=ablation)  # type: ignore[arg-type]


def _on_grid(v: np.ndarray, lsb: float) -> bool:
    return bool(np.allclose(v / lsb, np.round(v / lsb), atol=1e-6))


def test_dac_switches_act_on_one_coil_only() -> None:
    lsb = BASE.dac_lsb
    base = _run(None)
    assert _on_grid(base.volts_macro, lsb) and _on_grid(base.volts_micro, lsb)
    m = _run(Ablation.only("dac_macro"))
    assert not _on_grid(m.volts_macro, lsb) and _on_grid(m.volts_micro, lsb)
    u = _run(Ablation.only("dac_micro"))
    assert _on_grid(u.volts_macro, lsb) and not _on_grid(u.volts_micro, lsb)


def test_encoder_switch() -> None:
    base = _run(None)
    assert not np.array_equal(base.measured, base.position)
    off = _run(Ablation.only("encoder"))
    assert np.array_equal(off.measured, off.position)
    assert _on_grid(off.volts_macro, BASE.dac_lsb)  # the DACs still quantise


def test_drive_lag_switch_steps_the_current() -> None:
    # without noise, the current equals the DAC set-point from the sample instant on; the
    # 5 kHz lag has relaxed by e^(-31) at the next sample either way, so the lag shows in the
    # trajectory, not in the sampled current
    quiet = DualCoilStage(
        StageParameters(current_noise_macro=0.0, current_noise_micro=0.0, force_noise=0.0)
    )
    ref = _ref()
    base = simulate(quiet, ref, mode="macro", seed=3)
    off = simulate(quiet, ref, mode="macro", seed=3, ablation=Ablation.only("drive_lag"))
    g, i0 = quiet.drive("macro")
    set_b = g * base.volts_macro[:-1] + i0
    set_o = g * off.volts_macro[:-1] + i0
    assert np.max(np.abs(off.current_macro[1:] - set_o)) < 1e-12
    assert np.max(np.abs(base.current_macro[1:] - set_b)) < 1e-9
    assert not np.array_equal(base.position, off.position)


def test_voltage_limit_switch() -> None:
    # a 12 V supply (4 V above the drop) makes the 5 mm 5 Hz reference slew-limited
    st = DualCoilStage(StageParameters(supply_macro=12.0, supply_micro=12.0))
    t = np.arange(400) * 1e-3
    ref = 4e-3 * np.sin(2 * np.pi * 5 * t) * np.minimum(1.0, t / 0.1)
    base = simulate(st, ref, mode="macro", seed=3, check_gains=False)
    off = simulate(
        st, ref, mode="macro", seed=3, check_gains=False, ablation=Ablation.only("voltage_limit")
    )
    assert base.events["volt_macro"] > 0
    assert off.events["volt_macro"] == 0


def test_p_inv_delay_switch_leaves_the_macro_loop_alone() -> None:
    a = _run(None, "macro")
    b = _run(Ablation.only("p_inv_delay"), "macro")
    assert np.array_equal(a.position, b.position)
    c = _run(None)
    d = _run(Ablation.only("p_inv_delay"))
    assert not np.array_equal(c.position, d.position)


def test_noise_switches_change_only_their_noise() -> None:
    for name, field in (
        ("noise_macro", "current_noise_macro"),
        ("noise_micro", "current_noise_micro"),
        ("noise_force", "force_noise"),
    ):
        st = ablated_stage(STAGE, Ablation.only(name))
        assert getattr(st.params, field) == 0.0
        assert _changed_fields(BASE, st.params) == {field}


def test_ablation_rejects_bad_input() -> None:
    with pytest.raises(ProblemError, match="unknown switch"):
        Ablation.only("thermal")
    with pytest.raises(ProblemError, match=r"Ablation\.encoder"):
        Ablation(encoder=1)  # type: ignore[arg-type]
    with pytest.raises(ProblemError, match="ablation"):
        simulate(STAGE, _ref(), mode="macro", ablation="encoder")  # type: ignore[arg-type]
