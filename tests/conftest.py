"""Test-session setup: single-threaded BLAS and a private surrogate cache.

The identification works on small matrices, where BLAS threads only contend (10-50x slower
on a loaded 2-core machine); the variables must be set before numpy is first imported.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pytest  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def _session_surrogate_cache(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("BOLT_TENSION_CACHE", str(tmp_path_factory.mktemp("surrogate-cache")))
    yield
    mp.undo()


@pytest.fixture(autouse=True)
def _restore_root_logging():
    """Undo what a CLI's ``configure_logging`` did to the root logger (``--quiet`` sets it to
    ERROR), so that a later test's ``caplog`` still sees warnings whatever the test order."""
    import logging

    root = logging.getLogger()
    level = root.level
    yield
    root.setLevel(level)
    for handler in list(root.handlers):
        if type(handler) is logging.StreamHandler:  # basicConfig's, bound to a test's stderr
            root.removeHandler(handler)


def pytest_collection_modifyitems(config, items):
    """Mark slow the tests listed in ``slow_tests.txt`` (measured at 0.2 s or more each), so
    that ``make test-fast`` (``-m "not slow"``) stays under a minute."""
    from pathlib import Path

    listed = Path(__file__).with_name("slow_tests.txt")
    slow = {line.strip() for line in listed.read_text().splitlines()
            if line.strip() and not line.startswith("#")}
    for item in items:
        if item.nodeid in slow:
            item.add_marker(pytest.mark.slow)
