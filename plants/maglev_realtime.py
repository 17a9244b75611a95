"""Constrained commutation one sample at a time: the real-time loop with current limits.

A :class:`ConstrainedCommutator` (``act.constrained_commutator(n, backend, amplifier=...)``)
solves, per call, the problem :meth:`~plants.maglev_linear.LinearMaglevActuator.commutate`
builds (the d-scaled peak box, the R-L slew window from the previous currents, the
back-EMF, a ready box), and carries the previous currents from call to call, as an
amplifier loop does. It works on the active coils only:

* Γ and the weights of the ``n`` active coils come from the pure-Python
  :meth:`~plants.maglev_fast.MaglevCommutator.window` (about 5 µs);
* every bound is elementwise, so the active coils' bounds are those of the full problem
  restricted to them, and one :meth:`allocator.Allocator.solve_arrays` call solves it;
* a coil outside the window has weight 0 and current 0. That is exact as long as 0 stays
  within its bounds: its box contains 0, and its slew window does too,
  :math:`(a_k/g_k)|i_{prev,k}| + |e_k| \\le V_k` with :math:`g_k = (1 - a_k)/R_k`. Its
  back-EMF :math:`e_k = g_x a + g_z b` (:math:`a = v_x + r_z\\omega_y`,
  :math:`b = v_z - (c_k - x_{com})\\omega_y`) is bounded without evaluating the coil:
  :math:`(g_x, g_z)` is :math:`(-k_x E\\sin\\varphi, k_z E\\cos\\varphi)` rotated by
  θ, so :math:`|e_k| \\le \\max(k_x, k_z) E \\sqrt{a^2 + b^2}`, with E the largest
  field attenuation over the array and the lever arms bounded by the array span.

Where that bound cannot exclude a stuck coil, a step takes the validated general path
(:meth:`~plants.maglev_linear.LinearMaglevActuator.commutate`) instead; the same holds
with an ohmic-power limit or the closed form. So every step returns exactly what
``commutate`` would (tested sample by sample).
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from allocator import AllocationProblem, AllocationResult, Allocator, Limits
from allocator._validate import FloatArray
from allocator.errors import ProblemError
from allocator.limits import Amplifier

from ._checks import (
    as_count,
    as_name,
    as_pose,
    as_real_array,
    as_sample_vector,
    as_scalar,
    check_instance,
)

if TYPE_CHECKING:
    from .maglev_linear import LinearMaglevActuator

__all__ = ["ConstrainedCommutator", "check_dt", "check_options", "check_path", "slew_bounds"]

_EMPTY: list[int] = []
_minimum, _maximum = np.minimum, np.maximum
_less, _greater = np.less, np.greater
_any, _all = np.logical_or.reduce, np.logical_and.reduce
_isfinite = math.isfinite
_perf = time.perf_counter
_BLOCK = 1024  # samples whose active Γ is computed at once in path()
_INF = float("inf")
_NDARRAY, _F64, _F64S = np.ndarray, np.dtype(np.float64), np.float64


def _vec3(value: object, field: str) -> FloatArray:
    """A finite float64 vector of 3 (cheap when it already is one, or 3 floats)."""
    tp = type(value)
    if tp is _NDARRAY and value.dtype is _F64 and value.shape == (3,):  # type: ignore[attr-defined]
        a, b, c = value.tolist()  # type: ignore[attr-defined]
        if _isfinite(a) and _isfinite(b) and _isfinite(c):
            return value  # type: ignore[return-value]
    elif (tp is tuple or tp is list) and len(value) == 3:  # type: ignore[arg-type]
        a, b, c = value  # type: ignore[misc]
        if (
            type(a) is float
            and type(b) is float
            and type(c) is float
            and _isfinite(a)
            and _isfinite(b)
            and _isfinite(c)
        ):
            return np.array((a, b, c))
    return as_real_array(value, field, shape=(3,))


_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


def check_dt(dt: object) -> float:
    """The sample time as a float: real, finite and > 0."""
    step = as_scalar(dt, "dt")
    if not step > 0:
        raise ProblemError(f"dt: must be finite and > 0, got {dt!r}")
    return step


def check_options(
    limits: object, amplifier: object, solver: object, backend: object, mode: object, gamma: object
) -> None:
    """Types of the options shared by :meth:`LinearMaglevActuator.commutate` and the
    constrained commutator (values are checked where they are used)."""
    if limits is not None:
        check_instance(limits, Limits, "limits")
    if amplifier is not None:
        check_instance(amplifier, Amplifier, "amplifier")
    if solver is not None:
        check_instance(solver, Allocator, "solver")
        return
    as_name(backend, "backend")
    as_name(mode, "mode")
    if not as_scalar(gamma, "gamma") > 0:
        raise ProblemError(f"gamma: must be finite and > 0, got {gamma!r}")


def check_path(
    wrenches: object,
    px: object,
    pz: object,
    theta: object,
    velocity: object,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray | None]:
    """Validated samples of a path: wrenches (k, 3), px (k,), pz and θ scalars or (k,)
    broadcast to (k,), velocity (k, 3) or None; clearances > 0 and |θ| <= 0.1 rad.

    The stroke is checked by the caller (it depends on the scheme).
    """
    x = as_real_array(px, "px", shape=(None,))
    k = x.shape[0]
    w = as_real_array(wrenches, "wrenches", shape=(k, 3))
    z = as_sample_vector(pz, "pz", k)
    th = np.zeros(k) if theta is None else as_sample_vector(theta, "theta", k)
    vel = None if velocity is None else as_real_array(velocity, "velocity", shape=(k, 3))
    if (z <= 0).any():
        j = int(np.argmax(z <= 0))
        raise ProblemError(f"pz[{j}]: mechanical clearance must be > 0, got {z[j]}")
    if (np.abs(th) > 0.1).any():
        j = int(np.argmax(np.abs(th) > 0.1))
        raise ProblemError(f"theta[{j}]: {th[j]} rad is beyond the small-angle range")
    return w, x, z, th, vel


def slew_bounds(
    lo: FloatArray, hi: FloatArray, slo: FloatArray, shi: FloatArray, d: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, list[int], list[int]]:
    r"""One sample's box: the other bounds ``[lo, hi]`` met with the slew window.

    .. math::

        \ell' = \min(\max(\ell, s^-), s^+), \qquad u' = \max(\min(u, s^+), s^-)

    is the intersection where it is not empty. Where the window ``[slo, shi]`` misses
    ``[lo, hi]``, physics wins: the coil is held at the window's edge nearest to them
    (``overrides``; then :math:`\ell' < \ell` or :math:`u' > u`). A coil with
    :math:`d_k = 0` whose box then excludes 0 cannot reach 0 within the sample and is
    held there with a weight floor of 1e-6 (``forced``).

    Returns
    -------
    lo, hi, d, overrides, forced
        The box, the weights (a copy when a coil is forced), and the coil indices.
    """
    new_lo = _minimum(_maximum(lo, slo), shi)
    new_hi = _maximum(_minimum(hi, shi), slo)
    overrides = _EMPTY
    if _any(_less(new_lo, lo)) or _any(_greater(new_hi, hi)):
        overrides = np.flatnonzero((shi < lo) | (slo > hi)).tolist()
    forced = _EMPTY
    if not _all(d):  # a weight is 0
        stuck = (d == 0.0) & ((new_lo > 0.0) | (new_hi < 0.0))
        if stuck.any():
            forced = np.flatnonzero(stuck).tolist()
            d = d.copy()
            d[stuck] = 1e-6
    return new_lo, new_hi, d, overrides, forced


def annotate(res: AllocationResult, overrides: list[int], forced: list[int]) -> AllocationResult:
    """Record where the slew window overrode the other bounds, and forced coils."""
    if overrides:
        res.extras["slew_overrides"] = overrides
        note = f"slew window overrides the other bounds of coils {overrides}"
        res.message = f"{res.message}; {note}" if res.message else note
    if forced:
        res.extras["forced_coils"] = forced
    return res


class ConstrainedCommutator:
    """Persistent constrained commutation of one scheme, one sample per :meth:`step`.

    Parameters
    ----------
    actuator
        The model.
    n_active
        Active coils (5..10).
    backend
        Allocator backend (one persistent :class:`allocator.Allocator`).
    limits, amplifier, dt, mode, gamma, priority_weights, **settings
        As in :meth:`~plants.maglev_linear.LinearMaglevActuator.commutate`.
    initial_currents
        Currents of all N coils before the first step; ``None`` means no slew window at
        the first step (only the other bounds).
    """

    def __init__(
        self,
        actuator: LinearMaglevActuator,
        n_active: int = 5,
        backend: str = "daqp",
        *,
        limits: Limits | None = None,
        amplifier: Amplifier | None = None,
        dt: float | None = None,
        mode: str = "priority",
        gamma: float = 1e6,
        priority_weights: object = None,
        initial_currents: object = None,
        **settings: Any,
    ) -> None:
        from .maglev_linear import LinearMaglevActuator

        check_instance(actuator, LinearMaglevActuator, "actuator")
        check_options(limits, amplifier, None, backend, mode, gamma)
        p = actuator.params
        n = actuator.n_coils
        n_active = as_count(n_active, "n_active", 5, n)
        self.actuator = actuator
        self.n_active = n_active
        self.n_coils = n
        self.backend = backend
        self._com = actuator.commutator(n_active)
        self._dt = 1.0 / p.sample_rate if dt is None else check_dt(dt)
        s = (
            np.array([1.0, 1.0, 2.0 / p.array_length])
            if priority_weights is None
            else as_real_array(priority_weights, "priority_weights", shape=(3,))
        )
        if not (s > 0).all():
            raise ProblemError(f"priority_weights: every entry must be > 0, got {s}")
        s = s.copy()
        s.setflags(write=False)  # checked once by the allocator (it cannot change)
        self._s = s
        self.solver = Allocator(backend, mode=mode, gamma=gamma, **settings)
        self._limits, self._amp = limits, amplifier
        box: tuple[FloatArray, FloatArray] = (
            (np.full(n, -np.inf), np.full(n, np.inf)) if limits is None else limits.box(n)
        )
        self._lo, self._hi = box
        self._unboxed = limits is None
        # the general path: the power cone and the closed form need full problems; a
        # box that excludes 0 makes coils outside the window matter
        self._general = (
            backend == "closed-form"
            or (limits is not None and limits.max_power is not None)
            or not bool((self._lo <= 0.0).all() and (self._hi >= 0.0).all())
        )
        if amplifier is not None:
            r = np.broadcast_to(amplifier.resistance, (n,))
            a = np.exp(-r * self._dt / np.broadcast_to(amplifier.inductance, (n,)))
            self._peak = np.broadcast_to(amplifier.peak_current, (n,)).astype(np.float64)
            self._peak_finite = bool(np.isfinite(self._peak).all())
            volt = np.broadcast_to(amplifier.supply_voltage, (n,))
            self._a, self._gain = a, (1.0 - a) / r
            self._gv = self._gain * volt  # the window is base ± g·V
            # 0 stays reachable for a coil with |e| + (a/g)|i_prev| <= V_min
            self._v_min = float(np.min(volt))
            self._hold = float(np.min(self._gain / a))
        # model constants of the back-EMF bound (see the module docstring)
        self._k = max(p.k_x, p.k_z)
        self._lam, self._f, self._h = p.lam, p.force_depth, p.com_height
        c = actuator.coil_centres
        self._span = float(np.max(c) - np.min(c))
        self._prev: FloatArray | None = None
        self._zero_outside = False  # previous is 0 outside the window it was solved on
        self._first = -1
        self.reset(initial_currents)

    @property
    def previous(self) -> FloatArray | None:
        """The currents of the last successful step (all N coils), or ``None``.

        Read-only: :meth:`reset` sets it (the fast path relies on knowing which coils
        it left at 0).
        """
        return self._prev

    def reset(self, currents: object = None) -> None:
        """Set the previous currents (all N coils), or ``None`` for no slew window."""
        self._prev = (
            None
            if currents is None
            else as_real_array(currents, "initial_currents", shape=(self.n_coils,))
        )
        self._zero_outside = False
        self._first = -1

    def _outside_ok(
        self, prev: FloatArray, first: int, nu: FloatArray, pz: float, th: float
    ) -> bool:
        """True when every coil outside the window can stay at (or reach) 0."""
        n = self.n_active
        if self._zero_outside and first == self._first:
            worst = 0.0
        else:
            out = np.abs(prev)
            out[first : first + n] = 0.0
            worst = float(np.max(out))
        vx, vz, wy = nu.tolist()
        vx, vz, wy = abs(vx), abs(vz), abs(wy)
        if vx == vz == wy == 0.0:
            emf = 0.0
        else:
            ct, st = math.cos(th), abs(math.sin(th))
            e = math.exp(-self._lam * (ct * (pz + self._f) - st * self._span - self._f))
            a = vx + wy * (self._f + pz + self._h)  # |vx + r_z ω|
            b = vz + wy * (self._span + st * self._h)  # |vz − (c_k − x_com) ω|
            emf = self._k * e * math.sqrt(a * a + b * b)
        # 0 ∈ a·p + g·(±V − e)  ⟸  |e| + (a/g)|p| ≤ V, for every coil
        return emf + worst / self._hold <= self._v_min

    def _bounds(
        self,
        idx: slice,
        gam: FloatArray,
        d: FloatArray,
        prev: FloatArray | None,
        nu: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray, list[int], list[int]]:
        """The box of coils ``idx`` (Γ and d of those coils), as ``commutate`` builds it.

        Same arithmetic as :meth:`~allocator.limits.Amplifier.peak_box` and
        :func:`~allocator.limits.slew_window` (base ± g·V, base = a·i_prev − g·e).
        """
        if self._amp is None:
            return self._lo[idx], self._hi[idx], d, _EMPTY, _EMPTY
        if self._peak_finite:
            cap = d * self._peak[idx]
        else:  # inf·0 at d = 0: 0, as peak_limits has it
            with np.errstate(invalid="ignore"):
                cap = np.where(d == 0.0, 0.0, d * self._peak[idx])
        if self._unboxed:
            lo, hi = -cap, cap
        else:
            lo, hi = _maximum(self._lo[idx], -cap), _minimum(self._hi[idx], cap)
        if prev is None:
            return lo, hi, d, _EMPTY, _EMPTY
        base = self._a[idx] * prev[idx] - self._gain[idx] * (nu @ gam)
        gv = self._gv[idx]
        return slew_bounds(lo, hi, base - gv, base + gv, d)

    def step(
        self,
        wrench: object,
        px: float,
        pz: float,
        theta: float = 0.0,
        velocity: object = None,
    ) -> AllocationResult:
        """Currents of all N coils for one sample; carries them to the next step.

        Returns what :meth:`~plants.maglev_linear.LinearMaglevActuator.commutate` returns
        for the same sample with ``previous_currents`` set to the last step's currents:
        status, currents, ``extras["slew_overrides"]``/``["forced_coils"]`` and the
        problem (built when first read). A failed step keeps the previous currents for
        the next one.

        Raises
        ------
        ProblemError, OutOfStroke
            A non-finite, complex or misshapen wrench or velocity, a pose that is not a
            real float (a string, ``None``, a 1-element array) or lies outside the
            stroke, a bad clearance or angle.
        """
        t0 = _perf()
        w = _vec3(wrench, "wrench")
        nu = _ZERO3 if velocity is None else _vec3(velocity, "velocity")
        if type(px) is not float or type(pz) is not float or type(theta) is not float:
            px, pz, theta = as_pose(px, pz, theta)
        if self._general:
            return self._step_general(w, px, pz, theta, nu)
        first, gam, d = self._com.window(px, pz, theta)  # validates the pose
        return self._solve_window(first, gam, d, w, px, pz, theta, nu, t0)

    def _solve_window(
        self,
        first: int,
        gam: FloatArray,
        d: FloatArray,
        w: FloatArray,
        px: float,
        pz: float,
        theta: float,
        nu: FloatArray,
        t0: float,
    ) -> AllocationResult:
        """One step on the active coils ``first..`` (Γ (3, n) and d (n,) of a valid pose)."""
        prev = self._prev
        if (
            prev is not None
            and self._amp is not None
            and not self._outside_ok(prev, first, nu, pz, theta)
        ):
            return self._step_general(w, px, pz, theta, nu)
        win = slice(first, first + self.n_active)
        lo, hi, d, overrides, forced = self._bounds(win, gam, d, prev, nu)
        # every value is finite and in range by construction (w, ν and the previous
        # currents checked, Γ and d from a validated pose), so the allocator skips its
        # value checks (not its shape checks)
        sub = self.solver.solve_arrays(gam, w, d, lo, hi, self._s, check=False)
        cur = np.zeros(self.n_coils)
        cur[win] = sub.currents
        res = AllocationResult._deferred(
            self._problem,
            (w, px, pz, theta, nu, prev),
            cur,
            sub.status,
            sub.backend,
            _perf() - t0,
            sub.iterations,
            sub.message,
            dict(sub.extras) if sub.extras else {},
        )
        if overrides or forced:
            annotate(res, [k + first for k in overrides], [k + first for k in forced])
        if cur.dot(cur) < _INF:  # finite
            self._prev = cur.copy()  # the result's array may be changed by its user
            self._zero_outside, self._first = True, first
        return res

    def path(
        self,
        w: object,
        x: object,
        z: object,
        th: object = None,
        vel: object = None,
    ) -> list[AllocationResult]:
        """:meth:`step` over k samples, with Γ and d of the active coils computed for
        all of them at once.

        ``w`` (k, 3) wrenches, ``x`` (k,) positions, ``z`` and ``th`` scalars or (k,)
        (``th=None``: 0), ``vel`` (k, 3) velocity twists or ``None``; validated in bulk
        first (finite reals, clearance > 0, |θ| <= 0.1 rad, inside the stroke).
        """
        ww, xx, zz, tt, vv = check_path(w, x, z, th, vel)
        self._com.scheme.check_positions(xx)
        return self._path(ww, xx, zz, tt, vv)

    def _path(
        self,
        w: FloatArray,
        x: FloatArray,
        z: FloatArray,
        th: FloatArray,
        vel: FloatArray | None,
    ) -> list[AllocationResult]:
        """:meth:`path` of validated samples."""
        k = x.shape[0]
        if self._general:
            nus = np.zeros((k, 3)) if vel is None else vel
            return [
                self._step_general(w[j], float(x[j]), float(z[j]), float(th[j]), nus[j])
                for j in range(k)
            ]
        out: list[AllocationResult] = []
        perf = _perf
        for start in range(0, k, _BLOCK):
            sl = slice(start, start + _BLOCK)
            gx, gz, gt, d, first = self._com._active_effectiveness(x[sl], z[sl], th[sl])
            gam = np.ascontiguousarray(np.stack((gx, gz, gt)).transpose(2, 0, 1))  # (b, 3, n)
            dd = np.ascontiguousarray(d.T)
            firsts = first.tolist()
            xs, zs, ts = x[sl].tolist(), z[sl].tolist(), th[sl].tolist()
            ws = w[sl]
            vs = None if vel is None else vel[sl]
            for j in range(len(xs)):
                nu = _ZERO3 if vs is None else vs[j]
                out.append(
                    self._solve_window(
                        firsts[j], gam[j], dd[j], ws[j], xs[j], zs[j], ts[j], nu, perf()
                    )
                )
        return out

    def _problem(
        self,
        w: FloatArray,
        px: float,
        pz: float,
        theta: float,
        nu: FloatArray,
        prev: FloatArray | None,
    ) -> AllocationProblem:
        """The full problem of one fast step (all N coils), as ``commutate`` builds it."""
        act = self.actuator
        gam = act._effectiveness_many(px, pz, theta)[0]
        d = act.scheme(self.n_active).full_weights(px)
        lo, hi, d, _, _ = self._bounds(slice(None), gam, d, prev, nu)
        finite = bool(np.isfinite(lo).any() or np.isfinite(hi).any())
        box = Limits._trusted(lo, hi) if finite else None
        return AllocationProblem._trusted(gam, w, d, lo, hi, self._s, box)

    def _step_general(
        self, w: FloatArray, px: float, pz: float, theta: float, nu: FloatArray
    ) -> AllocationResult:
        """One step through the validated ``commutate`` (power cone, closed form, ...)."""
        amp = self._amp
        res = self.actuator.commutate(
            w,
            px,
            pz,
            theta=theta,
            n_active=self.n_active,
            limits=self._limits,
            amplifier=amp,
            previous_currents=self._prev if amp is not None else None,
            velocity=nu,
            dt=self._dt,
            priority_weights=self._s,
            solver=self.solver,
        )
        if np.isfinite(res.currents).all():
            self._prev = res.currents.copy()
            self._zero_outside = False
        return res
