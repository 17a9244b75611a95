"""The commutation models ``coilbench export --model`` writes as C.

* ``nominal``: the first-harmonic model of seed 000 (eqs. 3-6), nominal coil centres;
* ``section_v``: that model at the coil centres of the section V calibration, with its
  amplifier-offset correction (the ``section_v`` model of ``coilbench commutation``);
* ``fitted``: the shared-profile map identified from the single-coil load-cell sweeps,
  with its amplifier correction (the ``fitted`` model of ``coilbench commutation``): a
  :class:`~plants.maglev.tabulated.TabulatedModel`, its spline coefficients in the C;
* ``harmonic``: a :class:`~plants.maglev.harmonic.HarmonicModel` of orders 1, 3, 5 at
  the fitted map's coil centres, its amplitudes and phases the least-squares fit of the
  fitted map's profile over the coordinates the 5-coil scheme's active coils see
  (|u| <= 2.5 pitches: beyond, the finite magnet array's field falls off, which a periodic
  series does not represent), at the map's
  clearances (each order decays as :math:`e^{-n\\lambda g}`, so the fit is linear); the
  fitted map's correction. Its residual against the map is reported.

Section V and the fit come from the same calibration run as ``coilbench commutation``
(the plant draw and the seeds of :data:`benchmarks.commutation.true.SEEDS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.harmonic import HarmonicModel
from plants.maglev.model import MaglevModel
from plants.maglev.tabulated import TabulatedModel

__all__ = ["EXPORT_MODELS", "Variant", "harmonic_fit", "variant"]

EXPORT_MODELS = ("nominal", "section_v", "fitted", "harmonic")
HARMONIC_ORDERS = (1, 3, 5)


@dataclass(frozen=True)
class Variant:
    """One exportable model: the model, its amplifier correction and a description."""

    name: str
    model: Any
    correction: tuple[FloatArray, FloatArray] | None
    describe: str
    info: dict[str, Any]


def harmonic_fit(
    fit: TabulatedModel, offsets: FloatArray, span: float
) -> tuple[HarmonicModel, float]:
    """The odd-harmonic model closest (least squares) to the map ``fit`` over |u| <= span.

    Per order n and component, :math:`F = e^{-n\\lambda g}(a\\sin n\\lambda u + b\\cos n
    \\lambda u)`, linear in (a, b), fitted at the map's clearance nodes; the amplitude is
    :math:`\\sqrt{a^2+b^2}` and the phase :math:`\\operatorname{atan2}(b, a)` (signs as in
    :class:`~plants.maglev.harmonic.HarmonicModel`). Returns the model (the same profile
    for every coil, at the coil centres ``nominal + offsets``) and the largest residual
    over the fitted points as a fraction of the map's largest force.
    """
    p = fit.params
    lam = np.pi / p.tau_n
    u = fit.u[np.abs(fit.u) <= span]
    if u.size < 4 * len(HARMONIC_ORDERS):
        raise ProblemError(f"span: {span} m covers too few map nodes for the harmonic fit")
    gu, gg = np.meshgrid(u, fit.gaps)  # (gaps, u)
    vals = fit.lookup(gu, gg, np.zeros(gu.shape, dtype=np.intp))  # (3, gaps, u)
    cols = []
    for o in HARMONIC_ORDERS:
        e = np.exp(-o * lam * gg)
        cols += [e * np.sin(o * lam * gu), e * np.cos(o * lam * gu)]
    basis = np.stack([c.ravel() for c in cols], axis=1)
    amp = np.zeros((p.n_coils, len(HARMONIC_ORDERS), 2))
    ph = np.zeros_like(amp)
    worst = 0.0
    for comp in (0, 1):
        coef, *_ = np.linalg.lstsq(basis, vals[comp].ravel(), rcond=None)
        worst = max(worst, float(np.abs(basis @ coef - vals[comp].ravel()).max()))
        for j in range(len(HARMONIC_ORDERS)):
            a, b = coef[2 * j], coef[2 * j + 1]
            if comp == 0:  # F_x = -A sin(θ + φ) = -A (cos φ sin θ + sin φ cos θ)
                amp[:, j, 0], ph[:, j, 0] = np.hypot(a, b), np.arctan2(-b, -a)
            else:  # F_z = A cos(θ + φ) = A (cos φ cos θ − sin φ sin θ)
                amp[:, j, 1], ph[:, j, 1] = np.hypot(a, b), np.arctan2(-a, b)
    model = HarmonicModel(p, HARMONIC_ORDERS, amp, ph, offsets)
    return model, worst / float(np.abs(vals[:2]).max())


def variant(act: LinearMaglevActuator, name: str) -> Variant:
    """Build the export model ``name`` (one of :data:`EXPORT_MODELS`)."""
    if name not in EXPORT_MODELS:
        raise ProblemError(f"--model: expected one of {EXPORT_MODELS}, got {name!r}")
    if name == "nominal":
        return Variant(name, act.model, None, "the nominal first-harmonic model (eqs. 3-6)", {})
    from plants.maglev.true import TrueMaglevActuator

    from ..commutation.models import Commutations
    from ..commutation.true import SEEDS

    plant = TrueMaglevActuator(seed=SEEDS["tolerances"])
    com = Commutations.build(
        act,
        plant,
        calibration_seed=SEEDS["load_cell_noise"],
        fit_seed=SEEDS["fit_load_cell"],
        oracle=False,
    )
    n = act.n_coils
    cal = com.calibration
    if name == "section_v":
        model = MaglevModel(act.params, cal.coil_offsets)
        corr = (np.ones(n), np.asarray(cal.offset_correction, dtype=np.float64))
        return Variant(
            name, model, corr, "section V calibration: calibrated coil centres and offsets", {}
        )
    fit = com.fit
    if name == "fitted":
        m = fit.model
        return Variant(
            name,
            m,
            fit.correction,
            f"fitted map from the load-cell sweeps ({m.u.size} x {m.gaps.size} nodes)",
            {"map_nodes": int(m.u.size * m.gaps.size), "coefficients": int(m._coef.size)},
        )
    # the 5-coil scheme's active coils sit within 2.5 pitches of px; beyond, the map's
    # field falls off at the magnet array's ends, which no periodic series represents
    # (measured here: residual 1.9 % of the peak force at 2.5 pitches, 11 % at 3, 39 % at 3.5)
    span = 2.5 * act.params.coil_pitch
    harm, resid = harmonic_fit(fit.model, fit.model.coil_offsets, span)
    return Variant(
        name,
        harm,
        fit.correction,
        f"harmonic model (orders {HARMONIC_ORDERS}) fitted to the fitted map, at "
        "the fitted map's coil centres",
        {"orders": list(HARMONIC_ORDERS), "fit_residual_of_peak_force": resid},
    )
