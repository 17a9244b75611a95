"""Every error of ``coilbench`` is one line on stderr, before any computation (issue 20).

Classes, each tried on every subcommand where it applies:

* argparse's own errors (unknown option, a value that is not a number, a missing value,
  an unknown subcommand): one line and status 2, not argparse's usage block;
* options outside their domain: an ``--active`` count the subcommand does not run
  (or any count, for the subcommands that take none), a clearance grid that overflows
  or is absurd, zero or negative counts, NaN and inf;
* a ``--scheduler`` that is not a dask scheduler (a TCP server started here that
  answers garbage, closes, or stays silent);
* ``--out`` and ``--json`` targets that cannot be created or written;
* warnings raised before an error never precede its line; an unexpected exception is
  one line too (status 3).

As in tests/benchmarks/test_cli_robust.py, every subcommand's ``run`` is replaced by a fake that
fails the test if it is called: each case asserts status 2, exactly one stderr line,
nothing on stdout, and that nothing ran (no fake called, ``--out`` not created). The
``--scheduler`` cases run the real sweep ``run`` (the connection is made inside it)
with the engine's task functions replaced by fakes that fail if called.
"""

from __future__ import annotations

import os
import socket
import stat
import struct
import subprocess
import sys
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import benchmarks.cli as cli
import benchmarks.commutation
import benchmarks.export
import benchmarks.planar
import benchmarks.solvers
import benchmarks.stage
import benchmarks.sweep
from allocator.errors import ProblemError
from tests import REPO_ROOT

ROOT = REPO_ROOT
MODULES = {
    "commutation": benchmarks.commutation,
    "solvers": benchmarks.solvers,
    "stage": benchmarks.stage,
    "export": benchmarks.export,
    "planar": benchmarks.planar,
    "sweep": benchmarks.sweep,
}
NAMES = list(MODULES)


class Recorder:
    """A subcommand ``run`` that records its keyword options and writes a report."""

    def __init__(self) -> None:
        self.calls: list[dict[str, Any]] = []

    def __call__(self, out: Path, **kw: Any) -> dict[str, Any]:
        self.calls.append(kw)
        (out / "report.md").write_text("fake\n")
        return {"fake": True}


@pytest.fixture
def runs(monkeypatch: pytest.MonkeyPatch) -> dict[str, Recorder]:
    """Every subcommand's ``run`` replaced by a :class:`Recorder` (their checks stay)."""
    fakes = {}
    for name, mod in MODULES.items():
        fakes[name] = Recorder()
        monkeypatch.setattr(mod, "run", fakes[name])
        monkeypatch.setattr(mod, "summary", lambda results: "summary")
    return fakes


def refused(argv: list[str], capsys: pytest.CaptureFixture[str], runs: dict[str, Recorder]) -> str:
    """Run ``main(argv)``: status 2, one stderr line, no stdout, no ``run`` called."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        status = cli.main(argv)
    out, err = capsys.readouterr()
    assert status == 2, (status, err)
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("coilbench: error: "), lines[0]
    assert out == ""
    assert [n for n, r in runs.items() if r.calls] == []
    assert caught == []  # no warning went out either
    return lines[0]


# ---- argparse's own errors: one line, status 2 ----------------------------------------

ARGPARSE_CASES = {
    "unknown option": (["--bogus"], "unrecognized arguments: --bogus"),
    "not an int": (["--active", "x"], "argument --active: invalid int value: 'x'"),
    "a float count": (["--active", "5.0"], "argument --active: invalid int value: '5.0'"),
    "missing value": (["--json"], "argument --json: expected one argument"),
    "empty --out": (["--out", ""], "argument --out: expected a path"),
    "empty --json": (["--json", ""], "argument --json: expected a path"),
    "stray word": (["extra-word"], "unrecognized arguments: extra-word"),
}


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("case", list(ARGPARSE_CASES))
def test_argparse_errors_are_one_line(name, case, tmp_path, capsys, runs):
    args, message = ARGPARSE_CASES[case]
    out = tmp_path / "reports"
    line = refused([name, "-q", "--out", str(out), *args], capsys, runs)
    assert message in line
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["nosuch"], "argument command: invalid choice: 'nosuch'"),
        (["--active"], "argument --active: expected at least one argument"),
        (["--quick=yes"], "argument --quick: ignored explicit argument 'yes'"),
        (["export", "--clearance-grid", "1", "2"], "expected 3 arguments"),
        (["export", "--clearance-grid", "1", "x", "1"], "expected a number, got 'x'"),
        (["sweep", "--draws", "many"], "argument --draws: invalid int value: 'many'"),
        (["sweep", "--workers", "1.5"], "argument --workers: invalid int value: '1.5'"),
        (["sweep", "--scale-tasks", "x"], "argument --scale-tasks: invalid int value"),
        (["sweep", "--seed", "0x10"], "argument --seed: invalid int value"),
        (["sweep", "--levels"], "argument --levels: expected at least one argument"),
        (["sweep", "--scheduler"], "argument --scheduler: expected one argument"),
        (["commutation", "--clearance-grid", "1", "2", "1"], "unrecognized arguments"),
        (["stage", "--draws", "3"], "unrecognized arguments: --draws 3"),
    ],
)
def test_more_argparse_errors_are_one_line(argv, message, tmp_path, capsys, runs):
    out = tmp_path / "reports"
    line = refused(["-q", "--out", str(out), *argv], capsys, runs)
    assert message in line
    assert "--help" in line  # where to look
    assert not out.exists()


def test_argparse_error_of_the_real_command_is_one_line(tmp_path):
    """The console script's process: stderr is the one line, as in the cases above."""
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.cli", "sweep", "--draws", "x", "--out", "r"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2
    assert proc.stderr == (
        "coilbench: error: argument --draws: invalid int value: 'x' (see coilbench sweep --help)\n"
    )
    assert proc.stdout == "" and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv", [["--help"], ["export", "--help"], ["sweep", "-h"]])
def test_help_is_unchanged(argv, capsys, runs):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 0
    out, err = capsys.readouterr()
    assert out.startswith("usage: coilbench") and len(out.splitlines()) > 5
    assert err == ""
    assert [n for n, r in runs.items() if r.calls] == []


# ---- non-finite numbers ------------------------------------------------------------------

#: (``-inf`` or ``-1e999`` as a separate word looks like an option to argparse, whose error
#: is then "expected one argument": see the ``--spec=`` case.)
NONFINITE = ["nan", "NaN", "inf", "Infinity", "1e999"]


@pytest.mark.parametrize("value", NONFINITE)
@pytest.mark.parametrize(
    "argv",
    [
        ["export", "--clearance-grid", "{}", "3", "1"],
        ["export", "--clearance-grid", "1", "{}", "1"],
        ["export", "--clearance-grid", "1", "3", "{}"],
        ["sweep", "--levels", "1", "{}"],
        ["sweep", "--spec", "{}"],
        ["sweep", "--spec={}"],
    ],
)
def test_non_finite_numbers_are_refused(argv, value, tmp_path, capsys, runs):
    out = tmp_path / "reports"
    argv = [a.format(value) for a in argv]
    line = refused(["-q", "--out", str(out), *argv], capsys, runs)
    option = next(a for a in argv if a.startswith("--")).split("=")[0]
    assert f"argument {option}: expected a finite number, got '{value}'" in line
    assert not out.exists()


def test_minus_inf_is_refused(tmp_path, capsys, runs):
    for value in ("-inf", "-1e999"):
        line = refused(
            ["sweep", "-q", "--out", str(tmp_path / "r"), f"--spec={value}"], capsys, runs
        )
        assert f"argument --spec: expected a finite number, got '{value}'" in line


# ---- --active outside what the subcommand runs ---------------------------------------------

ACTIVE_REFUSED = {
    "commutation": [(["4"], "--active 4: n_active: 4 does not fit"),
                    (["11"], "--active 11: n_active: 11 does not fit"),
                    (["0"], "--active 0"),
                    (["-5"], "--active -5"),
                    (["5", "6", "5"], "--active: 5 is given twice")],
    "export": [(["4"], "--active 4: n_active: 4 does not fit"),
               (["99999999999999999999"], "--active 99999999999999999999"),
               (["7", "7"], "--active: 7 is given twice")],
    "sweep": [(["11"], "--active 11: n_active: 11 does not fit"),
              (["-1"], "--active -1"),
              (["6", "6"], "--active: 6 is given twice")],
    "solvers": [(["4"], "--active 4: coilbench solvers runs fixed scenarios"),
                (["5"], "--active 5: coilbench solvers runs fixed scenarios")],
    "stage": [(["5", "6"], "--active 5 6: coilbench stage runs the dual-coil stage")],
}  # fmt: skip


@pytest.mark.parametrize(
    ("name", "values", "message"),
    [(n, v, m) for n, cases in ACTIVE_REFUSED.items() for v, m in cases],
)
@pytest.mark.parametrize("where", ["before", "after"])
def test_active_outside_the_subcommand_is_refused(
    name, values, message, where, tmp_path, capsys, runs
):
    out = tmp_path / "reports"
    active = ["--active", *values]
    argv = [*active, name] if where == "before" else [name, *active]
    line = refused(["-q", "--out", str(out), *argv], capsys, runs)
    assert line.startswith(f"coilbench: error: {message}"), line
    assert not out.exists()


def test_repeated_active_is_checked_as_one_list(tmp_path, capsys, runs):
    out = tmp_path / "reports"
    # (an abbreviation is no longer unique: --actuator exists beside --active)
    line = refused(["export", "--active", "5", "-q", "--out", str(out), "--active=5"], capsys, runs)
    assert "--active: 5 is given twice" in line


def test_plain_run_checks_active_before_running_anything(tmp_path, capsys, runs):
    out = tmp_path / "reports"
    line = refused(["-q", "--out", str(out), "--active", "5", "4"], capsys, runs)
    assert "--active 4: n_active: 4 does not fit" in line
    assert not out.exists()


def test_plain_run_gives_active_only_to_the_subcommands_that_take_it(tmp_path, capsys, runs):
    assert cli.main(["-q", "--out", str(tmp_path), "--active", "6"]) == 0
    given = {name: r.calls[0]["active"] for name, r in runs.items()}
    assert given == {
        "commutation": [6],
        "export": [6],
        "sweep": [6],
        "solvers": None,
        "stage": None,
        "planar": None,
    }
    assert capsys.readouterr().err == ""


# ---- option values outside their domain ---------------------------------------------------

DOMAIN = [
    # a grid step that overflows or is absurd
    (["export", "--clearance-grid", "1", "3", "1e-300"], "gives inf clearances, more than 250"),
    (["export", "--clearance-grid", "1", "1e308", "1"], "gives inf clearances, more than 250"),
    (["export", "--clearance-grid", "1", "3", "0.0079"], "gives 255 clearances, more than 250"),
    (["export", "--clearance-grid", "1", "1.0000001", "1e-9"], "at least 0.001 mm"),
    (["export", "--clearance-grid", "2", "1", "0.5"], "expected 0 < START < STOP"),
    (["export", "--clearance-grid", "0", "1", "0.5"], "expected 0 < START < STOP"),
    (["export", "--clearance-grid", "-1", "1", "0.5"], "expected 0 < START < STOP"),
    (["export", "--clearance-grid", "1", "3", "0"], "STEP > 0"),
    (["export", "--clearance-grid", "1", "3", "-1"], "STEP > 0"),
    # counts: zero, negative, absurd
    (["sweep", "--draws", "0"], "--draws: must be >= 1, got 0"),
    (["sweep", "--draws", "-3"], "--draws: must be >= 1, got -3"),
    (["sweep", "--draws", "100000000"], "at most 1000000 tasks"),
    (["sweep", "--workers", "0"], "--workers: must be >= 1, got 0"),
    (["sweep", "--workers", "-2"], "--workers: must be >= 1, got -2"),
    (["sweep", "--workers", "100000"], "--workers: must be <= "),
    (["sweep", "--scale-tasks", "-1"], "--scale-tasks: must be >= 0, got -1"),
    (["sweep", "--scale-tasks", "13"], "--scale-tasks: must be <= 12"),
    (["sweep", "--seed", "-1"], "--seed: must be >= 0, got -1"),
    (["sweep", "--seed", str(2**63)], "--seed: must be <= 9223372036854775807 (int64)"),
    # numbers
    (["sweep", "--levels", "0"], "--levels: each must be finite and > 0"),
    (["sweep", "--levels", "-1"], "--levels: each must be finite and > 0"),
    (["sweep", "--levels", "1e308"], "--levels: each must be <= 100"),
    (["sweep", "--levels", "1", "1"], "--levels: must be distinct"),
    (["sweep", "--levels", "1e-300"], "--levels: must be distinct and >= 0.001"),
    (["sweep", "--spec", "0"], "--spec: must be a fraction in (0, 1]"),
    (["sweep", "--spec", "-0.1"], "--spec: must be a fraction in (0, 1]"),
    (["sweep", "--spec", "2"], "--spec: must be a fraction in (0, 1]"),
    # options that would be silently ignored, or cannot be an address
    (["sweep", "--scheduler", "tcp://127.0.0.1:9", "--workers", "2"], "--workers 2: sizes the local"),
    (["sweep", "--scheduler", ""], "--scheduler: expected an address"),
    (["sweep", "--scheduler", " tcp://127.0.0.1:9"], "--scheduler: expected an address"),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "message"), DOMAIN)
def test_options_outside_their_domain_are_refused(argv, message, tmp_path, capsys, runs):
    out = tmp_path / "reports"
    line = refused(["-q", "--out", str(out), *argv], capsys, runs)
    assert message in line, line
    assert not out.exists()


def test_the_scale_bound_is_the_sample_it_takes_tasks_from():
    """``--scale-tasks`` N runs N tasks on one worker and 2N on two, from the quick size's
    draws at level 1: the bound is what that sample holds."""
    from benchmarks.sweep.run import MAX_SCALE_TASKS, make_spec

    sample = make_spec(True, (5,), None, (1.0,), 1, 0.01, False).tasks()
    assert 2 * MAX_SCALE_TASKS <= len(sample) < 2 * (MAX_SCALE_TASKS + 1)


def test_run_from_python_checks_the_same(tmp_path):
    """The subcommands' ``run`` checks its options itself, before any output."""
    from benchmarks.export.run import run as export_run
    from benchmarks.solvers.run import run as solvers_run
    from benchmarks.stage.run import run as stage_run
    from benchmarks.sweep.run import run as sweep_run

    calls = [
        (export_run, {"clearance_grid": (1.0, 3.0, 1e-300)}, "--clearance-grid"),
        (export_run, {"active": [5, 5]}, "given twice"),
        (solvers_run, {"active": [5]}, "takes no --active"),
        (stage_run, {"active": [5]}, "takes no --active"),
        (sweep_run, {"draws": 2.5}, "--draws: expected an integer"),
        (sweep_run, {"scale_tasks": 13}, "--scale-tasks"),
    ]
    for run, kw, message in calls:
        with pytest.raises(ProblemError, match=message):
            run(tmp_path / "out", verbose=False, **kw)
    assert list(tmp_path.iterdir()) == []


# ---- a --scheduler that is not a dask scheduler ------------------------------------------


class FakeServer:
    """A TCP server on 127.0.0.1 that accepts and then writes ``reply`` and closes (or,
    with ``reply=None``, holds the connection open and says nothing)."""

    def __init__(self, reply: bytes | None) -> None:
        self.reply = reply
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.held: list[socket.socket] = []
        self.accepted = 0
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:  # closed
                return
            self.accepted += 1
            if self.reply is None:
                self.held.append(conn)
                continue
            try:
                conn.sendall(self.reply)
            except OSError:
                pass
            conn.close()

    def close(self) -> None:
        self.sock.close()
        for c in self.held:
            c.close()


@pytest.fixture
def no_tasks(monkeypatch: pytest.MonkeyPatch) -> None:
    """The sweep engine's task functions fail the test if called (nothing may compute)."""
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from benchmarks.sweep import engine

    def never(*a: Any, **k: Any) -> Any:
        raise AssertionError("a sweep task ran")

    monkeypatch.setattr(engine, "execute", never)
    monkeypatch.setattr(engine, "measure_scale", never)
    monkeypatch.setattr(engine, "LocalCluster", never)
    # the connection deadline: 1 s where it is the expected outcome whatever the machine's
    # speed (a silent peer, a refused port), else a generous guard (see ``server``)
    monkeypatch.setattr(engine, "CONNECT_S", 1)


@pytest.fixture
def server(
    request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch, no_tasks: None
) -> Iterator[FakeServer]:
    """A :class:`FakeServer`; one that answers gets 60 s to do so, not ``no_tasks``'s 1 s."""
    srv = FakeServer(request.param)
    if request.param is not None:
        from benchmarks.sweep import engine

        monkeypatch.setattr(engine, "CONNECT_S", 60)
    yield srv
    srv.close()


REPLIES = {
    "http": b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n",
    "ssh": b"SSH-2.0-OpenSSH_9.6\r\n",
    "short": b"\x01\x00\x00",
    "a frame of garbage": struct.pack("Q", 16) + b"\xff" * 16,
    "frame of zeros": b"\x00" * 64,
    "closes": b"",
    "silent": None,
}


@pytest.mark.parametrize("server", list(REPLIES.values()), ids=list(REPLIES), indirect=True)
def test_a_scheduler_that_is_not_dask_is_one_line(server, no_tasks, tmp_path, capsys):
    argv = ["sweep", "--quick", "-q", "--out", str(tmp_path), "--scheduler", server.address]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        status = cli.main(argv)
    out, err = capsys.readouterr()
    assert status == 2
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"coilbench: error: --scheduler {server.address}: "), err
    assert "not a dask scheduler" in err or "cannot connect" in err
    assert "MemoryError(" not in err  # dask's absurd allocation is named, not dumped
    assert out == "" and caught == []
    assert server.accepted >= 1  # it was really asked
    assert not (tmp_path / "sweep").exists()
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []  # no rows, no report


@pytest.mark.parametrize(
    ("server", "message"),
    [
        (REPLIES["http"], "not a dask scheduler (its first message announces "),
        (REPLIES["frame of zeros"], "not a dask scheduler (its first message announces 0 bytes"),
        (REPLIES["a frame of garbage"], "(its first message is not a dask handshake: struct.error"),
        (None, "not a dask scheduler (it accepted the connection but sent no dask handshake"),
    ],
    ids=["garbage", "zeros", "frame", "silent"],
    indirect=["server"],
)
def test_the_message_says_what_the_peer_did(server, message, no_tasks, tmp_path, capsys):
    argv = ["sweep", "-q", "--out", str(tmp_path), "--scheduler", server.address]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err


def test_a_refused_port_is_still_cannot_connect(no_tasks, tmp_path, capsys):
    """The unreachable-scheduler behaviour is kept: ProblemError, status 2, one line."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))  # bound, not listening: connections are refused
    try:
        address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
        assert cli.main(["sweep", "-q", "--out", str(tmp_path), "--scheduler", address]) == 2
    finally:
        sock.close()
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1
    assert err.startswith(f"coilbench: error: --scheduler {address}: cannot connect"), err
    assert not (tmp_path / "sweep").exists()


def test_connect_raises_problem_error_keeping_the_cause():
    """dask's own exception for the peer's bytes is kept as the ProblemError's cause."""
    pytest.importorskip("distributed")
    from benchmarks.sweep.engine import connect

    srv = FakeServer(REPLIES["a frame of garbage"])
    try:
        with pytest.raises(ProblemError, match="not a dask scheduler") as info:
            with connect(srv.address, None):
                raise AssertionError("connected")
    finally:
        srv.close()
    assert isinstance(info.value.__cause__, struct.error)


# ---- --out and --json that cannot be created or written ------------------------------------

_ROOT_USER = hasattr(os, "geteuid") and os.geteuid() == 0


def _unwritable_system_folder() -> Path | None:
    """A folder nobody can create files in, even root (Linux ``/sys``), or None."""
    sys_dir = Path("/sys")
    if not sys_dir.is_dir():
        return None
    try:
        probe = sys_dir / ".coilbench-probe"
        probe.write_text("")
    except OSError:
        return sys_dir
    probe.unlink()
    return None


@pytest.mark.parametrize("name", [*NAMES, None])
def test_json_in_a_folder_nobody_can_write(name, tmp_path, capsys, runs):
    folder = _unwritable_system_folder()
    if folder is None:
        pytest.skip("needs a read-only system folder (Linux /sys)")
    out = tmp_path / "reports"
    js = folder / "results.json"
    line = refused(
        [*([name] if name else []), "-q", "--out", str(out), "--json", str(js)], capsys, runs
    )
    assert line.startswith(f"coilbench: error: --json {js}: cannot write a file in {folder}")
    assert not out.exists()


@pytest.mark.skipif(_ROOT_USER, reason="root writes in a read-only folder")
@pytest.mark.parametrize("name", NAMES)
def test_json_in_a_read_only_folder(name, tmp_path, capsys, runs):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        out = tmp_path / "reports"
        js = ro / "x.json"
        line = refused([name, "-q", "--out", str(out), "--json", str(js)], capsys, runs)
        assert line.startswith(f"coilbench: error: --json {js}: cannot write a file in {ro}")
        missing = ro / "sub" / "x.json"  # a folder to create in the read-only one
        line = refused([name, "-q", "--out", str(out), "--json", str(missing)], capsys, runs)
        assert line.startswith(f"coilbench: error: --json {missing}: cannot create a folder")
        assert not out.exists()
    finally:
        ro.chmod(stat.S_IRWXU)


@pytest.mark.skipif(_ROOT_USER, reason="root writes a read-only file")
@pytest.mark.parametrize("name", NAMES)
def test_json_file_that_is_read_only(name, tmp_path, capsys, runs):
    js = tmp_path / "x.json"
    js.write_text("{}")
    js.chmod(stat.S_IRUSR)
    line = refused([name, "-q", "--out", str(tmp_path / "r"), "--json", str(js)], capsys, runs)
    assert line == f"coilbench: error: --json {js}: the file is read-only"
    assert js.read_text() == "{}"


def _bad_json(tmp: Path, name: str | None) -> dict[str, tuple[Path, str]]:
    """--json targets under ``tmp`` (``--out`` is ``tmp/reports``) and the reason given."""
    out = tmp / "reports"
    (tmp / "a-folder").mkdir()
    (tmp / "file").write_text("x")
    cases = {
        "a directory": (tmp / "a-folder", "is a directory"),
        "under a file": (tmp / "file" / "x.json", "is not a directory"),
        "the --out folder": (out, "the --out folder"),
        "a parent of --out": (tmp, "the --out folder"),
        "a name too long": (tmp / ("x" * 250 + ".json"), "too long"),
        "a missing folder's name too long": (tmp / ("d" * 300) / "x.json", "too long"),
    }
    if Path("/dev/null").exists():
        cases["a device"] = (Path("/dev/null"), "not a regular file")
    if name is None:
        cases["the index"] = (out / "index.md", "the index.md that coilbench writes last")
    for n in [name] if name else NAMES:
        cases[f"the {n} report folder"] = (out / n, f"it is the folder of the {n} report")
    if name in (None, "sweep"):
        cases["the sweep's data"] = (out / "sweep-data" / "x.json", "the sweep's data store")
    return cases


@pytest.mark.parametrize("name", [*NAMES, None])
def test_json_that_cannot_be_written_is_one_line(name, tmp_path, capsys, runs):
    out = tmp_path / "reports"
    for case, (js, reason) in _bad_json(tmp_path, name).items():
        argv = [*([name] if name else []), "-q", "--out", str(out), "--json", str(js)]
        line = refused(argv, capsys, runs)
        assert line.startswith(f"coilbench: error: --json {js}: "), (case, line)
        assert reason in line, (case, line)
        assert not out.exists(), case
    assert (tmp_path / "file").read_text() == "x"


@pytest.mark.parametrize("name", [*NAMES, None])
def test_out_that_cannot_be_created_is_one_line(name, tmp_path, capsys, runs):
    (tmp_path / "file").write_text("x")
    cases = {
        tmp_path / "file": "not a directory",
        tmp_path / "file" / "sub": "is not a directory",
        tmp_path / ("d" * 300): "too long",
    }
    folder = _unwritable_system_folder()
    if folder is not None:
        cases[folder / "reports"] = f"cannot create a folder in {folder}"
    for out, reason in cases.items():
        line = refused([*([name] if name else []), "-q", "--out", str(out)], capsys, runs)
        assert line.startswith(f"coilbench: error: --out {out}: "), line
        assert reason in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_sweep_data_that_is_a_file_is_refused(tmp_path, capsys, runs):
    (tmp_path / "sweep-data").write_text("x")
    line = refused(["sweep", "-q", "--out", str(tmp_path)], capsys, runs)
    assert "sweep-data, the sweep's data store, is not a directory" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep-data"]


def test_options_are_checked_before_the_paths(tmp_path, capsys, runs):
    """A bad option wins over a bad path: nothing is probed or created first."""
    line = refused(
        ["sweep", "-q", "--out", str(tmp_path / "r"), "--json", str(tmp_path), "--draws", "0"],
        capsys,
        runs,
    )
    assert "--draws" in line


# ---- warnings, and errors nobody planned ------------------------------------------------


def _warn_then(exc: BaseException | None) -> Any:
    def run(out: Path, **_: Any) -> dict[str, Any]:
        import numpy as np

        with np.errstate(all="warn"):
            np.float64(1.0) / np.float64(0.0)  # RuntimeWarning: divide by zero
        warnings.warn("a user warning", UserWarning, stacklevel=1)
        if exc is not None:
            raise exc
        return {"fake": True}

    return run


def test_warnings_before_an_error_are_dropped(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(benchmarks.commutation, "run", _warn_then(ProblemError("bad wrench")))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cli.main(["commutation", "-q", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == "coilbench: error: bad wrench\n"
    assert caught == []


def test_warnings_of_a_successful_run_are_shown_after_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(benchmarks.commutation, "run", _warn_then(None))
    monkeypatch.setattr(benchmarks.commutation, "summary", lambda results: "summary")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert cli.main(["commutation", "-q", "--out", str(tmp_path)]) == 0
    kinds = sorted(w.category.__name__ for w in caught)
    assert kinds == ["RuntimeWarning", "UserWarning"]


#: A child whose commutation ``run`` warns (numpy and Python) and then fails as asked.
_WARNING_CHILD = """
import sys, warnings
import numpy as np
import benchmarks.commutation as com
from allocator.errors import ProblemError
from benchmarks.cli import main

def run(out, **_):
    np.log(np.zeros(3))                     # RuntimeWarning: divide by zero
    np.sqrt(np.array([-1.0]))               # RuntimeWarning: invalid value
    warnings.warn("deprecated thing", DeprecationWarning, stacklevel=1)
    if sys.argv[1] == "fail":
        raise ProblemError("the run failed")
    return {}

com.run, com.summary = run, lambda r: "summary"
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize("outcome", ["fail", "ok"])
def test_real_process_stderr_with_warnings(outcome, tmp_path):
    argv = [outcome, "commutation", "-q", "--out", str(tmp_path)]
    proc = subprocess.run(
        [sys.executable, "-c", _WARNING_CHILD, *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if outcome == "fail":
        assert proc.returncode == 2
        assert proc.stderr == "coilbench: error: the run failed\n"
        assert proc.stdout == ""
    else:
        assert proc.returncode == 0, proc.stderr
        assert "RuntimeWarning" in proc.stderr and "DeprecationWarning" in proc.stderr


def test_an_unexpected_exception_is_one_line_status_3(tmp_path, monkeypatch, capsys):
    def buggy(out: Path, **_: Any) -> dict[str, Any]:
        raise TypeError("unsupported operand\ntype(s)")

    monkeypatch.setattr(benchmarks.commutation, "run", buggy)
    assert cli.main(["commutation", "-q", "--out", str(tmp_path)]) == 3
    err = capsys.readouterr().err
    assert err == (
        "coilbench: internal error: TypeError: unsupported operand type(s) "
        f"(a bug; {cli.TRACEBACK_ENV}=1 shows the traceback)\n"
    )
    assert not (tmp_path / "commutation").exists()
    monkeypatch.setenv(cli.TRACEBACK_ENV, "1")
    with pytest.raises(TypeError, match="unsupported operand"):
        cli.main(["commutation", "-q", "--out", str(tmp_path)])
