"""The line-board driver against the simulated board over a real loopback TCP socket."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from helpers import WAIT, read_until, wait_for

from core.far.peaks import find_peaks
from devices.base import DeviceError, State
from devices.engine import Engine
from devices.linecam_board import LineBoard
from devices.sim_board import FakeLineBoard


@pytest.fixture
def board():
    fb = FakeLineBoard(camera_id=1, camera="1R", line_rate_hz=2000).start()
    yield fb
    fb.stop()


def drain(dev, quiet=0.3, limit=WAIT):
    """Read until nothing arrived for ``quiet`` s (after a pause); at most ``limit`` s."""
    out = []
    last = t0 = time.monotonic()
    while time.monotonic() - last < quiet:
        assert time.monotonic() - t0 < limit, "the stream did not stop"
        got = dev.read(0.05)
        if got:
            out += got
            last = time.monotonic()
    return out


def stop_and_drain(dev, fb, before):
    dev.pause()
    out = before + drain(dev)
    return out


def test_raw_lines_show_the_scene_spot(board):
    dev = LineBoard("1R", url=board.url, camera_id=1)
    dev.open()
    try:
        frames = read_until(dev, lambda o: len(o) >= 200)
    finally:
        dev.close()
    c = np.array([f.counter for f in frames])
    assert np.all(np.diff(c) == 1)
    assert [f.meta["strobe"] for f in frames] == list(c % 4)
    t = np.array([f.meta["t_board"] for f in frames])      # the exposure, board clock
    u, bright, _ = board.scene.line_spots("1R", t, c)
    lit = bright * 3000 > 300
    assert lit.sum() > 100
    pk = find_peaks(np.stack([f.data for f in frames]), "fit")
    np.testing.assert_array_equal(pk.frame, np.flatnonzero(lit))
    assert np.max(np.abs(pk.u - u[lit])) < 0.1
    assert frames[0].data.dtype == np.uint16 and frames[0].data.shape == (2048,)


def test_every_fault_is_counted_exactly(board):
    dev = LineBoard("1R", url=board.url, camera_id=1)
    dev.open()
    try:
        got = read_until(dev, lambda o: len(o) >= 50)
        for kind, n in [("crc", 1), ("gap", 5), ("truncate", 1), ("garbage", 100), ("header", 1),
                        ("crc", 1), ("garbage", 33)]:
            board.inject(kind, n)
        sent0 = board.stats["sent"]
        assert board.wait_sent(sent0 + 100, WAIT)
        got = stop_and_drain(dev, board, got)
    finally:
        dev.close()
    c = dev.counters()
    fs = board.stats
    assert c["frames"] == len(got) == fs["sent"]
    assert fs["spoiled"] == 4 and fs["skipped"] == 5
    assert c["missing"] == fs["spoiled"] + fs["skipped"] == 9
    assert c["crc_error"] == 2 and c["truncated"] == 1 and c["bad_header"] == 1
    # 33 bytes between good frames, the header-broken frame less one byte; the
    # 100 bytes right after the cut frame go with the cut frame
    assert c["garbage_bytes"] == 33 + 4126 - 1
    counters = np.array([f.counter for f in got])
    assert np.all(np.diff(counters) >= 1)
    assert int(np.sum(np.diff(counters) - 1)) == 9


def test_peak_mode_at_10khz_loses_nothing():
    with FakeLineBoard(camera_id=0, camera="1L", line_rate_hz=10000, mode="peaks") as fb:
        dev = LineBoard("1L", url=fb.url, camera_id=0, mode="peaks", line_rate_hz=10000)
        dev.open()
        try:
            frames = read_until(dev, lambda o: len(o) >= 5000)
        finally:
            dev.close()
        c = np.array([f.counter for f in frames])
        assert np.all(np.diff(c) == 1) and dev.counters().get("missing", 0) == 0
        assert dev.applied["set_line_rate"] == 10_000_000
        t = np.array([f.meta["t_board"] for f in frames])
        u, bright, _ = fb.scene.line_spots("1L", t, c)
        has = np.array([len(f.data) == 1 for f in frames])
        np.testing.assert_array_equal(has, bright * 3000 > 200)
        pos = np.array([f.data[0, 0] for f in frames if len(f.data)])
        assert np.std(pos - u[has]) < 0.05          # the board's 0.03 px noise, quantised


def test_configure_exposure_changes_the_signal(board):
    dev = LineBoard("1R", url=board.url, camera_id=1)
    dev.open()
    try:
        before = read_until(dev, lambda o: len(o) >= 40)
        dev.configure(exposure_us=200)
        read_until(dev, lambda o: dev.applied.get("set_exposure") == 200)
        after = read_until(dev, lambda o: len(o) >= 40)
    finally:
        dev.close()
    assert board.exposure_us == 200
    amp = lambda fs: np.median([f.data.max() - np.median(f.data) for f in fs])  # noqa: E731
    assert 1.6 < amp(after) / amp(before) < 2.4


def test_board_that_stalls_goes_to_fault_and_back(board):
    dev = LineBoard("1R", url=board.url, camera_id=1, stall_timeout_s=0.2)
    states = []
    dev.add_listener(lambda e: states.append(e.data.get("new")) if e.kind == "state" else None)
    dev.open()
    try:
        read_until(dev, lambda o: len(o) >= 20)
        board.inject("stall", 0.35)             # 700 frames: less than the board's FIFO
        read_until(dev, lambda o: dev.state == State.FAULT)
        read_until(dev, lambda o: dev.state == State.STREAMING and len(o) > 0)
        read_until(dev, lambda o: len(o) > 100)
    finally:
        dev.close()
    assert states.count("fault") == 1 and states[-1] == "closed"
    assert dev.counters()["stalls"] == 1
    assert board.stats["skipped"] == 0
    assert dev.counters().get("missing", 0) == 0     # the FIFO held them, sent late


def test_stall_longer_than_the_fifo_loses_frames_and_says_so():
    with FakeLineBoard(camera_id=0, line_rate_hz=2000, fifo_frames=200) as fb:
        dev = LineBoard("1L", url=fb.url, stall_timeout_s=0.1)
        dev.open()
        try:
            got = read_until(dev, lambda o: len(o) >= 20)
            fb.inject("stall", 0.3)             # 600 frames, FIFO 200
            read_until(dev, lambda o: dev.state == State.FAULT)
            got += read_until(dev, lambda o: len(o) > 100)
            got = stop_and_drain(dev, fb, got)
        finally:
            dev.close()
        assert fb.stats["fifo_overflow"] > 0
        assert dev.counters()["missing"] == fb.stats["skipped"] == fb.stats["fifo_overflow"]
        assert dev.counters()["frames"] == fb.stats["sent"]


def test_connection_refused_is_a_device_error_not_a_crash():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    dev = LineBoard("x", url=f"socket://127.0.0.1:{port}")
    with pytest.raises(DeviceError):
        dev.open()
    assert dev.state == State.DISCONNECTED


def test_board_that_disappears_and_comes_back_is_retried_by_the_engine(board):
    dev = LineBoard("1R", url=board.url, camera_id=1)
    frames, events = [], []
    eng = Engine([dev], retry_min_s=0.05, retry_max_s=0.2)
    eng.subscribe(frames.extend)
    eng.subscribe(events.append, "events")
    eng.start()
    try:
        wait_for(lambda: len(frames) >= 100)
        board.inject("disconnect", 0.4)
        wait_for(lambda: board.stats["connections"] >= 2)
        n = len(frames)
        wait_for(lambda: len(frames) >= n + 200)
        dev.pause()
        time.sleep(0.3)
    finally:
        eng.stop()
    st = eng.stats()["1R"]
    assert board.stats["unplugged"] == 1 and board.stats["connections"] == 2
    assert st["connection_lost"] == 1 and st["connects"] == 2
    assert st["open_failures"] >= 1                 # it was tried while the port was gone
    assert st["delivered"] == len(frames) == board.stats["sent"]
    assert st["missing"] == board.stats["skipped"] > 0
    c = np.array([f.counter for f in frames])
    assert int(np.sum(np.diff(c) - 1)) == st["missing"]
    assert any(e.kind == "error" and "connection lost" in e.message for e in events)


def test_configure_from_another_thread_while_reading(board):
    import threading

    dev = LineBoard("1R", url=board.url, camera_id=1)
    dev.open()
    values = list(range(101, 151))

    def turn_knob():
        for v in values:
            dev.configure(exposure_us=v)
            time.sleep(0.002)

    try:
        th = threading.Thread(target=turn_knob)
        th.start()
        read_until(dev, lambda o: not th.is_alive() and not dev._pending)
    finally:
        dev.close()
    c = dev.counters()
    assert c["commands"] == 7 + len(values)
    assert c.get("unexpected_acks", 0) == 0 and c.get("nak", 0) == 0
    assert c.get("ack_timeouts", 0) == 0
    assert dev.applied["set_exposure"] == board.exposure_us == values[-1]
