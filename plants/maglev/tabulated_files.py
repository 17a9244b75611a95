"""The files of a :class:`~plants.maglev.tabulated.TabulatedModel`: ``.npz`` and CSV.

The layouts are those of :mod:`plants.maglev.tabulated`'s docstring. Every reader raises
:class:`~allocator.ProblemError` naming the file and the field for empty, truncated,
corrupt or inconsistent content, and the :class:`OSError` as it is for a file that
cannot be opened; a writer replaces its target atomically.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, TypeVar

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import ProblemError
from allocator.tables import read_npz

from .params import MaglevParameters

__all__ = ["CSV_COLUMNS", "MapData"]

T = TypeVar("T")


class MapData(Protocol):
    """What the writers read of a map (:class:`~plants.maglev.tabulated.TabulatedModel`)."""

    @property
    def u(self) -> FloatArray:
        """Coil-local coordinates [m]."""
        ...

    @property
    def gaps(self) -> FloatArray:
        """Clearances [m]."""
        ...

    @property
    def values(self) -> FloatArray:
        """The map (maps, 3, gaps, u)."""
        ...

    @property
    def coil_offsets(self) -> FloatArray:
        """Coil offsets [m]."""
        ...

    @property
    def outside(self) -> str:
        """``"zero"`` or ``"error"``."""
        ...

    @property
    def shared(self) -> bool:
        """One map for every coil."""
        ...

    @property
    def n_coils(self) -> int:
        """Number of coils."""
        ...


#: The columns of the CSV format.
CSV_COLUMNS = ("map", "gap_m", "u_m", "fx_N_per_A", "fz_N_per_A", "moment_Nm_per_A")


def save(self: MapData, path: str | os.PathLike[str]) -> Path:
    """Write the map ``self`` as ``.npz`` or ``.csv`` (by the suffix), atomically."""
    p = Path(path)
    if p.suffix not in (".npz", ".csv"):
        raise ProblemError(f"path: expected a .npz or .csv file name, got {str(path)!r}")
    tmp = p.with_name(p.name + ".tmp" + p.suffix)
    try:
        if p.suffix == ".npz":
            np.savez(
                tmp,
                u=self.u,
                gaps=self.gaps,
                values=self.values,
                coil_offsets=self.coil_offsets,
                outside=np.array(self.outside),
            )
        else:
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(_csv_text(self))
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)  # no half-written file left beside the target
        raise
    return p


def load(cls: Callable[..., T], path: str | os.PathLike[str], params: MaglevParameters) -> T:
    """Read a map written by :meth:`save` (``.npz`` or ``.csv``).

    Content that is not such a map (empty, truncated, corrupt, a field missing, of the
    wrong type or inconsistent with the others or with ``params``) raises
    :class:`~allocator.ProblemError` naming the file and the field; a file that
    cannot be opened, the :class:`OSError`.
    """
    p = Path(path)
    if p.suffix == ".npz":
        d = read_npz(p, ("u", "gaps", "values", "coil_offsets"), ("outside",))
        if d["outside"].ndim != 0:
            raise ProblemError(
                f"{p.name}: field 'outside' must be one word, got {d['outside'].tolist()!r}"
            )
        args = (d["u"], d["gaps"], d["values"], d["coil_offsets"], str(d["outside"]))
        try:
            return cls(params, *args)
        except ProblemError as exc:
            raise ProblemError(f"{p.name}: {exc}") from exc
    if p.suffix == ".csv":
        try:
            return _read_csv(cls, p, params)
        except ProblemError as exc:
            if str(exc).startswith(p.name):
                raise
            raise ProblemError(f"{p.name}: {exc}") from exc
    raise ProblemError(f"path: expected a .npz or .csv file name, got {str(path)!r}")


def _csv_text(model: MapData) -> str:
    """The CSV form of a map (see the module docstring)."""
    lines = [
        "# coilbench tabulated maglev effectiveness map, version 1",
        "# u_m: coil-local coordinate u = c_k - px of the coil's force point [m]",
        "# gap_m: clearance of the force point below the magnets, minus force_depth [m]",
        "# fx_N_per_A, fz_N_per_A: force on the translator per ampere, translator frame [N/A]",
        "# moment_Nm_per_A: moment about the coil's force point per ampere [N*m/A]",
        "# map: coil index (0-based), or -1 for one map shared by all coils",
        f"# outside: {model.outside}",
        "# coil_offsets_m: " + " ".join(f"{v:.17g}" for v in model.coil_offsets),
        ",".join(CSV_COLUMNS),
    ]
    maps = [-1] if model.shared else list(range(model.n_coils))
    for m, vm in zip(maps, model.values, strict=True):
        for j, g in enumerate(model.gaps):
            for i, u in enumerate(model.u):
                fx, fz, mo = vm[:, j, i]
                lines.append(f"{m},{g:.17g},{u:.17g},{fx:.17g},{fz:.17g},{mo:.17g}")
    return "\n".join(lines) + "\n"


def _read_csv(cls: Callable[..., T], path: Path, params: MaglevParameters) -> T:
    """Parse the CSV form (see the module docstring)."""
    outside: str = "error"
    offsets: FloatArray | None = None
    where = path.name
    with open(path, encoding="utf-8") as fh:
        header = []
        line = ""
        try:
            for line in fh:
                if not line.startswith("#"):
                    break
                header.append(line[1:].strip())
            if line.strip() != ",".join(CSV_COLUMNS):
                raise ProblemError(
                    f"{where}: expected the column header {','.join(CSV_COLUMNS)!r}, got "
                    f"{line.strip()!r}"
                )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "no data": refused below
                rows = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=np.float64)
        except ProblemError:
            raise
        except UnicodeError as exc:
            raise ProblemError(f"{where}: not a text (UTF-8) file ({exc})") from exc
        except ValueError as exc:
            raise ProblemError(
                f"{where}: a data row is not {len(CSV_COLUMNS)} numbers ({exc})"
            ) from exc
    if rows.size == 0:
        raise ProblemError(f"{where}: no data rows")
    for h in header:
        if h.startswith("outside:"):
            outside = h.split(":", 1)[1].strip()
        elif h.startswith("coil_offsets_m:"):
            text = h.split(":", 1)[1]
            try:
                offsets = np.array(text.split(), dtype=np.float64)
            except ValueError as exc:
                raise ProblemError(
                    f"{where}: header field 'coil_offsets_m' is not numbers: {text.strip()!r}"
                ) from exc
    if rows.shape[1] != len(CSV_COLUMNS):
        raise ProblemError(f"{where}: expected {len(CSV_COLUMNS)} columns, got {rows.shape[1]}")
    if not np.isfinite(rows[:, :3]).all():
        j = int(np.argmax(~np.isfinite(rows[:, :3]).all(axis=1)))
        raise ProblemError(f"{where}: data row {j + 1}: map, gap_m and u_m must be finite")
    maps = np.unique(rows[:, 0])
    n = int(params.n_coils)
    if not (np.array_equal(maps, [-1.0]) or np.array_equal(maps, np.arange(n))):
        raise ProblemError(
            f"{where}: column 'map' must be -1 on every row (one shared map) or the coil "
            f"indices 0..{n - 1} (one map each), got {maps.tolist()[:12]}"
        )
    gaps, u = np.unique(rows[:, 1]), np.unique(rows[:, 2])
    want = maps.size * gaps.size * u.size
    if rows.shape[0] != want:
        raise ProblemError(
            f"{where}: {rows.shape[0]} rows do not fill a grid of {maps.size} map(s) × "
            f"{gaps.size} gaps × {u.size} coordinates"
        )
    order = np.lexsort((rows[:, 2], rows[:, 1], rows[:, 0]))
    grid = np.stack([a.ravel() for a in np.meshgrid(maps, gaps, u, indexing="ij")], axis=1)
    if not np.array_equal(rows[order, :3], grid):
        raise ProblemError(
            f"{where}: the rows do not cover each (map, gap_m, u_m) grid point exactly once"
        )
    values = rows[order, 3:].reshape(maps.size, gaps.size, u.size, 3).transpose(0, 3, 1, 2)
    return cls(params, u, gaps, values, offsets, outside)
