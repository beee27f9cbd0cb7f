"""Fixtures shared by every test folder.  The tests mirror the package (``tests/models``,
``tests/methods``, ``tests/native``, ...); ``_reference.py`` (slow one-problem reference
implementations) and ``_helpers.py`` (data generators, paths) live here, beside this file.

Test files in different folders must still have different base names: the folders are not
packages (pytest's default "prepend" import mode)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

# pytest's prepend mode already puts this folder on sys.path for conftest.py; do it
# explicitly so `from _helpers import ...` also works under --import-mode=importlib
_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from _helpers import DATA, ROOT, shared_data  # noqa: E402

# Hypothesis: `.ci/run` sets HYPOTHESIS_PROFILE=ci, the same examples on every run (a CI
# result does not depend on the luck of the draw); elsewhere each run draws new examples,
# so local runs keep exploring (a failure prints its example, to add as a regression test).
try:
    import os

    from hypothesis import settings

    settings.register_profile("ci", derandomize=True, print_blob=True)
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
except ImportError:  # hypothesis is a test extra; the files that use it import it themselves
    pass


@pytest.fixture
def rng():
    """A fresh generator with a fixed seed (0), per test."""
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def data_dir():
    """``tests/data``: the committed annotations and references."""
    return DATA


@pytest.fixture(scope="session")
def kusvod_dir():
    """``shared/data/kusvod2`` (the KUSVOD2 two-view pairs); skips the test if absent."""
    d = shared_data("kusvod2")
    if not d.is_dir():
        pytest.skip("kusvod2 data absent")
    return d


@pytest.fixture(scope="session")
def bench_robust():
    """The module ``benchmarks/bench_robust.py`` (KUSVOD2 readers and scores)."""
    path = str(ROOT / "benchmarks")
    if path not in sys.path:
        sys.path.insert(0, path)
    import bench_robust

    return bench_robust
