"""The C-emission contract (allocator.emit) for every model, compiled and compared.

The truth is the numpy path of :meth:`allocator.Plan.run` (the compiled kernel switched
off), an independent implementation of the same Γ and eq. 16. Every variant's source
compiles on its own (only its own folder on the include path) with
``-std=c99 -Wall -Wextra -Werror -pedantic`` at -O2 and -O3, and its commands equal the
plan's to 1e-12 of the peak current in double. A toy model written here, with its own
emitted Γ (2 wrench components, a 2-coordinate pose), proves the contract generic and
exercises the m ≠ 3 (Cholesky) solve and its singularity test.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from allocator import CommutationScheme, Plan
from allocator.emit import CTarget, EmittableModel, ModelC, generate
from allocator.errors import BackendNotFound, OutOfDomain, ProblemError, SingularProblem
from plants.maglev import compiled
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.harmonic import HarmonicModel
from plants.maglev.model import MaglevModel
from plants.maglev.params import MaglevParameters
from plants.maglev.tabulated import TabulatedModel

needs_cc = pytest.mark.skipif(
    compiled.compiler() is None, reason="no C compiler (cc, gcc, clang): the C is not compiled"
)
RNG = np.random.default_rng(2027)
P = MaglevParameters()
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("COILBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "cb-cache"))


def _harmonic() -> HarmonicModel:
    n = P.n_coils
    amp = np.zeros((n, 3, 2))
    amp[:, 0] = P.k_x * RNG.uniform(0.95, 1.05, (n, 2))
    amp[:, 1:] = P.k_x * RNG.uniform(0.0, 0.08, (n, 2, 2))
    ph = RNG.uniform(-0.2, 0.2, (n, 3, 2))
    return HarmonicModel(P, (1, 3, 5), amp, ph, RNG.normal(0.0, 1e-4, n))


def _models() -> dict[str, object]:
    harm = _harmonic()
    u = np.linspace(-0.1, 0.1, 201)
    return {
        "nominal": MaglevModel(P),
        "calibrated": MaglevModel(P, RNG.normal(0.0, 1.5e-4, P.n_coils)),
        "harmonic": harm,
        "tabulated_per_coil": TabulatedModel.from_model(
            harm, u, np.linspace(0.5e-3, 4e-3, 6), outside="zero"
        ),
        "tabulated_shared_2gaps": TabulatedModel.from_model(
            harm, u, np.array([0.5e-3, 4e-3]), coil=3, outside="error"
        ),
    }


MODELS = _models()
CORR = (RNG.uniform(0.98, 1.02, P.n_coils), RNG.normal(0.0, 0.02, P.n_coils))


def _samples(sch: CommutationScheme, k: int) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = sch.stroke
    x = RNG.uniform(lo, hi, k)
    sw = np.array([sch.alpha_start(a) for a in sch.alphas[1:]])
    x[: sw.size] = sw
    x[sw.size : sw.size + 2] = lo, hi
    theta = np.where(np.arange(k) % 2 == 0, 0.0, RNG.uniform(-2e-3, 2e-3, k))
    poses = np.stack([x, RNG.uniform(1.2e-3, 2.8e-3, k), theta], axis=1)
    w = RNG.uniform([-20.0, -20.0, -0.3], [20.0, 20.0, 0.3], (k, 3))
    return w, poses


def _numpy_plan(model: object, sch: object, **options: object) -> Plan:
    plan = Plan(model, sch, **options)
    plan.compiled = False
    return plan


def _compile_alone(tmp: Path, src, opt: str) -> None:
    """The source compiles on its own: only its folder on the include path, strict flags."""
    folder = tmp / f"{src.real}{opt}"
    folder.mkdir()
    (folder / src.header_name).write_text(src.header)
    c = folder / (src.header_name[:-2] + ".c")
    c.write_text(src.source)
    done = subprocess.run(
        [
            compiled.compiler(),
            *STRICT,
            opt,
            "-I",
            str(folder),
            "-c",
            str(c),
            "-o",
            str(folder / "x.o"),
        ],
        capture_output=True,
        text=True,
        cwd=folder,
    )
    assert done.returncode == 0, done.stderr


@needs_cc
@pytest.mark.parametrize("name", list(MODELS))
def test_every_model_compiles_strictly_and_equals_plan_run(name: str, tmp_path) -> None:
    model = MODELS[name]
    schemes = [CommutationScheme(n, P.coil_pitch, P.n_coils) for n in (5, 6)]
    corr = CORR if name != "nominal" else None
    for real in ("double", "float"):
        src = generate(model, schemes, peak=1e3, correction=corr, real=real)
        for opt in ("-O2", "-O3"):
            _compile_alone(tmp_path, src, opt)
    src = generate(model, schemes, peak=1e3, correction=corr)
    for sch in schemes:
        w, poses = _samples(sch, 20_000)
        ref = _numpy_plan(model, sch, correction=corr).run(w, poses)
        want = ref.currents if ref.commanded is None else ref.commanded
        cmd, status = compiled.CompiledCommutation(src, sch.n_active).run(w, poses, threads=2)
        assert (status == 0).all(), np.unique(status)
        assert np.abs(cmd - want).max() <= 1e-12 * np.abs(want).max(), (name, sch.n_active)


@needs_cc
@pytest.mark.parametrize("name", ["harmonic", "tabulated_per_coil"])
def test_plan_run_takes_the_kernel_of_any_emittable_model(name: str) -> None:
    model = MODELS[name]
    sch = CommutationScheme(5, P.coil_pitch, P.n_coils)
    w, poses = _samples(sch, 5000)
    fast = Plan(model, sch)
    fast.compiled = True
    got = fast.run(w, poses)
    assert fast._kernel is not None  # the compiled kernel answered
    ref = _numpy_plan(model, sch).run(w, poses)
    assert np.abs(got.currents - ref.currents).max() <= 1e-12 * np.abs(ref.currents).max()


@needs_cc
def test_return_codes_nan_inf_stroke_domain_peak_are_documented() -> None:
    act = LinearMaglevActuator()
    sch = act.scheme(5)
    src = generate(act.model, [sch], peak=5.0)
    cc = compiled.CompiledCommutation(src, 5)
    hi = sch.stroke[1]
    zmax = act.model.domain.pz[1]
    cases = [
        ((np.nan, 2e-3, 0.0), (1.0, 1.0, 0.0), 4),  # NaN pose
        ((0.0, 2e-3, 0.0), (np.inf, 1.0, 0.0), 4),  # infinite wrench
        ((hi + 1e-6, 2e-3, 0.0), (1.0, 1.0, 0.0), 1),  # outside the stroke
        ((hi + 1.0, 2 * zmax, 0.0), (1.0, 1.0, 0.0), 4),  # domain before stroke
        ((0.0, -1e-4, 0.0), (1.0, 1.0, 0.0), 4),  # clearance <= 0
        ((0.0, 2e-3, 0.2), (1.0, 1.0, 0.0), 4),  # beyond the angle range
        ((0.0, 2e-3, 0.0), (500.0, 500.0, 0.0), 2),  # above the peak
    ]
    out = np.full(10, 7.0)
    for pose, w, code in cases:
        buf = np.array([*pose, *w])
        assert cc.step_into(buf, out) == code, (pose, w)
        assert (out == 7.0).all()  # untouched unless CB_OK
    with pytest.raises(OutOfDomain):
        cc.commutate((1.0, 1.0, 0.0), (0.0, 2 * zmax, 0.0))
    cmd, status = cc.run(np.array([c[1] for c in cases]), np.array([c[0] for c in cases]))
    assert status.tolist() == [c[2] for c in cases]
    assert np.isnan(cmd).all()  # failed rows are NaN, never a silent number


# ---- a toy model outside plants, exported through the contract ---------------------------


class ToyModel:
    """Γ of a toy actuator: pose (x [m], s [-]), wrench (F1, F2), coil k at c_k:
    Γ = [cos(x − c_k), s · sin(x − c_k)]. Singular at s = 0; its domain is |s| <= 2."""

    n_dof = 2
    pose_size = 2

    def __init__(self, n: int = 6) -> None:
        self.n_coils = n
        self.centres = np.arange(n) * 0.7

    def effectiveness(self, poses: np.ndarray, coils: np.ndarray) -> np.ndarray:
        if not (np.abs(poses[:, 1]) <= 2).all():
            raise OutOfDomain("s: beyond |s| <= 2")
        d = poses[:, :1] - self.centres[coils]
        return np.stack([np.cos(d), poses[:, 1:2] * np.sin(d)], axis=1)

    def emit_c(self, target: CTarget) -> ModelC:
        p, r = target.prefix, target.real
        decls = target.array(f"{p}_c", self.centres)
        dom = f"    return {target.fn('fabs')}(pose[1]) <= {target.lit(2.0)} ? CB_OK : CB_DOMAIN;"
        gam = f"""    int j;
    for (j = 0; j < count; ++j) {{
        const {r} d = pose[0] - {p}_c[coil[j]];
        g[j] = {target.fn("cos")}(d);
        g[count + j] = pose[1] * {target.fn("sin")}(d);
    }}
    return CB_OK;"""
        return ModelC(decls, dom, gam, "a toy model of the contract's test")

    def closed_form_kernel(self, schedule: object, *, build: bool = True) -> object:
        return compiled.closed_form_kernel(self, schedule, build=build)


@needs_cc
def test_a_toy_model_exports_through_the_contract(tmp_path) -> None:
    toy = ToyModel()
    assert isinstance(toy, EmittableModel)
    sch = CommutationScheme(3, 0.7, toy.n_coils)
    src = generate(toy, [sch], peak=1e6)
    for opt in ("-O2", "-O3"):
        _compile_alone(tmp_path, src, opt)
    assert src.n_dof == 2 and src.pose_size == 2 and src.n_coils == 6
    lo, hi = sch.stroke
    k = 5000
    poses = np.stack([RNG.uniform(lo, hi, k), RNG.uniform(0.5, 2.0, k)], axis=1)
    w = RNG.uniform(-1.0, 1.0, (k, 2))
    ref = _numpy_plan(toy, sch).run(w, poses)
    cmd, status = compiled.CompiledCommutation(src, 3).run(w, poses)
    assert (status == 0).all()
    assert np.abs(cmd - ref.currents).max() <= 1e-12 * np.abs(ref.currents).max()
    # KKT of eq. 16 independently: Γ i = w on the active coils
    gam = toy.effectiveness(poses, *[sch.active(poses)[0]])
    act_i = np.take_along_axis(cmd, sch.active(poses)[0], axis=1)
    assert np.abs(np.einsum("kma,ka->km", gam, act_i) - w).max() <= 1e-10
    # the engine's kernel: Plan.run takes it for the toy model too
    fast = Plan(toy, sch)
    fast.compiled = True
    got = fast.run(w, poses)
    assert fast._kernel is not None
    assert np.abs(got.currents - ref.currents).max() <= 1e-12 * np.abs(ref.currents).max()
    cc = compiled.CompiledCommutation(src, 3)
    out = np.full(6, 7.0)
    x = 0.5 * (lo + hi)
    assert cc.step_into(np.array([x, 0.0, 1.0, 1.0]), out) == 3  # singular: s = 0
    assert cc.step_into(np.array([x, 3.0, 1.0, 1.0]), out) == 4  # outside its domain
    assert cc.step_into(np.array([hi + 1.0, 1.0, 1.0, 1.0]), out) == 1  # off the stroke
    assert (out == 7.0).all()
    with pytest.raises(SingularProblem):
        cc.commutate((1.0, 1.0), (x, 0.0))
    with pytest.raises(ProblemError, match="NaN"):
        cc.commutate((1.0, 1.0), (x, np.nan))


def test_the_contract_refuses_what_is_not_emittable() -> None:
    with pytest.raises(ProblemError, match="EmittableModel"):
        generate(object(), [CommutationScheme(5, P.coil_pitch)], peak=1.0)  # type: ignore[arg-type]
    with pytest.raises(ProblemError, match="schedules\\[0\\]"):
        generate(MaglevModel(P), [object()], peak=1.0)
    with pytest.raises(ProblemError, match="10 coils"):
        generate(MaglevModel(P), [CommutationScheme(5, P.coil_pitch, 12)], peak=1.0)


def test_no_compiler_is_a_clear_error_and_the_sources_are_still_written(
    monkeypatch, tmp_path
) -> None:
    from benchmarks.export.generated import generated_part

    monkeypatch.setattr(compiled, "compiler", lambda: None)
    act = LinearMaglevActuator()
    src = generate(act.model, [act.scheme(5)], peak=10.0)
    with pytest.raises(BackendNotFound, match="install one"):
        compiled.CompiledCommutation(src, 5)
    assert compiled.closed_form_kernel(MODELS["harmonic"], act.scheme(5)) is None
    info = generated_part(act, [5], tmp_path, True, model="harmonic")
    assert info["compiled"] is False and "no C compiler" in info["why_not"]
    for f in ("commutation.h", "commutation.c", "commutation_f.h", "commutation_f.c"):
        assert (tmp_path / f).stat().st_size > 0


def test_the_harmonic_fit_recovers_a_known_series() -> None:
    from benchmarks.export.variants import harmonic_fit

    n = P.n_coils
    amp = np.zeros((n, 3, 2))
    amp[:] = [[8.0, 7.5], [0.3, 0.1], [0.05, 0.02]]
    ph = np.zeros_like(amp)
    ph[:] = [[0.01, -0.02], [0.4, -0.3], [2.0, 1.0]]
    truth = HarmonicModel(P, (1, 3, 5), amp, ph)
    u = np.linspace(-0.1, 0.1, 801)
    tab = TabulatedModel.from_model(truth, u, np.linspace(1.5e-3, 2.5e-3, 3), coil=0)
    model, resid = harmonic_fit(tab, np.zeros(n), 0.08)
    assert resid <= 1e-8
    assert np.allclose(model.amplitudes, amp, rtol=1e-7, atol=1e-9)
    wrapped = np.angle(np.exp(1j * (model.phases - ph)))
    assert np.abs(wrapped).max() <= 1e-6


@needs_cc
@pytest.mark.parametrize("name", ["section_v", "fitted"])
def test_coilbench_export_model_writes_that_model(name: str, tmp_path) -> None:
    import json

    from benchmarks.cli import main

    args = ["export", "--quick", "--quiet", "--out", str(tmp_path), "--active", "5"]
    assert main([*args, "--model", name]) == 0
    res = json.loads((tmp_path / "export" / "results.json").read_text())
    g = res["generated_c"]
    assert res["model"]["name"] == g["model"] == name
    assert g["compiled"] and g["equivalence"]["5"]["double"] <= 1e-12
    src = (tmp_path / "export" / "commutation.c").read_text()
    assert "cb_model_coef" in src if name == "fitted" else "cb_model_centre" in src
    # argparse refuses a model it does not know: one line, exit 2 (the CLI's error contract)
    assert main([*args, "--model", "oracle"]) == 2
