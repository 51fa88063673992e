"""The tilt-sensor driver against the simulated inclinometer on a real pseudo-terminal."""

from __future__ import annotations

import time

import numpy as np
import pytest
from helpers import read_until, wait_for

from devices.base import DeviceError, State
from devices.engine import Engine
from devices.scene import SimpleScene
from devices.sim_tilt import FakeInclinometer
from devices.tiltsensor import TiltSensor


def settle(dev, fake, seconds=0.3):
    """Stop polling, let the last answer arrive, read it."""
    dev.configure(poll_hz=0.1)
    end = time.monotonic() + seconds
    out = []
    while time.monotonic() < end:
        out += dev.read(0.05)
    return out


class StaticScene:
    """A target standing still at a known tilt (exact data -> exact answer)."""

    def __init__(self, x_deg=12.3456789, y_deg=-0.5678912):
        self.xy = np.radians([x_deg, y_deg])

    def tilt(self, t):
        return np.broadcast_to(self.xy, np.shape(t) + (2,)).copy()


@pytest.mark.parametrize("protocol, nbytes, expected", [
    ("bin68", 3, (12.35, -0.57)), ("bin68", 4, (12.3457, -0.5679)), ("ascii", 3, (12.346, -0.568))])
def test_readings_are_the_sensor_angles_quantised_by_the_protocol(tmp_path, protocol, nbytes,
                                                                  expected):
    with FakeInclinometer(protocol, scene=StaticScene(), bcd_bytes=nbytes, noise_deg=0.0,
                          link_dir=tmp_path) as fake:
        dev = TiltSensor("tilt", url=fake.path, protocol=protocol, poll_hz=50)
        dev.open()
        try:
            out = read_until(dev, lambda o: len(o) >= 10)
        finally:
            dev.close()
    assert [f.counter for f in out] == list(range(len(out)))
    np.testing.assert_allclose(np.array([f.data for f in out]),
                               np.tile(np.radians(expected), (len(out), 1)), rtol=0, atol=1e-15)
    assert all(f.meta["raw_deg"] == expected for f in out)


def test_readings_follow_the_moving_scene(tmp_path):
    scene = SimpleScene(t0=time.time() - 3.0)     # 3 s into the motion: angles well away from 0
    with FakeInclinometer("bin68", scene=scene, bcd_bytes=4, noise_deg=0.0,
                          link_dir=tmp_path) as fake:
        dev = TiltSensor("tilt", url=fake.path, poll_hz=50)
        dev.open()
        try:
            out = read_until(dev, lambda o: len(o) >= 10)
        finally:
            dev.close()
    truth = scene.tilt(np.array([f.t_host for f in out]))
    # the angle moves < 1 deg/s: 0.1 deg allows 100 ms between the sensor and the host
    assert np.max(np.abs(np.degrees(np.array([f.data for f in out]) - truth))) < 0.1
    assert np.max(np.abs(np.degrees(truth))) > 0.5


def test_silent_sensor_timeouts_fault_and_recovery(tmp_path):
    with FakeInclinometer("bin68", link_dir=tmp_path) as fake:
        dev = TiltSensor("tilt", url=fake.path, poll_hz=50, reply_timeout_s=0.05, fault_after=3)
        states = []
        dev.add_listener(lambda e: states.append(e.data["new"]) if e.kind == "state" else None)
        dev.open()
        try:
            out = read_until(dev, lambda o: len(o) >= 5)
            fake.inject("silent", 0.4)
            out += read_until(dev, lambda o: dev.state == State.FAULT)
            out += read_until(dev, lambda o: dev.state == State.STREAMING and len(o) >= 5)
            out += settle(dev, fake)
        finally:
            dev.close()
        c = dev.counters()
        assert states == ["connecting", "streaming", "fault", "streaming", "closed"]
        assert c["timeouts"] == fake.stats["ignored"] >= 3
        assert c["frames"] == len(out) == fake.stats["answered"]
        assert c["polls"] == c["frames"] + c["timeouts"]
        counters = np.array([f.counter for f in out])
        assert int(np.sum(np.diff(counters) - 1)) == c["timeouts"]


def test_garbage_and_bad_checksum_counted(tmp_path):
    with FakeInclinometer("bin68", link_dir=tmp_path) as fake:
        dev = TiltSensor("tilt", url=fake.path, poll_hz=50, reply_timeout_s=0.25)
        dev.open()
        try:
            out = read_until(dev, lambda o: len(o) >= 5)
            fake.inject("garbage", 40)
            out += read_until(dev, lambda o: len(o) >= 3)
            fake.inject("checksum")
            out += read_until(dev, lambda o: len(o) >= 5)
            out += settle(dev, fake)
        finally:
            dev.close()
        c = dev.counters()
        assert c["checksum_error"] == fake.stats["bad_checksum_sent"] == 1
        # the garbage, then the 13 bytes of the bad frame after its 0x68
        assert c["garbage_bytes"] == 40 + 13
        assert c["timeouts"] == 1                     # the poll whose answer was spoiled
        assert c["frames"] == len(out) == fake.stats["answered"]


def test_ascii_free_running_with_garbage(tmp_path):
    with FakeInclinometer("ascii", stream_hz=100, link_dir=tmp_path) as fake:
        dev = TiltSensor("tilt", url=fake.path, protocol="ascii", poll_hz=0)
        dev.open()
        try:
            out = read_until(dev, lambda o: len(o) >= 5)
            fake.inject("garbage", 30)
            out += read_until(dev, lambda o: len(o) >= 10)
        finally:
            dev.close()
        c = dev.counters()
        assert c["bad_lines"] == 1                    # the garbage spoils exactly one line
        assert [f.counter for f in out] == list(range(len(out)))


def test_zeroing_device_and_software(tmp_path):
    with FakeInclinometer("bin68", scene=StaticScene(), noise_deg=0.0, bcd_bytes=4,
                          link_dir=tmp_path) as fake:
        dev = TiltSensor("tilt", url=fake.path, poll_hz=50)
        dev.open()
        try:
            read_until(dev, lambda o: len(o) >= 2)
            dev.zero("device")
            read_until(dev, lambda o: dev.counters().get("zeroed") == 1)
            z = read_until(dev, lambda o: len(o) >= 3)
            assert fake.stats["zeroed"] == 1
            np.testing.assert_allclose([f.data for f in z], 0.0, atol=1e-15)   # the new zero
            fake.zero_deg[:] = 0
            dev.zero("software")
            s = read_until(dev, lambda o: len(o) >= 3)
        finally:
            dev.close()
        np.testing.assert_allclose(s[0].data, [0.0, 0.0], atol=1e-15)
        assert dev.counters()["zeroed"] == 2


def test_port_that_disappears_and_comes_back(tmp_path):
    with FakeInclinometer("bin68", link_dir=tmp_path) as fake:
        dev = TiltSensor("tilt", url=fake.path, poll_hz=50, reply_timeout_s=0.05)
        frames, events = [], []
        eng = Engine([dev], retry_min_s=0.05, retry_max_s=0.2)
        eng.subscribe(frames.extend)
        eng.subscribe(events.append, "events")
        eng.start()
        try:
            wait_for(lambda: len(frames) >= 5)
            fake.inject("unplug", 0.4)
            wait_for(lambda: eng.stats()["tilt"].get("connects", 0) >= 2)
            n = len(frames)
            wait_for(lambda: len(frames) >= n + 5)
        finally:
            eng.stop()
        st = eng.stats()["tilt"]
        assert fake.stats["unplugged"] == 1
        assert st["connection_lost"] == 1 and st["connects"] == 2 and st["open_failures"] >= 1
        assert st["delivered"] == len(frames) >= n + 5
        assert st["polls"] == st["frames"] + st.get("timeouts", 0) + st.get("interrupted", 0)
        assert any("connection lost" in e.message for e in events)


def test_missing_port_is_a_device_error(tmp_path):
    dev = TiltSensor("tilt", url=str(tmp_path / "nothing"))
    with pytest.raises(DeviceError):
        dev.open()
    assert dev.state == State.DISCONNECTED
