"""A user's own readings (issue 24, item 5): CSV in, the same fit out, tabulated files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from allocator.errors import ProblemError
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.calibration import LabCalibration, LabSettings, calibrate_lab
from plants.maglev.fit import fit_profile, grow_per_coil
from plants.maglev.measurement import LoadCell, SweepProtocol, load_csv, measure, save_csv
from plants.maglev.tabulated import TabulatedModel
from plants.maglev.true import TrueMaglevActuator
from plants.maglev.true_params import Imperfections

ACT = LinearMaglevActuator()
PROTO = SweepProtocol(clearances=(1.25e-3, 1.75e-3, 2.25e-3, 2.75e-3), step=2e-3)


def test_csv_round_trip_gives_the_same_fit_and_a_loadable_model(tmp_path: Path) -> None:
    plant = TrueMaglevActuator(seed=1, imperfections=Imperfections.only("coil_shape"))
    m = measure(plant, ACT.scheme(5).stroke, PROTO, seed=3)
    back = load_csv(save_csv(m, tmp_path / "readings.csv"))
    for name in ("coil", "command", "px", "pz", "wrench", "sigma"):
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))
    a, b = fit_profile(m, ACT.params), fit_profile(back, ACT.params)
    np.testing.assert_array_equal(a.gains, b.gains)
    grown = grow_per_coil(b, back, ACT.params)
    path = grown.fit.model.save(tmp_path / "fitted.npz")
    again = TabulatedModel.load(path, ACT.params)
    poses = np.array([[0.01, 2e-3, 0.0]])
    coils = np.arange(10)[None]
    np.testing.assert_allclose(
        again.effectiveness(poses, coils), grown.fit.model.effectiveness(poses, coils), atol=1e-9
    )


def test_csv_with_the_labs_correction(tmp_path: Path) -> None:
    """Raw readings of a miscalibrated cell, corrected on loading: as measured corrected."""
    plant = TrueMaglevActuator(seed=1, imperfections=Imperfections.only("load_cell_gain"))
    cell = calibrate_lab(plant, LoadCell().sigma, LabSettings(), seed=4).cell_matrix
    chain = LabCalibration(cell, 0.0)  # the clearance referenced already (as in a CSV)
    raw = measure(plant, ACT.scheme(5).stroke, PROTO, seed=3)
    fixed = measure(plant, ACT.scheme(5).stroke, PROTO, seed=3, correction=chain)
    back = load_csv(save_csv(raw, tmp_path / "raw.csv"), correction=chain)
    np.testing.assert_allclose(back.wrench, fixed.wrench, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("coil,command_A\n", "line 1"),
        ("# sigma: 0.02,0.02,0.0002\ncoil,command_A,px_m,pz_m,fx_N,fz_N\n", "columns"),
        (
            "# sigma: 0.02,0.02,0.0002\ncoil,command_A,px_m,pz_m,fx_N,fz_N,ty_Nm\n"
            "0,2,0.01,0.002,abc,1,0\n",
            "line 3, fx_N",
        ),
        ("# sigma: 0.02,0.02,0.0002\ncoil,command_A,px_m,pz_m,fx_N,fz_N,ty_Nm\n", "no readings"),
    ],
)
def test_bad_csv_is_refused_naming_the_line(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ProblemError, match=match):
        load_csv(p)


def test_missing_csv_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ProblemError, match="no readings file"):
        load_csv(tmp_path / "none.csv")
