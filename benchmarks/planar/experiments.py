"""The experiments of ``coilbench planar``: pose classes, open-loop ripple, the moves.

* **Pose classes** over the stroke (seeded random poses): the active-coil count (weight
  > 0 and = 1), the copper loss and peak current of hover + 14 m/s² along x on the model,
  and σ_min of the schedule's scaled Γ.
* **Open-loop ripple** on the true plant: the model's closed-form currents for hover +
  14 m/s² along the sweep, through the seeded amplifiers, into the true Γ; RMS and peak
  of true minus demanded wrench (mean included) along straight x, y and diagonal sweeps
  and an x sweep at rz = 10 mrad.
* **Moves** (jerk-limited, 14 m/s², jerk time 5 ms = 2800 m/s³): along x, y and the
  diagonal over 80 % of the stroke in that direction, at 1.4 m/s or the top speed that
  fits; an rz rotation of 16 mrad (−8 to +8 mrad) at 5 rad/s² up to 1 rad/s; and the x
  move with one active coil's amplifier switched off in its cruise.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from allocator.arrays import FloatArray
from allocator.errors import AllocatorError
from plants import PlanarMaglevActuator
from plants.maglev.planar.loop import (
    CoilFailure,
    LoopSettings,
    PlanarReference,
    PlanarRun,
    planar_move,
    simulate_planar,
)
from plants.maglev.planar.true import TruePlanarActuator, TruePlanarParameters

from ..constants import FAST_ACCEL, FAST_FRACTION, FAST_SPEED
from ..report import Progress

__all__ = [
    "JERK_TIME",
    "MOVES",
    "REFERENCE",
    "RIPPLE_KEYS",
    "SEEDS",
    "Bench",
]

SEEDS = {"tolerances": 1, "sensor_noise": 7, "poses": 3}
JERK_TIME = 5e-3  # [s]: 14 m/s² / 5 ms = 2800 m/s³ (the linear bench's)
RZ_MOVE = 16e-3  # [rad] the rz move, −8 to +8 mrad
RZ_ACCEL, RZ_RATE = 5.0, 1.0  # [rad/s²], [rad/s]
REFERENCE = {"xyz_um": 30.0, "rot_urad": 100.0}  # seed 000 §VI, ref. [10]
MOONSHOT = {"xyz_um": 10.0, "rot_urad": 30.0}
MOVES = ("x", "y", "diagonal", "rz")
RIPPLE_KEYS = ("fx_rms_N", "fy_rms_N", "fz_rms_N", "tx_rms_Nm", "ty_rms_Nm", "tz_rms_Nm")
_NAMES = ("fx", "fy", "fz", "tx", "ty", "tz")
_UNITS = ("N", "N", "N", "Nm", "Nm", "Nm")
GAP = 1e-3  # [m] nominal gap of every experiment


def ripple_metrics(err: FloatArray) -> dict[str, float]:
    """RMS and peak per component of a wrench error (k, 6), mean included."""
    out: dict[str, float] = {}
    for j, (n, u) in enumerate(zip(_NAMES, _UNITS, strict=True)):
        out[f"{n}_rms_{u}"] = float(np.sqrt(np.mean(err[:, j] ** 2)))
    for j, (n, u) in enumerate(zip(_NAMES, _UNITS, strict=True)):
        out[f"{n}_peak_{u}"] = float(np.abs(err[:, j]).max())
    return out


@dataclass
class Bench:
    """The model, the seeded true plant and the sizes of one run."""

    quick: bool
    verbose: bool = True

    def __post_init__(self) -> None:
        self.model = PlanarMaglevActuator()
        tp = TruePlanarParameters()
        if self.quick:  # coarser quadrature, 2.5× faster (docs/planar.md)
            tp = replace(tp, n_along=16, n_end=6)
        self.plant = TruePlanarActuator(tp, seed=SEEDS["tolerances"])
        self.params = self.model.params
        self.dt = 1.0 / self.params.sample_rate
        self.settle = 0.03 if self.quick else 0.1
        self.dwell_after = 0.02 if self.quick else 0.1
        self.scale = 0.08 if self.quick else 1.0  # of the move lengths
        self.settings = LoopSettings(seed=SEEDS["sensor_noise"])
        self.calibrated = self.model  # until :meth:`calibrate`

    # ---- the model over the stroke --------------------------------------------------------
    def pose_classes(self) -> dict[str, Any]:
        """Counts, loss, peak current and σ_min per pose class (seeded random poses)."""
        rng = np.random.default_rng(SEEDS["poses"])
        k = 200 if self.quick else 2000
        sched = self.model.schedule()
        (x0, x1), (y0, y1) = sched.stroke
        classes = {
            "flat_1mm": (GAP, 0.0, 0.0),
            "flat_2mm": (2e-3, 0.0, 0.0),
            "rz_10mrad": (GAP, 0.0, 10e-3),
            "tilt_0.5mrad": (GAP, 0.5e-3, 0.0),
        }
        m, g = self.params.mass, 9.81
        demand = np.array([m * FAST_ACCEL, 0.0, m * g, 0.0, 0.0, 0.0])
        plan = self.model.plan()
        out: dict[str, Any] = {}
        for name, (gap, tilt, rz) in classes.items():
            poses = np.column_stack(
                [
                    rng.uniform(x0, x1, k),
                    rng.uniform(y0, y1, k),
                    np.full(k, gap),
                    rng.uniform(-tilt, tilt, k),
                    rng.uniform(-tilt, tilt, k),
                    rng.uniform(-rz, rz, k),
                ]
            )
            w = sched.weights(poses)
            coils, d = sched.active(poses)
            sig = sched.sigma_min(poses, coils, d)
            res = plan.run(np.broadcast_to(demand, (k, 6)), poses)
            loss = self.params.resistance * (res.currents**2).sum(axis=1)
            out[name] = {
                "poses": k,
                "gap_mm": gap * 1e3,
                "tilt_mrad": tilt * 1e3,
                "rz_mrad": rz * 1e3,
                "active_min": int((w > 0).sum(axis=1).min()),
                "active_max": int((w > 0).sum(axis=1).max()),
                "full_weight_min": int((w >= 1).sum(axis=1).min()),
                "full_weight_max": int((w >= 1).sum(axis=1).max()),
                "mean_loss_W": float(loss.mean()),
                "peak_loss_W": float(loss.max()),
                "peak_current_A": float(np.abs(res.currents).max()),
                "sigma_min_N_per_A": float(sig.min()),
                "all_optimal": bool(res.ok.all()),
            }
        return out

    # ---- open loop --------------------------------------------------------------------
    def sweeps(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        """Sweep name -> (poses (k, 6), demanded wrench (6,))."""
        k = 40 if self.quick else 300
        (x0, x1), (y0, y1) = self.model.schedule().stroke
        s = np.linspace(0.0, 1.0, k)
        m, g = self.params.mass, 9.81
        z = np.full(k, GAP)
        zero = np.zeros(k)
        diag = np.array([x1 - x0, y1 - y0]) / np.hypot(x1 - x0, y1 - y0)
        margin = 0.98
        defs = {
            "x": (
                np.column_stack([margin * (x0 + (x1 - x0) * s), zero, z, zero, zero, zero]),
                (1.0, 0.0),
            ),
            "y": (
                np.column_stack([zero, margin * (y0 + (y1 - y0) * s), z, zero, zero, zero]),
                (0.0, 1.0),
            ),
            "diagonal": (
                np.column_stack(
                    [
                        margin * (x0 + (x1 - x0) * s),
                        margin * (y0 + (y1 - y0) * s),
                        z,
                        zero,
                        zero,
                        zero,
                    ]
                ),
                (float(diag[0]), float(diag[1])),
            ),
            "x_rz_10mrad": (
                np.column_stack(
                    [margin * (x0 + (x1 - x0) * s), zero, z, zero, zero, np.full(k, 10e-3)]
                ),
                (1.0, 0.0),
            ),
        }
        return {
            n: (p, np.array([m * FAST_ACCEL * u[0], m * FAST_ACCEL * u[1], m * g, 0, 0, 0]))
            for n, (p, u) in defs.items()
        }

    def calibrate(self, traces: dict[str, Any]) -> float:
        """The force depth :math:`d` [m] from the open-loop sweeps of the nominal model.

        A load-cell calibration in the spirit of seed 000's section V: the model puts each
        coil's force at the coil plane, the true force acts inside the bundles, so the
        true torque about the centre of mass misses :math:`d\\,(F_y, -F_x)`. Least squares
        over every sweep sample: :math:`d = \\sum(\\Delta T_x F_y - \\Delta T_y F_x) /
        \\sum(F_x^2 + F_y^2)`. The calibrated model's centre-of-mass height is
        :math:`h + d` (its torque arm).
        """
        num = den = 0.0
        for poses, err, w in traces.values():
            num += float(np.sum(err[:, 3] * w[1] - err[:, 4] * w[0]))
            den += float(poses.shape[0] * (w[0] ** 2 + w[1] ** 2))
        d = num / den
        self.calibrated = PlanarMaglevActuator(
            replace(self.params, com_height=self.params.com_height + d)
        )
        return d

    def ripple(
        self, model: PlanarMaglevActuator | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Ripple metrics (all sweeps together and per sweep) and the traces for plots."""
        plan = (self.model if model is None else model).plan()
        per: dict[str, Any] = {}
        traces: dict[str, Any] = {}
        errs = []
        for name, (poses, w) in self.sweeps().items():
            res = plan.run(np.broadcast_to(w, (poses.shape[0], 6)), poses)
            true = np.array(
                [self.plant.wrench(i, p) for i, p in zip(res.currents, poses, strict=True)]
            )
            err = true - w
            errs.append(err)
            per[name] = ripple_metrics(err)
            traces[name] = (poses, err, w)
        total = ripple_metrics(np.concatenate(errs))
        return {**total, "sweeps": per, "demand": "hover + 14 m/s² along the sweep"}, traces

    # ---- moves ---------------------------------------------------------------------------
    def reference(self, move: str) -> PlanarReference:
        """The reference of ``move`` (see the module docstring)."""
        (x0, x1), (y0, y1) = self.model.schedule().stroke
        kw: dict[str, Any] = {
            "accel": FAST_ACCEL,
            "jerk_time": JERK_TIME,
            "dt": self.dt,
            "dwell_after": self.dwell_after,
        }
        if move == "rz":
            dist = RZ_MOVE * self.scale
            start = np.array([0.0, 0.0, GAP, 0.0, 0.0, -dist / 2])
            kw.update(accel=RZ_ACCEL, v_max=RZ_RATE)
            return planar_move(start, np.array([0.0, 0, 0, 0, 0, 1]), dist, **kw)
        span = {"x": (x1 - x0, 0.0), "y": (0.0, y1 - y0), "diagonal": (x1 - x0, y1 - y0)}[move]
        length = float(np.hypot(*span))
        u = np.array(span) / length
        dist = FAST_FRACTION * length * self.scale
        start = np.array([-dist / 2 * u[0], -dist / 2 * u[1], GAP, 0.0, 0.0, 0.0])
        return planar_move(start, np.array([u[0], u[1], 0, 0, 0, 0]), dist, v_max=FAST_SPEED, **kw)

    def track(
        self,
        move: str,
        failure: CoilFailure | None = None,
        model: PlanarMaglevActuator | None = None,
    ) -> PlanarRun:
        """One closed-loop run (default: the calibrated model's commutation)."""
        return simulate_planar(
            self.plant,
            self.calibrated if model is None else model,
            self.reference(move),
            settings=self.settings,
            settle=self.settle,
            failure=failure,
        )

    def failure(self) -> CoilFailure:
        """The coil that carries the most current at the middle of the x move, off then."""
        ref = self.reference("x")
        k = int(np.argmin(np.abs(ref.t - 0.5 * ref.move_end)))
        w = np.array([self.params.mass * ref.acc[k, 0], 0.0, self.params.mass * 9.81, 0, 0, 0])
        i = self.model.commutate(w, ref.pose[k]).currents
        return CoilFailure(int(np.argmax(np.abs(i))), float(ref.t[k]))

    def limits(self) -> dict[str, Any]:
        """What limits the x move: the same move with one cause removed at a time.

        ``ideal_plant``: the true plant's first harmonic of the infinite array over the
        real bundles, no tolerances (the commutation error left is the bundles' own);
        ``no_sensor_noise``; ``no_delay`` (0 samples of computation delay);
        ``bandwidth_150Hz`` (every loop at 150 Hz).
        """
        ideal = TruePlanarActuator(replace(self.plant.params.ideal()))
        cases: dict[str, tuple[TruePlanarActuator, LoopSettings]] = {
            "ideal_plant": (ideal, self.settings),
            "no_sensor_noise": (
                self.plant,
                replace(
                    self.settings,
                    noise_position=0.0,
                    noise_angle=0.0,
                    quant_position=0.0,
                    quant_angle=0.0,
                ),
            ),
            "no_delay": (self.plant, replace(self.settings, delay_samples=0)),
            "bandwidth_150Hz": (
                self.plant,
                replace(
                    self.settings,
                    bandwidth_xy_hz=150.0,
                    bandwidth_z_hz=150.0,
                    bandwidth_tilt_hz=150.0,
                    bandwidth_rz_hz=150.0,
                ),
            ),
        }
        out: dict[str, Any] = {}
        for name, (plant, cfg) in cases.items():
            try:
                run = simulate_planar(
                    plant, self.calibrated, self.reference("x"), settings=cfg, settle=self.settle
                )
            except AllocatorError as exc:  # e.g. the translator left the stroke: say so
                out[name] = {"error": f"{type(exc).__name__}: {exc}"}
                continue
            out[name] = run.metrics()
        return out

    def tracking(
        self, prog: Progress
    ) -> tuple[dict[str, Any], dict[str, PlanarRun], Any, dict[str, Any]]:
        """Every move (calibrated and nominal model) and the coil failure (calibrated)."""
        runs: dict[str, PlanarRun] = {}
        out: dict[str, Any] = {}
        nominal: dict[str, Any] = {}
        for move in MOVES:
            runs[move] = self.track(move)
            out[move] = runs[move].metrics()
            if not self.quick or move == "x":  # --quick: the nominal model on x only
                nominal[move] = self.track(move, model=self.model).metrics()
            prog.step(f"move {move}")
        fail = self.failure()
        runs["coil_failure"] = self.track("x", fail)
        failure = {
            **runs["coil_failure"].metrics(),
            "coil": fail.coil,
            "time_s": fail.time,
            "move": "x",
        }
        prog.step("coil failure")
        return out, runs, failure, nominal
