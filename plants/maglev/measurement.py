"""What a lab measures on the maglev actuator: a load cell, the amplifiers, single-coil sweeps.

The measurement protocol of the fitted commutation model. An H-drive moves the translator
to positions ``px`` at a clearance ``pz`` (θ = 0); with only amplifier ``k`` enabled
(the others off, so their coils carry no current), it is commanded each current of
``currents`` and the load cell reads the wrench ``[Fx, Fz, Ty]`` on the translator about
its centre of mass. Per reading, with the amplifier :math:`i_k = g_k c + o_k`,

.. math::

    w = \\Gamma_k(p_x, p_z)\\,(g_k c + o_k) + \\varepsilon, \\qquad
    \\varepsilon \\sim \\mathcal N(0, \\mathrm{diag}(\\sigma_F^2, \\sigma_F^2, \\sigma_T^2)).

The defaults: commands −2, 0 and +2 A; clearances 1.5 and 2.5 mm (2 mm stays held out
for validation); positions at most 0.75 mm apart across the given stroke, both ends
included (the 5th harmonic's period is 2τn/5 ≈ 8.5 mm); σ_F = 0.02 N and σ_T = 0.2 mN·m
(the load cell of seed 000's section V, estimate). The number of readings is
``n_coils × len(currents) × len(clearances) × positions`` and is refused above
``max_readings`` (30 000).

The readings are all that :func:`plants.maglev.fit.fit_profile` sees: never the plant's
field, coil offsets or amplifier errors.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from allocator.arrays import FloatArray, IntArray
from allocator.errors import ProblemError

from .true import TrueMaglevActuator

__all__ = [
    "CSV_COLUMNS",
    "LabCorrection",
    "LoadCell",
    "Measurements",
    "SweepProtocol",
    "load_csv",
    "measure",
    "save_csv",
]


class LabCorrection(Protocol):
    """What :func:`measure` needs of a lab calibration (``calibration.LabCalibration``)."""

    @property
    def clearance_error(self) -> float:
        """Estimated true minus indicated clearance of the sweeps [m]."""
        ...

    def correct(self, readings: FloatArray) -> FloatArray:
        """Readings (k, 3) corrected for the load cell's matrix.

        Parameters
        ----------
        readings : ndarray, shape (k, 3)

        Returns
        -------
        ndarray, shape (k, 3)
        """
        ...


def _numbers(value: object, name: str) -> np.ndarray:
    """``value`` as an array of real numbers (integer or floating), or a ProblemError."""
    a = np.asarray(value) if not isinstance(value, str) else np.array(value)
    if a.dtype.kind not in "iuf":
        raise ProblemError(f"Measurements.{name}: expected real numbers, got {a.dtype}")
    return a


@dataclass(frozen=True)
class LoadCell:
    """A seeded load cell reading ``[Fx, Fz, Ty]`` with Gaussian noise.

    Parameters
    ----------
    force_noise
        1σ noise of Fx and Fz per reading [N] (estimate: 0.02 N, the section V cell).
    torque_noise
        1σ noise of Ty per reading [N·m] (estimate: 0.2 mN·m).
    """

    force_noise: float = 0.02
    torque_noise: float = 2e-4

    def __post_init__(self) -> None:
        for name in ("force_noise", "torque_noise"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not (math.isfinite(v) and v >= 0)
            ):
                raise ProblemError(f"LoadCell.{name}: must be finite and >= 0, got {v!r}")

    @property
    def sigma(self) -> FloatArray:
        """The 1σ noise of ``[Fx, Fz, Ty]`` [N, N, N·m]."""
        return np.array([self.force_noise, self.force_noise, self.torque_noise])

    def read(self, wrench: FloatArray, rng: np.random.Generator) -> FloatArray:
        """Readings of true wrenches (k, m), m <= 3 (the first m components), with noise.

        The noise of component j is ``rng.normal(0, sigma[j])``, drawn for the whole
        (k, m) block at once.

        Parameters
        ----------
        wrench : ndarray, shape (k, m)
            True wrenches [N, N, N·m].
        rng : numpy.random.Generator

        Returns
        -------
        ndarray, shape (k, m)

        Raises
        ------
        ProblemError
            ``wrench`` not of shape (k, 1..3).
        """
        w = np.asarray(wrench, dtype=np.float64)
        if w.ndim != 2 or not 1 <= w.shape[1] <= 3:
            raise ProblemError(f"wrench: expected shape (k, 1..3), got {w.shape}")
        return np.asarray(w + rng.normal(0.0, 1.0, w.shape) * self.sigma[: w.shape[1]])


@dataclass(frozen=True)
class SweepProtocol:
    """The single-coil sweeps: commands, clearances, position spacing, data budget.

    Parameters
    ----------
    currents
        Commands of the enabled amplifier [A] (at least two distinct values).
    clearances
        Clearances of the sweeps [m], uniform and increasing, at least two (the fitted
        map interpolates between them).
    step
        Largest position spacing [m].
    max_readings
        The data budget: the protocol is refused above it.
    """

    currents: tuple[float, ...] = (-2.0, 0.0, 2.0)
    clearances: tuple[float, ...] = (1.5e-3, 2.5e-3)
    step: float = 0.75e-3
    max_readings: int = 30_000

    def __post_init__(self) -> None:
        for name in ("currents", "clearances"):
            v = getattr(self, name)
            raw = np.asarray(v) if isinstance(v, tuple | list | np.ndarray) else np.array([])
            if raw.dtype.kind not in "iuf":
                raise ProblemError(f"SweepProtocol.{name}: expected real numbers, got {v!r}")
            arr = raw.astype(np.float64)
            if arr.ndim != 1 or arr.size < 2 or not np.isfinite(arr).all():
                raise ProblemError(f"SweepProtocol.{name}: expected >= 2 finite values, got {v!r}")
            object.__setattr__(self, name, tuple(float(x) for x in arr))
        if len(set(self.currents)) < 2:
            raise ProblemError(
                f"SweepProtocol.currents: need two distinct commands, got {self.currents}"
            )
        g = np.array(self.clearances)
        if not (g[0] > 0 and (np.diff(g) > 0).all()):
            raise ProblemError(
                f"SweepProtocol.clearances: must be > 0 and increasing, got {self.clearances}"
            )
        if np.ptp(np.diff(g)) > 1e-9 * g[-1]:
            raise ProblemError(
                f"SweepProtocol.clearances: must be uniformly spaced, got {self.clearances}"
            )
        st = self.step
        if (
            isinstance(st, bool)
            or not isinstance(st, int | float | np.integer | np.floating)
            or not (math.isfinite(st) and st > 0)
        ):
            raise ProblemError(f"SweepProtocol.step: must be finite and > 0 [m], got {st!r}")
        object.__setattr__(self, "step", float(st))
        mr = self.max_readings
        if isinstance(mr, bool) or not isinstance(mr, int | np.integer) or mr < 1:
            raise ProblemError(f"SweepProtocol.max_readings: expected an integer >= 1, got {mr!r}")
        object.__setattr__(self, "max_readings", int(mr))

    def positions(self, stroke: tuple[float, float]) -> FloatArray:
        """Sweep positions [m]: both ends of ``stroke``, at most :attr:`step` apart.

        Parameters
        ----------
        stroke : tuple of float
            ``(lo, hi)`` [m].

        Returns
        -------
        ndarray

        Raises
        ------
        ProblemError
            A stroke that is not two finite increasing values.
        """
        raw = np.asarray(stroke) if not isinstance(stroke, str) else np.array([])
        if raw.shape != (2,) or raw.dtype.kind not in "iuf":
            raise ProblemError(f"stroke: expected two numbers (lo, hi) [m], got {stroke!r}")
        lo, hi = (float(v) for v in raw)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ProblemError(f"stroke: expected finite (lo, hi) with lo < hi, got {stroke!r}")
        return np.linspace(lo, hi, math.ceil((hi - lo) / self.step - 1e-9) + 1)

    def readings(self, n_coils: int, stroke: tuple[float, float]) -> int:
        """Load-cell readings the protocol takes.

        Parameters
        ----------
        n_coils : int
        stroke : tuple of float
            ``(lo, hi)`` [m].

        Returns
        -------
        int
        """
        n_pos = self.positions(stroke).size
        return n_coils * len(self.currents) * len(self.clearances) * n_pos


@dataclass(frozen=True)
class Measurements:
    """Load-cell readings of single-coil sweeps, one row per reading.

    Parameters
    ----------
    coil
        Index of the enabled coil, (r,).
    command
        Its command [A], (r,).
    px, pz
        Position and clearance of the reading [m], (r,) each (θ = 0).
    wrench
        The reading ``[Fx, Fz, Ty]`` [N, N, N·m], (r, 3).
    sigma
        The load cell's 1σ noise of ``[Fx, Fz, Ty]``.
    """

    coil: IntArray
    command: FloatArray
    px: FloatArray
    pz: FloatArray
    wrench: FloatArray
    sigma: FloatArray

    def __post_init__(self) -> None:
        """Check the shapes and types (the values' finiteness is the fit's to judge)."""
        coil = _numbers(self.coil, "coil")
        if coil.ndim != 1:
            raise ProblemError(f"Measurements.coil: expected shape (r,), got {coil.shape}")
        r = coil.shape[0]
        if coil.dtype.kind == "f":
            if not (np.isfinite(coil).all() and (coil == np.round(coil)).all()):
                raise ProblemError("Measurements.coil: expected integer coil indices")
        object.__setattr__(self, "coil", coil.astype(np.intp))
        for name in ("command", "px", "pz"):
            v = _numbers(getattr(self, name), name).astype(np.float64)
            if v.shape != (r,):
                raise ProblemError(
                    f"Measurements.{name}: expected shape ({r},) like coil, got {v.shape}"
                )
            object.__setattr__(self, name, v)
        w = _numbers(self.wrench, "wrench").astype(np.float64)
        if w.shape != (r, 3):
            raise ProblemError(f"Measurements.wrench: expected shape ({r}, 3), got {w.shape}")
        object.__setattr__(self, "wrench", w)
        sig = _numbers(self.sigma, "sigma").astype(np.float64)
        if sig.shape != (3,) or not (np.isfinite(sig).all() and (sig >= 0).all()):
            raise ProblemError(
                f"Measurements.sigma: expected 3 finite values >= 0 [N, N, N·m], got {sig!r}"
            )
        object.__setattr__(self, "sigma", sig)

    @property
    def readings(self) -> int:
        """Number of load-cell readings."""
        return int(self.coil.size)

    def select(self, keep: object) -> Measurements:
        """The readings where ``keep`` (a boolean mask or index array) holds.

        Parameters
        ----------
        keep : array_like of bool or int

        Returns
        -------
        Measurements
        """
        k = np.asarray(keep)
        return Measurements(
            self.coil[k], self.command[k], self.px[k], self.pz[k], self.wrench[k], self.sigma
        )


def measure(
    plant: TrueMaglevActuator,
    stroke: tuple[float, float],
    protocol: SweepProtocol | None = None,
    load_cell: LoadCell | None = None,
    seed: int = 0,
    correction: LabCorrection | None = None,
) -> Measurements:
    r"""Run the single-coil sweeps of ``protocol`` on the plant.

    With imperfections (``plant.lab``, docs/true_plant.md) the readings pass through the real lab:
    the sweep axis puts the translator at ``lab.position(px)`` (a repeatable per-position
    error and a scale error), the true clearance is the indicated one plus the reference
    error, θ is the fixture's tilt, the amplifier is the one before its drift
    (:meth:`~plants.maglev.true.TrueMaglevActuator.amplifier_at_calibration`), the
    magnets are at the reference temperature (``at_calibration``), and the
    cell indicates :math:`C w` plus a zero drift linear in the reading's index. The
    recorded ``px``, ``pz`` are the indicated ones.

    Parameters
    ----------
    plant
        The true actuator (its field, offsets and amplifier errors stay inside it).
    stroke
        ``(lo, hi)`` [m] the H-drive sweeps (e.g. the 5-coil stroke).
    protocol, load_cell
        The sweeps and the load cell (defaults: :class:`SweepProtocol`,
        :class:`LoadCell`).
    seed
        Seed of the load-cell noise.
    correction
        The lab's calibration of its chain
        (:class:`~plants.maglev.calibration.LabCalibration`, duck-typed: ``correct(w)``
        and ``clearance_error``): readings corrected by :math:`\hat C^{-1}` and the
        clearances set against the touch-down reference.

    Returns
    -------
    Measurements

    Raises
    ------
    ProblemError
        If the protocol exceeds its data budget.
    """
    if not isinstance(plant, TrueMaglevActuator):
        raise ProblemError(f"plant: expected TrueMaglevActuator, got {type(plant).__name__}")
    proto = protocol if protocol is not None else SweepProtocol()
    cell = load_cell if load_cell is not None else LoadCell()
    if not isinstance(proto, SweepProtocol):
        raise ProblemError(f"protocol: expected SweepProtocol, got {type(proto).__name__}")
    if not isinstance(cell, LoadCell):
        raise ProblemError(f"load_cell: expected LoadCell, got {type(cell).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ProblemError(f"seed: expected an integer >= 0, got {seed!r}")
    n = plant.n_coils
    total = proto.readings(n, stroke)
    if total > proto.max_readings:
        raise ProblemError(
            f"SweepProtocol: {total} load-cell readings exceed the budget max_readings = "
            f"{proto.max_readings} (coarser step or fewer currents/clearances)"
        )
    x = proto.positions(stroke)
    rng = np.random.default_rng(seed)
    lab = plant.lab
    # the lab's reality (issue 24): where the axis really is, the true clearance and tilt
    x_true = x if lab is None else lab.position(x)
    g_err, tilt = (0.0, 0.0) if lab is None else (lab.clearance_error, lab.sweep_tilt)
    if correction is not None:
        g_err -= correction.clearance_error  # the lab zeroes its z axis at the reference
    blocks = []
    done = 0
    for g in proto.clearances:
        gam = plant.effectiveness_many(x_true, g + g_err, tilt, at_calibration=True)  # per A
        for k in range(n):
            for c in proto.currents:
                cmd = np.zeros((x.size, n))
                cmd[:, k] = c
                actual = plant.amplifier_at_calibration(cmd)[:, k]  # only amplifier k is on
                true = gam[:, :, k] * actual[:, None]
                if lab is not None:
                    true = lab.read(true, (done + np.arange(x.size)) / total)
                done += x.size
                w = cell.read(true, rng)
                if correction is not None:
                    w = correction.correct(w)
                blocks.append((np.full(x.size, k), np.full(x.size, c), x, np.full(x.size, g), w))
    coil, command, px, pz, wrench = (np.concatenate(parts) for parts in zip(*blocks, strict=True))
    return Measurements(coil.astype(np.intp), command, px, pz, wrench, cell.sigma)


# ---- a user's own readings (issue 24, item 5) ---------------------------------------------

#: The columns of a readings CSV, in order, with their units.
CSV_COLUMNS = ("coil", "command_A", "px_m", "pz_m", "fx_N", "fz_N", "ty_Nm")


def save_csv(m: Measurements, path: str | os.PathLike[str]) -> Path:
    """Write readings as CSV: one header comment with the noise, then :data:`CSV_COLUMNS`.

    ``coil`` is the 0-based coil index, ``command_A`` the enabled amplifier's command
    [A], ``px_m``/``pz_m`` the indicated position and clearance [m], ``fx_N``, ``fz_N``,
    ``ty_Nm`` the load cell's reading about the translator's centre of mass [N, N, N·m].
    The first line, ``# sigma: σFx,σFz,σTy``, is the cell's 1σ noise [N, N, N·m].

    Parameters
    ----------
    m : Measurements
    path : str or os.PathLike

    Returns
    -------
    Path
    """
    out = Path(path)
    sig = ",".join(repr(float(v)) for v in m.sigma)
    lines = [f"# sigma: {sig}", ",".join(CSV_COLUMNS)]
    cols = (m.coil, m.command, m.px, m.pz, m.wrench[:, 0], m.wrench[:, 1], m.wrench[:, 2])
    for row in zip(*cols, strict=True):
        lines.append(",".join([str(int(row[0]))] + [repr(float(v)) for v in row[1:]]))
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


def load_csv(path: str | os.PathLike[str], correction: LabCorrection | None = None) -> Measurements:
    """Read :func:`save_csv`'s format (a lab's own readings) into :class:`Measurements`.

    With ``correction`` (the lab's :class:`~plants.maglev.calibration.LabCalibration`),
    the readings are corrected by its :math:`\\hat C^{-1}`; the clearances are taken as
    already referenced (the lab measured them against its touch-down).

    Parameters
    ----------
    path : str or os.PathLike
    correction : LabCorrection, optional

    Returns
    -------
    Measurements

    Raises
    ------
    ProblemError
        A missing file, a missing ``# sigma`` line, other columns than
        :data:`CSV_COLUMNS`, or a value that is not a number (naming the line and column).
    """
    p = Path(path)
    if not p.is_file():
        raise ProblemError(f"path: no readings file at {str(p)!r}")
    text = p.read_text(encoding="utf-8").splitlines()
    if len(text) < 2 or not text[0].startswith("# sigma:"):
        raise ProblemError(f"{p.name}: line 1 must be '# sigma: σFx,σFz,σTy' [N, N, N·m]")
    try:
        sigma = np.array([float(v) for v in text[0].split(":", 1)[1].split(",")])
    except ValueError as exc:
        raise ProblemError(f"{p.name}: line 1: the noise is not three numbers ({exc})") from None
    head = tuple(c.strip() for c in text[1].split(","))
    if head != CSV_COLUMNS:
        raise ProblemError(f"{p.name}: line 2: expected the columns {CSV_COLUMNS}, got {head}")
    rows = []
    for i, line in enumerate(text[2:], start=3):
        if not line.strip():
            continue
        parts = line.split(",")
        if len(parts) != len(CSV_COLUMNS):
            raise ProblemError(f"{p.name}: line {i}: expected {len(CSV_COLUMNS)} values")
        vals = []
        for name, v in zip(CSV_COLUMNS, parts, strict=True):
            try:
                vals.append(float(v))
            except ValueError:
                raise ProblemError(f"{p.name}: line {i}, {name}: not a number: {v!r}") from None
        rows.append(vals)
    if not rows:
        raise ProblemError(f"{p.name}: no readings")
    a = np.array(rows)
    wrench = a[:, 4:7]
    if correction is not None:
        wrench = correction.correct(wrench)
    return Measurements(a[:, 0], a[:, 1], a[:, 2], a[:, 3], wrench, sigma)
