"""Test configuration.

* hypothesis runs derandomized and without its example database, so CI is reproducible
  and nothing is written into the checkout;
* hypothesis keeps its cache in the session's temporary folder;
* every test runs in its own temporary working folder, and the compiled-kernel cache and
  matplotlib's cache point into a temporary folder of the session (inherited by child
  processes): a test writes only under temporary folders.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings
from hypothesis.configuration import set_hypothesis_home_dir

settings.register_profile("repo", derandomize=True, deadline=None, print_blob=True, database=None)
settings.load_profile("repo")
# hypothesis caches the constants of the modules under test while the tests are collected,
# before any fixture runs: its home is a temporary folder from the start, removed at exit
_HYPOTHESIS_HOME = tempfile.mkdtemp(prefix="coilbench-hypothesis-")
set_hypothesis_home_dir(_HYPOTHESIS_HOME)
atexit.register(shutil.rmtree, _HYPOTHESIS_HOME, ignore_errors=True)


@pytest.fixture(scope="session", autouse=True)
def _caches_in_a_temporary_folder(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    root = tmp_path_factory.mktemp("caches")
    saved = {k: os.environ.get(k) for k in ("COILBENCH_CACHE", "MPLCONFIGDIR")}
    os.environ["COILBENCH_CACHE"] = str(root / "coilbench")
    os.environ["MPLCONFIGDIR"] = str(root / "matplotlib")
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(autouse=True)
def _work_in_a_temporary_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
