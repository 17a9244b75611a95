"""Commutation as a lookup table over the pose, in the formats controller tools read.

Without limits the closed form is linear in the wrench, :math:`i = T(p)\\,w` with
:math:`T(p) = D\\Gamma^\\top(\\Gamma D \\Gamma^\\top)^{-1}` on the active coils
(:meth:`allocator.Plan.table`), and with an amplifier correction affine: the commands are
:math:`(T(p)\\,w - o)/g`. :func:`commutation_table` samples :math:`T` on a breakpoint grid
over one or two pose coordinates (the others held), and :class:`CommutationTable` writes it
as

* ``.npz``: ``table`` (k_1[, k_2], n_coils, m), one breakpoint vector per axis
  (``bp_<axis>``), ``gain`` and ``offset`` (n_coils,) when a correction is set, and the
  names and units;
* CSV: ``#`` header lines with the units, then one row per grid point: the axis values,
  then ``T_<coil>_<component>`` for every coil (1-based) and wrench component, ``%.17g``
  (round-trip exact);
* ``.mat`` (:func:`scipy.io.savemat`), laid out for Simulink's n-D Lookup Table block: the
  breakpoint vectors ``bp_<axis>`` and one table ``T_c<coil>_<component>`` per coil and
  component with one dimension per axis (in axis order), plus the stacked ``table``;
* a C header of ``static const double`` arrays and a linear interpolation routine that
  returns a status code instead of clipping (:meth:`CommutationTable.c_header`).

Names are C identifiers (they become C, MATLAB and CSV column names), units are free of
the CSV's separators, the gain is > 0 with a finite reciprocal, and a table holds at most
:data:`MAX_TABLE_VALUES` doubles: a table that exists can be written, and what is written
reads back. :meth:`CommutationTable.load` (and :func:`read_npz`, which
:class:`~plants.maglev.tabulated.TabulatedModel` shares) raises
:class:`~allocator.ProblemError` naming the file and the field for empty, truncated,
corrupt or inconsistent content.

:meth:`CommutationTable.interpolate` is the reference interpolation (linear as the Lookup
Table block computes it between breakpoints, or a not-a-knot cubic), used to state the
table's error against the exact plan. scipy is imported only by the ``.mat`` writer and
the cubic interpolation.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import table_c, table_files
from .arrays import FloatArray
from .errors import ProblemError
from .table_files import read_npz

if TYPE_CHECKING:
    from .plan import Plan

__all__ = ["MAX_TABLE_VALUES", "CommutationTable", "commutation_table", "read_npz"]

#: The largest table a writer produces, in doubles (n_grid_points · n_coils · m): 2**24,
#: 128 MiB in memory and about 400 MB of C source. Well below the 2**31 at which the
#: header's ``int`` index arithmetic would overflow; the export's default tables hold
#: 1.3-5.7e4.
MAX_TABLE_VALUES = 2**24
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,30}\Z")
_UNIT = re.compile(r"[^,\[\]#\s]{1,16}\Z")


def _name(value: object, field: str) -> str:
    """A name that is a C (and MATLAB) identifier: a letter, then letters, digits or ``_``
    (at most 31 characters), or a ProblemError naming ``field``."""
    if not isinstance(value, str) or not _IDENT.match(value):
        raise ProblemError(
            f"{field}: expected a C identifier (a letter, then letters, digits or '_', at most "
            f"31 characters), got {value!r}"
        )
    return value


def _unit(value: object, field: str) -> str:
    """A unit string the CSV and npz round-trip: 1-16 characters, no ``, [ ] #`` or space."""
    if not isinstance(value, str) or not _UNIT.match(value):
        raise ProblemError(
            f"{field}: expected a unit of 1-16 characters without ',', '[', ']', '#' or "
            f"spaces, got {value!r}"
        )
    return value


def _strings(value: object, field: str) -> tuple[Any, ...]:
    """A tuple or list of names or units as a tuple, or a ProblemError naming ``field``
    (one string is not a sequence of them)."""
    if not isinstance(value, tuple | list):
        raise ProblemError(f"{field}: expected a tuple of strings, got {value!r:.60}")
    return tuple(value)


def _axis(values: object, name: str) -> FloatArray:
    raw = np.asarray(values) if not isinstance(values, str) else np.array([])
    if raw.dtype.kind not in "iuf":
        raise ProblemError(f"{name}: breakpoints must be real numbers, got {raw.dtype} {values!r}")
    a = np.array(raw, dtype=np.float64)
    if a.ndim != 1 or a.size < 2 or not np.isfinite(a).all() or not (np.diff(a) > 0).all():
        raise ProblemError(
            f"{name}: breakpoints must be >= 2 finite, strictly increasing values, got {values!r}"
        )
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class CommutationTable:
    """:math:`T(p)` on a breakpoint grid, with the amplifier correction.

    Parameters
    ----------
    axes
        Names of the pose coordinates of the grid (one or two), e.g. ``("px", "pz")``.
    breakpoints
        One increasing vector per axis.
    table
        :math:`T` at the grid points, shape (k_1[, k_2], n_coils, m) [A per wrench unit].
    wrench_names, wrench_units
        Names and units of the m wrench components.
    axis_units
        Units of the axes.
    gain, offset
        The correction (n_coils,) each, or ``None``: commands = (T w − offset) / gain.
    """

    axes: tuple[str, ...]
    breakpoints: tuple[FloatArray, ...]
    table: FloatArray
    wrench_names: tuple[str, ...]
    wrench_units: tuple[str, ...]
    axis_units: tuple[str, ...]
    gain: FloatArray | None = None
    offset: FloatArray | None = None

    def __post_init__(self) -> None:
        axes = _strings(self.axes, "axes")
        for field in ("wrench_names", "wrench_units", "axis_units"):
            object.__setattr__(self, field, _strings(getattr(self, field), field))
        if not isinstance(self.breakpoints, tuple | list):
            raise ProblemError(
                f"breakpoints: expected one vector per axis (a tuple), got {self.breakpoints!r:.60}"
            )
        bps_in = tuple(self.breakpoints)
        if len(axes) not in (1, 2) or len(axes) != len(bps_in):
            raise ProblemError(f"axes: expected 1 or 2 axes with breakpoints, got {self.axes}")
        for j, a in enumerate(axes):
            _name(a, f"axes[{j}]")
        if len({a.upper() for a in axes}) != len(axes):
            raise ProblemError(f"axes: expected distinct names (case-blind), got {axes}")
        if len(self.axis_units) != len(axes):
            raise ProblemError(
                f"axis_units: expected {len(axes)} units, got {tuple(self.axis_units)!r}"
            )
        for j, u in enumerate(self.axis_units):
            _unit(u, f"axis_units[{j}]")
        bps = tuple(_axis(b, f"breakpoints[{j}]") for j, b in enumerate(bps_in))
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "breakpoints", bps)
        object.__setattr__(self, "axis_units", tuple(self.axis_units))
        raw = np.asarray(self.table)
        if raw.dtype.kind not in "iuf":
            raise ProblemError(f"table: must hold real numbers, got {raw.dtype}")
        t = np.asarray(raw, dtype=np.float64)
        grid = tuple(b.size for b in bps)
        if t.ndim != len(grid) + 2 or t.shape[: len(grid)] != grid or 0 in t.shape:
            raise ProblemError(f"table: expected shape {grid} + (n_coils, m), got {t.shape}")
        if t.size > MAX_TABLE_VALUES:
            raise ProblemError(
                f"table: {t.size} values exceed the {MAX_TABLE_VALUES} a table may hold"
            )
        if not np.isfinite(t).all():
            at = tuple(int(v) for v in np.argwhere(~np.isfinite(t))[0])
            raise ProblemError(f"table{list(at)}: must be finite, got {t[at]}")
        object.__setattr__(self, "table", t)
        m = t.shape[-1]
        if len(self.wrench_names) != m or len(self.wrench_units) != m:
            raise ProblemError(
                f"wrench_names: expected {m} names and units, got {tuple(self.wrench_names)}, "
                f"{tuple(self.wrench_units)}"
            )
        for j, (w, u) in enumerate(zip(self.wrench_names, self.wrench_units, strict=True)):
            _name(w, f"wrench_names[{j}]")
            _unit(u, f"wrench_units[{j}]")
        if len(set(self.wrench_names)) != m:
            raise ProblemError(f"wrench_names: expected distinct names, got {self.wrench_names}")
        object.__setattr__(self, "wrench_names", tuple(self.wrench_names))
        object.__setattr__(self, "wrench_units", tuple(self.wrench_units))
        if (self.gain is None) != (self.offset is None):
            raise ProblemError("gain, offset: give both (the correction) or neither")
        if self.gain is not None and self.offset is not None:
            object.__setattr__(self, "gain", self._correction(self.gain, "gain"))
            object.__setattr__(self, "offset", self._correction(self.offset, "offset"))
            g = self.gain
            with np.errstate(divide="ignore", over="ignore"):
                ok = (g > 0) & np.isfinite(1.0 / g)
            if not ok.all():
                k = int(np.argmax(~ok))
                raise ProblemError(
                    f"gain[{k}]: the amplifier gain must be > 0 with a finite reciprocal "
                    f"(commands = (T w - offset) / gain), got {g[k]}"
                )

    def _correction(self, value: object, name: str) -> FloatArray:
        """``gain`` or ``offset``: (n_coils,) finite real numbers."""
        raw = np.asarray(value) if not isinstance(value, str) else np.array([])
        if raw.dtype.kind not in "iuf":
            raise ProblemError(f"{name}: must hold real numbers, got {raw.dtype}")
        v = np.array(raw, dtype=np.float64)
        if v.shape != (self.n_coils,):
            raise ProblemError(f"{name}: expected shape ({self.n_coils},), got {v.shape}")
        if not np.isfinite(v).all():
            k = int(np.argmax(~np.isfinite(v)))
            raise ProblemError(f"{name}[{k}]: must be finite, got {v[k]}")
        v.setflags(write=False)
        return v

    @property
    def n_coils(self) -> int:
        """Coils of the table."""
        return int(self.table.shape[-2])

    # ---- evaluation ---------------------------------------------------------------------
    def interpolate(self, points: object, method: str = "linear") -> FloatArray:
        """:math:`T` at points (k, n_axes) inside the grid, shape (k, n_coils, m).

        ``"linear"``: piecewise linear per axis (bilinear for two), as the n-D Lookup Table
        block interpolates between breakpoints; ``"cubic"``: a not-a-knot cubic spline per
        axis. A point outside the grid raises :class:`~allocator.ProblemError` (never
        clipped).

        Parameters
        ----------
        points : array_like, shape (k, n_axes)
            Points inside the grid.
        method : {"linear", "cubic"}, optional

        Returns
        -------
        ndarray, shape (k, n_coils, m)

        Raises
        ------
        ProblemError
            Points of another shape or not real, a point outside the grid, or an unknown
            method.
        """
        raw = np.asarray(points) if not isinstance(points, str) else np.array([])
        if raw.dtype.kind not in "iuf":
            raise ProblemError(f"points: expected real numbers, got {raw.dtype}")
        pts = np.array(raw, dtype=np.float64, ndmin=2)
        if pts.ndim != 2:
            raise ProblemError(f"points: expected shape (k, {len(self.axes)}), got {pts.shape}")
        if pts.shape[1] != len(self.axes):
            raise ProblemError(f"points: expected shape (k, {len(self.axes)}), got {pts.shape}")
        for j, (name, b) in enumerate(zip(self.axes, self.breakpoints, strict=True)):
            bad = ~((pts[:, j] >= b[0]) & (pts[:, j] <= b[-1]))
            if bad.any():
                v = float(pts[np.argmax(bad), j])
                raise ProblemError(f"{name}: {v} is outside the table's [{b[0]}, {b[-1]}]")
        if method == "linear":
            out = self.table
            for j, b in enumerate(self.breakpoints):  # contract one axis at a time
                i = np.clip(np.searchsorted(b, pts[:, j], side="right") - 1, 0, b.size - 2)
                t = (pts[:, j] - b[i]) / (b[i + 1] - b[i])
                shape = (-1,) + (1,) * (out.ndim - 1 - (j > 0))
                if j == 0:
                    out = out[i] * (1 - t).reshape(shape) + out[i + 1] * t.reshape(shape)
                else:
                    k = np.arange(pts.shape[0])
                    out = out[k, i] * (1 - t).reshape(shape) + out[k, i + 1] * t.reshape(shape)
            return np.asarray(out)
        if method == "cubic":
            from scipy.interpolate import CubicSpline

            out = CubicSpline(self.breakpoints[0], self.table, axis=0)(pts[:, 0])
            if len(self.axes) == 2:
                k = np.arange(pts.shape[0])
                cols = CubicSpline(self.breakpoints[1], out, axis=1)
                out = np.stack([cols(pts[j, 1])[j] for j in k]) if k.size else out[:, 0]
            return np.asarray(out)
        raise ProblemError(f"method: expected 'linear' or 'cubic', got {method!r}")

    # ---- files (allocator.table_files, allocator.table_c) --------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``.npz``, ``.csv``, ``.mat`` or ``.h`` (by the suffix), atomically.

        Parameters
        ----------
        path : str or os.PathLike
            The file; its suffix picks the format.

        Returns
        -------
        Path
            ``path``.

        Raises
        ------
        ProblemError
            An unknown suffix.
        """
        p = Path(path)
        writers: dict[str, Callable[[Path], None]] = {
            ".npz": partial(table_files.write_npz, self),
            ".csv": partial(table_files.write_csv, self),
            ".mat": partial(table_files.write_mat, self),
            ".h": self._header,
        }
        if p.suffix not in writers:
            raise ProblemError(f"path: expected .npz, .csv, .mat or .h, got {str(path)!r}")
        tmp = p.with_name(p.name + ".tmp" + p.suffix)
        try:
            writers[p.suffix](tmp)
            os.replace(tmp, p)
        except BaseException:
            tmp.unlink(missing_ok=True)  # no half-written file left beside the target
            raise
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> CommutationTable:
        """Read a table written by :meth:`save` as ``.npz`` or ``.csv``.

        Content that is not such a table (empty, truncated, corrupt, fields missing or
        inconsistent) raises :class:`~allocator.ProblemError` naming the file and the
        field; a file that cannot be opened, the :class:`OSError`.

        Parameters
        ----------
        path : str or os.PathLike
            A ``.npz`` or ``.csv`` file.

        Returns
        -------
        CommutationTable

        Raises
        ------
        ProblemError
            See above.
        OSError
            The file cannot be opened.
        """
        return table_files.load(cls, path)

    def c_header(self, prefix: str = "cb_table") -> str:
        """A C99 header: the grid and table as ``static const double`` and a lookup routine.

        ``int <prefix>_currents(const double x[AXES], const double w[M], double i[N])``
        interpolates :math:`T` linearly (bilinearly for two axes) and writes
        :math:`i = T w`, then the commands ``(i - offset) / gain`` when a correction is
        set. It returns 0, ``<PREFIX>_OUTSIDE`` (1) when a coordinate lies outside the
        grid or is NaN, ``<PREFIX>_DOMAIN`` (2) when a wrench component is not finite
        (``i`` is then left untouched: nothing is clipped). ``prefix`` must be a C
        identifier. Breakpoints may be non-uniform (a binary
        search); no allocation, no recursion, fixed loop bounds.

        Parameters
        ----------
        prefix : str, optional
            The C identifier that prefixes every name.

        Returns
        -------
        str
            The header text.

        Raises
        ------
        ProblemError
            ``prefix`` is not a C identifier.
        """
        return table_c.c_header(self, _name(prefix, "prefix"))

    def _header(self, path: Path) -> None:
        path.write_text(self.c_header(), encoding="utf-8")


def commutation_table(
    plan: Plan,
    pose: Sequence[float],
    axes: Sequence[tuple[str, int, object]],
    *,
    wrench_names: Sequence[str],
    wrench_units: Sequence[str],
    axis_units: Sequence[str],
) -> CommutationTable:
    """Sample ``plan.table`` on a grid: ``axes`` = ``[(name, pose index, breakpoints), ...]``.

    The other pose coordinates are those of ``pose``. The plan's correction, if any, goes
    with the table.

    Parameters
    ----------
    plan : Plan
        A closed-form plan without limits (:meth:`allocator.Plan.table`).
    pose : sequence of float
        The pose whose other coordinates are held.
    axes : sequence of (str, int, array_like)
        One or two ``(name, pose index, breakpoints)``.
    wrench_names, wrench_units : sequence of str
        Names and units of the m wrench components.
    axis_units : sequence of str
        Units of the axes.

    Returns
    -------
    CommutationTable

    Raises
    ------
    ProblemError
        A pose of the wrong size or not finite, malformed axes, a pose coordinate given
        twice, or a grid of more than :data:`MAX_TABLE_VALUES` values.
    """
    raw = np.asarray(pose) if not isinstance(pose, str) else np.array([])
    base = np.array(raw, dtype=np.float64) if raw.dtype.kind in "iuf" else np.array([])
    if base.shape != (plan.pose_size,) or not np.isfinite(base).all():
        raise ProblemError(f"pose: expected {plan.pose_size} finite values, got {pose!r}")
    if isinstance(axes, str) or len(axes) not in (1, 2):
        raise ProblemError(f"axes: expected one or two (name, index, breakpoints), got {axes!r}")
    for j, a in enumerate(axes):
        if isinstance(a, str) or len(a) != 3:
            raise ProblemError(f"axes[{j}]: expected (name, pose index, breakpoints), got {a!r}")
    names = tuple(_name(a[0], f"axes[{j}] name") for j, a in enumerate(axes))
    idx = []
    for j, a in enumerate(axes):
        i = a[1]
        if (
            isinstance(i, bool)
            or not isinstance(i, int | np.integer)
            or not (0 <= i < plan.pose_size)
        ):
            raise ProblemError(
                f"axes[{j}] index: expected an integer pose coordinate 0..{plan.pose_size - 1}, "
                f"got {i!r}"
            )
        idx.append(int(i))
    if len(set(idx)) != len(idx):
        raise ProblemError(
            f"axes: pose coordinate {idx[0]} given twice ({names}): the table would not vary "
            "along the second"
        )
    bps = tuple(_axis(a[2], f"breakpoints of {a[0]}") for a in axes)
    points = int(np.prod([b.size for b in bps]))
    need = points * int(plan.n_coils) * int(plan.n_dof)
    if need > MAX_TABLE_VALUES:
        raise ProblemError(
            f"breakpoints: a {' x '.join(str(b.size) for b in bps)} grid needs {need} table "
            f"values, more than the {MAX_TABLE_VALUES} a table may hold (a coarser grid)"
        )
    mesh = np.meshgrid(*bps, indexing="ij")
    poses = np.tile(base, (mesh[0].size, 1))
    for j, g in zip(idx, mesh, strict=True):
        poses[:, j] = g.reshape(-1)
    t = plan.table(poses).reshape(*mesh[0].shape, plan.n_coils, plan.n_dof)
    corr = plan.correction
    return CommutationTable(
        names,
        bps,
        t,
        tuple(wrench_names),
        tuple(wrench_units),
        tuple(axis_units),
        None if corr is None else np.array(corr[0]),
        None if corr is None else np.array(corr[1]),
    )
