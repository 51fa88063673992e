"""The turntable controller: protocol bytes, the driver against recorded exchanges
(ScriptedPort), and the driver against its twin on a real pseudo-terminal."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from devices import turntable_protocol as P
from devices.base import DeviceError, State
from devices.engine import Engine
from devices.scene_beams import Sweep
from devices.sim_turntable import FakeTurntable
from devices.transport import ScriptedPort
from devices.turntable import Turntable

WAIT = 20.0


# ----------------------------------------------------------------------------- protocol bytes
def test_command_and_reply_bytes_as_documented():
    assert P.poll_request() == b"$POLL*1F\r\n"
    assert P.stream_request(100) == b"$STRM,100*05\r\n"
    assert P.stream_request(0) == b"$STRM,0*04\r\n"
    assert P.angle_reply(17, 12.345678, 1.23456, -10.0, 0.00001) == \
        b"$ANG,17,12.345678,+1.23456,-10.00000,+0.00001*70\r\n"
    assert P.ack_reply("STRM", 100) == b"$ACK,STRM,100*60\r\n"
    # the check is the XOR of the body: recomputed here byte by byte
    body = b"ANG,17,12.345678,+1.23456,-10.00000,+0.00001"
    x = 0
    for b in body:
        x ^= b
    assert x == 0x70


def test_parser_counts_garbage_checksum_and_bad_lines():
    p = P.Parser()
    good = P.angle_reply(3, 1.5, 0.1, -0.2, 0.3)
    bad = good[:-4] + b"00\r\n"
    out = p.feed(b"noise\r\n" + good[:10])
    assert out == []
    out = p.feed(good[10:] + bad + b"xx" + good + b"$ANG,1,2*Z9\r\n")
    assert [m.kind for m in out] == ["ANG", "ANG"]
    assert p.stats["checksum_error"] == 1
    assert p.stats["bad_lines"] == 2                    # "noise", the "*Z9" line
    assert p.stats["garbage_bytes"] == 7 + 2 + 13        # "noise\r\n", "xx", the bad line
    a = P.angles(out[0])
    assert (a.counter, a.t_s, a.deg) == (3, 1.5, (0.1, -0.2, 0.3))


@given(st.integers(0, 2**32 - 1), st.floats(0, 1e6), st.lists(st.floats(-180, 180), min_size=3,
                                                             max_size=3))
def test_angle_reply_round_trip_to_the_resolution(counter, t, deg):
    (m,) = P.Parser().feed(P.angle_reply(counter, t, *deg))
    a = P.angles(m)
    assert a.counter == counter
    assert abs(a.t_s - t) <= 5e-7 + 1e-12 * t
    np.testing.assert_allclose(a.deg, deg, rtol=0, atol=5e-6 + 1e-12)


# ----------------------------------------------------------------------------- recorded exchanges
def _scripted(script, **params):
    port = ScriptedPort(script)
    params.setdefault("reply_timeout_s", 0.05)
    params.setdefault("clock_sync", False)
    dev = Turntable("tt", port_factory=lambda: port, **params)
    dev.open()
    return dev, port


def _read_n(dev, n, limit=40):
    out = []
    for _ in range(limit):
        out += dev.read(0.01)
        if len(out) >= n:
            break
    return out


def test_poll_mode_byte_for_byte():
    r1 = P.angle_reply(0, 100.0, 1.5, -2.25, 0.0001)
    r2 = P.angle_reply(1, 100.005, 1.50001, -2.25, -0.0001)
    dev, port = _scripted([(b"$STRM,0*04\r\n", b"$ACK,STRM,0*61\r\n"),
                           (b"$POLL*1F\r\n", r1), (b"$POLL*1F\r\n", r2)],
                          mode="poll", rate_hz=200)
    out = _read_n(dev, 2)
    port.done()
    assert [f.counter for f in out] == [0, 1]
    assert [f.t_device for f in out] == [100.0, 100.005]
    np.testing.assert_allclose(out[0].data, np.radians([1.5, -2.25, 0.0001]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(out[1].data, np.radians([1.50001, -2.25, -0.0001]), rtol=0,
                               atol=1e-15)
    assert out[1].kind == "attitude" and out[1].meta["deg"] == (1.50001, -2.25, -0.0001)
    assert dev.counters()["acks"] == 1 and dev.counters()["polls"] == 2


def test_stream_mode_byte_for_byte_with_a_lost_reply_and_a_checksum_error():
    replies = [P.angle_reply(k, 10 + k / 100, k * 0.1, 0, 0) for k in range(5)]
    spoiled = replies[2][:-4] + b"FF\r\n"
    stream = b"".join([P.ack_reply("STRM", 100), replies[0], replies[1], spoiled, replies[4]])
    dev, port = _scripted([(b"$STRM,100*05\r\n", stream)], mode="stream", rate_hz=100)
    out = _read_n(dev, 3)
    port.done()
    assert [f.counter for f in out] == [0, 1, 4]
    c = dev.counters()
    assert c["checksum_error"] == 1 and c["missing"] == 2      # 2 spoiled, 3 never sent
    assert c.get("timeouts", 0) == 0


def test_refusal_and_unanswered_poll_counted():
    dev, port = _scripted([(b"$STRM,0*04\r\n", P.error_reply(2, "unknown command")),
                           (b"$POLL*1F\r\n", b"")], mode="poll", rate_hz=1, fault_after=1)
    assert dev.read(0.2) == []
    port.done()
    c = dev.counters()
    assert c["refused"] == 1 and c["timeouts"] == 1 and c["polls"] == 1
    assert dev.state == State.FAULT


# ----------------------------------------------------------------------------- twin on a pty
class StaticSweep:
    """The table standing still at known angles (exact data -> exact answer)."""

    def __init__(self, deg=(1.234567891, -9.876543219, 0.000004)):
        self.a = np.radians(deg)

    def table(self, t):
        return np.broadcast_to(self.a, np.shape(t) + (3,)).copy()


def read_until(dev, cond, timeout=WAIT):
    out = []
    end = time.monotonic() + timeout
    while not cond(out):
        if time.monotonic() > end:
            raise AssertionError(f"condition not met in {timeout} s ({len(out)} samples)")
        out += dev.read(0.05)
    return out


@pytest.mark.parametrize("mode", ["poll", "stream"])
def test_twin_readings_quantised_to_the_protocol_resolution(tmp_path, mode):
    with FakeTurntable(StaticSweep(), link_dir=tmp_path) as fake:
        dev = Turntable("tt", url=fake.path, mode=mode, rate_hz=100, clock_sync=False)
        dev.open()
        try:
            out = read_until(dev, lambda o: len(o) >= 10)
        finally:
            dev.close()
    np.testing.assert_allclose(np.array([f.data for f in out]),
                               np.tile(np.radians([1.23457, -9.87654, 0.0]), (len(out), 1)),
                               rtol=0, atol=1e-15)
    assert np.all(np.diff([f.counter for f in out]) == 1)
    if mode == "stream":    # latched on the controller's 100 Hz clock
        t = np.array([f.t_device for f in out])
        np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-6)


def test_twin_follows_the_sweep_and_clock_sync_maps_its_clock(tmp_path):
    sweep = Sweep(t0=time.time() - 2.0)
    with FakeTurntable(sweep, clock_offset_s=5000.0, link_dir=tmp_path) as fake:
        dev = Turntable("tt", url=fake.path, mode="stream", rate_hz=200, clock_sync=True)
        dev.open()
        try:
            out = read_until(dev, lambda o: len(o) >= 100)
        finally:
            dev.close()
    t = np.array([f.t_device for f in out])
    assert abs(np.mean([f.meta["t_controller"] for f in out]) - (t.mean() - 5000.0)) < 0.1
    # mapped time = latch time + the smallest latency seen (well under 20 ms on a pty)
    truth = sweep.table(t[50:] - 0.0)
    err = np.degrees(np.array([f.data for f in out[50:]]) - truth)
    assert np.max(np.abs(err)) < 0.25          # <= 20 ms at <= 11 deg/s
    assert np.max(np.abs(np.degrees(truth))) > 1.0


def test_twin_faults_garbage_checksum_silent_counted_exactly(tmp_path):
    with FakeTurntable(link_dir=tmp_path) as fake:
        dev = Turntable("tt", url=fake.path, mode="stream", rate_hz=100, reply_timeout_s=0.1,
                        fault_after=2, clock_sync=False)
        states = []
        dev.add_listener(lambda e: states.append(e.data["new"]) if e.kind == "state" else None)
        dev.open()
        try:
            out = read_until(dev, lambda o: len(o) >= 5)
            fake.inject("garbage", 25)
            out += read_until(dev, lambda o: len(o) >= 5)
            fake.inject("checksum", 2)
            out += read_until(dev, lambda o: len(o) >= 5)
            fake.inject("silent", 0.5)
            out += read_until(dev, lambda o: dev.state == State.FAULT)
            out += read_until(dev, lambda o: dev.state == State.STREAMING and len(o) >= 5)
        finally:
            dev.close()
        c = dev.counters()
    assert c["garbage_bytes"] == fake.stats["garbage_bytes"] == 27
    assert c["bad_lines"] == 1
    assert c["checksum_error"] == fake.stats["bad_checksum_sent"] == 2
    assert c["timeouts"] >= 2
    assert states == ["connecting", "streaming", "fault", "streaming", "closed"]
    # every reply the controller did not deliver intact is a counter gap
    counters = np.array([f.counter for f in out])
    lost = int(np.sum(np.diff(counters) - 1))
    assert lost == c["missing"] == 2 + fake.stats["ignored_angle_replies"]
    assert c["frames"] == len(out)


def test_poll_mode_over_the_pty_timeouts_balance(tmp_path):
    with FakeTurntable(link_dir=tmp_path) as fake:
        dev = Turntable("tt", url=fake.path, mode="poll", rate_hz=50, reply_timeout_s=0.05,
                        clock_sync=False)
        dev.open()
        try:
            out = read_until(dev, lambda o: len(o) >= 5)
            fake.inject("silent", 0.3)
            out += read_until(dev, lambda o: dev.counters().get("timeouts", 0) >= 2)
            out += read_until(dev, lambda o: len(o) >= 5)
        finally:
            dev.close()
        c = dev.counters()
    assert c["polls"] == c["frames"] + c["timeouts"] + c.get("interrupted", 0)
    assert c["timeouts"] == fake.stats["ignored"]


def test_unplugged_port_reconnects_through_the_engine(tmp_path):
    with FakeTurntable(link_dir=tmp_path) as fake:
        dev = Turntable("tt", url=fake.path, mode="stream", rate_hz=100, reply_timeout_s=0.1,
                        clock_sync=False)
        frames, events = [], []
        eng = Engine([dev], retry_min_s=0.05, retry_max_s=0.2)
        eng.subscribe(frames.extend)
        eng.subscribe(events.append, "events")
        eng.start()
        try:
            end = time.monotonic() + WAIT
            while len(frames) < 5 and time.monotonic() < end:
                time.sleep(0.01)
            fake.inject("unplug", 0.4)
            while eng.stats()["tt"].get("connects", 0) < 2 and time.monotonic() < end:
                time.sleep(0.01)
            n = len(frames)
            while len(frames) < n + 5 and time.monotonic() < end:
                time.sleep(0.01)
        finally:
            eng.stop()
    st_ = eng.stats()["tt"]
    assert fake.stats["unplugged"] == 1
    assert st_["connection_lost"] == 1 and st_["connects"] == 2 and st_["open_failures"] >= 1
    assert st_["delivered"] == len(frames) >= n + 5
    assert any("connection lost" in e.message for e in events)


def test_missing_port_is_a_device_error(tmp_path):
    dev = Turntable("tt", url=str(tmp_path / "nothing"))
    with pytest.raises(DeviceError):
        dev.open()
    assert dev.state == State.DISCONNECTED
