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
import subprocess  # noqa: E402
import sys  # noqa: E402

import pytest  # noqa: E402

#: a test running longer than this is taken for hung (the slowest take ~60 s on 2 cores)
HANG_S = float(os.environ.get("POSEMETER_TEST_HANG_S", "600"))


@pytest.fixture(autouse=True)
def _collect_garbage_after_each_test():
    """Collect each test's cyclic garbage (closed windows, pyqtgraph items) at its end,
    while no device thread runs, rather than in the middle of a later test.  Four
    full-suite runs hung (issue 13 notes) in tests that acquire in the GUI process,
    every time with the GUI thread 'Garbage-collecting' and every other thread waiting;
    the cause is not found yet, and this keeps older tests' Qt objects out of it."""
    yield
    gc.collect()


@pytest.fixture(scope="session", autouse=True)
def _hang_watch(request):
    """A watchdog process for the intermittent hang (see
    :func:`_collect_garbage_after_each_test`): a test still running after :data:`HANG_S`
    gets its process's stacks dumped and is aborted (``tests/hangwatch.py``).  A process
    outside, because the hang holds the GIL: no thread of ours could run."""
    here = os.path.dirname(os.path.abspath(__file__))
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():        # its report on the run's own stderr
        proc = subprocess.Popen([sys.executable, os.path.join(here, "hangwatch.py"),
                                 str(os.getpid()), str(HANG_S)], stdin=subprocess.PIPE,
                                text=True)
    _WATCH["proc"] = proc
    yield
    _WATCH.pop("proc", None)
    try:
        proc.stdin.close()
    except OSError:
        pass
    proc.wait(10)


_WATCH: dict = {}


@pytest.fixture(autouse=True)
def _hang_mark(request):
    _tell(f"start {request.node.nodeid}")
    yield
    _tell("end")


def _tell(line: str) -> None:
    proc = _WATCH.get("proc")
    if proc is not None:
        try:
            proc.stdin.write(line + "\n")
            proc.stdin.flush()
        except OSError:                   # the watchdog ended: the tests go on unwatched
            _WATCH.pop("proc", None)
