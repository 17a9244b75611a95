"""The rigid-body geometry that every maglev effectiveness model shares.

Coil ``k`` sits at :math:`c_k` on the stator; the translator's reference point O (the
magnet underside below the centre of mass) is at :math:`(p_x, p_z)` above the coil tops,
rotated by θ about y. A model gives the force on the translator per ampere in the
translator frame, :math:`(F^t_x, F^t_z)`, and its moment :math:`M` about the coil's force
point P_k, ``f = force_depth`` below the coil top, as functions of where P_k lies in the
translator frame,

.. math::

    u_k = \\cos\\theta\\,(c_k - p_x) + \\sin\\theta\\,(p_z + f), \\qquad
    g_k = \\cos\\theta\\,(p_z + f) - \\sin\\theta\\,(c_k - p_x) - f

(:func:`coil_frame`: the coil-local coordinate and the clearance). Rotated back to the
stator frame, :math:`F = R(\\theta) F^t`, acting at P_k, the wrench about the centre of
mass (``com_height`` above O) is (:func:`stage_wrench`)

.. math::

    T_y = M + r_z F_x - r_x F_z, \\qquad
    r_x = c_k - (p_x + \\sin\\theta\\, h), \\quad r_z = -f - (p_z + \\cos\\theta\\, h).

The tilt of the coil inside the field is neglected (second order in θ). Both functions
are elementwise, so they run on numpy arrays (poses (k, 1) against coils (k, a)) and on
Python floats alike. :class:`~plants.maglev.model.MaglevModel`,
:class:`~plants.maglev.harmonic.HarmonicModel`,
:class:`~plants.maglev.tabulated.TabulatedModel` and the true plant
(:class:`~plants.maglev.true.TrueMaglevActuator`) use them: one copy of the geometry.
"""

from __future__ import annotations

from typing import Any

__all__ = ["coil_frame", "stage_wrench"]


def coil_frame(x: Any, z: Any, ct: Any, st: Any, c: Any, f: float) -> tuple[Any, Any]:
    """``(u, gap)`` of the force point of coils at ``c`` [m] in the translator frame.

    ``x, z`` are the pose's :math:`p_x, p_z` [m], ``ct, st`` :math:`\\cos\\theta,
    \\sin\\theta`, ``f`` the force depth [m].

    .. math::

        u = \\cos\\theta\\,(c - p_x) + \\sin\\theta\\,(p_z + f), \\qquad
        g = \\cos\\theta\\,(p_z + f) - \\sin\\theta\\,(c - p_x) - f

    Parameters
    ----------
    x, z : float or ndarray
        :math:`p_x, p_z` [m].
    ct, st : float or ndarray
        :math:`\\cos\\theta, \\sin\\theta`.
    c : float or ndarray
        Coil centres [m].
    f : float
        Force depth [m].

    Returns
    -------
    u, gap : float or ndarray
        The coil-local coordinate and the clearance [m], elementwise.
    """
    dx = c - x
    depth = z + f
    return ct * dx + st * depth, ct * depth - st * dx - f


def stage_wrench(
    ftx: Any, ftz: Any, mom: Any, x: Any, z: Any, ct: Any, st: Any, c: Any, f: float, h: float
) -> tuple[Any, Any, Any]:
    """``(Fx, Fz, Ty)`` on the translator about its centre of mass.

    From the translator-frame force ``(ftx, ftz)`` [N] and the moment ``mom`` [N·m] about
    the force point (``0`` for a point force); ``h`` is the centre-of-mass height [m].

    .. math::

        F = R(\\theta) F^t, \\qquad T_y = M + r_z F_x - r_x F_z, \\qquad
        r_x = c - (p_x + \\sin\\theta\\,h), \\quad r_z = -f - (p_z + \\cos\\theta\\,h)

    Parameters
    ----------
    ftx, ftz : float or ndarray
        Translator-frame force per ampere [N/A].
    mom : float or ndarray
        Moment about the force point per ampere [N·m/A].
    x, z : float or ndarray
        :math:`p_x, p_z` [m].
    ct, st : float or ndarray
        :math:`\\cos\\theta, \\sin\\theta`.
    c : float or ndarray
        Coil centres [m].
    f : float
        Force depth [m].
    h : float
        Centre-of-mass height above O [m].

    Returns
    -------
    fx, fz, ty : float or ndarray
        The stage-frame wrench per ampere [N/A, N/A, N·m/A].
    """
    gx = ct * ftx + st * ftz
    gz = ct * ftz - st * ftx
    gt = (-f - (z + ct * h)) * gx - (c - (x + st * h)) * gz
    return gx, gz, gt + mom
