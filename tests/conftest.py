"""Shared test configuration.

Hypothesis runs without per-example deadlines: CI shares two cores between the
suite and whatever else runs, and a timing deadline would make property tests
flaky without testing anything about correctness.
"""

import os
import tempfile

from hypothesis import settings

settings.register_profile("posemeter", deadline=None, print_blob=True)
settings.load_profile("posemeter")
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
# the application's log file (app/applog.py) goes here, not into the user's data directory
os.environ.setdefault("POSEMETER_LOG_DIR", tempfile.mkdtemp(prefix="posemeter-test-log-"))


import gc  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _collect_garbage_after_each_test():
    """Collect each test's cyclic garbage (closed windows, pyqtgraph items) at its end,
    while no device thread runs, rather than in the middle of a later test.  Four
    full-suite runs hung (issue 13 notes) in tests that acquire in the GUI process,
    every time with the GUI thread 'Garbage-collecting' and every other thread waiting;
    the cause is not found yet, and this keeps older tests' Qt objects out of it."""
    yield
    gc.collect()
