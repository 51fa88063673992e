"""The one thread → GUI adaptor: queued delivery on the GUI thread, nothing lost that
must be kept, coalescing of display-only data, no delivery to destroyed owners."""

import threading

import pytest

pytest.importorskip("pytestqt")
from PySide6.QtCore import QObject  # noqa: E402

from app.qtbridge import Bridge  # noqa: E402


def test_keeps_every_payload_in_order_on_the_gui_thread(qtbot):
    b = Bridge()
    got, where = [], set()
    b.on("r", lambda p: (got.append(p), where.add(threading.current_thread().name)))
    n, k = 4, 3000

    def worker(i):
        for j in range(k):
            b.post("r", (i, j))

    ts = [threading.Thread(target=worker, args=(i,), name=f"w{i}") for i in range(n)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert got == []                      # queued: nothing ran on the posting threads
    qtbot.waitUntil(lambda: len(got) == n * k, timeout=10000)
    assert where == {threading.main_thread().name}
    for i in range(n):                    # per thread, every payload, in order
        assert [j for (ii, j) in got if ii == i] == list(range(k))
    assert b.stats["posted"] == b.stats["delivered"] == n * k
    assert b.stats["coalesced"] == 0


def test_latest_policy_coalesces_per_key(qtbot):
    b = Bridge()
    got = []
    b.on("img", got.append)
    t = threading.Thread(target=lambda: [b.post("img", ("a", j), key="a", latest=True)
                                         for j in range(500)]
                         + [b.post("img", ("b", 0), key="b", latest=True)])
    t.start()
    t.join()
    qtbot.waitUntil(lambda: ("b", 0) in got, timeout=5000)
    qtbot.wait(50)
    a = [p for p in got if p[0] == "a"]
    assert a[-1] == ("a", 499)            # the newest always arrives
    assert len(a) < 500
    assert b.stats["coalesced"] + b.stats["delivered"] == b.stats["posted"] == 501


def test_no_delivery_to_destroyed_owner_nor_after_close(qtbot):
    b = Bridge()
    owner = QObject()
    got, kept = [], []
    b.on("x", got.append, owner)
    b.on("x", kept.append)
    b.post("x", 1)
    owner.deleteLater()
    qtbot.waitUntil(lambda: kept == [1], timeout=2000)
    b.post("x", 2)
    qtbot.waitUntil(lambda: kept == [1, 2], timeout=2000)
    assert got in ([], [1])                # 1 may have arrived before the deletion
    assert 2 not in got
    b.post("x", 3)
    b.close()                              # queued 3 is discarded, later posts too
    b.post("x", 4)
    qtbot.wait(50)
    assert kept == [1, 2]
    assert b.stats["after_close"] == 2


def test_handler_error_does_not_stop_others(qtbot):
    b = Bridge()
    got = []
    b.on("x", lambda p: 1 / 0)
    b.on("x", got.append)
    b.post("x", 7)
    qtbot.waitUntil(lambda: got == [7], timeout=2000)
    assert b.stats["handler_errors"] == 1


def test_a_backlog_is_delivered_in_turns_in_order_and_posting_never_calls_qt(qtbot,
                                                                            monkeypatch):
    import time

    from PySide6.QtCore import QTimer

    import app.qtbridge as qb

    b = Bridge()
    got, turns = [], []
    b.on("r", lambda p: (got.append(p), time.sleep(0.002)))
    # a posting thread only touches Python objects and a socket: Qt's signal machinery,
    # whose locks the GUI thread also takes while it deletes objects, is not used at all
    assert not hasattr(Bridge, "_carry")
    ticker = QTimer()
    ticker.timeout.connect(lambda: turns.append(len(got)))
    ticker.start(0)
    t = threading.Thread(target=lambda: [b.post("r", j) for j in range(300)])
    t.start()
    t.join()
    qtbot.waitUntil(lambda: len(got) == 300, timeout=10000)
    ticker.stop()
    assert got == list(range(300))
    # ~2 ms handlers, DRAIN_S 8 ms a turn: the event loop turned in between (timers ran)
    steps = [b - a for a, b in zip(turns, turns[1:]) if b > a]
    assert steps and max(steps) <= qb.DRAIN_S / 0.002 + 2, max(steps)
