"""The first-harmonic moving-magnet physics both maglev actuators share (seed 000, eqs. 1-5).

A 2-D quasi-Halbach array rotated 45° to the coils has, to its first harmonic, in coil
axes and in the translator frame (origin at the reference point on the magnet face, ζ
the height, negative below the face),

.. math::

    B_z = \\tfrac{B_z^{eff}}{2} e^{\\lambda\\zeta}
          \\left(\\cos\\lambda\\xi + \\cos\\lambda\\eta\\right), \\quad
    B_x = -\\tfrac{B_z^{eff}}{2} e^{\\lambda\\zeta} \\sin\\lambda\\xi, \\quad
    B_y = -\\tfrac{B_z^{eff}}{2} e^{\\lambda\\zeta} \\sin\\lambda\\eta,

:math:`\\lambda = \\pi/\\tau_n`, :math:`\\tau_n = \\tau/\\sqrt2` (the 45° rotation turns
:math:`\\cos(\\pi x_m/\\tau)\\cos(\\pi y_m/\\tau)` into the sum of two coil-axis waves), so
:math:`B_{xy} = B_z/\\sqrt2` exactly for a pure first harmonic. A coil of ``N`` turns
whose long sides (:math:`4\\tau_n` long, :math:`\\tau_n` apart, bundles as filaments)
run across one wave sees, per ampere, the force on the translator

.. math::

    F_{\\parallel} = -K e^{-\\lambda g}\\sin(\\pi u/\\tau_n), \\qquad
    F_z = K_z e^{-\\lambda g}\\cos(\\pi u/\\tau_n),

with :math:`u` the coil's offset from the reference point along the wave (coil minus
translator) and :math:`g` its gap, :math:`K = 4NB_z\\tau_n`,
:math:`K_z = 4\\sqrt2 NB_{xy}\\tau_n` (:func:`wave_force`). The other wave integrates to
zero along the long sides but leaves the intrinsic torque about the coil centre of its
end bundles, :math:`K_t = 2\\sqrt2 NB_{xy}\\tau_n^2` (:func:`force_constants`). Any
amplitude factor (bundle factor, coil-height average) is in the effective :math:`B`, so
it scales all three constants alike. The back-EMF follows by reciprocity from the same
Γ (:func:`allocator.limits.back_emf`), and the pose geometry of each actuator maps its
pose to :math:`(u, g)`: :mod:`plants.maglev.geometry` for the 3-DOF linear actuator (one
row of coils, rotation about y), :mod:`plants.maglev.planar.model` for the 6-DOF planar
one (the same frame in 3-D: at :math:`r_x = r_z = 0` and a coil at depth ``f`` it is the
linear actuator's :func:`~plants.maglev.geometry.coil_frame`, tested equal).

Both functions are elementwise: numpy arrays and Python floats alike.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["end_torque", "force_constants", "wave_force"]


def force_constants(
    turns: float, b_z: float, b_xy: float, tau_n: float
) -> tuple[float, float, float]:
    """``(K, K_z, K_t)`` at zero gap: :math:`4NB_z\\tau_n` [N/A], :math:`4\\sqrt2 NB_{xy}
    \\tau_n` [N/A] and :math:`2\\sqrt2 NB_{xy}\\tau_n^2` [N·m/A] (seed 000, eqs. 3-4).

    Parameters
    ----------
    turns : float
        :math:`N`, turns per coil.
    b_z, b_xy : float
        First-harmonic flux densities [T].
    tau_n : float
        Magnet pole pitch :math:`\\tau_n` [m].

    Returns
    -------
    K, K_z, K_t : float
    """
    return (
        4.0 * turns * b_z * tau_n,
        4.0 * math.sqrt(2.0) * turns * b_xy * tau_n,
        2.0 * math.sqrt(2.0) * turns * b_xy * tau_n * tau_n,
    )


def wave_force(
    u: Any,
    gap: Any,
    k: float,
    k_z: float,
    lam: float,
    k_phase: float,
    sin: Any,
    cos: Any,
    exp: Any,
) -> tuple[Any, Any]:
    """``(F_par, F_z)`` per ampere on the translator of coils at offset ``u`` and gap ``gap``.

    :math:`F_\\parallel = -K e^{-\\lambda g}\\sin(k_\\varphi u)`,
    :math:`F_z = K_z e^{-\\lambda g}\\cos(k_\\varphi u)`, :math:`k_\\varphi = \\pi/\\tau_n`;
    ``sin, cos, exp`` from :mod:`math` (floats) or numpy (arrays).

    Parameters
    ----------
    u : float or ndarray
        Offset along the array [m].
    gap : float or ndarray
        Clearance [m].
    k, k_z : float
        :math:`K, K_z` [N/A].
    lam : float
        :math:`\\lambda` [1/m].
    k_phase : float
        :math:`k_\\varphi` [1/m].

    sin, cos, exp : callable
        From :mod:`math` (floats) or numpy (arrays).

    Returns
    -------
    f_par, f_z : float or ndarray
        [N/A].
    """
    decay = exp(-lam * gap)
    phase = k_phase * u
    return -k * decay * sin(phase), k_z * decay * cos(phase)


def end_torque(v: Any, gap: Any, k_t: float, lam: float, k_phase: float, sin: Any, exp: Any) -> Any:
    """The intrinsic torque per ampere on the translator about the coil's long axis.

    :math:`T = K_t e^{-\\lambda g}\\sin(k_\\varphi v)` with ``v`` the coil's offset from
    the reference point along its long sides (coil minus translator): the couple of the
    end bundles' vertical forces, :math:`\\pm 2\\tau_n` from the coil centre.

    Parameters
    ----------
    v : float or ndarray
        Offset along the coil's long sides [m].
    gap : float or ndarray
        Clearance [m].
    k_t : float
        :math:`K_t` [N·m/A].
    lam : float
        :math:`\\lambda` [1/m].
    k_phase : float
        :math:`k_\\varphi = \\pi/\\tau_n` [1/m].
    sin, exp : callable
        From :mod:`math` (floats) or numpy (arrays).

    Returns
    -------
    float or ndarray
        :math:`T` [N·m/A].
    """
    return k_t * exp(-lam * gap) * sin(k_phase * v)
