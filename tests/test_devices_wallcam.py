"""Simulated wall cameras: shared trigger, frames as shared-memory views, what they render."""

from __future__ import annotations

import time

import numpy as np

from core.system_a.spots import SpotTracker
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
    cam = SimWallCamera("wall1", scene=scene, epoch=epoch)
    cam.open()
    try:
        # the detect-spots tracker over 3 s of the sweep at 50 fps: once it has learned
        # the wall it finds the drawn centres to a few hundredths of a pixel
        tr = SpotTracker({1: scene.spots_uv("wall1", epoch)[0] + 3.0,
                          2: scene.spots_uv("wall1", epoch)[1] - 3.0})
        errs, sat = [], []
        for k in range(150):
            t = epoch + k / 50
            det = tr.update(cam.render(k, t))
            sat.append(det.saturated)
            if k >= 60:
                errs.append(det.uv - scene.spots_uv("wall1", t))
        e = np.array(errs).reshape(-1, 2)
        assert np.all(np.isfinite(e))
        assert np.all(np.abs(e.mean(axis=0)) < 0.02) and np.all(np.sqrt((e ** 2).mean(0)) < 0.06)
        sat = np.array(sat)
        # beam line 1 saturates; beam line 2 only where the lamp's light is brightest
        assert np.all(sat[:, 0] >= 3) and np.mean(sat[:, 1] == 0) > 0.8
        # elliptical and oblique: the spots' image covariances are not round
        _, cov, rel = scene.spots("wall1", epoch + 1.0)
        ev = np.linalg.eigvalsh(cov)
        assert np.all(np.sqrt(ev[:, 1] / ev[:, 0]) > 1.2) and np.all(np.abs(rel - 1) < 0.5)
    finally:
        cam.release()
    # the light scales with exposure (wall and spots; beam line 2 does not saturate)
    cam = SimWallCamera("wall1", scene=scene, epoch=epoch, noise=0.0, spot_peak=150.0)
    cam.open()
    try:
        t = epoch + 0.37
        (u1, v1), (u2, v2) = np.round(scene.spots_uv("wall1", t)).astype(int)
        img = cam.render(7, t).astype(float)
        cam.configure(exposure=250.0)                 # half the light
        img2 = cam.render(7, t).astype(float)
        for u, v in ((u1, v1), (u2, v2), (600, 500)):
            a, b = img[v - 1:v + 2, u - 1:u + 2].mean(), img2[v - 1:v + 2, u - 1:u + 2].mean()
            assert abs(b - a / 2) < 2.0, (u, v, a, b)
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
        tr = SpotTracker({1: truth[0], 2: truth[1]})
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
    assert tr.full_searches >= 1            # the gap needed a full-frame search
    for k in (1, 2):
        assert np.hypot(*(found.uv[k - 1] - truth_last[k - 1])) < 0.5


def _pipeline_run(gaps=(), exchange_at=None, check=True):
    """BeamsPipeline on frame pairs of the simulated rig's twins, one set per call, with
    frames left out (``gaps``: counters not given, as to a pipeline that fell behind) and
    optionally wall 2's tracker given the wrong ids at frame ``exchange_at``.  Returns
    the pipeline and the attitude errors against the truth (arcmin, max over the axes)."""
    from core.geometry.rotation import matrix_to_euler
    from core.io.fileio import read_json
    from core.system_a.chain import measure_attitude
    from devices.aligner import AlignedSet
    from devices.base import Frame
    from devices.pipeline_beams import BeamsPipeline
    from devices.rigconfig import SYSTEM_A_RIG, load_rig

    cfg = load_rig(SYSTEM_A_RIG)
    pl = BeamsPipeline(cfg.raw["beams"], {k: read_json(p) for k, p in cfg.calibrations.items()})
    if not check:
        pl._check_ids = lambda *a: None
    epoch = time.time()
    scene = BeamsScene(0, t0=epoch, hold_s=1.0)
    cams = {n: SimWallCamera(n, scene=scene, epoch=epoch, slots=4) for n in ("wall1", "wall2")}
    errs = []
    try:
        for c in cams.values():
            c.open()
        for k in range(400):
            if k in gaps:
                continue
            if k == exchange_at:
                pl.trackers["wall2"].exchange(3, 4)
            t = epoch + k / 50
            fr = {n: Frame(n, k, t, t, "image", c.render(k, t), {}) for n, c in cams.items()}
            r = pl.process([AlignedSet(k, t, fr)])
            # the result is the measure-beams chain's on the pixels it reports
            m = measure_attitude(pl.chain_rig, np.stack([r["u"], r["v"]], -1), pl.method)
            assert np.array_equal(m.attitude.euler, np.c_[r["pitch"], r["yaw"], r["roll"]],
                                  equal_nan=True)
            if r["valid"][0]:
                e = np.array([r["pitch"][0], r["yaw"][0], r["roll"][0]]) - \
                    matrix_to_euler(scene.attitude(t))
                errs.append(np.degrees(np.abs(e)).max() * 60)
    finally:
        for c in cams.values():
            c.release()
    return pl, np.array(errs)


def test_spots_found_again_after_a_long_gap_and_ids_kept_by_the_beam_geometry():
    """4.5 s without frames (a starved pipeline): the spots are far from where they were,
    so they are searched in the whole frame (not extrapolated over the gap), and every
    pair given is solved.  A wall whose two spots got each other's ids is caught by the
    beam lines' angle (rigid on the body) and put right."""
    gaps = set(range(110, 335))
    pl, e = _pipeline_run(gaps)
    assert len(e) == 400 - len(gaps)                   # every pair given was solved
    assert e.max() < 1.0, e.max()                      # arcmin, against the truth
    assert pl.stats["full_search"] >= 2 and pl.stats["ids_exchanged"] == 0
    pl, e = _pipeline_run(exchange_at=150)
    assert len(e) == 400 and e.max() < 1.0, e.max()
    assert pl.stats["ids_exchanged"] == 1
    _, e_plain = _pipeline_run(exchange_at=150, check=False)
    assert e_plain[150:].min() > 60                    # unchecked, every later one is wrong


def test_the_twin_renders_each_frame_as_a_fresh_copy_would_and_cheaply():
    """The twin restores only its spots' rectangles in a reused slot and computes the
    spots' geometry for frames ahead: every frame is still the renderer's full frame for
    the scene's spots at its time, through slot reuse and a change of exposure."""
    from devices.wallcam import AHEAD, wall_renderer

    epoch = time.time()
    scene = BeamsScene(0, t0=epoch)
    cam = SimWallCamera("wall1", scene=scene, epoch=epoch, fps=100, slots=8, bank=4)
    cam.open()
    try:
        ref = wall_renderer(scene, "wall1", 0, 1.0, cam.params["noise"], 4)
        peaks = np.array([cam.params["spot_peak"], cam.params["spot2_peak"]]) / 255.0
        n = 3 * AHEAD + 5                    # several blocks ahead, every slot reused
        for k in range(n):
            t = epoch + k / 100
            if k == 2 * AHEAD:
                cam.configure(exposure=250.0)            # a new bank: the slots are copied
                ref = wall_renderer(scene, "wall1", 0, 0.5, cam.params["noise"], 4)
                peaks = peaks * 0.5
            img = cam.render(k, t)
            uv, cov, rel = scene.spots("wall1", t)       # one instant, as the core draws it
            want = ref.render(k, uv, cov, rel * peaks)
            assert np.array_equal(img, want), k
        # a time off the trigger's grid is computed for that time
        t = epoch + 0.123456
        uv, cov, rel = scene.spots("wall1", t)
        assert np.array_equal(cam.render(n, t), ref.render(n, uv, cov, rel * peaks))
    finally:
        cam.release()
