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

:meth:`CommutationTable.interpolate` is the reference interpolation (linear as the Lookup
Table block computes it between breakpoints, or a not-a-knot cubic), used to state the
table's error against the exact plan. scipy is imported only by the ``.mat`` writer and
the cubic interpolation.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .arrays import FloatArray
from .errors import ProblemError

__all__ = ["CommutationTable", "commutation_table"]


def _axis(values: object, name: str) -> FloatArray:
    a = np.array(values, dtype=np.float64) if not isinstance(values, str) else np.array([])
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
        if len(self.axes) not in (1, 2) or len(self.axes) != len(self.breakpoints):
            raise ProblemError(f"axes: expected 1 or 2 axes with breakpoints, got {self.axes}")
        bps = tuple(_axis(b, f"breakpoints[{j}]") for j, b in enumerate(self.breakpoints))
        object.__setattr__(self, "breakpoints", bps)
        t = np.asarray(self.table, dtype=np.float64)
        grid = tuple(b.size for b in bps)
        if t.ndim != len(grid) + 2 or t.shape[: len(grid)] != grid:
            raise ProblemError(f"table: expected shape {grid} + (n_coils, m), got {t.shape}")
        if not np.isfinite(t).all():
            raise ProblemError("table: must be finite")
        if len(self.wrench_names) != t.shape[-1] or len(self.wrench_units) != t.shape[-1]:
            raise ProblemError(
                f"wrench_names: expected {t.shape[-1]} names and units, got {self.wrench_names}"
            )
        if (self.gain is None) != (self.offset is None):
            raise ProblemError("gain, offset: give both (the correction) or neither")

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
        """
        pts = np.array(points, dtype=np.float64, ndmin=2)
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

    # ---- files --------------------------------------------------------------------------
    def _columns(self) -> list[str]:
        return [f"T_{c + 1}_{w}" for c in range(self.n_coils) for w in self.wrench_names]

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``.npz``, ``.csv``, ``.mat`` or ``.h`` (by the suffix), atomically."""
        p = Path(path)
        writers = {".npz": self._npz, ".csv": self._csv, ".mat": self._mat, ".h": self._header}
        if p.suffix not in writers:
            raise ProblemError(f"path: expected .npz, .csv, .mat or .h, got {str(path)!r}")
        tmp = p.with_name(p.name + ".tmp" + p.suffix)
        writers[p.suffix](tmp)
        os.replace(tmp, p)
        return p

    def _arrays(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            f"bp_{a}": b for a, b in zip(self.axes, self.breakpoints, strict=True)
        }
        out["table"] = self.table
        if self.gain is not None and self.offset is not None:
            out["gain"], out["offset"] = self.gain, self.offset
        return out

    def _npz(self, path: Path) -> None:
        np.savez(
            path,
            **self._arrays(),
            axes=np.array(self.axes),
            axis_units=np.array(self.axis_units),
            wrench_names=np.array(self.wrench_names),
            wrench_units=np.array(self.wrench_units),
        )

    def _mat(self, path: Path) -> None:
        from scipy.io import savemat

        data = self._arrays()
        for c in range(self.n_coils):
            for j, w in enumerate(self.wrench_names):
                data[f"T_c{c + 1:02d}_{w}"] = np.ascontiguousarray(self.table[..., c, j])
        data["axes"] = np.array(self.axes, dtype=object)
        data["wrench_names"] = np.array(self.wrench_names, dtype=object)
        with open(path, "wb") as fh:
            savemat(fh, data, do_compression=False, oned_as="column")

    def _csv(self, path: Path) -> None:
        def spec(names: Sequence[str], units: Sequence[str]) -> str:
            return ", ".join(f"{a} [{u}]" for a, u in zip(names, units, strict=True))

        lines = [
            "# coilbench commutation table, version 1: currents i = T(p) w",
            "# axes: " + spec(self.axes, self.axis_units),
            "# wrench: " + spec(self.wrench_names, self.wrench_units),
            "# T_<coil>_<component>: current [A] per unit of that wrench component",
        ]
        if self.gain is not None and self.offset is not None:
            lines.append("# correction: commands [A] = (T w - offset) / gain, per coil")
            lines.append("# gain: " + " ".join(f"{v:.17g}" for v in self.gain))
            lines.append("# offset_A: " + " ".join(f"{v:.17g}" for v in self.offset))
        heads = [f"{a}_{u}" for a, u in zip(self.axes, self.axis_units, strict=True)]
        lines.append(",".join([*heads, *self._columns()]))
        grid = np.meshgrid(*self.breakpoints, indexing="ij")
        flat_axes = np.stack([g.reshape(-1) for g in grid], axis=1)
        flat_t = self.table.reshape(flat_axes.shape[0], -1)
        for a, t in zip(flat_axes, flat_t, strict=True):
            lines.append(",".join(f"{v:.17g}" for v in (*a, *t)))
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> CommutationTable:
        """Read a table written by :meth:`save` as ``.npz`` or ``.csv``."""
        p = Path(path)
        if p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as d:
                axes = tuple(str(a) for a in d["axes"])
                return cls(
                    axes,
                    tuple(d[f"bp_{a}"] for a in axes),
                    d["table"],
                    tuple(str(w) for w in d["wrench_names"]),
                    tuple(str(w) for w in d["wrench_units"]),
                    tuple(str(u) for u in d["axis_units"]),
                    d["gain"] if "gain" in d.files else None,
                    d["offset"] if "offset" in d.files else None,
                )
        if p.suffix == ".csv":
            return _read_csv(p)
        raise ProblemError(f"path: expected a .npz or .csv file, got {str(path)!r}")

    def c_header(self, prefix: str = "cb_table") -> str:
        """A C99 header: the grid and table as ``static const double`` and a lookup routine.

        ``int <prefix>_currents(const double x[AXES], const double w[M], double i[N])``
        interpolates :math:`T` linearly (bilinearly for two axes) and writes
        :math:`i = T w`, then the commands ``(i - offset) / gain`` when a correction is
        set. It returns 0, or 1 when a coordinate lies outside the grid (``i`` is then
        left untouched: nothing is clipped). Breakpoints may be non-uniform (a binary
        search); no allocation, no recursion, fixed loop bounds.
        """
        return _c_header(self, prefix)

    def _header(self, path: Path) -> None:
        path.write_text(self.c_header(), encoding="utf-8")


def _specs(text: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``"Fx [N], Fz [N]"`` -> (names, units)."""
    names, units = [], []
    for part in text.split(","):
        name, _, unit = part.strip().partition(" [")
        names.append(name)
        units.append(unit.rstrip("]"))
    return tuple(names), tuple(units)


def _read_csv(path: Path) -> CommutationTable:
    header: list[str] = []
    with open(path, encoding="utf-8") as fh:
        line = ""
        for line in fh:
            if not line.startswith("#"):
                break
            header.append(line[1:].strip())
        cols = line.strip().split(",")
        try:
            rows = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=np.float64)
        except ValueError as exc:
            raise ProblemError(f"{path.name}: a data row is not numbers ({exc})") from exc
    meta = {k.strip(): v.strip() for k, _, v in (h.partition(":") for h in header)}
    if "axes" not in meta or "wrench" not in meta:
        raise ProblemError(f"{path.name}: the header lacks the 'axes' or 'wrench' line")
    axes, units = _specs(meta["axes"])
    wrench_names, wrench_units = _specs(meta["wrench"])
    na, m = len(axes), len(wrench_names)
    if rows.size == 0 or rows.shape[1] != len(cols) or (len(cols) - na) % m:
        raise ProblemError(f"{path.name}: the columns do not match the header")
    bps = tuple(np.unique(rows[:, j]) for j in range(na))
    grid = tuple(b.size for b in bps)
    mesh = np.stack([g.reshape(-1) for g in np.meshgrid(*bps, indexing="ij")], axis=1)
    if rows.shape[0] != mesh.shape[0] or not np.array_equal(rows[:, :na], mesh):
        raise ProblemError(f"{path.name}: the rows are not the {grid} grid in order")
    table = rows[:, na:].reshape(*grid, (len(cols) - na) // m, m)
    gain, offset = meta.get("gain"), meta.get("offset_A")
    return CommutationTable(
        axes,
        bps,
        table,
        wrench_names,
        wrench_units,
        units,
        None if gain is None else np.array(gain.split(), dtype=np.float64),
        None if offset is None else np.array(offset.split(), dtype=np.float64),
    )


def commutation_table(
    plan: Any,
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
    """
    base = np.array(pose, dtype=np.float64)
    if base.shape != (plan.pose_size,) or not np.isfinite(base).all():
        raise ProblemError(f"pose: expected {plan.pose_size} finite values, got {pose!r}")
    if len(axes) not in (1, 2):
        raise ProblemError(f"axes: expected one or two, got {len(axes)}")
    names = tuple(str(a[0]) for a in axes)
    idx = [int(a[1]) for a in axes]
    bps = tuple(_axis(a[2], f"breakpoints of {a[0]}") for a in axes)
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


def _c_array(name: str, values: FloatArray) -> str:
    """A flat ``static const double`` array, one value per line group, round-trip exact."""
    flat = values.reshape(-1)
    rows = [", ".join(f"{v:.17g}" for v in flat[j : j + 6]) for j in range(0, flat.size, 6)]
    body = ",\n    ".join(rows)
    return f"static const double {name}[{flat.size}] = {{\n    {body}\n}};"


def _c_header(tab: CommutationTable, prefix: str) -> str:
    p = prefix
    n, m, na = tab.n_coils, tab.table.shape[-1], len(tab.axes)
    guard = f"{p.upper()}_H"
    parts = [
        f"/* Generated by coilbench: commutation table over {', '.join(tab.axes)}. */",
        "/* i = T(p) w, linear interpolation; see allocator/tables.py. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        f"#define {p.upper()}_N {n}",
        f"#define {p.upper()}_M {m}",
        f"#define {p.upper()}_AXES {na}",
        "#define " + p.upper() + "_OUTSIDE 1",
    ]
    for a, b in zip(tab.axes, tab.breakpoints, strict=True):
        parts.append(f"#define {p.upper()}_K_{a.upper()} {b.size}")
        parts.append(_c_array(f"{p}_bp_{a}", b))
    parts.append(_c_array(f"{p}_T", tab.table.reshape(-1, n, m)))
    if tab.gain is not None and tab.offset is not None:
        parts.append(_c_array(f"{p}_gain", tab.gain))
        parts.append(_c_array(f"{p}_offset", tab.offset))
    search = f"""
static int {p}_locate(const double *bp, int k, double x, int *j, double *t)
{{
    int lo = 0, hi = k - 1, step;
    if (!(x >= bp[0] && x <= bp[k - 1])) return {p.upper()}_OUTSIDE;
    for (step = 0; step < 64 && hi - lo > 1; ++step) {{
        int mid = lo + (hi - lo) / 2;
        if (bp[mid] <= x) lo = mid; else hi = mid;
    }}
    *j = lo;
    *t = (x - bp[lo]) / (bp[lo + 1] - bp[lo]);
    return 0;
}}
"""
    parts.append(search)
    k1 = f"{p.upper()}_K_{tab.axes[0].upper()}"
    if na == 1:
        body = f"""    int j0, c, r;
    double t0;
    double out[{n}];
    if ({p}_locate({p}_bp_{tab.axes[0]}, {k1}, x[0], &j0, &t0)) return {p.upper()}_OUTSIDE;
    for (c = 0; c < {n}; ++c) {{
        double s = 0.0;
        for (r = 0; r < {m}; ++r)
            s += ((1.0 - t0) * {p}_T[(j0 * {n} + c) * {m} + r] + t0 * {p}_T[((j0 + 1) * {n} + c) * {m} + r]) * w[r];
        out[c] = s;
    }}"""
    else:
        k2 = f"{p.upper()}_K_{tab.axes[1].upper()}"
        body = f"""    int j0, j1, c, r;
    double t0, t1;
    double out[{n}];
    if ({p}_locate({p}_bp_{tab.axes[0]}, {k1}, x[0], &j0, &t0)) return {p.upper()}_OUTSIDE;
    if ({p}_locate({p}_bp_{tab.axes[1]}, {k2}, x[1], &j1, &t1)) return {p.upper()}_OUTSIDE;
    for (c = 0; c < {n}; ++c) {{
        double s = 0.0;
        for (r = 0; r < {m}; ++r) {{
            const int a = j0 * {k2} + j1, b = (j0 + 1) * {k2} + j1;
            double v = (1.0 - t0) * ((1.0 - t1) * {p}_T[(a * {n} + c) * {m} + r] + t1 * {p}_T[((a + 1) * {n} + c) * {m} + r])
                     + t0 * ((1.0 - t1) * {p}_T[(b * {n} + c) * {m} + r] + t1 * {p}_T[((b + 1) * {n} + c) * {m} + r]);
            s += v * w[r];
        }}
        out[c] = s;
    }}"""
    if tab.gain is not None:
        finish = f"    for (c = 0; c < {n}; ++c) i[c] = (out[c] - {p}_offset[c]) / {p}_gain[c];"
    else:
        finish = f"    for (c = 0; c < {n}; ++c) i[c] = out[c];"
    parts.append(
        f"""/* 0: i holds the currents (commands with the correction); {p.upper()}_OUTSIDE: a
   coordinate is outside the grid and i is untouched. */
static int {p}_currents(const double x[{na}], const double w[{m}], double i[{n}])
{{
{body}
{finish}
    return 0;
}}
#endif
"""
    )
    return "\n".join(parts)
