"""Area cameras: OpenCV VideoCapture on a real video file, HDF5 replay, the simulated twin."""

from __future__ import annotations

import time

import cv2
import h5py
import numpy as np
import pytest

from devices.areacam import AreaCamera, ReplayCamera, SimAreaCamera
from devices.base import DeviceError, State
from devices.scene import SimpleScene


def _video(path, n=12, size=(64, 48), fps=30.0):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert w.isOpened()
    for k in range(n):
        img = np.full((size[1], size[0], 3), 10 + 20 * k, np.uint8)
        w.write(img)
    w.release()
    return path


def read_all(dev, n, limit=200):
    out = []
    for _ in range(limit):
        out += dev.read(0.05)
        if len(out) >= n:
            break
    return out


def test_video_file_through_videocapture(tmp_path):
    path = _video(tmp_path / "clip.avi")
    dev = AreaCamera("area", source=str(path), pace=False)
    events = []
    dev.add_listener(events.append)
    dev.open()
    out = read_all(dev, 12)
    assert dev.read(0.01) == [] and dev.state == State.FAULT      # end of file, reported once
    dev.close()
    assert [f.counter for f in out] == list(range(12))
    assert out[0].data.shape == (48, 64) and out[0].data.dtype == np.uint8
    means = np.array([f.data.mean() for f in out])
    np.testing.assert_allclose(means, 10 + 20 * np.arange(12), atol=3)   # MJPG is lossy
    assert any("end of the video file" in e.message for e in events)
    assert dev.counters().get("missing", 0) == 0


def test_video_file_loops_and_paces(tmp_path):
    path = _video(tmp_path / "clip.avi", n=5, fps=50.0)
    dev = AreaCamera("area", source=str(path), loop=True)
    dev.open()
    t0 = time.monotonic()
    out = read_all(dev, 10)
    dt = time.monotonic() - t0
    dev.close()
    assert [f.counter for f in out[:10]] == [0, 1, 2, 3, 4] * 2
    assert dev.counters()["rewinds"] == 1
    assert dt >= 8 / 50.0                      # played at the file's 50 fps, not faster


def test_settings_the_backend_refuses_are_reported(tmp_path):
    path = _video(tmp_path / "clip.avi")
    dev = AreaCamera("area", source=str(path), exposure=-5.0, gain=2.0, pace=False)
    warnings = []
    dev.add_listener(lambda e: warnings.append(e.message) if e.kind == "warning" else None)
    dev.open()
    dev.close()
    assert dev.counters()["unsupported_settings"] == 2
    assert any("exposure" in w for w in warnings) and any("gain" in w for w in warnings)


def test_missing_source_is_a_device_error(tmp_path):
    dev = AreaCamera("area", source=str(tmp_path / "none.avi"))
    with pytest.raises(DeviceError):
        dev.open()
    assert dev.state == State.DISCONNECTED


def test_hdf5_replay_paced_by_its_timestamps(tmp_path):
    path = tmp_path / "rec.h5"
    imgs = np.arange(8 * 16 * 16, dtype=np.uint32).reshape(8, 16, 16).astype(np.uint8)
    with h5py.File(path, "w") as f:
        f["images"] = imgs
        f["t"] = 100.0 + 0.02 * np.arange(8)
    dev = ReplayCamera("area", path=str(path))
    dev.open()
    t0 = time.monotonic()
    out = read_all(dev, 8)
    dt = time.monotonic() - t0
    assert dev.read(0.01) == [] and dev.state == State.FAULT
    dev.close()
    assert [f.counter for f in out] == list(range(8))
    np.testing.assert_array_equal(np.stack([f.data for f in out]), imgs)
    np.testing.assert_allclose([f.t_device for f in out], 100.0 + 0.02 * np.arange(8))
    assert dt >= 0.13


def test_hdf5_without_images_is_a_device_error(tmp_path):
    path = tmp_path / "bad.h5"
    with h5py.File(path, "w") as f:
        f["other"] = np.zeros(3)
    with pytest.raises(DeviceError, match="images"):
        ReplayCamera("area", path=str(path)).open()


def test_simulated_camera_sees_the_inner_ring_and_counts_drops():
    epoch = time.time()
    scene = SimpleScene(t0=epoch - 30.0)        # at scene time 30 s the target is at 4 m
    cam = SimAreaCamera("area", scene=scene, epoch=epoch, fps=100)
    img = cam.render(epoch, 0)
    uv = scene.image_points(epoch)
    assert len(uv) == 4
    for u, v in uv:
        assert img[int(round(v)), int(round(u))] > 150
    assert img.mean() < 20
    cam.open()
    out = read_all(cam, 5)
    cam.inject("drop", 3)
    out += read_all(cam, 5)
    cam.close()
    c = np.array([f.counter for f in out])
    assert cam.counters()["missing"] == int(np.sum(np.diff(c) - 1)) >= 3


def test_simulated_camera_copies_only_frames_with_leds_in_view():
    epoch = time.time()
    scene = SimpleScene(t0=epoch - 30.0)        # 4 m: the inner ring in view
    cam = SimAreaCamera("area", scene=scene, epoch=epoch, fps=100)
    bank = cam.bank.copy()
    lit = cam.render(epoch, 1)
    assert lit.flags.writeable and not np.shares_memory(lit, cam.bank)
    dark = cam.render(epoch + 10.0, 1)          # 40 s: far away, no LED in the camera
    assert not len(scene.image_points(epoch + 10.0))
    assert np.shares_memory(dark, cam.bank) and not dark.flags.writeable
    np.testing.assert_array_equal(dark, bank[1])
    np.testing.assert_array_equal(cam.bank, bank)   # drawing the LEDs left the bank alone
    assert (lit != bank[1]).any()


def test_replay_of_a_recorded_session_stream(tmp_path):
    from core.session import SessionRecorder
    imgs = np.random.default_rng(3).integers(0, 255, (5, 24, 32)).astype(np.uint8)
    path = tmp_path / "s.h5"
    with SessionRecorder(path, "acquisition") as rec:
        rec.append("streams", "image_area", {"t": 10.0 + 0.05 * np.arange(5),
                                            "frame": np.arange(5) * 6, "image": imgs},
                   units={"image": "DN"})
    dev = ReplayCamera("area", path=str(path), dataset="entry/streams/image_area/image", fps=0)
    dev.open()
    out = read_all(dev, 5)
    dev.close()
    np.testing.assert_array_equal(np.stack([f.data for f in out]), imgs)
    np.testing.assert_allclose([f.t_device for f in out], 10.0 + 0.05 * np.arange(5))
