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


def _logger_levels() -> dict:
    import logging

    return {name: lg.level for name, lg in logging.root.manager.loggerDict.items()
            if isinstance(lg, logging.Logger)}


@pytest.fixture(scope="session")
def _logging_baseline():
    """Logger levels before any test ran (the root's included)."""
    import logging

    return logging.getLogger().level, _logger_levels()


@pytest.fixture(autouse=True)
def _restore_logging(_logging_baseline):
    """After each test, put the logging levels back to where they were before any test ran.

    ``configure_logging`` (``--quiet`` sets the root to ERROR), ``estimate-tension``'s
    ``_quiet_libraries`` and the pool/service worker initializers (run in-process by some
    tests and module fixtures) set logger levels that would otherwise persist into later
    tests and hide their ``caplog`` warnings, depending on the order the tests run in.
    """
    import logging

    yield
    root_level, levels = _logging_baseline
    root = logging.getLogger()
    root.setLevel(root_level)
    for handler in list(root.handlers):
        if type(handler) is logging.StreamHandler:  # basicConfig's, bound to a test's stderr
            root.removeHandler(handler)
    for name, level in _logger_levels().items():
        if name in levels:
            if level != levels[name]:
                logging.getLogger(name).setLevel(levels[name])
        elif name.split(".")[0] in ("estimator", "calibration"):
            logging.getLogger(name).setLevel(logging.NOTSET)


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
