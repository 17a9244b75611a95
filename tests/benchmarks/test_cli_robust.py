"""`coilbench` fails early and clearly (issue 10).

Bad ``--out``/``--json`` exit 2 before any computation; options work before or after the
subcommand; report files get the umask's normal mode; Ctrl-C exits 130 with one line; a
report folder is replaced as a whole and ``index.md`` is written last.

Most tests run the real ``main`` with a subcommand's ``run`` replaced by a fake that
records its call (or fails if called); two run the real command: a ``--quick``
``commutation`` with one scheme, and one interrupted by a real SIGINT.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

import benchmarks.cli as cli
import benchmarks.commutation
import benchmarks.stage
from allocator.errors import ProblemError
from benchmarks.report import atomic_write_text, staged_dir
from tests import REPO_ROOT

ROOT = REPO_ROOT
MODULES = {"commutation": benchmarks.commutation, "stage": benchmarks.stage}


def one_line(err: str) -> str:
    """The single stderr line (fails on a traceback or any second line)."""
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    return lines[0]


def leftovers(out: Path) -> list[str]:
    """Temporary files or folders (``.NAME.tmp-*``, ``.NAME.old-*``, probes) in ``out``."""
    return sorted(p.name for p in out.glob(".*"))


class Fake:
    """A subcommand ``run`` that records its calls and writes ``files`` into ``out``."""

    def __init__(self, files: dict[str, str] | None = None, fail: BaseException | None = None):
        self.files = files if files is not None else {"report.md": "new\n"}
        self.fail = fail
        self.calls: list[dict[str, Any]] = []

    def __call__(
        self, out: Path, *, quick: bool, active: list[int] | None, verbose: bool
    ) -> dict[str, Any]:
        self.calls.append({"out": out, "quick": quick, "active": active, "verbose": verbose})
        for name, text in self.files.items():
            (out / name).write_text(text)
        if self.fail is not None:
            raise self.fail
        return {"fake": True}


@pytest.fixture
def fake(monkeypatch):
    """``fake(name, run)`` puts ``run`` in place of ``benchmarks.<name>.run``."""

    def install(name: str, run: Any) -> Any:
        monkeypatch.setattr(MODULES[name], "run", run)
        monkeypatch.setattr(MODULES[name], "summary", lambda results: "summary")
        return run

    return install


def must_not_run(out: Path, **_: Any) -> dict[str, Any]:
    raise AssertionError(f"run was called with {out}")


def old_report(folder: Path, text: str = "old\n") -> dict[str, str]:
    """A complete earlier report in ``folder``; returns its content by file name."""
    folder.mkdir(parents=True)
    files = {"report.md": text, "results.json": "{}\n", "a.png": "png"}
    for name, body in files.items():
        (folder / name).write_text(body)
    return files


def content(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(folder.iterdir())}


# ---- --out and --json are checked before any computation -------------------------------


def _bad_outs(tmp: Path) -> list[Path]:
    (tmp / "file").write_text("x")
    bad = [tmp / "file", tmp / "file" / "sub"]
    if Path("/proc/self").exists():
        bad.append(Path("/proc/x"))
    return bad


def test_bad_out_exits_2_before_computing(tmp_path, fake, capsys):
    fake("commutation", must_not_run)
    for out in _bad_outs(tmp_path):
        assert cli.main(["commutation", "--quick", "-q", "--out", str(out)]) == 2
        line = one_line(capsys.readouterr().err)
        assert line.startswith(f"coilbench: error: --out {out}: "), line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs Linux /proc")
def test_bad_out_real_command_one_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.cli", "commutation", "--quick", "--out", "/proc/x"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert one_line(proc.stderr).startswith("coilbench: error: --out /proc/x: cannot create")
    assert proc.stdout == ""
    assert not (tmp_path / "reports").exists()


def test_bad_json_exits_2_before_computing(tmp_path, fake, capsys):
    fake("commutation", must_not_run)
    out = tmp_path / "reports"
    (tmp_path / "file").write_text("x")
    bad = [tmp_path, tmp_path / "file" / "x.json"]
    if Path("/dev/null").exists():
        bad.append(Path("/dev/null"))
    for js in bad:
        args = ["--json", str(js), "commutation", "--quick", "-q", "--out", str(out)]
        assert cli.main(args) == 2
        line = one_line(capsys.readouterr().err)
        assert line.startswith(f"coilbench: error: --json {js}: "), line
    assert not out.exists()
    assert (tmp_path / "file").read_text() == "x"


# ---- options before or after the subcommand -----------------------------------------------

OPTIONS = {
    "--out": (["--out", "elsewhere"], "out"),
    "--quick": (["--quick"], "quick"),
    "--json": (["--json", "copy.json"], "json"),
    "--active": (["--active", "5", "6"], "active"),
    "-q": (["-q"], "verbose"),
    "--quiet": (["--quiet"], "verbose"),
}


def _call(cwd: Path, argv: list[str], fake: Any, monkeypatch: Any) -> tuple[dict, list[str]]:
    """Run ``main(argv)`` in ``cwd`` with a recording fake: its call and the files made.

    The call's ``out`` (a temporary folder) is given as its parent relative to ``cwd``.
    """
    cwd.mkdir(exist_ok=True)
    monkeypatch.chdir(cwd)
    run = fake("commutation", Fake())
    assert cli.main(argv) == 0
    (call,) = run.calls
    call = {**call, "out": os.path.relpath(call["out"].parent, cwd)}
    made = sorted(str(p.relative_to(cwd)) for p in cwd.rglob("*"))
    return call, made


@pytest.mark.parametrize("option", list(OPTIONS))
def test_option_before_or_after_subcommand(option, tmp_path, fake, monkeypatch):
    given, key = OPTIONS[option]
    before, made_before = _call(tmp_path / "before", [*given, "commutation"], fake, monkeypatch)
    after, made_after = _call(tmp_path / "after", ["commutation", *given], fake, monkeypatch)
    assert before == after
    assert made_before == made_after
    default, _ = _call(tmp_path / "default", ["commutation"], fake, monkeypatch)
    if key == "json":
        assert "copy.json" in made_before
        assert json.loads((tmp_path / "before" / "copy.json").read_text()) == {"fake": True}
    else:
        assert before[key] != default[key]  # the option took effect in both positions
    if key == "out":
        assert before["out"] == "elsewhere"
        assert "elsewhere/commutation/report.md" in made_before
        assert not (tmp_path / "before" / "reports").exists()


def test_option_after_subcommand_wins(tmp_path, fake, monkeypatch):
    argv = ["--out", "a", "--active", "5", "commutation", "--out", "b"]
    call, _ = _call(tmp_path, argv, fake, monkeypatch)
    assert call["out"] == "b"
    assert call["active"] == [5]


# ---- the real command, options before the subcommand, file modes --------------------------


def test_real_quick_run_options_before_subcommand(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out, js = tmp_path / "given", tmp_path / "copy.json"
    old = os.umask(0o022)
    try:
        argv = ["--out", str(out), "--quick", "-q", "--json", str(js), "--active", "5"]
        assert cli.main([*argv, "commutation"]) == 0
    finally:
        os.umask(old)
    stdout = capsys.readouterr().out
    assert f"-> {out / 'commutation' / 'report.md'}" in stdout
    assert ".tmp-" not in stdout
    assert not (tmp_path / "reports").exists()  # --out before the subcommand was used
    folder = out / "commutation"
    res = json.loads((folder / "results.json").read_text())
    assert list(res["schemes"]) == ["5"]
    assert res["schemes"]["5"]["step_um"] == pytest.approx(250.0, rel=0.01)  # --quick: 0.25 mm
    assert json.loads(js.read_text())["schemes"].keys() == res["schemes"].keys()
    assert ".tmp-" not in (folder / "report.md").read_text()
    assert leftovers(out) == [] and leftovers(folder) == []
    files = [*folder.iterdir(), js]
    assert any(p.suffix == ".png" for p in files)
    for p in files:
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p
    assert stat.S_IMODE(folder.stat().st_mode) == 0o755


def test_modes_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.md", "a")
        with staged_dir(tmp_path / "sub") as tmp:
            atomic_write_text(tmp / "b.md", "b")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.md").stat().st_mode) == 0o640
    assert stat.S_IMODE((tmp_path / "sub" / "b.md").stat().st_mode) == 0o640
    assert stat.S_IMODE((tmp_path / "sub").stat().st_mode) == 0o750


# ---- a report folder is replaced as a whole -----------------------------------------------


def test_run_writes_a_temporary_sibling_and_paths_name_the_final_folder(tmp_path, fake, capsys):
    old_report(tmp_path / "commutation")  # a.png, report.md, results.json
    run = fake("commutation", Fake({"report.md": "new\n", "b.png": "png"}))
    assert cli.main(["commutation", "-q", "--out", str(tmp_path)]) == 0
    given = run.calls[0]["out"]
    assert given.parent == tmp_path and given.name.startswith(".commutation.tmp-")
    assert content(tmp_path / "commutation") == {"b.png": "png", "report.md": "new\n"}
    assert leftovers(tmp_path) == []
    assert f"-> {tmp_path / 'commutation' / 'report.md'}" in capsys.readouterr().out


def test_interrupted_rewrite_keeps_the_old_report(tmp_path, fake, capsys):
    fake("commutation", Fake({"report.md": "v1\n", "results.json": "{}\n", "a.png": "png"}))
    assert cli.main(["commutation", "-q", "--out", str(tmp_path)]) == 0
    first = content(tmp_path / "commutation")
    capsys.readouterr()
    fake("commutation", Fake({"report.md": "v2\n", "b.png": "png"}, fail=KeyboardInterrupt()))
    assert cli.main(["commutation", "-q", "--out", str(tmp_path)]) == 130
    assert one_line(capsys.readouterr().err) == "coilbench: interrupted"
    assert content(tmp_path / "commutation") == first
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize(
    ("error", "status", "message"),
    [
        (ProblemError("bad wrench: nan"), 2, "coilbench: error: bad wrench: nan"),
        (
            OSError(errno.ENOSPC, "No space left on device", "/x/y.png"),
            1,
            "coilbench: error: cannot write /x/y.png: No space left on device",
        ),
    ],
)
def test_errors_are_one_line_and_leave_the_old_report(
    error, status, message, tmp_path, fake, capsys
):
    old = old_report(tmp_path / "commutation")
    fake("commutation", Fake(fail=error))
    assert cli.main(["commutation", "-q", "--out", str(tmp_path)]) == status
    assert one_line(capsys.readouterr().err) == message
    assert content(tmp_path / "commutation") == old
    assert leftovers(tmp_path) == []


#: The real command in a child whose commutation ``run`` marks that it has started and then
#: waits until it is interrupted: the SIGINT lands inside ``run`` on any machine's speed.
_WAITING_CHILD = """
import sys, time
import benchmarks.commutation as com
from benchmarks.cli import main

def waiting_run(out, **_):
    (out / "started").write_text("")
    while True:
        time.sleep(3600)

com.run = waiting_run
sys.exit(main(sys.argv[1:]))
"""


def test_real_sigint_exits_130_and_keeps_the_old_report(tmp_path):
    old = old_report(tmp_path / "commutation")
    argv = ["commutation", "--quick", "-q", "--active", "5", "--out", str(tmp_path)]
    proc = subprocess.Popen(
        [sys.executable, "-c", _WAITING_CHILD, *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell's background job may inherit SIGINT ignored; give the child the default
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 300  # a bound on a stuck start-up, not a timing
        while not list(tmp_path.glob(".commutation.tmp-*/started")):  # run() is waiting
            assert proc.poll() is None and time.monotonic() < deadline, proc.returncode
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert one_line(stderr) == "coilbench: interrupted"
    assert stdout == ""
    assert content(tmp_path / "commutation") == old
    assert leftovers(tmp_path) == []


def test_ctrl_c_inside_the_swap_waits_until_it_is_done(tmp_path, monkeypatch):
    """A SIGINT between the two renames is held until the new folder is in place."""
    old_report(tmp_path / "r")
    rename = os.rename

    def rename_then_interrupt(src: Any, dst: Any) -> None:
        rename(src, dst)
        os.kill(os.getpid(), signal.SIGINT)  # lands right after "old -> aside"

    # a shell's background job inherits SIGINT ignored; the test is about the deferral,
    # so it runs with Python's default handler whatever the process inherited
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with staged_dir(tmp_path / "r") as tmp:
                (tmp / "report.md").write_text("new\n")
                monkeypatch.setattr(os, "rename", rename_then_interrupt)
    finally:
        signal.signal(signal.SIGINT, previous)
    monkeypatch.setattr(os, "rename", rename)
    assert content(tmp_path / "r") == {"report.md": "new\n"}
    assert leftovers(tmp_path) == []


# ---- a plain run writes index.md last ------------------------------------------------------


class IndexNotYet(Fake):
    """Checks, while it runs, that the earlier folder is final and index.md is the old one."""

    def __init__(self, out: Path, fail: BaseException | None = None):
        super().__init__({"report.md": "stage new\n"}, fail)
        self.root = out

    def __call__(self, out: Path, **kw: Any) -> dict[str, Any]:
        assert (self.root / "index.md").read_text() == "old index\n"
        assert (self.root / "commutation" / "report.md").read_text() == "new\n"
        return super().__call__(out, **kw)


def test_plain_run_writes_index_last(tmp_path, fake, monkeypatch):
    monkeypatch.setattr(cli, "SUBCOMMANDS", {n: m.__name__ for n, m in MODULES.items()})
    (tmp_path / "index.md").write_text("old index\n")
    fake("commutation", Fake())
    stage = fake("stage", IndexNotYet(tmp_path))
    assert cli.main(["-q", "--out", str(tmp_path)]) == 0
    assert len(stage.calls) == 1
    index = tmp_path / "index.md"
    assert "[stage](stage/report.md)" in index.read_text()
    reports = [p for p in tmp_path.rglob("*") if p != index]
    assert all(p.stat().st_mtime_ns <= index.stat().st_mtime_ns for p in reports)


def test_interrupted_plain_run_keeps_the_old_index(tmp_path, fake, monkeypatch, capsys):
    monkeypatch.setattr(cli, "SUBCOMMANDS", {n: m.__name__ for n, m in MODULES.items()})
    (tmp_path / "index.md").write_text("old index\n")
    old = old_report(tmp_path / "stage")
    fake("commutation", Fake())
    fake("stage", IndexNotYet(tmp_path, fail=KeyboardInterrupt()))
    assert cli.main(["-q", "--out", str(tmp_path)]) == 130
    assert one_line(capsys.readouterr().err) == "coilbench: interrupted"
    assert (tmp_path / "index.md").read_text() == "old index\n"
    assert content(tmp_path / "stage") == old
    assert content(tmp_path / "commutation") == {"report.md": "new\n"}
    assert leftovers(tmp_path) == []
