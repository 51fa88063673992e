"""Simulated wall cameras: shared trigger, frames as shared-memory views, what they render."""

from __future__ import annotations

import time

import numpy as np

from devices.pipeline_beams import WindowTracker
from devices.scene_beams import BeamsScene
from devices.shmring import ShmRing
from devices.wallcam import SimWallCamera, Trigger


def _read_n(cams, n, timeout=30.0):
    out = {c.name: [] for c in cams}
    end = time.monotonic() + timeout
    while min(len(v) for v in out.values()) < n:
        assert time.monotonic() < end, {k: len(v) for k, v in out.items()}
        for c in cams:
            out[c.name] += c.read(0.02)
    return out


def test_two_cameras_on_one_trigger_share_counters_and_times_without_copies():
    epoch = time.time()
    scene = BeamsScene(0, t0=epoch)
    trig = Trigger(2)                 # both start on the same first frame, whatever the load
    cams = [SimWallCamera(n, scene=scene, epoch=epoch, fps=50, slots=256, trigger=trig)
            for n in ("wall1", "wall2")]
    for c in cams:
        c.open()
    try:
        out = _read_n(cams, 10)
        f1 = {f.counter: f for f in out["wall1"]}
        f2 = {f.counter: f for f in out["wall2"]}
        common = sorted(set(f1) & set(f2))
        assert len(common) >= 5
        for k in common:
            assert f1[k].t_device == f2[k].t_device == epoch + k / 50
            # the frame is a view of the camera's shared-memory slot: no copy was made
            assert np.shares_memory(f1[k].data, cams[0].ring.images)
            assert f1[k].meta["ring"].valid(k)
        assert out["wall1"][0].data.shape == (1024, 1280) and out["wall1"][0].data.dtype == np.uint8
        # another process could attach by name and see the same pixels
        other = ShmRing.attach(cams[0].ring.name, cams[0].ring.slots, (1024, 1280))
        k = common[-1]
        assert np.array_equal(other.images[k % other.slots], f1[k].data)
    finally:
        for c in cams:
            c.close()
            c.release()


def test_spots_rendered_where_the_scene_puts_them_and_scaled_by_exposure():
    epoch = time.time()
    scene = BeamsScene(0, t0=epoch)
    cam = SimWallCamera("wall1", scene=scene, epoch=epoch, noise=0.0)
    cam.open()
    try:
        errs = []
        for k in range(40):                           # positions all over the sweep
            t = epoch + 0.37 * k
            truth = scene.spots_uv("wall1", t)
            img = cam.render(k, t)
            found = WindowTracker({1: truth[0] + 3.0, 2: truth[1] - 3.0}).update(img)
            errs += [found[1] - truth[0], found[2] - truth[1]]
        e = np.array(errs)
        # unbiased; the scatter is the wall's texture under the spot (~0.1 px)
        assert np.all(np.abs(e.mean(axis=0)) < 0.03) and np.all(np.sqrt((e ** 2).mean(0)) < 0.15)
        t = epoch + 0.37
        truth = scene.spots_uv("wall1", t)
        img = cam.render(7, t).copy()
        peak = [int(img[int(round(v)), int(round(u))]) for u, v in truth]
        cam.configure(exposure=250.0)                 # half the light
        img2 = cam.render(8, t)
        peak2 = [int(img2[int(round(v)), int(round(u))]) for u, v in truth]
        assert all(abs(p2 - p / 2) < 3 for p, p2 in zip(peak, peak2))
    finally:
        cam.release()


def test_injected_drop_and_a_reused_slot_are_seen():
    epoch = time.time()
    cam = SimWallCamera("wall2", scene=BeamsScene(0, t0=epoch), epoch=epoch, fps=100, slots=4)
    cam.open()
    try:
        first = _read_n([cam], 3)["wall2"]
        cam.inject("drop", 3)
        more = _read_n([cam], 3)["wall2"]
        # with 4 slots the first frames' slots have been reused by now
        assert not first[0].meta["ring"].valid(first[0].counter)
        assert more[-1].meta["ring"].valid(more[-1].counter)
    finally:
        cam.release()
    assert cam.counters()["missing"] >= 3
    assert more[0].counter - first[-1].counter >= 4
    assert not more[-1].meta["ring"].valid(more[-1].counter)     # released


def test_tracker_finds_a_spot_again_after_a_gap_without_swapping_ids():
    epoch = time.time()
    scene = BeamsScene(0, t0=epoch)
    cam = SimWallCamera("wall1", scene=scene, epoch=epoch)
    cam.open()
    try:
        t = epoch + 2.0
        truth = scene.spots_uv("wall1", t)
        tr = WindowTracker({1: truth[0], 2: truth[1]})
        tr.update(cam.render(0, t))
        # 0.4 s lost (40 frames at 100 fps): the spots moved far beyond the 16 px window
        t2 = t + 0.4
        truth2 = scene.spots_uv("wall1", t2)
        assert np.min(np.hypot(*(truth2 - truth).T)) > 20
        found = {}
        for j in range(6):
            found = tr.update(cam.render(1 + j, t2 + j / 100))
        truth_last = scene.spots_uv("wall1", t2 + 5 / 100)
    finally:
        cam.release()
    for k in (1, 2):
        assert found[k] is not None
        assert np.hypot(*(found[k] - truth_last[k - 1])) < 0.5
