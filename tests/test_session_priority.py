"""The recorder's threads yield to the live path (issue 13): the flush thread, which
compresses a second of raw lines at a time, and the sink's writer run at a lower CPU
priority than the thread that made them (Linux per-thread nice)."""

import os
import sys
import threading

import pytest

from core.session import SessionRecorder
from core.session.recorder import BACKGROUND_NICE, background_priority
from devices.recorder import SessionSink

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="per-thread nice is Linux's")


def _nice(thread: threading.Thread) -> int:
    return os.getpriority(os.PRIO_PROCESS, thread.native_id)


def _expected() -> int:
    return min(19, os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) + BACKGROUND_NICE)


def test_flush_and_sink_threads_run_nicer_than_the_acquisition(tmp_path):
    mine = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    rec = SessionRecorder(str(tmp_path / "s.h5"), "acquisition", flush_interval=0.05)
    sink = SessionSink(rec)
    try:
        for th in (rec._timer, sink._thread):
            for _ in range(100):                 # set by the thread itself, at its start
                if _nice(th) == _expected():
                    break
                threading.Event().wait(0.01)
            assert _nice(th) == _expected(), th.name
        # the calling thread (the acquisition's) keeps its priority
        assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == mine
    finally:
        sink.close()
        rec.close("success")


def test_background_priority_lowers_only_the_calling_thread():
    mine = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    seen = {}

    def body():
        seen["ok"] = background_priority(3)
        seen["nice"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    th = threading.Thread(target=body)
    th.start()
    th.join()
    assert seen["ok"] and seen["nice"] == min(19, mine + 3)
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == mine
