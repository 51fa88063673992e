"""The display pacer (app.pacing): a frame soon after data arrive, never faster than
its rate, and frames without data at the idle period."""

import time

import pytest

pytest.importorskip("pytestqt")

from app.pacing import FramePacer  # noqa: E402


def _pacer(qtbot, hz=20.0, idle_s=10.0):
    times = []
    p = FramePacer(lambda: times.append(time.monotonic()), hz, idle_s)
    return p, times


def test_a_request_draws_at_once_and_many_requests_draw_once(qtbot):
    p, times = _pacer(qtbot)
    t0 = time.monotonic()
    for _ in range(50):                    # one delivery of many items: one frame
        p.request({"t": 0})
    qtbot.waitUntil(lambda: len(times) == 1, timeout=1000)
    assert times[0] - t0 < 0.03            # not a display period later (50 ms at 20 Hz)
    qtbot.wait(120)
    assert len(times) == 1                 # nothing more without a request (idle 10 s)
    p.stop()


def test_requests_faster_than_the_rate_are_drawn_at_the_rate(qtbot):
    p, times = _pacer(qtbot, hz=20.0)
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:        # data every ~2 ms for 0.6 s
        p.request()
        qtbot.wait(2)
    p.stop()
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert len(times) >= 8                 # ≈ 12 at 20 Hz
    assert min(gaps) >= 0.05 - 0.002       # never faster than 1/hz (ms timer rounding)


def test_idle_frames_without_data_and_none_after_stop(qtbot):
    p, times = _pacer(qtbot, hz=40.0, idle_s=0.05)
    qtbot.waitUntil(lambda: len(times) >= 3, timeout=1000)
    p.stop()
    n = len(times)
    p.request()
    qtbot.wait(150)
    assert len(times) == n


def test_bad_rates_are_refused():
    with pytest.raises(ValueError):
        FramePacer(lambda: None, 0.0)
    with pytest.raises(ValueError):
        FramePacer(lambda: None, 40.0, idle_s=0.0)


def test_run_events_handles_events_and_waits_for_them(qtbot):
    """app.pacing.run_events runs the event loop for a time, sleeping between events
    (the processEvents loops it replaced burnt a core of the GUI process)."""
    from PySide6.QtCore import QTimer

    from app.pacing import run_events

    fired = []
    QTimer.singleShot(50, lambda: fired.append(time.monotonic()))
    t0, c0 = time.monotonic(), time.thread_time()
    run_events(0.3)
    wall, cpu = time.monotonic() - t0, time.thread_time() - c0
    assert fired and 0.28 <= wall < 1.0
    assert cpu < 0.05, f"{cpu:.3f} s of CPU in 0.3 s: the loop did not wait"
