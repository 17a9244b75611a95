"""What the allocator knows of a plant: an effectiveness model and a coil schedule.

Two protocols (structural, :class:`typing.Protocol`) are all that :class:`allocator.Plan`
needs:

* an **effectiveness model** maps ``k`` poses (k, p) and coil indices (k, a) to
  :math:`\\Gamma` (k, m, a), the wrench per ampere of those coils at those poses;
* a **coil schedule** says, per pose, which ``a = n_active`` coils are energised and
  with which weights :math:`d \\in [0, 1]` (eq. 13's :math:`D`), and which poses it covers.

The rest of this module is the schedule of seed 000, :class:`CommutationScheme`.

Long-stroke switching over a periodic coil array (seed 000, eqs. 7-9 and 13-15).

``N`` coils (even, the paper: 10) sit at pitch :math:`p` (the paper: :math:`3/2\\,\\tau_n`)
with centres :math:`c_k = (k - (N-1)/2)\\,p`, so the origin lies between the two middle
coils. A scheme energises ``n`` adjacent coils. The stroke is cut into windows of one
pitch, numbered by the absolute-position counter :math:`\\alpha`; inside a window the
repeating coordinate :math:`r = x - \\alpha p` runs over

* odd ``n`` (5, 7, 9): :math:`r \\in [0, p)`, active coils at :math:`r`-relative offsets
  :math:`(j - (n-1)/2 + 1/2)\\,p` (eqs. 7 and 9);
* even ``n`` (6, 8, 10): the centred window :math:`r \\in [-p/2, p/2)`, offsets
  :math:`(j - (n-1)/2)\\,p` (eq. 8).

The two outer active coils get the raised-cosine weights of eqs. 14-15 with the angle
measured from the start of the window,

.. math::

    d_{left} = \\tfrac12 + \\tfrac12\\cos\\frac{\\pi (r - r_{min})}{p}, \\qquad
    d_{right} = \\tfrac12 - \\tfrac12\\cos\\frac{\\pi (r - r_{min})}{p},

and the inner ones :math:`d = 1`. At a window boundary the coil leaving the set has
:math:`d = 0` and the coil joining it :math:`d = 0`, so the weight vector over all
``N`` coils, and with it the currents of eq. 16, is continuous in :math:`x`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ._scalars import as_integer, as_real
from .arrays import BoolArray, FloatArray, IntArray
from .errors import OutOfStroke, ProblemError

__all__ = [
    "CoilSchedule",
    "CommutationScheme",
    "DescribesMiss",
    "EffectivenessModel",
    "ScalarModel",
    "ScalarSchedule",
    "Stroke",
]

#: A schedule's stroke: one ``(lo, hi)`` per pose coordinate it uses, or the pair itself.
Stroke = tuple[float, float] | tuple[tuple[float, float], ...]


@runtime_checkable
class EffectivenessModel(Protocol):
    """The wrench per ampere of each coil as a function of the pose.

    Attributes
    ----------
    n_coils
        Number of coils ``n`` of the actuator.
    n_dof
        Wrench components ``m`` (3 for the maglev actuator's ``[Fx, Fz, Ty]``).
    pose_size
        Pose coordinates ``p`` (3 for ``(px, pz, theta)``).

    Notes
    -----
    :meth:`effectiveness` is numpy only and vectorised over the ``k`` poses. It
    validates its own domain (e.g. a clearance > 0) and raises
    :class:`~allocator.ProblemError` naming the offending pose; the plan has already
    checked that the poses are finite and of shape (k, p), and the coil indices in
    ``0..n-1``. It is the model's one implementation of :math:`\\Gamma`: a model may use
    its structure to evaluate it fast, but never keeps a second copy beside it.
    """

    @property
    def n_coils(self) -> int:
        """Number of coils ``n``."""
        ...

    @property
    def n_dof(self) -> int:
        """Wrench components ``m``."""
        ...

    @property
    def pose_size(self) -> int:
        """Pose coordinates ``p``."""
        ...

    def effectiveness(self, poses: FloatArray, coils: IntArray) -> FloatArray:
        """:math:`\\Gamma` (k, m, a) of coils (k, a) at poses (k, p).

        Parameters
        ----------
        poses : ndarray, shape (k, p)
            Poses, one row per sample (``p = pose_size``).
        coils : ndarray of int, shape (k, a)
            The coils (0-based) whose columns are wanted at each pose.

        Returns
        -------
        ndarray, shape (k, m, a)
            :math:`\\Gamma_{:, c}(p_j)` per sample ``j`` and coil ``c`` (wrench per ampere).
        """
        ...


@runtime_checkable
class CoilSchedule(Protocol):
    """Which coils are energised at a pose, and how strongly (the weights of eq. 13).

    Attributes
    ----------
    n_active
        Coils ``a`` energised at once.
    stroke
        Bounding box of the covered poses: one ``(lo, hi)`` per pose coordinate the
        schedule uses, in pose order. A schedule over one coordinate may give the pair
        itself, ``(lo, hi)`` (as :class:`CommutationScheme` does). Informative only:
        :meth:`contains` decides.

    Notes
    -----
    Optional members, each in its own protocol: :class:`ScalarSchedule`
    (``contains_at``, ``active_at``: one pose on Python floats) and
    :class:`DescribesMiss` (``describe_miss``: the message of an uncovered pose in the
    schedule's own terms). A schedule that can emit C is an
    :class:`~allocator.emit.EmittableSchedule`.
    """

    @property
    def n_active(self) -> int:
        """Coils ``a`` energised at once."""
        ...

    @property
    def stroke(self) -> Stroke:
        """The bounding box of the covered poses."""
        ...

    def contains(self, poses: FloatArray) -> BoolArray:
        """True (k,) where a pose (k, p) is covered (False for NaN).

        Parameters
        ----------
        poses : ndarray, shape (k, p)
            Poses, one row per sample.

        Returns
        -------
        ndarray of bool, shape (k,)
            Whether each pose is covered.
        """
        ...

    def active(self, poses: FloatArray) -> tuple[IntArray, FloatArray]:
        """The active coils (k, a) int and their weights (k, a) in [0, 1] at covered poses.

        Parameters
        ----------
        poses : ndarray, shape (k, p)
            Covered poses (see :meth:`contains`).

        Returns
        -------
        coils : ndarray of int, shape (k, a)
            The active coils (0-based) per pose.
        weights : ndarray, shape (k, a)
            Their weights :math:`d_k \\in [0, 1]`.
        """
        ...


@runtime_checkable
class ScalarModel(Protocol):
    """Optional member of an :class:`EffectivenessModel`: Γ of one pose on Python floats.

    ``effectiveness_at(pose, coils)`` gives one column of ``m`` floats per coil of
    ``coils``, the same formula as ``effectiveness`` evaluated with :mod:`math`
    (write the formula once, elementwise: ``MaglevModel._columns``). ``pose`` is a tuple
    of ``p`` finite floats and ``coils`` distinct indices in ``0..n-1`` (the plan has
    checked both); the model checks its own domain, as ``effectiveness`` does.
    :meth:`allocator.Plan.step` uses it, with :class:`ScalarSchedule`, where numpy's
    per-call overhead would dominate a 3 × 5 problem.
    """

    def effectiveness_at(
        self, pose: tuple[float, ...], coils: tuple[int, ...]
    ) -> Sequence[Sequence[float]]:
        """Γ's columns (one m-sequence of floats per coil) at one pose.

        Parameters
        ----------
        pose : tuple of float
            One pose, ``p`` finite floats (SI: m, rad), as a row of ``effectiveness``'s
            ``poses``.
        coils : tuple of int
            Distinct coil indices in ``0..n-1``.

        Returns
        -------
        Sequence of Sequence of float
            One column of ``m`` floats [N/A, N·m/A] per coil of ``coils``, in their
            order: the same values as ``effectiveness(pose)[:, coils]``.
        """
        ...


@runtime_checkable
class ScalarSchedule(Protocol):
    """Optional members of a :class:`CoilSchedule`: one pose on Python floats.

    The same laws as ``contains`` and ``active`` (one elementwise formula:
    ``CommutationScheme._edges``); :meth:`allocator.Plan.step` takes them only when the
    model is a :class:`ScalarModel` too, and checks every answer.
    """

    def contains_at(self, pose: tuple[float, ...]) -> bool:
        """True when the pose (``p`` finite floats) is covered.

        Parameters
        ----------
        pose : tuple of float
            One pose, ``p`` finite floats (SI: m, rad).

        Returns
        -------
        bool
            ``contains`` of that one pose.
        """
        ...

    def active_at(self, pose: tuple[float, ...]) -> tuple[tuple[int, ...], Sequence[float]]:
        """The active coils (``a`` ints) and their weights (``a`` floats in [0, 1]).

        Parameters
        ----------
        pose : tuple of float
            One covered pose, ``p`` finite floats (SI: m, rad).

        Returns
        -------
        coils : tuple of int
            The ``a`` active coils (0-based), as a row of ``active``'s ``coils``.
        weights : Sequence of float
            Their weights :math:`d_k \\in [0, 1]`, as a row of ``active``'s ``weights``.
        """
        ...


@runtime_checkable
class DescribesMiss(Protocol):
    """Optional member of a :class:`CoilSchedule`: its own words for an uncovered pose.

    ``describe_miss(poses, j)`` is the message of the
    :class:`~allocator.OutOfStroke` the plan raises for pose ``j`` of ``poses`` (k, p)
    (the maglev scheme names ``px`` in mm); without it the plan names the pose and the
    stroke.
    """

    def describe_miss(self, poses: FloatArray, j: int) -> str:
        """The message for uncovered pose ``j``.

        Parameters
        ----------
        poses : ndarray, shape (k, p)
            The poses of the call (SI: m, rad).
        j : int
            The row of ``poses`` that is not covered.

        Returns
        -------
        str
            The whole :class:`~allocator.OutOfStroke` message (the plan raises it as
            is; anything but a str is a :class:`~allocator.ProblemError`).
        """
        ...


@dataclass(frozen=True)
class CommutationScheme:
    """The active sets, weights and stroke of one ``n_active`` scheme.

    Parameters
    ----------
    n_active
        Number of simultaneously energised adjacent coils.
    pitch
        Coil pitch :math:`p` [m] (the period of the repeating coordinate).
    n_coils
        Number of coils in the array (even).
    axis
        The pose coordinate along the array (``poses[:, axis]`` is :math:`x`) for the
        :class:`CoilSchedule` methods :meth:`contains` and :meth:`active`.

    Raises
    ------
    ProblemError
        A field that is not a number of its kind, or out of range, naming the field:
        ``n_active``, ``n_coils`` and ``axis`` take integers (a numpy integer, or a
        float equal to an integer such as ``10.0``, is taken as that int), ``pitch`` a
        real number; ``None``, booleans, strings, complex numbers and arrays are
        refused (:mod:`allocator._scalars`). The fields are stored as Python ``int``
        and ``float``.
    """

    n_active: int
    pitch: float
    n_coils: int = 10
    axis: int = 0

    def __post_init__(self) -> None:
        # every field normalised to its Python type (a numpy integer or an integral float
        # is taken as the int it equals; see allocator._scalars), so that equal schemes
        # compare and hash equal
        n_coils = as_integer(self.n_coils, "n_coils")
        n_active = as_integer(self.n_active, "n_active")
        axis = as_integer(self.axis, "axis")
        pitch = as_real(self.pitch, "pitch")
        if n_coils < 2 or n_coils % 2:
            raise ProblemError(f"n_coils: expected an even count >= 2, got {self.n_coils!r}")
        if not (math.isfinite(pitch) and pitch > 0):
            raise ProblemError(f"pitch: must be finite and > 0, got {self.pitch!r}")
        if not (2 <= n_active <= n_coils):
            raise ProblemError(
                f"n_active: {self.n_active!r} does not fit {n_coils} coils (expected 2..{n_coils})"
            )
        if axis < 0:
            raise ProblemError(f"axis: expected a pose index >= 0, got {self.axis!r}")
        for name, value in (
            ("n_active", n_active),
            ("pitch", pitch),
            ("n_coils", n_coils),
            ("axis", axis),
        ):
            object.__setattr__(self, name, value)

    # ---- window geometry -------------------------------------------------------------
    @property
    def centred(self) -> bool:
        """True for even ``n_active`` (window centred on the origin, eq. 8)."""
        return self.n_active % 2 == 0

    @property
    def r_min(self) -> float:
        """Start of the repeating coordinate's window [m]."""
        return -0.5 * self.pitch if self.centred else 0.0

    @property
    def _first_offset(self) -> int:
        """Index of the first active coil for alpha = 0."""
        n, half = self.n_active, self.n_coils // 2
        return half - n // 2 if self.centred else half - (n - 1) // 2

    @property
    def alphas(self) -> tuple[int, ...]:
        """Every value of the absolute-position counter on the stroke."""
        first = self._first_offset
        return tuple(range(-first, self.n_coils - self.n_active - first + 1))

    @property
    def switch_periods(self) -> int:
        """Number of distinct alpha values on the stroke (``N + 1 - n_active``)."""
        return len(self.alphas)

    @property
    def stroke(self) -> tuple[float, float]:
        """Closed stroke interval ``(x_min, x_max)`` [m]."""
        a = self.alphas
        return (a[0] * self.pitch + self.r_min, (a[-1] + 1) * self.pitch + self.r_min)

    @property
    def coil_centres(self) -> FloatArray:
        """Coil centres :math:`c_k` [m], shape (N,)."""
        return np.asarray(
            (np.arange(self.n_coils) - (self.n_coils - 1) / 2) * self.pitch, dtype=np.float64
        )

    def first_coil(self, alpha: int) -> int:
        """Index (0-based) of the first active coil in window ``alpha``.

        Parameters
        ----------
        alpha : int
            The window index :math:`\\alpha` (eq. 8).

        Returns
        -------
        int
            :math:`\\alpha` plus the scheme's first-coil offset.
        """
        return int(alpha) + self._first_offset

    def alpha_start(self, alpha: int) -> float:
        """Start of window ``alpha`` [m] (it owns ``[start, start + p)``).

        Parameters
        ----------
        alpha : int
            The window index :math:`\\alpha`.

        Returns
        -------
        float
            :math:`\\alpha p + r_{min}` [m].
        """
        return alpha * self.pitch + self.r_min

    # ---- scalar queries --------------------------------------------------------------
    def check_position(self, px: float) -> float:
        """Return ``px`` as float, or raise :class:`OutOfStroke` naming the stroke.

        Parameters
        ----------
        px : float
            Position [m].

        Returns
        -------
        float
            ``px`` as a float.

        Raises
        ------
        OutOfStroke
            ``px`` is outside the closed stroke (NaN included).
        """
        x = float(px)
        lo, hi = self.stroke
        if not (lo <= x <= hi):
            raise OutOfStroke(
                f"px: {x * 1e3:.6g} mm is outside the {self.n_active}-coil stroke "
                f"[{lo * 1e3:.6g}, {hi * 1e3:.6g}] mm"
            )
        return x

    def locate(self, px: float) -> tuple[int, tuple[int, ...]]:
        """Alpha and the active coil indices (0-based) at position ``px``.

        Parameters
        ----------
        px : float
            Position [m] on the stroke.

        Returns
        -------
        alpha : int
            The window :math:`\\alpha` (eq. 8; the last window owns ``x_max``).
        coils : tuple of int
            The ``n_active`` adjacent active coils, increasing.
        """
        alpha = int(self.alpha_of(np.array([self.check_position(px)]))[0])
        first = alpha + self._first_offset
        return alpha, tuple(range(first, first + self.n_active))

    def weights(self, px: float) -> FloatArray:
        """Weights of the active coils at ``px``, in the order of :meth:`locate`.

        Parameters
        ----------
        px : float
            Position [m] on the stroke.

        Returns
        -------
        ndarray, shape (n_active,)
            Eq. 13's weights: 1 inside, the raised cosines of eqs. 14-15 on the two edges.
        """
        alpha, _ = self.locate(px)
        return self._window_weights(np.array([float(px) - alpha * self.pitch]))[0]

    def full_weights(self, px: float) -> FloatArray:
        """Weights of all ``N`` coils at ``px`` (0 outside the active set).

        Parameters
        ----------
        px : float
            Position [m] on the stroke.

        Returns
        -------
        ndarray, shape (N,)
            The weights of every coil.
        """
        return self.full_weights_many(np.array([self.check_position(px)]))[0]

    # ---- vectorised queries ----------------------------------------------------------
    def check_positions(self, px: FloatArray) -> FloatArray:
        """Validate an array of positions against the stroke (raises on the first miss).

        Parameters
        ----------
        px : array_like of float
            Positions [m].

        Returns
        -------
        ndarray
            ``px`` as float64, same shape.

        Raises
        ------
        OutOfStroke
            Naming the first position outside the stroke (NaN included).
        """
        x = np.asarray(px, dtype=np.float64)
        lo, hi = self.stroke
        bad = ~((x >= lo) & (x <= hi))
        if bad.any():
            k = int(np.argmax(bad.ravel()))
            raise OutOfStroke(
                f"px[{k}]: {x.ravel()[k] * 1e3:.6g} mm is outside the {self.n_active}-coil "
                f"stroke [{lo * 1e3:.6g}, {hi * 1e3:.6g}] mm"
            )
        return x

    def alpha_of(self, px: FloatArray) -> FloatArray:
        """Alpha for each (already validated) position; the last window owns x_max.

        .. math:: \\alpha = \\mathrm{clip}(\\lfloor (x - r_{min})/p \\rfloor, \\alpha_0, \\alpha_{last})

        Parameters
        ----------
        px : ndarray
            Positions [m] on the stroke.

        Returns
        -------
        ndarray
            :math:`\\alpha` per position, as floats, same shape.
        """
        a = self.alphas
        alpha = np.floor((np.asarray(px) - self.r_min) / self.pitch)
        return np.clip(alpha, a[0], a[-1])

    def _edges(self, r: Any, cos: Any) -> tuple[Any, Any]:
        """Eqs. 14-15, elementwise (floats or arrays): the weights of the first and last
        active coil at repeating coordinates ``r`` (the one copy of the fading law)."""
        c = cos(math.pi * (r - self.r_min) / self.pitch)
        return 0.5 + 0.5 * c, 0.5 - 0.5 * c

    def _window_weights(self, r: FloatArray) -> FloatArray:
        """Active-coil weights (k, n) for repeating coordinates ``r`` (k,)."""
        w = np.ones((r.shape[0], self.n_active))
        w[:, 0], w[:, -1] = self._edges(r, np.cos)
        return w

    def full_weights_many(self, px: FloatArray) -> FloatArray:
        """Weights of all ``N`` coils for each position, shape (k, N).

        Parameters
        ----------
        px : array_like of float
            Positions [m] on the stroke.

        Returns
        -------
        ndarray, shape (k, N)
            The weights of every coil per position (0 outside the active set).
        """
        x = self.check_positions(px).reshape(-1)
        alpha = self.alpha_of(x)
        first = (alpha + self._first_offset).astype(np.intp)
        ww = self._window_weights(x - alpha * self.pitch)
        out = np.zeros((x.shape[0], self.n_coils))
        cols = first[:, None] + np.arange(self.n_active)
        np.put_along_axis(out, cols, ww, axis=1)
        return out

    # ---- the CoilSchedule protocol ---------------------------------------------------
    def contains(self, poses: FloatArray) -> BoolArray:
        """True (k,) where ``poses[:, axis]`` lies on the closed stroke (NaN: False).

        Parameters
        ----------
        poses : ndarray, shape (k, p)
            Poses; column ``axis`` is the position along the array.

        Returns
        -------
        ndarray of bool, shape (k,)
        """
        x = poses[:, self.axis]
        lo, hi = self.stroke
        return np.asarray((x >= lo) & (x <= hi))

    def describe_miss(self, poses: FloatArray, j: int) -> str:
        """The message of pose ``j``, outside the stroke (used by :class:`allocator.Plan`).

        Parameters
        ----------
        poses : ndarray, shape (k, p)
            The poses of the call.
        j : int
            The uncovered pose's row.

        Returns
        -------
        str
            The message, naming the position [mm] and the stroke.
        """
        x = float(poses[j, self.axis])
        lo, hi = self.stroke
        where = "px" if poses.shape[0] == 1 else f"px[{j}]"
        what = "is not finite, so" if not np.isfinite(x) else "mm is"
        return (
            f"{where}: {x * 1e3:.6g} {what} outside the {self.n_active}-coil stroke "
            f"[{lo * 1e3:.6g}, {hi * 1e3:.6g}] mm"
        )

    @cached_property
    def _scalar(self) -> tuple[float, float, float, float, int, int, int]:
        """Constants of :meth:`active_at`: stroke, r_min, pitch, first alpha, last, offset."""
        lo, hi = self.stroke
        a = self.alphas
        return lo, hi, self.r_min, self.pitch, a[0], a[-1], self._first_offset

    def contains_at(self, pose: tuple[float, ...]) -> bool:
        """:meth:`contains` of one pose given as floats (False for NaN).

        Parameters
        ----------
        pose : tuple of float
            One pose.

        Returns
        -------
        bool
        """
        lo, hi = self._scalar[:2]
        return bool(lo <= pose[self.axis] <= hi)

    def active_at(self, pose: tuple[float, ...]) -> tuple[tuple[int, ...], list[float]]:
        """:meth:`active` of one covered pose given as floats, on Python floats.

        The same law (:meth:`_edges`, the clamped alpha); :class:`allocator.Plan` uses it
        for one sample, where numpy's per-call overhead would dominate.

        Parameters
        ----------
        pose : tuple of float
            One covered pose.

        Returns
        -------
        coils : tuple of int
            The active coils, increasing.
        weights : list of float
            Their weights (eqs. 13-15).
        """
        _, _, rmin, pitch, amin, amax, off = self._scalar
        x = pose[self.axis]
        a = math.floor((x - rmin) / pitch)
        a = amin if a < amin else (amax if a > amax else a)
        left, right = self._edges(x - a * pitch, math.cos)
        n = self.n_active
        first = a + off
        d = [1.0] * n
        d[0], d[-1] = left, right
        return tuple(range(first, first + n)), d

    def active(self, poses: FloatArray) -> tuple[IntArray, FloatArray]:
        """Active coils (k, n_active) and their raised-cosine weights, for covered poses.

        Coils are adjacent, in increasing order; the last window owns ``x_max``.

        Parameters
        ----------
        poses : ndarray, shape (k, p)
            Covered poses.

        Returns
        -------
        coils : ndarray of int, shape (k, n_active)
        weights : ndarray, shape (k, n_active)
            Eq. 13's weights, the raised cosines of eqs. 14-15 on the edges.
        """
        x = poses[:, self.axis]
        alpha = self.alpha_of(x)
        first = (alpha + self._first_offset).astype(np.intp)
        # built as (a, k) and returned as (k, a) views: contiguous vectors over the poses
        coils = np.arange(self.n_active)[:, None] + first
        w = np.ones((self.n_active, x.shape[0]))
        w[0], w[-1] = self._edges(x - alpha * self.pitch, np.cos)
        return coils.T, w.T
