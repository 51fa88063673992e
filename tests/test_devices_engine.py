"""The acquisition engine: rings and drop accounting, alignment, retry, shutdown time."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from helpers import wait_for

from devices.aligner import Aligner
from devices.base import Device, Frame
from devices.engine import Engine, Ring
from devices.linecam_board import LineBoard
from devices.rigconfig import Rig, load_rig
from devices.scene import SimpleScene
from devices.sim_board import FakeLineBoard


class Counting(Device):
    """A synthetic device: ``batch`` frames every ``period`` s, counters 0, 1, 2 ..."""

    def __init__(self, name, batch=10, period=0.001, limit=None):
        super().__init__(name)
        self.batch, self.period, self.limit, self.k = batch, period, limit, 0

    def _open(self):
        pass

    def _close(self):
        pass

    def _read(self, timeout):
        if self.limit is not None and self.k >= self.limit:
            time.sleep(timeout)
            return []
        time.sleep(self.period)
        n = self.batch if self.limit is None else min(self.batch, self.limit - self.k)
        now = time.time()
        out = [Frame(self.name, self.k + i, now, now, "x", None) for i in range(n)]
        self.k += n
        return out


def test_ring_drops_oldest_and_counts():
    r = Ring(10)
    assert r.put_many(list(range(7))) == 0
    assert r.put_many(list(range(7, 25))) == 15
    assert r.drain() == list(range(15, 25))
    assert (r.received, r.dropped, len(r), r.high_water) == (25, 15, 0, 10)
    with pytest.raises(ValueError):
        Ring(0)


def test_slow_subscriber_drops_are_counted_exactly():
    dev = Counting("a", batch=20, period=0.001, limit=3000)
    eng = Engine([dev], buffer_frames=100)
    got = []

    def slow(frames):
        got.extend(f.counter for f in frames)
        time.sleep(0.02)

    eng.subscribe(slow)
    eng.start()
    wait_for(lambda: dev.k >= 3000)
    eng.stop()
    st = eng.stats()["a"]
    assert st["received"] == 3000
    assert st["ring_dropped"] > 0
    assert st["delivered"] + st["ring_dropped"] + st["in_ring"] == 3000
    assert st["delivered"] == len(got) and st["in_ring"] == 0
    assert len(set(got)) == len(got) and got == sorted(got)     # no duplicates, in order


def test_fast_subscriber_gets_everything():
    dev = Counting("a", batch=50, period=0.001, limit=5000)
    eng = Engine([dev], buffer_frames=100000)
    got = []
    eng.subscribe(lambda fs: got.extend(f.counter for f in fs))
    eng.start()
    wait_for(lambda: dev.k >= 5000)
    eng.stop()
    assert got == list(range(5000)) and eng.stats()["a"]["ring_dropped"] == 0


def test_subscriber_errors_are_counted_and_do_not_stop_delivery():
    dev = Counting("a", batch=5, period=0.005, limit=100)
    eng = Engine([dev])
    got, events = [], []
    eng.subscribe(lambda fs: 1 / 0)
    eng.subscribe(lambda fs: got.extend(fs))
    eng.subscribe(events.append, "events")
    eng.start()
    wait_for(lambda: len(got) >= 100)
    eng.stop()
    assert eng.stats()["engine"]["subscriber_errors"] >= 1
    assert len(got) == 100
    assert any("ZeroDivisionError" in e.message for e in events)


def test_subscribers_run_on_the_dispatch_thread():
    names = set()
    dev = Counting("a", batch=5, period=0.005, limit=20)
    eng = Engine([dev])
    eng.subscribe(lambda fs: names.add(threading.current_thread().name))
    eng.subscribe(lambda ev: names.add(threading.current_thread().name), "events")
    eng.start()
    wait_for(lambda: dev.k >= 20)
    eng.stop()
    assert names == {"dispatch"}


def _f(dev, c, t):
    return Frame(dev, c, t, t, "line", None)


def test_aligner_groups_by_counter_and_attaches_nearest():
    al = Aligner(["1L", "1R", "2L"], ["tilt"], window_s=0.01, nearest_tol_s=0.01)
    al.feed([_f("tilt", 0, 1.000), _f("tilt", 1, 1.050)])
    sets = al.feed([_f("1L", 10, 1.001), _f("1R", 10, 1.001), _f("2L", 10, 1.001),
                    _f("1L", 11, 1.0015), _f("2L", 11, 1.0015)])
    assert len(sets) == 1 and sets[0].complete and sets[0].counter == 10
    assert sets[0].nearest["tilt"].counter == 0 and sets[0].dt["tilt"] == pytest.approx(-0.001)
    sets = al.feed([_f("1L", c, 1.0015 + (c - 11) * 0.004) for c in range(12, 16)])
    assert sets == []                     # feed never gives up on a set by itself
    sets = al.expire()
    # 1R went silent; newest frame t = 1.0175: 11 (1.0015) and 12 (1.0055) are more than
    # the 0.01 s window older, 13 (1.0095) is not
    assert [(s.counter, s.complete) for s in sets] == [(11, False), (12, False)]
    sets = al.feed([_f("1R", 11, 1.0)])                          # too late for its set
    assert sets == [] and al.stats["late_frames"] == 1
    rest = al.flush()
    assert [s.counter for s in rest] == [13, 14, 15] and not any(s.complete for s in rest)
    assert al.stats["complete_sets"] == 1 and al.stats["incomplete_sets"] == 5
    far = al.feed([_f("1L", 40, 2.0), _f("1R", 40, 2.0), _f("2L", 40, 2.0)])
    assert far[0].nearest == {}                                  # tilt 0.95 s away: not attached


def test_aligner_expires_a_set_once_every_device_moved_past_it():
    al = Aligner(["A", "B"], window_s=1000.0)
    assert al.feed([_f("A", 1, 0.0), _f("A", 2, 0.0), _f("A", 3, 0.0)]) == []
    assert al.expire() == []                 # B may still deliver 1, 2, 3
    sets = al.feed([_f("B", 1, 0.0), _f("B", 3, 0.0)])      # B lost counter 2
    assert [(s.counter, s.complete) for s in sets] == [(1, True), (3, True)]
    assert [(s.counter, s.complete) for s in al.expire()] == [(2, False)]


def test_boards_on_one_clock_align_with_the_tilt_sensor(tmp_path):
    cfg = load_rig()
    with Rig(cfg) as rig:
        eng = rig.engine()
        sets = []
        eng.subscribe(sets.extend, "aligned")
        eng.start()
        wait_for(lambda: sum(s.complete for s in sets) >= 1000 and
                 any("tilt" in s.nearest for s in sets))
        eng.stop()
    done = [s for s in sets if s.complete]
    for s in done[:200]:
        assert {f.counter for f in s.frames.values()} == {s.counter}
        # one exposure: the same board time stamp on every board
        assert len({round(f.meta["t_board"], 6) for f in s.frames.values()}) == 1
    # each board's clock map converges on its fastest frame: host times agree once settled
    spread = [np.ptp([f.t_device for f in s.frames.values()]) for s in done[-200:]]
    assert max(spread) < 0.02
    with_tilt = [s for s in done if "tilt" in s.nearest]
    assert with_tilt and all(abs(s.dt["tilt"]) <= 0.1 for s in with_tilt)
    st = eng.stats()
    assert st["engine"]["complete_sets"] == len(done)
    assert eng.shutdown_s < 1.0 and st["engine"]["threads_not_stopped"] == 0


def test_shutdown_under_a_second_even_while_a_device_hangs_in_open():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)                      # accepts the connection, never answers a command
    hung = LineBoard("hung", url=f"socket://127.0.0.1:{srv.getsockname()[1]}", ack_timeout_s=30)
    with FakeLineBoard(camera_id=0) as fb:
        ok = LineBoard("ok", url=fb.url)
        eng = Engine([hung, ok])
        got = []
        eng.subscribe(got.extend)
        eng.start()
        wait_for(lambda: len(got) > 100)
        t = eng.stop()
    srv.close()
    assert t < 0.5                   # (pyserial's socket close alone would sleep 0.3 s)
    assert eng.stats()["engine"]["threads_not_stopped"] == 0


def test_one_device_lost_the_others_keep_running():
    epoch = time.time()
    scene = SimpleScene(t0=epoch)
    with FakeLineBoard(0, "1L", scene, epoch=epoch) as a, FakeLineBoard(1, "1R", scene, epoch=epoch) as b:
        da, db = LineBoard("1L", url=a.url, camera_id=0), LineBoard("1R", url=b.url, camera_id=1)
        eng = Engine([da, db], retry_min_s=0.05, retry_max_s=0.1)
        seen = {"1L": [], "1R": []}
        exposed = {"1L": [], "1R": []}
        eng.subscribe(lambda fs: seen[fs[0].device].extend(f.t_host for f in fs))
        eng.subscribe(lambda fs: exposed[fs[0].device].extend(f.meta["t_board"] for f in fs))
        eng.start()
        wait_for(lambda: len(seen["1L"]) > 100 and len(seen["1R"]) > 100)
        t_lost = time.time()
        a.inject("disconnect", 0.5)
        wait_for(lambda: a.stats["connections"] == 2 and len(seen["1L"]) > 0
                 and seen["1L"][-1] > t_lost + 0.5)
        eng.stop()
    during = np.array(seen["1R"])
    n_during = np.sum((during > t_lost + 0.1) & (during < t_lost + 0.4))
    assert n_during > 0                        # delivered while 1L was away ...
    # ... and none lost: every exposure of 1R during the 0.5 s outage arrived (2 kHz)
    ex = np.array(exposed["1R"])
    assert np.sum((ex >= t_lost + 0.05) & (ex < t_lost + 0.45)) == pytest.approx(800, abs=2)
    st = eng.stats()
    assert st["1R"].get("missing", 0) == 0 and st["1R"]["connects"] == 1
    assert st["1L"]["connects"] == 2 and st["1L"]["missing"] > 0


def test_dispatcher_delivers_at_most_once_per_period_and_everything():
    """Woken by every read (here up to 500 a second), the dispatcher still delivers at
    most once per ``dispatch_period_s``, every frame in order."""
    calls, took = {}, {}
    for period in (0.0, 0.05):
        dev = Counting("a", batch=2, period=0.002, limit=1000)
        eng = Engine([dev], dispatch_period_s=period)
        got = []
        eng.subscribe(lambda fs, got=got: got.append([f.counter for f in fs]))
        t0 = time.monotonic()
        eng.start()
        wait_for(lambda got=got: sum(map(len, got)) == 1000, 20)
        took[period] = time.monotonic() - t0
        eng.stop()
        assert [c for b in got for c in b] == list(range(1000))
        calls[period] = len(got)
    assert calls[0.05] <= took[0.05] / 0.05 + 3
    assert calls[0.0] > 2 * calls[0.05]


def test_queued_subscriber_with_a_period_joins_batches_and_closes_at_once():
    from devices.engine import QueuedSubscriber
    got = []
    q = QueuedSubscriber(lambda b: got.append(list(b)), "p", coalesce=True, min_period_s=0.1)
    t0 = time.monotonic()
    for k in range(300):                                # ~0.6 s of batches, one per 2 ms
        q([k])
        time.sleep(0.002)
    t1 = time.monotonic()
    assert q.close(5.0)
    assert time.monotonic() - t1 < 0.1                  # the last period is not waited out
    assert [x for b in got for x in b] == list(range(300))
    assert len(got) <= (t1 - t0) / 0.1 + 2
    assert q.stats["batches"] == 300 and q.stats["merged"] == 300 - len(got)
