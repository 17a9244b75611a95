"""The files of a :class:`~allocator.tables.CommutationTable`: ``.npz``, CSV and ``.mat``.

The layouts are those of :mod:`allocator.tables`; :func:`read_npz` is shared with
:class:`~plants.maglev.tabulated.TabulatedModel`. Every reader raises
:class:`~allocator.ProblemError` naming the file and the field for empty, truncated,
corrupt or inconsistent content, and the :class:`OSError` as it is for a file that cannot
be opened. scipy is imported only by the ``.mat`` writer.
"""

from __future__ import annotations

import os
import warnings
import zipfile
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np

from .arrays import FloatArray
from .errors import ProblemError

__all__ = ["TableData", "read_npz"]

T = TypeVar("T")


class TableData(Protocol):
    """What the writers read of a table (:class:`~allocator.tables.CommutationTable`)."""

    @property
    def axes(self) -> tuple[str, ...]:
        """Names of the axes."""
        ...

    @property
    def breakpoints(self) -> tuple[FloatArray, ...]:
        """One breakpoint vector per axis."""
        ...

    @property
    def table(self) -> FloatArray:
        """:math:`T` on the grid, (k_1[, k_2], n_coils, m)."""
        ...

    @property
    def wrench_names(self) -> tuple[str, ...]:
        """Names of the wrench components."""
        ...

    @property
    def wrench_units(self) -> tuple[str, ...]:
        """Units of the wrench components."""
        ...

    @property
    def axis_units(self) -> tuple[str, ...]:
        """Units of the axes."""
        ...

    @property
    def gain(self) -> FloatArray | None:
        """The correction's gain (n_coils,), or None."""
        ...

    @property
    def offset(self) -> FloatArray | None:
        """The correction's offset (n_coils,), or None."""
        ...

    @property
    def n_coils(self) -> int:
        """Coils of the table."""
        ...


#: What numpy's readers raise on content that is not what they expect: the file was
#: opened, so each of these means corrupt, truncated or foreign content.
_CORRUPT = (
    ValueError,
    EOFError,
    KeyError,
    OSError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
    RuntimeError,
    UnicodeError,
)


def read_npz(
    path: str | os.PathLike[str], numeric: Sequence[str], text: Sequence[str] = ()
) -> dict[str, np.ndarray]:
    """The arrays of a ``.npz`` file, or a ProblemError naming the file and the field.

    Parameters
    ----------
    path
        The ``.npz`` file.
    numeric
        Names of arrays that must be present and hold real numbers (integer or floating
        dtype, never complex, boolean, text or objects).
    text
        Names of arrays that must be present and hold strings.

    Returns
    -------
    dict of str to ndarray
        Every array of the file by name (the ones not named above as they are).

    Raises
    ------
    OSError
        The file cannot be opened (not found, a folder, no permission), as it is.
    ProblemError
        It opens but is not a readable ``.npz`` (empty, truncated, corrupt, pickled
        objects), lacks a named array, or a named array has the wrong kind.
    """
    p = Path(path)
    with open(p, "rb") as fh:  # not found, a folder, no permission: the OSError as it is
        try:
            with np.load(fh, allow_pickle=False) as d:
                files = list(d.files)
                missing = [k for k in (*numeric, *text) if k not in files]
                if missing:
                    raise ProblemError(f"{p.name}: missing arrays {missing} (has {files})")
                out = {k: np.asarray(d[k]) for k in files}
        except ProblemError:
            raise
        except _CORRUPT as exc:
            raise ProblemError(
                f"{p.name}: not a readable .npz file ({type(exc).__name__}: {exc})"
            ) from exc
    for k in numeric:
        if out[k].dtype.kind not in "iuf":
            raise ProblemError(f"{p.name}: field {k!r} must hold real numbers, got {out[k].dtype}")
    for k in text:
        if out[k].dtype.kind != "U":
            raise ProblemError(f"{p.name}: field {k!r} must hold text, got {out[k].dtype}")
    return out


def _numbers(text: str, field: str, where: str) -> FloatArray:
    """Whitespace-separated numbers of a header line, or a ProblemError naming both."""
    try:
        return np.array(text.split(), dtype=np.float64)
    except ValueError as exc:
        raise ProblemError(f"{where}: header field {field!r} is not numbers: {text!r}") from exc


def _arrays(self: TableData) -> dict[str, Any]:
    """The numeric arrays every format holds: ``bp_<axis>``, ``table``, ``gain``, ``offset``."""
    out: dict[str, Any] = {f"bp_{a}": b for a, b in zip(self.axes, self.breakpoints, strict=True)}
    out["table"] = self.table
    if self.gain is not None and self.offset is not None:
        out["gain"], out["offset"] = self.gain, self.offset
    return out


def write_npz(self: TableData, path: Path) -> None:
    """Write ``self`` as ``.npz`` to ``path``."""
    np.savez(
        path,
        **_arrays(self),
        axes=np.array(self.axes),
        axis_units=np.array(self.axis_units),
        wrench_names=np.array(self.wrench_names),
        wrench_units=np.array(self.wrench_units),
    )


def write_mat(self: TableData, path: Path) -> None:
    """Write ``self`` as ``.mat`` (Simulink's n-D Lookup Table layout) to ``path``."""
    from scipy.io import savemat

    data = _arrays(self)
    for c in range(self.n_coils):
        for j, w in enumerate(self.wrench_names):
            data[f"T_c{c + 1:02d}_{w}"] = np.ascontiguousarray(self.table[..., c, j])
    data["axes"] = np.array(self.axes, dtype=object)
    data["wrench_names"] = np.array(self.wrench_names, dtype=object)
    with open(path, "wb") as fh:
        savemat(fh, data, do_compression=False, oned_as="column")


def write_csv(self: TableData, path: Path) -> None:
    """Write ``self`` as CSV (``#`` header lines, ``%.17g`` rows) to ``path``."""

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
    lines.append(
        ",".join(
            [*heads, *[f"T_{c + 1}_{w}" for c in range(self.n_coils) for w in self.wrench_names]]
        )
    )
    grid = np.meshgrid(*self.breakpoints, indexing="ij")
    flat_axes = np.stack([g.reshape(-1) for g in grid], axis=1)
    flat_t = self.table.reshape(flat_axes.shape[0], -1)
    for a, t in zip(flat_axes, flat_t, strict=True):
        lines.append(",".join(f"{v:.17g}" for v in (*a, *t)))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def load(cls: Callable[..., T], path: str | os.PathLike[str]) -> T:
    """Read a table written by :meth:`save` as ``.npz`` or ``.csv``.

    Content that is not such a table (empty, truncated, corrupt, fields missing or
    inconsistent) raises :class:`~allocator.ProblemError` naming the file and the
    field; a file that cannot be opened, the :class:`OSError`.
    """
    p = Path(path)
    if p.suffix == ".npz":
        text = ("axes", "axis_units", "wrench_names", "wrench_units")
        d = read_npz(p, ("table",), text)
        for k in text:
            if d[k].ndim != 1:
                raise ProblemError(f"{p.name}: field {k!r} must be a 1-D list of names")
        axes = tuple(str(a) for a in d["axes"])
        corr = [k for k in ("gain", "offset") if k in d]
        needed = [f"bp_{a}" for a in axes] + corr
        missing = [k for k in needed if k not in d]
        if missing:
            raise ProblemError(f"{p.name}: missing arrays {missing}")
        for k in needed:
            if d[k].dtype.kind not in "iuf":
                raise ProblemError(
                    f"{p.name}: field {k!r} must hold real numbers, got {d[k].dtype}"
                )
        try:
            return cls(
                axes,
                tuple(d[f"bp_{a}"] for a in axes),
                d["table"],
                tuple(str(w) for w in d["wrench_names"]),
                tuple(str(w) for w in d["wrench_units"]),
                tuple(str(u) for u in d["axis_units"]),
                d.get("gain"),
                d.get("offset"),
            )
        except ProblemError as exc:
            raise ProblemError(f"{p.name}: {exc}") from exc
    if p.suffix == ".csv":
        try:
            return _read_csv(cls, p)
        except ProblemError as exc:
            if str(exc).startswith(p.name):
                raise
            raise ProblemError(f"{p.name}: {exc}") from exc
    raise ProblemError(f"path: expected a .npz or .csv file, got {str(path)!r}")


def _specs(text: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``"Fx [N], Fz [N]"`` -> (names, units); the table checks them."""
    names, units = [], []
    for part in text.split(","):
        name, _, unit = part.strip().partition(" [")
        names.append(name)
        units.append(unit[:-1] if unit.endswith("]") else "")
    return tuple(names), tuple(units)


def _read_csv(cls: Callable[..., T], path: Path) -> T:
    """The table of a CSV file written by :func:`write_csv`."""
    header: list[str] = []
    where = path.name
    with open(path, encoding="utf-8") as fh:
        try:
            line = ""
            for line in fh:
                if not line.startswith("#"):
                    break
                header.append(line[1:].strip())
            cols = line.strip().split(",")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "no data": refused below
                rows = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=np.float64)
        except UnicodeError as exc:
            raise ProblemError(f"{where}: not a text (UTF-8) file ({exc})") from exc
        except ValueError as exc:
            raise ProblemError(f"{where}: a data row is not numbers ({exc})") from exc
    meta = {k.strip(): v.strip() for k, _, v in (h.partition(":") for h in header)}
    if "axes" not in meta or "wrench" not in meta:
        raise ProblemError(f"{where}: the header lacks the 'axes' or 'wrench' line")
    axes, units = _specs(meta["axes"])
    wrench_names, wrench_units = _specs(meta["wrench"])
    na, m = len(axes), len(wrench_names)
    if rows.size == 0:
        raise ProblemError(f"{where}: no data rows")
    if rows.shape[1] != len(cols) or len(cols) <= na or (len(cols) - na) % m:
        raise ProblemError(
            f"{where}: {rows.shape[1]} numbers a row under {len(cols)} columns do not match "
            f"the header's {na} axes and {m} wrench components"
        )
    n = (len(cols) - na) // m
    heads = [f"{a}_{u}" for a, u in zip(axes, units, strict=True)]
    want = heads + [f"T_{c + 1}_{w}" for c in range(n) for w in wrench_names]
    if cols != want:
        bad = next(j for j, (a, b) in enumerate(zip(cols, want, strict=True)) if a != b)
        raise ProblemError(
            f"{where}: column {bad} is {cols[bad]!r}, the header's axes and wrench say {want[bad]!r}"
        )
    if not np.isfinite(rows[:, :na]).all():
        raise ProblemError(f"{where}: the axis columns {heads} must be finite")
    bps = tuple(np.unique(rows[:, j]) for j in range(na))
    grid = tuple(b.size for b in bps)
    mesh = np.stack([g.reshape(-1) for g in np.meshgrid(*bps, indexing="ij")], axis=1)
    if rows.shape[0] != mesh.shape[0] or not np.array_equal(rows[:, :na], mesh):
        raise ProblemError(f"{where}: the rows are not the {grid} grid in order")
    table = rows[:, na:].reshape(*grid, n, m)
    gain, offset = meta.get("gain"), meta.get("offset_A")
    return cls(
        axes,
        bps,
        table,
        wrench_names,
        wrench_units,
        units,
        None if gain is None else _numbers(gain, "gain", where),
        None if offset is None else _numbers(offset, "offset_A", where),
    )
