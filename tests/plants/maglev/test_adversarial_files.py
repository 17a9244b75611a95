"""Adversarial files, names and generated C: a typed error naming the file and the field.

Every reader (:meth:`TabulatedModel.load`, :meth:`CommutationTable.load`) is fed empty,
truncated, corrupt, foreign and inconsistent content and must raise
:class:`~allocator.ProblemError` whose message names the file and the field (a file that
cannot be opened keeps its :class:`OSError`). Every writer (the table's header, CSV,
``.npz`` and ``.mat``, :func:`plants.maglev.codegen.generate`) must refuse names and
arguments that would give output that does not compile or does not load. The generated
C must return the documented ``CB_DOMAIN`` (4) for every non-finite input and every pose
outside the model's domain, ``CB_OUTSIDE`` (1) for a finite px outside the stroke, and
the compiled wrapper must raise the Python path's own error type for the same input. The
oracle of each case is the input itself (which field was broken), fixed here; every file
is written under the test's temporary folder.
"""

from __future__ import annotations

import ctypes
import subprocess
from types import SimpleNamespace

import numpy as np
import pytest

from allocator.errors import OutOfStroke, ProblemError
from allocator.tables import MAX_TABLE_VALUES, CommutationTable, commutation_table
from benchmarks.export.run import run as export_run
from plants.maglev import compiled
from plants.maglev.actuator import LinearMaglevActuator
from plants.maglev.codegen import RETURN_CODES, generate
from plants.maglev.params import MaglevParameters
from plants.maglev.tabulated import TabulatedModel

ACT = LinearMaglevActuator()
P = MaglevParameters()
NAMES = {"wrench_names": ("Fx", "Fz", "Ty"), "wrench_units": ("N", "N", "N*m")}
HAS_CC = compiled.compiler() is not None
needs_cc = pytest.mark.skipif(not HAS_CC, reason="no C compiler: the C is not compiled")


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("COILBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "cb-cache"))


@pytest.fixture(scope="module")
def shared() -> TabulatedModel:
    """A shared map (``map`` = -1) of the analytic model's coil 4."""
    return TabulatedModel.from_model(
        ACT.model, np.linspace(-0.06, 0.06, 49), [1.5e-3, 2.0e-3, 2.5e-3], coil=4
    )


@pytest.fixture(scope="module")
def per_coil() -> TabulatedModel:
    """Per-coil maps (``map`` = 0..9)."""
    return TabulatedModel.from_model(ACT.model, np.linspace(-0.06, 0.06, 13), [1.5e-3, 2.5e-3])


@pytest.fixture(scope="module")
def table() -> CommutationTable:
    plan = ACT.plan(5, correction=(np.linspace(0.98, 1.02, 10), np.linspace(-0.02, 0.02, 10)))
    return commutation_table(
        plan,
        (0.0, 2e-3, 0.0),
        [("px", 0, np.linspace(-0.02, 0.02, 9)), ("pz", 1, [1.5e-3, 2.0e-3, 2.5e-3])],
        axis_units=("m", "m"),
        **NAMES,
    )


def _raises(fn, *words: str) -> ProblemError:
    """``fn()`` raises ProblemError whose message holds every word (file, field)."""
    with pytest.raises(ProblemError) as info:
        fn()
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    return info.value


def _npz_arrays(model: TabulatedModel) -> dict[str, np.ndarray]:
    return {
        "u": model.u,
        "gaps": model.gaps,
        "values": model.values,
        "coil_offsets": model.coil_offsets,
        "outside": np.array(model.outside),
    }


# ---- the Γ map's .npz -----------------------------------------------------------------------
def test_map_npz_round_trips_exactly(tmp_path, shared) -> None:
    back = TabulatedModel.load(shared.save(tmp_path / "m.npz"), P)
    assert np.array_equal(back.values, shared.values) and np.array_equal(back.u, shared.u)


@pytest.mark.parametrize(
    "content",
    [b"", b"PK\x03\x04 truncated", b"hello, not an archive" * 4],
    ids=["empty", "zip-header-only", "junk"],
)
def test_map_npz_that_is_not_an_archive(tmp_path, content: bytes) -> None:
    path = tmp_path / "m.npz"
    path.write_bytes(content)
    _raises(lambda: TabulatedModel.load(path, P), "m.npz", "not a readable .npz")


def test_map_npz_truncated_halfway(tmp_path, shared) -> None:
    path = shared.save(tmp_path / "m.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    _raises(lambda: TabulatedModel.load(path, P), "m.npz")


def test_map_npz_with_a_corrupt_member(tmp_path, shared) -> None:
    path = shared.save(tmp_path / "m.npz")
    data = bytearray(path.read_bytes())
    start = data.find(b"\x93NUMPY", data.find(b"values.npy"))  # the values array's header
    data[start : start + 64] = b"\x00" * 64
    path.write_bytes(bytes(data))
    _raises(lambda: TabulatedModel.load(path, P), "m.npz")


def test_map_npz_with_pickled_objects(tmp_path, shared) -> None:
    arrays = _npz_arrays(shared)
    arrays["u"] = np.array([1.0, None], dtype=object)
    np.savez(tmp_path / "m.npz", **arrays)
    _raises(lambda: TabulatedModel.load(tmp_path / "m.npz", P), "m.npz", "not a readable")


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("u", None, ("missing arrays", "'u'")),
        ("outside", None, ("missing arrays", "'outside'")),
        ("u", np.array(["a", "b", "c", "d"]), ("'u'", "real numbers")),
        ("values", "complex", ("'values'", "real numbers")),
        ("gaps", np.array([True, False]), ("'gaps'", "real numbers")),
        ("outside", np.array(3.0), ("'outside'", "text")),
        ("outside", np.array(["zero", "error"]), ("'outside'", "one word")),
        ("outside", np.array("clip"), ("outside",)),
        ("coil_offsets", np.zeros(3), ("coil_offsets",)),
        ("values", "nan", ("values", "finite")),
        ("values", "shape", ("values", "shape")),
        ("u", "uneven", ("u", "uniform")),
        ("gaps", np.array([0.0, 1e-3, 2e-3]), ("gaps", "> 0")),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_map_npz_inconsistent_fields(tmp_path, shared, field, value, words) -> None:
    arrays = _npz_arrays(shared)
    if value is None:
        del arrays[field]
    elif isinstance(value, str):
        v = np.array(arrays[field])
        if value == "complex":
            v = v + 1j
        elif value == "nan":
            v = v.copy()
            v[0, 1, 0, 3] = np.nan
        elif value == "shape":
            v = v[:, :, :, :-1]
        elif value == "uneven":
            v = v.copy()
            v[2] += 1e-4
        arrays[field] = v
    else:
        arrays[field] = value
    np.savez(tmp_path / "m.npz", **arrays)
    _raises(lambda: TabulatedModel.load(tmp_path / "m.npz", P), "m.npz", *words)


def test_map_file_that_cannot_be_opened_keeps_its_os_error(tmp_path) -> None:
    with pytest.raises(FileNotFoundError):
        TabulatedModel.load(tmp_path / "absent.npz", P)
    (tmp_path / "folder.npz").mkdir()
    with pytest.raises(IsADirectoryError):
        TabulatedModel.load(tmp_path / "folder.npz", P)


# ---- the Γ map's CSV ------------------------------------------------------------------------
def _csv(model: TabulatedModel, tmp_path) -> tuple[list[str], int]:
    lines = model.save(tmp_path / "m.csv").read_text().splitlines()
    head = next(j for j, line in enumerate(lines) if line.startswith("map,"))
    return lines, head


def _write(tmp_path, lines: list[str], name: str = "m.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_map_csv_round_trips_exactly(tmp_path, shared, per_coil) -> None:
    for model in (shared, per_coil):
        back = TabulatedModel.load(model.save(tmp_path / "m.csv"), P)
        assert np.array_equal(back.values, model.values)
        assert np.array_equal(back.coil_offsets, model.coil_offsets)


def test_map_csv_empty_binary_or_headless(tmp_path) -> None:
    (tmp_path / "m.csv").write_bytes(b"")
    _raises(lambda: TabulatedModel.load(tmp_path / "m.csv", P), "m.csv", "column header")
    (tmp_path / "m.csv").write_bytes(b"\xff\xfe\x00\x01 binary")
    _raises(lambda: TabulatedModel.load(tmp_path / "m.csv", P), "m.csv", "UTF-8")
    (tmp_path / "m.csv").write_text("# a comment only\n")
    _raises(lambda: TabulatedModel.load(tmp_path / "m.csv", P), "m.csv", "column header")


def test_map_csv_truncated(tmp_path, shared) -> None:
    lines, head = _csv(shared, tmp_path)
    cut = [*lines[: head + 20], lines[head + 20][:12]]  # a row cut mid-number
    _raises(lambda: TabulatedModel.load(_write(tmp_path, cut), P), "m.csv", "data row")
    _raises(lambda: TabulatedModel.load(_write(tmp_path, lines[: head + 1]), P), "no data rows")
    short = lines[: len(lines) - 7]  # whole rows missing
    _raises(lambda: TabulatedModel.load(_write(tmp_path, short), P), "m.csv", "grid")


def test_map_csv_header_field_that_is_not_numbers(tmp_path, shared) -> None:
    lines, _ = _csv(shared, tmp_path)
    bad = [
        "# coil_offsets_m: 0 0 zero 0 0 0 0 0 0 0" if s.startswith("# coil_offsets_m") else s
        for s in lines
    ]
    _raises(lambda: TabulatedModel.load(_write(tmp_path, bad), P), "m.csv", "coil_offsets_m")
    bad = ["# coil_offsets_m: 0 0" if s.startswith("# coil_offsets_m") else s for s in lines]
    _raises(lambda: TabulatedModel.load(_write(tmp_path, bad), P), "m.csv", "coil_offsets")
    bad = ["# outside: clip" if s.startswith("# outside") else s for s in lines]
    _raises(lambda: TabulatedModel.load(_write(tmp_path, bad), P), "m.csv", "outside")


@pytest.mark.parametrize(
    "which, edit",
    [
        ("shared", lambda row: "3" + row[2:]),  # a shared map relabelled as coil 3 only
        ("shared", lambda row: "2.5" + row[2:]),  # not an index
        ("per_coil", lambda row: row.replace("9,", "11,", 1) if row.startswith("9,") else row),
        ("per_coil", lambda row: row.replace("0,", "-1,", 1) if row.startswith("0,") else row),
    ],
    ids=["shared-as-3", "fractional", "index-beyond-coils", "mixed-shared-and-coil"],
)
def test_map_csv_map_column_is_checked(tmp_path, request, which, edit) -> None:
    lines, head = _csv(request.getfixturevalue(which), tmp_path)
    rows = [edit(s) for s in lines[head + 1 :]]
    path = _write(tmp_path, lines[: head + 1] + rows)
    _raises(lambda: TabulatedModel.load(path, P), "m.csv", "'map'")


def test_map_csv_non_finite_or_repeated_rows(tmp_path, shared) -> None:
    lines, head = _csv(shared, tmp_path)
    row = lines[head + 5].split(",")
    bad = lines[:]
    bad[head + 5] = ",".join([row[0], "nan", *row[2:]])
    _raises(lambda: TabulatedModel.load(_write(tmp_path, bad), P), "m.csv", "gap_m")
    bad = lines[:]
    bad[head + 5] = ",".join([*row[:3], "inf", *row[4:]])
    _raises(lambda: TabulatedModel.load(_write(tmp_path, bad), P), "m.csv", "values", "finite")
    bad = lines[:]
    bad[head + 6] = lines[head + 5]  # one grid point twice, another missing
    _raises(lambda: TabulatedModel.load(_write(tmp_path, bad), P), "m.csv", "exactly once")


# ---- the commutation table: construction ---------------------------------------------------
def _with(tab: CommutationTable, **change) -> CommutationTable:
    args = {
        "axes": tab.axes,
        "breakpoints": tab.breakpoints,
        "table": tab.table,
        "wrench_names": tab.wrench_names,
        "wrench_units": tab.wrench_units,
        "axis_units": tab.axis_units,
        "gain": tab.gain,
        "offset": tab.offset,
    }
    args.update(change)
    return CommutationTable(**args)


@pytest.mark.parametrize(
    "change, field",
    [
        ({"gain": np.full(10, np.nan)}, "gain[0]"),
        ({"gain": np.r_[1.0, 0.0, np.ones(8)]}, "gain[1]"),
        ({"gain": np.r_[np.ones(9), -1.0]}, "gain[9]"),
        ({"gain": np.r_[1e-320, np.ones(9)]}, "gain[0]"),  # 1/gain overflows
        ({"gain": np.ones(3), "offset": np.zeros(3)}, "gain"),
        ({"gain": np.ones(10) + 0j}, "gain"),
        ({"offset": np.r_[np.inf, np.zeros(9)]}, "offset[0]"),
        ({"offset": None}, "gain, offset"),
        ({"axes": ("px", "p z")}, "axes[1]"),
        ({"axes": ("px", "PX")}, "axes"),
        ({"axes": ("px", "1pz")}, "axes[1]"),
        ({"axis_units": ("m", "m,m")}, "axis_units[1]"),
        ({"axis_units": ("m",)}, "axis_units"),
        ({"wrench_names": ("Fx", "Fx", "Ty")}, "wrench_names"),
        ({"wrench_names": ("Fx", "F z", "Ty")}, "wrench_names[1]"),
        ({"wrench_units": ("N", "N", "")}, "wrench_units[2]"),
        ({"table": "complex"}, "table"),
        ({"table": "nan"}, "table[0, 1, 2, 0]"),
    ],
)
def test_table_construction_refuses(table, change, field) -> None:
    if change.get("table") == "complex":
        change = {"table": table.table + 1j}
    elif change.get("table") == "nan":
        t = table.table.copy()
        t[0, 1, 2, 0] = np.nan
        change = {"table": t}
    _raises(lambda: _with(table, **change), field)


def test_commutation_table_refuses_what_would_not_vary_or_fit() -> None:
    plan, pose = ACT.plan(5), (0.0, 2e-3, 0.0)
    bp = np.linspace(-0.01, 0.01, 11)
    units = {"axis_units": ("m", "m")}
    _raises(
        lambda: commutation_table(plan, pose, [("px", 0, bp), ("x2", 0, bp)], **units, **NAMES),
        "given twice",
    )
    _raises(
        lambda: commutation_table(plan, pose, [("px", 3, bp)], axis_units=("m",), **NAMES),
        "axes[0] index",
    )
    _raises(
        lambda: commutation_table(plan, pose, [("px", 0.0, bp)], axis_units=("m",), **NAMES),
        "axes[0] index",
    )
    _raises(
        lambda: commutation_table(plan, pose, [("p-x", 0, bp)], axis_units=("m",), **NAMES),
        "axes[0] name",
    )
    _raises(
        lambda: commutation_table(plan, pose, [("px", 0, ["a", "b"])], axis_units=("m",), **NAMES),
        "breakpoints of px",
    )
    # 10⁴ x 10³ breakpoints would need 3e8 values: refused before anything is allocated
    huge = [("px", 0, np.linspace(-0.01, 0.01, 10_000)), ("pz", 1, np.linspace(1e-3, 3e-3, 1000))]
    err = _raises(lambda: commutation_table(plan, pose, huge, **units, **NAMES), "breakpoints")
    assert str(MAX_TABLE_VALUES) in str(err)


# ---- the commutation table: files -----------------------------------------------------------
@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_table_round_trips_exactly(tmp_path, table, suffix: str) -> None:
    back = CommutationTable.load(table.save(tmp_path / f"t{suffix}"))
    assert np.array_equal(back.table, table.table)
    assert np.array_equal(back.gain, table.gain) and np.array_equal(back.offset, table.offset)


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04", b"not a zip" * 9])
def test_table_npz_that_is_not_an_archive(tmp_path, content: bytes) -> None:
    (tmp_path / "t.npz").write_bytes(content)
    _raises(lambda: CommutationTable.load(tmp_path / "t.npz"), "t.npz", "not a readable")


def test_table_npz_truncated_foreign_or_inconsistent(tmp_path, table, shared) -> None:
    path = table.save(tmp_path / "t.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    _raises(lambda: CommutationTable.load(path), "t.npz")
    foreign = shared.save(tmp_path / "map.npz")  # a Γ map, not a table
    _raises(lambda: CommutationTable.load(foreign), "map.npz", "missing arrays")
    with np.load(table.save(tmp_path / "t.npz")) as d:
        arrays = {k: d[k] for k in d.files}
    for change, words in [
        ({"bp_pz": None}, ("missing arrays", "bp_pz")),
        ({"gain": np.array(["1"] * 10)}, ("'gain'", "real numbers")),
        ({"gain": np.zeros(10)}, ("t.npz", "gain[0]")),
        ({"offset": np.zeros(4)}, ("t.npz", "offset")),
        ({"axes": np.array("px")}, ("'axes'", "1-D")),
        ({"wrench_units": np.array([1.0, 2.0, 3.0])}, ("'wrench_units'", "text")),
        ({"table": arrays["table"][:, :2]}, ("t.npz", "table")),
    ]:
        bad = dict(arrays)
        for k, v in change.items():
            if v is None:
                del bad[k]
            else:
                bad[k] = v
        np.savez(tmp_path / "t.npz", **bad)
        _raises(lambda: CommutationTable.load(tmp_path / "t.npz"), "t.npz", *words)


def _first(line: str, head: str, value: str) -> str:
    """``line`` with the first number after ``head`` replaced by ``value``."""
    if not line.startswith(head):
        return line
    rest = line[len(head) :].split(" ")
    return head + " ".join([value, *rest[1:]])


def test_table_csv_empty_truncated_or_inconsistent(tmp_path, table) -> None:
    lines = table.save(tmp_path / "t.csv").read_text().splitlines()
    head = next(j for j, s in enumerate(lines) if not s.startswith("#"))
    (tmp_path / "t.csv").write_text("")
    _raises(lambda: CommutationTable.load(tmp_path / "t.csv"), "t.csv", "'axes'")
    (tmp_path / "t.csv").write_bytes(b"\xff\xfe\x00binary")
    _raises(lambda: CommutationTable.load(tmp_path / "t.csv"), "t.csv", "UTF-8")
    cases = [
        ([*lines[: head + 3], lines[head + 3][:20]], ("t.csv", "data row")),
        (lines[: head + 1], ("t.csv", "no data rows")),
        (lines[:-4], ("t.csv", "grid")),
        ([s.replace("T_3_Fz", "T_3_Fy") for s in lines], ("t.csv", "column", "T_3_Fz")),
        ([_first(s, "# gain: ", "x") for s in lines], ("t.csv", "'gain'")),
        ([s for s in lines if not s.startswith("# offset")], ("t.csv", "gain, offset")),
        ([_first(s, "# gain: ", "0") for s in lines], ("t.csv", "gain[0]")),
        ([_first(s, "# offset_A: ", "nan") for s in lines], ("t.csv", "offset[0]")),
        ([s.replace("Ty [N*m]", "Ty [N m]") for s in lines], ("t.csv", "wrench_units[2]")),
    ]
    for bad, words in cases:
        path = _write(tmp_path, bad, "t.csv")
        _raises(lambda: CommutationTable.load(path), *words)  # noqa: B023


def test_table_load_keeps_the_os_error_of_a_missing_file(tmp_path) -> None:
    with pytest.raises(FileNotFoundError):
        CommutationTable.load(tmp_path / "absent.csv")


# ---- writers whose output must compile ------------------------------------------------------
@pytest.mark.parametrize("prefix", ["1table", "cb-table", "cb table", "", "ç_table", "a" * 40])
def test_header_prefix_must_be_a_c_identifier(table, prefix: str) -> None:
    _raises(lambda: table.c_header(prefix), "prefix")


@needs_cc
def test_table_header_codes_for_nan_position_and_wrench(tmp_path, table) -> None:
    """The header compiles under another valid prefix and returns its codes: 1 for a NaN
    coordinate, 2 for a non-finite wrench component; the output stays untouched."""
    header = tmp_path / "t.h"
    header.write_text(table.c_header("my_tab2"), encoding="utf-8")
    src = tmp_path / "t.c"
    src.write_text(
        f'#include "{header}"\n'
        "int lookup(const double *x, const double *w, double *i) "
        "{ return my_tab2_currents(x, w, i); }\n"
        "int outside(void) { return MY_TAB2_OUTSIDE; }\n"
        "int domain(void) { return MY_TAB2_DOMAIN; }\n"
    )
    lib = tmp_path / "t.so"
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-shared", "-fPIC"]
    done = subprocess.run(
        [compiled.compiler(), *flags, "-o", str(lib), str(src)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    so = ctypes.CDLL(str(lib))
    assert (so.outside(), so.domain()) == (1, 2)
    ptr = ctypes.c_void_p
    out = np.full(10, 7.0)

    def call(x, w) -> int:
        xa, wa = np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(w, float)
        return int(so.lookup(ptr(xa.ctypes.data), ptr(wa.ctypes.data), ptr(out.ctypes.data)))

    assert call([np.nan, 2e-3], [10.0, 10.0, 0.0]) == 1
    assert call([0.0, np.nan], [10.0, 10.0, 0.0]) == 1
    for j in range(3):
        for bad in (np.nan, np.inf, -np.inf):
            w = [10.0, 10.0, 0.0]
            w[j] = bad
            assert call([0.0, 2e-3], w) == 2
    assert (out == 7.0).all()
    assert call([0.0, 2e-3], [10.0, 10.0, 0.0]) == 0
    want = (table.interpolate([[0.0, 2e-3]])[0] @ [10.0, 10.0, 0.0] - table.offset) / table.gain
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "schemes, peak, correction, field",
    [
        ([], 10.0, None, "schemes"),
        ([5, 5], 10.0, None, "schemes[1]"),
        ("5", 10.0, None, "schemes"),
        ([5], "10", None, "peak"),
        ([5], True, None, "peak"),
        ([5], float("nan"), None, "peak"),
        ([5], 10.0, "complex", "correction"),
        ([5], 10.0, "tiny", "correction"),
        ([5], 10.0, "short", "correction"),
    ],
)
def test_generator_refuses_what_would_not_compile(schemes, peak, correction, field) -> None:
    sch = [ACT.scheme(n) for n in schemes] if isinstance(schemes, list) else schemes
    corr = {
        None: None,
        "complex": (np.ones(10) + 1j, np.zeros(10)),
        "tiny": (np.r_[1e-320, np.ones(9)], np.zeros(10)),
        "short": (np.ones(9), np.zeros(9)),
    }[correction]
    _raises(lambda: generate(ACT.model, sch, peak=peak, correction=corr), field)


def test_generator_refuses_a_scheme_of_another_array() -> None:
    other = LinearMaglevActuator(MaglevParameters(n_coils=12)).scheme(5)
    _raises(lambda: generate(ACT.model, [other], peak=10.0), "schemes[0]")


# ---- the generated C: domain codes and the wrapper's typed errors ---------------------------
GOOD = [0.01, 2e-3, 0.0, 10.0, 10.0, 0.0]  # px, pz, theta, Fx, Fz, Ty
FIELDS = ["pose", "pose", "pose", "wrench", "wrench", "wrench"]


@pytest.fixture(scope="module")
def kernels(tmp_path_factory) -> dict[str, compiled.CompiledCommutation]:
    if not HAS_CC:
        pytest.skip("no C compiler: the C is not compiled")
    mp = pytest.MonkeyPatch()
    mp.setenv("COILBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "cb-cache"))
    out = {}
    for real in ("double", "float"):
        src = generate(ACT.model, [ACT.scheme(5)], peak=10.0, real=real)
        out[real] = compiled.CompiledCommutation(src, 5)
    mp.undo()
    return out


@needs_cc
@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("index", range(6))
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "+inf", "-inf"])
def test_non_finite_input_is_cb_domain(kernels, real, index, bad) -> None:
    cc = kernels[real]
    row = np.array(GOOD, dtype=cc.dtype)
    row[index] = bad
    out = np.full(10, 7.0, dtype=cc.dtype)
    assert RETURN_CODES[cc.step_into(row, out)] == "CB_DOMAIN"
    assert (out == 7.0).all()
    field = FIELDS[index]
    with pytest.raises(ProblemError, match=rf"^{field}: ") as info:
        cc.commutate(row[3:], row[:3])
    assert type(info.value) is ProblemError
    # the Python path raises the same type, naming the same field
    with pytest.raises(ProblemError, match=rf"^{field}: ") as py:
        ACT.plan(5).step(row[3:].astype(float), row[:3].astype(float))
    assert type(py.value) is type(info.value)


@needs_cc
@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize(
    "pose, code, field, error",
    [
        ((0.01, 0.0, 0.0), "CB_DOMAIN", "pz", ProblemError),
        ((0.01, -1e-3, 0.0), "CB_DOMAIN", "pz", ProblemError),
        ((0.01, 2e-3, 0.2), "CB_DOMAIN", "theta", ProblemError),
        ((0.01, 2e-3, -0.2), "CB_DOMAIN", "theta", ProblemError),
        ((1.0, 2e-3, 0.0), "CB_OUTSIDE", "px", OutOfStroke),
        ((-1.0, 2e-3, 0.0), "CB_OUTSIDE", "px", OutOfStroke),
        ((1.0, -1e-3, 0.0), "CB_DOMAIN", "pz", ProblemError),  # the domain before the stroke
    ],
)
def test_pose_outside_the_domain_or_stroke(kernels, real, pose, code, field, error) -> None:
    cc = kernels[real]
    row = np.array([*pose, 10.0, 10.0, 0.0], dtype=cc.dtype)
    out = np.full(10, 7.0, dtype=cc.dtype)
    assert RETURN_CODES[cc.step_into(row, out)] == code
    assert (out == 7.0).all()
    with pytest.raises(error, match=rf"^{field}: ") as info:
        cc.commutate(row[3:], row[:3])
    if pose[0] == 1.0 and pose[1] < 0:
        return  # the Python path checks the stroke first: both are ProblemErrors
    with pytest.raises(error, match=rf"^{field}") as py:
        ACT.plan(5).step(np.asarray(row[3:], float), np.asarray(pose, float))
    assert type(py.value) is type(info.value)


@needs_cc
def test_the_models_domain_is_baked_into_the_c() -> None:
    """A model whose ``domain`` bounds pz to 10 mm and px to ±50 mm: beyond either CB_DOMAIN
    (not CB_SINGULAR where Γ has underflowed), the wrapper's error names the field; at
    the bound CB_OK with the plan's currents."""
    act = LinearMaglevActuator()
    act.model.domain = SimpleNamespace(pz=(0.0, 0.01), theta_max=0.1, px=(-0.05, 0.05))
    src = generate(act.model, [act.scheme(5)], peak=10.0)
    assert (src.domain.max_clearance, src.domain.max_theta) == (0.01, 0.1)
    cc = compiled.CompiledCommutation(src, 5)
    out = np.zeros(10)
    for pose, field in [
        ((0.01, 0.0100001, 0.0), "pz"),
        ((0.01, 5.0, 0.0), "pz"),
        ((0.01, 1e300, 0.0), "pz"),
        ((0.06, 2e-3, 0.0), "px"),  # inside the stroke, outside the domain
        ((-0.0500001, 2e-3, 0.0), "px"),
    ]:
        row = np.array([*pose, 1.0, 1.0, 0.0])
        assert RETURN_CODES[cc.step_into(row, out)] == "CB_DOMAIN", pose
        with pytest.raises(ProblemError, match=rf"^{field}: .*domain"):
            cc.commutate([1.0, 1.0, 0.0], pose)
    for pose in [(0.01, 0.01, 0.0), (0.05, 2e-3, 0.0)]:
        got = cc.commutate([1.0, 1.0, 0.0], pose)
        want = ACT.plan(5).step([1.0, 1.0, 0.0], pose).currents
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


@needs_cc
@pytest.mark.parametrize("real", ["double", "float"])
def test_beyond_the_analytic_models_clearance_bound(kernels, real) -> None:
    """Where the model states its domain (``model.domain``), the C refuses a clearance
    beyond it as the Python path does, with the same error type; where Γ underflows (pz
    of metres) it is CB_DOMAIN, not CB_SINGULAR."""
    dom = getattr(ACT.model, "domain", None)
    if dom is None:
        pytest.skip("this version of the model states no domain (no model.domain)")
    hi = float(dom.pz[1])
    cc = kernels[real]
    out = np.zeros(10, dtype=cc.dtype)
    for z in (hi * (1 + 1e-6), 5.0, 1e30):
        row = np.array([0.01, z, 0.0, 10.0, 10.0, 0.0], dtype=cc.dtype)
        assert RETURN_CODES[cc.step_into(row, out)] == "CB_DOMAIN", z
        with pytest.raises(ProblemError, match=r"^pz: ") as info:
            cc.commutate(row[3:], row[:3])
        with pytest.raises(ProblemError, match=r"^pz") as py:
            ACT.plan(5).step(row[3:].astype(float), row[:3].astype(float))
        assert type(py.value) is type(info.value)


@needs_cc
def test_batch_check_names_the_sample(kernels) -> None:
    cc = kernels["double"]
    poses = np.tile(GOOD[:3], (5, 1))
    w = np.tile(GOOD[3:], (5, 1))
    poses[3, 1] = np.nan
    cmd, status = cc.run(w, poses)
    assert status.tolist() == [0, 0, 0, 4, 0] and np.isnan(cmd[3]).all()
    with pytest.raises(ProblemError, match=r"^sample 3: pose: NaN at index \(1,\)"):
        cc.run(w, poses, check=True)


def test_raise_for_without_inputs_still_types_every_code() -> None:
    with pytest.raises(OutOfStroke):
        compiled.raise_for(1, 5)
    with pytest.raises(ProblemError, match="CB_PEAK"):
        compiled.raise_for(2, 5)
    with pytest.raises(ProblemError, match="CB_SINGULAR"):
        compiled.raise_for(3, 5)
    with pytest.raises(ProblemError, match="CB_DOMAIN"):
        compiled.raise_for(4, 5)
    compiled.raise_for(0, 5)  # CB_OK: nothing raised


# ---- the export's options -------------------------------------------------------------------
@pytest.mark.parametrize(
    "grid, words",
    [
        ((1.0, 3.0, 1e-300), ("--clearance-grid", "more than")),
        ((1.0, 3.0, 1e-3), ("--clearance-grid", "more than")),
        ((1.0, 3.0, float("inf")), ("--clearance-grid",)),
        ((3.0, 1.0, 0.5), ("--clearance-grid",)),
        ((1.0, 3.0), ("--clearance-grid",)),
    ],
)
def test_export_refuses_a_clearance_grid_before_writing(tmp_path, grid, words) -> None:
    out = tmp_path / "export"
    _raises(lambda: export_run(out, quick=True, verbose=False, clearance_grid=grid), *words)
    assert not out.exists()


def test_export_refuses_a_scheme_given_twice_before_writing(tmp_path) -> None:
    out = tmp_path / "export"
    _raises(lambda: export_run(out, quick=True, verbose=False, active=[5, 6, 5]), "--active")
    assert not out.exists()


def test_tabulating_refuses_a_coil_or_model_it_cannot_read() -> None:
    u, gaps = np.linspace(-0.03, 0.03, 13), [1.5e-3, 2.5e-3]
    for coil in (10, -1, 1.5, True):
        _raises(lambda: TabulatedModel.from_model(ACT.model, u, gaps, coil=coil), "coil")  # noqa: B023
    _raises(lambda: TabulatedModel.from_model("model", u, gaps), "model")
    _raises(lambda: TabulatedModel(P, u, gaps, np.zeros((1, 3, 2, 13)) + 1j), "values")
    _raises(lambda: TabulatedModel(P, u, gaps, np.zeros((1, 3, 2, 13)), outside=0), "outside")


@needs_cc
def test_compiled_wrapper_refuses_text_and_complex(kernels) -> None:
    cc = kernels["double"]
    pose = [[0.01, 2e-3, 0.0]]
    _raises(lambda: cc.run([["a", "b", "c"]], pose), "wrenches", "real numbers")
    _raises(lambda: cc.run(np.ones((1, 3)) + 1j, pose), "wrenches", "real numbers")
    _raises(lambda: cc.run(np.ones((1, 3)), np.ones((2, 3))), "poses, wrenches")
    _raises(lambda: cc.commutate("abc", pose[0]), "wrench")
    _raises(lambda: compiled.CompiledCommutation(cc.src, 6), "n_active")
    _raises(lambda: compiled.CompiledCommutation("source", 5), "src")
    _raises(lambda: compiled.raise_for("4", 5), "code")
    _raises(lambda: generate(ACT.model, [ACT.scheme(5)], peak=1.0, real=["double"]), "real")


def test_a_failed_write_leaves_no_temporary_file(tmp_path, shared, table) -> None:
    """Writing onto a folder fails with its OSError and leaves nothing beside it."""
    for name, obj in (("m.npz", shared), ("m.csv", shared), ("t.mat", table), ("t.h", table)):
        (tmp_path / name).mkdir()
        with pytest.raises(OSError):
            obj.save(tmp_path / name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "m.npz", "t.h", "t.mat"]
    assert all(p.is_dir() for p in tmp_path.iterdir())


def test_readers_refuse_each_others_csv(tmp_path, shared, table) -> None:
    _raises(lambda: CommutationTable.load(shared.save(tmp_path / "m.csv")), "m.csv", "'axes'")
    _raises(lambda: TabulatedModel.load(table.save(tmp_path / "t.csv"), P), "t.csv", "header")


def test_a_map_too_large_is_refused_before_it_is_allocated() -> None:
    u = np.linspace(-0.3, 0.3, 200_001)  # 10 maps x 3 x 3 gaps x 2e5 = 1.8e7 values
    _raises(lambda: TabulatedModel.from_model(ACT.model, u, [1e-3, 2e-3, 3e-3]), "u, gaps")
    # a map read from a file: 1 x 3 x 2 x 7e5 = 4.2e6 values, above the 2**22 cap
    big_u = np.linspace(-0.3, 0.3, 700_000)
    err = _raises(lambda: TabulatedModel(P, big_u, [1e-3, 2e-3], np.zeros((1, 3, 2, 700_000))))
    assert str(err).startswith("values:") and "exceed" in str(err)
