"""Commutation tables (allocator.tables) and ``coilbench export``.

The truth is the plan itself: at the breakpoints a table is ``plan.table`` exactly, read
back from CSV and .npz it is the same bits, from .mat the same doubles, and between the
breakpoints a Lookup-Table-style linear interpolation (written out here with np.interp,
independently of the module) stays within the stated error of the exact closed form. The
C header is compiled with the system compiler and must agree with that interpolation.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess

import numpy as np
import pytest

from allocator.errors import ProblemError
from allocator.tables import CommutationTable, commutation_table
from benchmarks.cli import main
from benchmarks.export.run import GRID_STEP, table_for
from plants.maglev.actuator import LinearMaglevActuator

ACT = LinearMaglevActuator()
W = np.array([10.0, 10.0, 0.0])
NAMES = {"wrench_names": ("Fx", "Fz", "Ty"), "wrench_units": ("N", "N", "N*m")}


@pytest.fixture(scope="module")
def tab1() -> CommutationTable:
    return table_for(ACT, 5, 0.5e-3)


@pytest.fixture(scope="module")
def tab2() -> CommutationTable:
    plan = ACT.plan(6, correction=(np.linspace(0.98, 1.02, 10), np.linspace(-0.02, 0.02, 10)))
    bp = np.linspace(*ACT.scheme(6).stroke, 120)
    return commutation_table(
        plan,
        (0.0, 2e-3, 0.0),
        [("px", 0, bp), ("pz", 1, np.linspace(1.5e-3, 2.5e-3, 5))],
        axis_units=("m", "m"),
        **NAMES,
    )


def test_breakpoints_hold_plan_table_exactly(tab1, tab2) -> None:
    bp = tab1.breakpoints[0]
    poses = np.stack([bp, np.full_like(bp, 2e-3), np.zeros_like(bp)], axis=1)
    assert np.array_equal(tab1.table, ACT.plan(5).table(poses))
    assert tab1.table.shape == (bp.size, 10, 3) and tab1.gain is None
    assert tab2.table.shape == (120, 5, 10, 3)
    px, pz = np.meshgrid(*tab2.breakpoints, indexing="ij")
    p = np.stack([px.ravel(), pz.ravel(), np.zeros(px.size)], axis=1)
    plan = ACT.plan(6)
    assert np.array_equal(tab2.table.reshape(-1, 10, 3), plan.table(p))
    assert tab2.gain is not None and tab2.offset is not None


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
@pytest.mark.parametrize("which", ["tab1", "tab2"])
def test_files_read_back_bit_for_bit(tmp_path, request, suffix: str, which: str) -> None:
    tab = request.getfixturevalue(which)
    back = CommutationTable.load(tab.save(tmp_path / f"t{suffix}"))
    assert np.array_equal(back.table, tab.table)
    for a, b in zip(back.breakpoints, tab.breakpoints, strict=True):
        assert np.array_equal(a, b)
    assert back.axes == tab.axes and back.wrench_units == tab.wrench_units
    if tab.gain is None:
        assert back.gain is None and back.offset is None
    else:
        assert np.array_equal(back.gain, tab.gain) and np.array_equal(back.offset, tab.offset)
    assert not list(tmp_path.glob("*.tmp*"))  # written atomically


def test_mat_file_has_the_lookup_table_layout(tmp_path, tab2) -> None:
    from scipy.io import loadmat

    d = loadmat(tab2.save(tmp_path / "t.mat"))
    assert np.array_equal(d["bp_px"].ravel(), tab2.breakpoints[0])
    assert np.array_equal(d["bp_pz"].ravel(), tab2.breakpoints[1])
    for c in (0, 4, 9):
        for j, w in enumerate(("Fx", "Fz", "Ty")):
            t = d[f"T_c{c + 1:02d}_{w}"]
            assert t.shape == (120, 5)  # one dimension per breakpoint vector, in axis order
            assert np.array_equal(t, tab2.table[:, :, c, j])  # the same doubles
    assert np.array_equal(d["table"], tab2.table)
    assert np.array_equal(d["gain"].ravel(), tab2.gain)


def test_lookup_table_interpolation_is_within_the_stated_error() -> None:
    """The n-D Lookup Table block's linear interpolation, written out with np.interp."""
    tab = table_for(ACT, 5, GRID_STEP)
    bp = tab.breakpoints[0]
    x = np.linspace(bp[0], bp[-1], 7001)
    flat = tab.table.reshape(bp.size, -1)
    lut = np.stack([np.interp(x, bp, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    i_lut = lut.reshape(x.size, 10, 3) @ W
    poses = np.stack([x, np.full_like(x, 2e-3), np.zeros_like(x)], axis=1)
    exact = ACT.plan(5).run(np.tile(W, (x.size, 1)), poses).currents
    err = np.abs(i_lut - exact).max() / np.abs(exact).max()
    assert err <= 1e-4
    assert np.allclose(tab.interpolate(x[:, None]) @ W, i_lut, rtol=0, atol=1e-14)
    assert (tab.interpolate(x[:, None], "cubic") @ W - exact).__abs__().max() < err


def test_bad_input_is_refused(tab1) -> None:
    with pytest.raises(ProblemError, match="px"):
        tab1.interpolate([[1.0]])
    with pytest.raises(ProblemError, match="method"):
        tab1.interpolate([[0.0]], "nearest")
    with pytest.raises(ProblemError, match="breakpoints"):
        commutation_table(
            ACT.plan(5), (0.0, 2e-3, 0.0), [("px", 0, [0.0, 0.0])], axis_units=("m",), **NAMES
        )
    with pytest.raises(ProblemError, match="pose"):
        commutation_table(
            ACT.plan(5), (0.0, np.nan, 0.0), [("px", 0, [0.0, 1e-3])], axis_units=("m",), **NAMES
        )
    with pytest.raises(ProblemError, match="path"):
        tab1.save("table.txt")


def _compile(tmp_path, tab: CommutationTable) -> ctypes.CDLL:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler on this machine: the C header is written but not compiled")
    header = tab.save(tmp_path / "t.h")
    src = tmp_path / "t.c"
    src.write_text(
        f'#include "{header}"\n'
        "int lookup(const double *x, const double *w, double *i) "
        "{ return cb_table_currents(x, w, i); }\n"
    )
    lib = tmp_path / "t.so"
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-shared", "-fPIC"]
    done = subprocess.run([cc, *flags, "-o", str(lib), str(src)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    return ctypes.CDLL(str(lib))


@pytest.mark.parametrize("which", ["tab1", "tab2"])
def test_c_header_compiles_warning_free_and_agrees(tmp_path, request, which: str) -> None:
    tab = request.getfixturevalue(which)
    fn = _compile(tmp_path, tab).lookup
    ptr = ctypes.c_void_p
    rng = np.random.default_rng(3)
    lo = [b[0] for b in tab.breakpoints]
    hi = [b[-1] for b in tab.breakpoints]
    pts = rng.uniform(lo, hi, (500, len(lo)))
    pts[:2] = [lo, hi]  # both ends of the grid
    ref = tab.interpolate(pts) @ W
    if tab.gain is not None:
        ref = (ref - tab.offset) / tab.gain
    out = np.zeros(10)
    for p, want in zip(pts, ref, strict=True):
        x = np.ascontiguousarray(p)
        assert fn(ptr(x.ctypes.data), ptr(W.ctypes.data), ptr(out.ctypes.data)) == 0
        np.testing.assert_allclose(out, want, rtol=0, atol=1e-13)
    out[:] = 7.0
    x = np.array([hi[0] + 1e-6, *hi[1:]])
    assert fn(ptr(x.ctypes.data), ptr(W.ctypes.data), ptr(out.ctypes.data)) == 1
    assert (out == 7.0).all()  # left untouched outside the grid: nothing is clipped


def test_coilbench_export_quick(tmp_path) -> None:
    assert main(["export", "--quick", "--quiet", "--out", str(tmp_path), "--active", "5", "7"]) == 0
    d = tmp_path / "export"
    res = json.loads((d / "results.json").read_text())
    assert set(res["schemes"]) == {"5", "7"}
    for s in res["schemes"].values():
        assert s["default_linear_error"] <= 1e-4
        for f in s["files"].values():
            assert (d / f["file"]).stat().st_size == f["bytes"] > 0
    assert (d / "interpolation_error.png").exists()
    g = res["generated_c"]
    for name in (
        "commutation.h",
        "commutation.c",
        "commutation_f.h",
        "commutation_f.c",
        "example.c",
    ):
        assert (d / name).stat().st_size > 0
    if g["compiled"]:  # where a compiler exists: checked against Plan.run, example run
        assert max(e["double"] for e in g["equivalence"].values()) <= 1e-12
        assert max(e["float"] for e in g["equivalence"].values()) <= 1e-5
        assert "code 1" in g["example_output"]
    else:
        assert "compiler" in g["why_not"]
    assert (
        main(
            [
                "export",
                "--quick",
                "--quiet",
                "--out",
                str(tmp_path),
                "--active",
                "5",
                "--clearance-grid",
                "1.5",
                "2.5",
                "0.5",
            ]
        )
        == 0
    )
    res = json.loads((d / "results.json").read_text())
    assert res["schemes"]["5"]["grid"] == [1911, 3] and res["clearance_grid_mm"] == [1.5, 2.0, 2.5]
    assert (
        main(["export", "--quiet", "--out", str(tmp_path), "--clearance-grid", "2", "1", "1"]) == 2
    )


def test_export_without_a_compiler_writes_the_sources_and_says_so(tmp_path, monkeypatch) -> None:
    from plants.maglev import compiled

    monkeypatch.setattr(compiled, "compiler", lambda: None)
    assert main(["export", "--quick", "--quiet", "--out", str(tmp_path), "--active", "5"]) == 0
    d = tmp_path / "export"
    res = json.loads((d / "results.json").read_text())
    assert res["generated_c"]["compiled"] is False
    assert "apt install gcc" in res["generated_c"]["why_not"]
    for name in ("commutation.h", "commutation.c", "example.c", "table_5.h", "table_5.mat"):
        assert (d / name).stat().st_size > 0
    assert "Not compiled here" in (d / "report.md").read_text()
