"""Dual-coil stage (seed 001): model facts, stability, errors, identification, experiments."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from allocator.errors import AllocatorError, OutOfStroke, ProblemError
from plants.dual_coil.control import (
    PAPER_GAINS,
    ControllerGains,
    check_stable,
    closed_loop_poles,
    plant_polynomials,
    spectral_radius,
)
from plants.dual_coil.params import StageParameters, flexure_stiffness
from plants.dual_coil.sim import simulate
from plants.dual_coil.stage import (
    DualCoilStage,
    ReferenceOutOfRange,
    SampleRateError,
    UnstableLoop,
)


@pytest.fixture(scope="module")
def stage() -> DualCoilStage:
    return DualCoilStage()


# ---- model facts against the paper -----------------------------------------------------
def test_flexure_stiffness_eq3() -> None:
    # eq. 3 with h = 0.4, b = 4, l = 22, l1 = 18 mm, E = 70.6 GPa: 612 N/m, 1836 N/m for three
    assert flexure_stiffness() == pytest.approx(612.0, abs=0.5)
    assert flexure_stiffness(count=3) == pytest.approx(1836.0, abs=1.0)
    # cubic in thickness
    assert flexure_stiffness(thickness=0.8e-3) == pytest.approx(8 * flexure_stiffness())


@pytest.mark.parametrize("field", ["young", "width", "thickness", "length", "length_1"])
def test_flexure_stiffness_rejects_nonpositive(field: str) -> None:
    with pytest.raises(ProblemError, match=field):
        flexure_stiffness(**{field: 0.0})


def test_eq20_transfer_function(stage: DualCoilStage) -> None:
    # X/F = 11.11 / (s² + 110.9 s + 18720): 1/m, c/m, k/m of the paper's m, c, k
    p = stage.params
    assert 1 / p.mass == pytest.approx(11.11, rel=1e-3)
    assert p.damping / p.mass == pytest.approx(110.9, rel=1e-3)
    assert p.stiffness / p.mass == pytest.approx(18720, rel=1e-3)
    assert p.natural_frequency == pytest.approx(21.78, abs=0.01)  # eq. 21


def test_open_loop_resolution_and_limits(stage: DualCoilStage) -> None:
    p = stage.params
    # eq. 12: 1.04 µm (macro) and 20 nm (micro) measured by the paper
    assert p.open_loop_resolution("macro") == pytest.approx(1.04e-6, rel=0.03)
    assert p.open_loop_resolution("micro") == pytest.approx(18.1e-9, rel=0.03)
    # micro: DAC 10 V × 0.1989 A/V − 0.0174 A < 12 V / 4.9 Ω
    assert p.current_limit("micro") == pytest.approx(10 * 0.1989 - 0.0174)
    assert p.coil_cutoff("macro") == pytest.approx(1787, rel=1e-3)  # eq. 14


def test_force_constant_curves_average_to_paper(stage: DualCoilStage) -> None:
    x = np.linspace(-5e-3, 5e-3, 20001)
    for coil, kbar in (("macro", 13.5), ("micro", 0.5)):
        push, pull = stage.k_curve(coil, x, True), stage.k_curve(coil, x, False)
        assert np.mean((push + pull) / 2) == pytest.approx(kbar, rel=1e-3)
        assert np.all(push > pull)
        assert stage.k_model(coil, 1e-3, 1.0) == pytest.approx(
            float(stage.k_curve(coil, np.array([1e-3]), True)[0])
        )
    d0, d1, _ = stage.mismatch("macro")
    assert math.hypot(d0, d1 / math.sqrt(2)) == pytest.approx(stage.params.k_uncertainty)


def test_dac_and_encoder_quantisation(stage: DualCoilStage) -> None:
    lsb = 20.0 / 2**16
    v, sat = stage.dac(1.3 * lsb)
    assert v == pytest.approx(lsb) and not sat
    assert stage.dac(12.0) == (pytest.approx(10.0 - lsb), True)
    assert stage.dac(-12.0) == (pytest.approx(-10.0), True)
    assert stage.encoder(14e-9) == pytest.approx(10e-9)


def test_parameters_validation() -> None:
    with pytest.raises(ProblemError, match=r"StageParameters\.mass"):
        StageParameters(mass=-1.0)
    with pytest.raises(ProblemError, match=r"StageParameters\.dac_bits"):
        StageParameters(dac_bits=16.5)  # type: ignore[arg-type]
    with pytest.raises(ProblemError, match=r"StageParameters\.drive_drop"):
        StageParameters(drive_drop=25.0)
    table = DualCoilStage().table()
    assert all(p.source and p.unit for p in table)
    assert any("[ESTIMATE" in p.source or p.source.startswith("estimate:") for p in table)
    assert any("[DERIVED] fitted:" in p.source for p in table)


# ---- discrete loop stability -------------------------------------------------------------
def test_plant_discretisation_matches_python_control(stage: DualCoilStage) -> None:
    control = pytest.importorskip("control")
    p = stage.params
    wd = 2 * math.pi * p.drive_bandwidth
    sys_c = control.tf([wd], np.polymul([p.mass, p.damping, p.stiffness], [1, wd]))
    sys_d = control.sample_system(sys_c, p.ts, method="zoh")
    num, den = plant_polynomials(stage)
    z = np.exp(1j * 2 * np.pi * np.array([1.0, 20.0, 200.0]) * p.ts)
    ours = np.polyval(num, z) / np.polyval(den, z)
    ref = np.array([complex(sys_d(zz)) for zz in z])
    np.testing.assert_allclose(ours, ref, rtol=1e-6)


def test_paper_gains_stability_findings(stage: DualCoilStage) -> None:
    # the paper's macro PID (error in metres) is stable for Kp 15, 120, 180 at N = 200
    for kp in (15.0, 120.0, 180.0):
        assert spectral_radius(stage, ControllerGains(kp=kp), "macro") < 1.0
        assert spectral_radius(stage, ControllerGains(kp=kp), "macro_micro") < 1.0
        # the paper's micro PI (Kp 2 read as N/N) is not
        assert spectral_radius(stage, PAPER_GAINS.with_(kp=kp), "macro_micro") > 1.0
    assert spectral_radius(stage, PAPER_GAINS, "micro") > 1.0
    # millimetre or micrometre error units are unstable with the paper's numbers
    assert spectral_radius(stage, ControllerGains(error_scale=1e3), "macro") > 1.0
    assert spectral_radius(stage, ControllerGains(error_scale=1e6), "macro") > 1.0
    # poles of conjugate pairs: real polynomial
    poles = closed_loop_poles(stage, ControllerGains(), "macro_micro")
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(poles.conj()), atol=1e-9)


def test_unstable_gains_raise_typed_error(stage: DualCoilStage) -> None:
    with pytest.raises(UnstableLoop, match=r"kp_micro=2.*\|z\| = 1\.0"):
        check_stable(stage, PAPER_GAINS, "macro_micro")
    with pytest.raises(UnstableLoop, match=r"ControllerGains\.n"):
        check_stable(stage, ControllerGains(n=2500.0), "macro")
    with pytest.raises(UnstableLoop, match="error_scale=1000: the macro loop"):
        simulate(stage, np.zeros(10), mode="macro", gains=ControllerGains(error_scale=1e3))
    assert issubclass(UnstableLoop, AllocatorError) and issubclass(UnstableLoop, ValueError)


def test_unchecked_unstable_gains_report_failure(stage: DualCoilStage) -> None:
    t = np.arange(1000) * 1e-3
    sim = simulate(
        stage,
        0.5e-3 * np.sin(2 * np.pi * t),
        mode="macro_micro",
        gains=PAPER_GAINS,
        check_gains=False,
    )
    assert sim.failure is not None and "saturat" in sim.failure
    assert math.isnan(sim.metrics()["rmse_um"])


def test_bad_reference_and_sample_rate(stage: DualCoilStage) -> None:
    with pytest.raises(ReferenceOutOfRange, match=r"5\.1 mm, beyond the ±5 mm"):
        simulate(stage, np.array([0.0, 5.1e-3]), mode="macro")
    assert issubclass(ReferenceOutOfRange, OutOfStroke)
    with pytest.raises(ProblemError, match="NaN"):
        simulate(stage, np.array([0.0, np.nan]), mode="macro")
    with pytest.raises(SampleRateError, match=r"sample_rate: 2000 Hz .*1786\.7"):
        DualCoilStage(StageParameters(sample_rate=2000.0)).check_sample_rate()
    with pytest.raises(ProblemError, match="mode"):
        simulate(stage, np.zeros(3), mode="fast")  # type: ignore[arg-type]
    with pytest.raises(ProblemError, match=r"ControllerGains\.kp"):
        ControllerGains(kp=0.0)


# ---- simulation behaviour ------------------------------------------------------------------
def test_simulation_deterministic_for_a_seed(stage: DualCoilStage) -> None:
    r = 1e-4 * np.sin(2 * np.pi * np.arange(300) * 1e-3)
    a = simulate(stage, r, mode="macro_micro", seed=5)
    b = simulate(stage, r, mode="macro_micro", seed=5)
    c = simulate(stage, r, mode="macro_micro", seed=6)
    np.testing.assert_array_equal(a.position, b.position)
    assert not np.array_equal(a.position, c.position)


def test_open_loop_static_gain(stage: DualCoilStage) -> None:
    # a constant 0.5 N through the inverse blocks settles at F(1 + δ0)/k within the DAC step,
    # the seeded mismatch and the saturation at 37 mA
    n = 1500
    p = stage.params
    sim = simulate(stage, np.zeros(n), mode="open_loop", force_input=np.full(n, 0.5), seed=1)
    x_ss = sim.position[-200:].mean()
    lsb_force = p.dac_lsb * p.g_macro * 13.5
    slack = 3 * p.k_uncertainty + abs(p.k_macro_slope) * 0.1 + p.k_macro_saturation * 0.04**2
    assert x_ss == pytest.approx(
        0.5 * (1.0 + p.k_macro_offset) / p.stiffness, rel=slack + lsb_force / 0.5 + 1e-4
    )


def test_allocation_split_respects_micro_limit() -> None:
    # a micro coil far too weak for the residual must be reported, not silently clipped
    from plants.dual_coil.sim import _make_allocator, _split

    alloc, name = _make_allocator(None)
    iu, limited = _split(alloc, 13.5, 0.5, 0.10, 13.5 * 0.10 + 0.2, 0.1)
    assert limited and abs(iu) <= 0.1 + 1e-9
    iu, limited = _split(alloc, 13.5, 0.5, 0.10, 13.5 * 0.10 + 0.02, 0.1)
    assert not limited and iu == pytest.approx(0.04, abs=1e-6)
    explicit, _ = _make_allocator("explicit")
    assert _split(explicit, 13.5, 0.5, 0.1, 1.37, 0.1) == (pytest.approx(0.04), False)
    assert name in ("daqp", "explicit")


def test_identification_recovers_plant(stage: DualCoilStage) -> None:
    from benchmarks.stage.experiments import identify

    # through a coil whose true K is (1 + δ0) times its F-I curve, the identified plant is
    # the true one divided by (1 + δ0): X/F absorbs the force-constant offset
    p = stage.params
    for coil, d0 in (("macro", p.k_macro_offset), ("micro", p.k_micro_offset)):
        res = identify(stage, quick=True, seed=3, coil=coil)
        for key in ("m_kg", "c_Ns_per_m", "k_N_per_m"):
            expected = res["true"][key] / (1.0 + d0)
            assert res[key] == pytest.approx(expected, rel=0.02), (coil, key, res["error_pct"])


def test_paper_table2_percentages() -> None:
    from benchmarks.stage.experiments import paper_improvements

    assert paper_improvements("sine_0.5mm_1Hz")["printed_mismatch"] == []
    # MAXE 0.510 -> 0.298 is 41.6 %, printed 52.1 %
    p = paper_improvements("sine_0.5mm_5Hz")
    assert "maxe" in p["printed_mismatch"]
    assert p["improvement_from_values_pct"]["maxe"] == pytest.approx(41.57, abs=0.01)
    for name in ("sine_1mm_1Hz", "sine_2.5mm_1Hz", "sine_5mm_1Hz"):
        assert paper_improvements(name)["printed_mismatch"] == ["maxe"]
    assert paper_improvements("sine_0.5mm_10Hz")["printed_mismatch"] == []
    # §5.1: 0.1247 -> 0.0417 µm is 66.6 %, printed as 66 % (truncated, not rounded)
    assert paper_improvements("random_path")["printed_mismatch"] == ["rmse"]


# ---- the subcommand, --quick -------------------------------------------------------------
@pytest.fixture(scope="module")
def quick_results(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from benchmarks.cli import main

    root = tmp_path_factory.mktemp("reports")
    rc = main(["stage", "--quick", "-q", "--out", str(root), "--json", str(root / "all.json")])
    assert rc == 0
    out = root / "stage"
    res = json.loads((out / "results.json").read_text())
    assert (
        json.loads((root / "all.json").read_text())["experiments"].keys()
        == res["experiments"].keys()
    )
    return {"json": res, "out": out}


def test_results_json_keys(quick_results: dict) -> None:
    res = quick_results["json"]
    names = {
        "sine_0.5mm_1Hz",
        "sine_0.5mm_5Hz",
        "sine_0.5mm_10Hz",
        "sine_1mm_1Hz",
        "sine_2.5mm_1Hz",
        "sine_5mm_1Hz",
        "random_path",
        "step_5mm",
    }
    assert set(res["experiments"]) == names
    for e in res["experiments"].values():
        for mode in ("macro", "macro_micro"):
            assert {"rmse_um", "maxe_um", "rmse_encoder_um", "maxe_encoder_um"} <= set(e[mode])
        assert "paper" in e
    assert {"macro", "macro_micro"} <= set(res["resolution_nm"])
    assert {"m_kg", "c_Ns_per_m", "k_N_per_m"} <= set(res["identification"])
    assert {"rmse_um", "maxe_um"} <= set(res["no_force_compensation"])
    assert {"baseline", "all_off", "k_asymmetry", "p_inv_delay"} <= set(res["ablation"]["rows"])
    assert set(res["force_constant_fit"]["theta"]) == set(res["force_constant_fit"]["bounds"])
    assert "stand_in_x5" in res["force_constant_families"]
    assert res["stability"]["max_stable_kp_micro"]["180"] < 2.0
    assert {"version", "git_commit", "seeds", "python", "cpu", "date"} <= set(res["meta"])
    for name in res["plots"]:
        assert (quick_results["out"] / name).stat().st_size > 1000
    assert "Table 2" in (quick_results["out"] / "report.md").read_text()


def test_micro_coil_lowers_every_error(quick_results: dict) -> None:
    for name, e in quick_results["json"]["experiments"].items():
        for mode in ("macro_micro", "allocation"):
            assert e[mode]["rmse_um"] < e["macro"]["rmse_um"], (name, mode)
            assert e[mode]["maxe_um"] < e["macro"]["maxe_um"], (name, mode)


def test_no_force_compensation_orders_of_magnitude(quick_results: dict) -> None:
    nf = quick_results["json"]["no_force_compensation"]
    assert nf["rmse_um"] > 10 * nf["with_compensation"]["rmse_um"]
    assert nf["maxe_um"] > 10 * nf["with_compensation"]["maxe_um"]


def test_resolution_needs_micro_coil(quick_results: dict) -> None:
    r = quick_results["json"]["resolution_nm"]
    assert r["macro"] is None or r["macro"] > 10
    assert r["allocation"] == 10
    assert r["macro_micro"] is not None and r["macro_micro"] <= 20


def test_micro_limit_reported_not_clipped(quick_results: dict) -> None:
    demo = quick_results["json"]["micro_limit_demo"]
    assert demo["hardware"]["micro_limited_samples"] == 0
    assert demo["0.5 mA"]["micro_limited_samples"] > 0
    # the commanded current respects the limit; the true one adds at most the micro DAC
    # step (61 µA) and noise
    assert demo["0.5 mA"]["peak_micro_current_mA"] < 0.5 + 0.07
    assert demo["0.5 mA"]["rmse_um"] > demo["hardware"]["rmse_um"]


def test_input_checks_reported(quick_results: dict) -> None:
    checks = quick_results["json"]["input_checks"]
    assert checks["reference_beyond_stroke"]["error"] == "ReferenceOutOfRange"
    assert checks["paper_micro_gains"]["error"] == "UnstableLoop"
    assert checks["sample_rate_2kHz"]["error"] == "SampleRateError"
    assert "saturat" in checks["paper_micro_gains_unchecked_run"]["failure"]


def test_inlined_true_force_constant_matches_method(stage: DualCoilStage) -> None:
    import math as _m

    from plants.dual_coil.sim import _true_k_constants

    for coil in ("macro", "micro"):
        kb, a, sp, sm, d0, d1, ph, sl, sat = _true_k_constants(stage, coil)
        for x, i in ((-4e-3, 0.3), (1e-3, -0.2), (4.9e-3, 1.0)):
            u = x / stage.params.stroke
            k = kb * (1 - a * u * u) * (sp if i >= 0 else sm)
            k *= 1 + d0 + sl * u + d1 * _m.sin(2 * _m.pi * x / stage.params.k_ripple_period + ph)
            k *= 1 - sat * i * i
            assert k == pytest.approx(stage.k_true(coil, x, i), rel=1e-12)


def _linear_stage() -> DualCoilStage:
    # quantisers, noise and every nonlinearity switched off: the simulated loop is then the
    # linear loop of closed_loop_poles, computed independently by the sub-stepped plant
    return DualCoilStage(
        StageParameters(
            dac_bits=32,
            encoder_resolution=1e-15,
            current_noise_macro=0.0,
            current_noise_micro=0.0,
            force_noise=0.0,
            k_uncertainty=0.0,
            k_macro_curvature=0.0,
            k_macro_asymmetry=0.0,
            k_micro_curvature=0.0,
            k_micro_asymmetry=0.0,
            k_macro_offset=0.0,
            k_macro_slope=0.0,
            k_macro_saturation=0.0,
            k_micro_offset=0.0,
        )
    )


def _decay_rate(e: np.ndarray, a: int, b: int, width: int = 60) -> float:
    return float(
        (np.max(np.abs(e[b : b + width])) / np.max(np.abs(e[a : a + width]))) ** (1.0 / (b - a))
    )


@pytest.mark.parametrize("kp", [15.0, 180.0])
def test_simulated_macro_loop_decays_at_the_pole_rate(kp: float) -> None:
    lin = _linear_stage()
    g = ControllerGains(kp=kp)
    rho = spectral_radius(lin, g, "macro")
    ref = np.full(700, 1e-3)  # large against the 32-bit DAC floor
    ref[:5] = 0.0
    sim = simulate(lin, ref, mode="macro", gains=g)
    assert _decay_rate(sim.error(), 100, 500) == pytest.approx(rho, abs=3e-3)


def test_simulated_paper_micro_gains_grow_at_the_pole_rate() -> None:
    lin = _linear_stage()
    rho = spectral_radius(lin, PAPER_GAINS, "macro_micro")
    assert rho > 1.0
    ref = np.full(400, 1e-9)
    ref[:5] = 0.0
    sim = simulate(lin, ref, mode="macro_micro", gains=PAPER_GAINS, check_gains=False)
    # before the micro DAC saturates the oscillation grows at the unstable pole's rate
    assert _decay_rate(sim.error(), 20, 120, width=20) == pytest.approx(rho, abs=5e-3)
