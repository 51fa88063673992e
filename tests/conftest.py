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
