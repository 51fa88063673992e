"""The twins driven by the core simulator: one pose for every sensor, and the far
pipeline fed by the engine recovers it."""

from __future__ import annotations

import time

import numpy as np

from core.geometry.camera import project
from core.geometry.rotation import euler_to_matrix
from core.segmented.sim import approach
from devices.pipeline import FarPipeline
from devices.rigconfig import Rig, load_rig
from devices.scene_core import CoreScene


def test_core_scene_is_the_core_geometry_exactly():
    s = CoreScene(t0=100.0)
    t = 100.0 + np.array([0.0, 12.5, 40.0, 79.0, 81.0, 150.0])
    tau = np.array([0.0, 12.5, 40.0, 79.0, 79.0, 10.0])      # back and forth over 80 s
    np.testing.assert_allclose(s.scene_time(t), tau, atol=1e-12)
    e, c = approach(tau, 80.0)
    counter = np.arange(6)
    led = np.asarray(s.pattern)[counter % len(s.pattern)]
    P = np.einsum("fij,fj->fi", euler_to_matrix(e), s.outer[led % 4]) + c
    for name in ("1L", "1R", "2L", "2R"):
        u, bright, L = s.line_spots(name, t, counter)
        # the boards image through the true rig (mounting errors and all)
        np.testing.assert_allclose(u, s.true_rig.camera(name).project(P), atol=1e-9)
        # the slot of the pattern while the outer ring is on, -1 (none lit) while off
        np.testing.assert_array_equal(L, np.where(P[:, 2] >= 5000, led, -1))
        np.testing.assert_array_equal(bright > 0, (P[:, 2] >= 5000) & (u > -10) & (u < 2058)
                                      & (led >= 0))
    np.testing.assert_allclose(s.tilt(t), e[:, [0, 2]] + np.radians([0.3, -0.2]), atol=1e-15)
    near = 100.0 + 79.0                                       # 1 m: the inner ring is lit
    ee, cc = approach(np.array([79.0]), 80.0)
    uv = project(s.camera, euler_to_matrix(ee)[0], cc[0], s.inner)
    np.testing.assert_allclose(s.image_points(near), uv, atol=1e-9)
    assert s.image_points(100.0).shape == (0, 2)             # 35 m: inner ring dark


def test_engine_and_far_pipeline_recover_the_simulated_led_positions():
    epoch = time.time()
    scene = CoreScene(t0=epoch - 45.0)                        # ~15 m into the approach
    from core.segmented.frames import SurveyToCamera
    results, mapped, health = [], [], []
    s2c = SurveyToCamera(euler_to_matrix(np.radians([10.0, -20.0, 30.0])),
                         np.array([100.0, -2000.0, 500.0]))
    with Rig(load_rig(), scene=scene, epoch=epoch) as rig:
        assert rig.survey_to_camera() is None                  # the simulated rig: identity
        eng = rig.engine()
        far = FarPipeline(rig.linecam_rig(), results.append)
        far.on_health = health.append
        eng.subscribe(far, "aligned")
        eng.subscribe(FarPipeline(rig.linecam_rig(), mapped.append, survey_to_camera=s2c),
                      "aligned")
        eng.run_for(1.0)
    r = {k: np.concatenate([x[k] for x in results]) for k in results[0]}
    m = {k: np.concatenate([x[k] for x in mapped]) for k in mapped[0]}
    P = np.column_stack([r["X"], r["Y"], r["Z"]])
    np.testing.assert_allclose(np.column_stack([m["X"], m["Y"], m["Z"]]), s2c.apply(P),
                               atol=1e-9)
    # while all four boards run the far segment is healthy (the last sets, as the boards
    # stop a few ms apart — longer on a loaded machine — may be incomplete: a fault then
    # is right)
    assert far.health() == health[-1]
    full = [h for h in health if h.expected > 100]
    best = max(full, key=lambda h: h.fraction)
    assert not best.fault and best.fraction > 0.9
    ok = r["status"] == 0
    dark = np.asarray(scene.pattern)[r["frame"] % len(scene.pattern)] < 0
    assert ok.sum() > 1000 and far.stats["dark"] == dark.sum() and not np.any(ok & dark)
    # every lit set seen by all four boards is located; sets missing a board (the boards
    # start and stop a few ms apart) may not be, and are counted
    assert np.all(ok[(r["n_cams"] == 4) & ~dark])
    assert far.stats["not_located"] <= eng.stats()["engine"].get("incomplete_sets", 0)
    assert set(r["led"][ok]) == {0, 1, 2, 3}
    truth = scene.outer_leds(r["t"][ok], r["led"][ok])
    err = np.column_stack([r["X"], r["Y"], r["Z"]])[ok] - truth
    rel = np.linalg.norm(err, axis=1) / np.linalg.norm(truth, axis=1)
    assert 8000 < truth[:, 2].min() and truth[:, 2].max() < 20000
    # the paper's goals (seed 001 §5.1): relative error < 0.5 %, RMSE < 40 mm; located with
    # the *calibrated* rig, so the calibration's error is part of it
    assert rel.max() < 0.005 and np.sqrt(np.mean(err ** 2, axis=0)).max() < 40.0
    st = eng.stats()
    for n in ("1L", "1R", "2L", "2R"):
        assert st[n].get("missing", 0) == 0 and st[n]["ring_dropped"] == 0


def test_near_pipeline_pose_agrees_with_truth_and_with_the_tilt_sensor():
    from core.near.pnp import ring_target
    from devices.pipeline import NearPipeline

    epoch = time.time()
    scene = CoreScene(t0=epoch - 75.0)                        # ~1.5 m: inner ring lit
    results, tilt = [], []
    with Rig(load_rig(), scene=scene, epoch=epoch) as rig:
        eng = rig.engine()
        near = NearPipeline(rig.area_camera_model(), ring_target(280.0), results.append)
        eng.subscribe(near, own_thread=True)
        eng.subscribe(lambda fs: tilt.extend(fs) if fs[0].device == "tilt" else None)
        eng.start()
        end = time.monotonic() + 15.0
        while near.stats["solved"] < 40 and time.monotonic() < end:
            time.sleep(0.05)
        eng.stop()
    r = {k: np.concatenate([x[k] for x in results]) for k in results[0]}
    assert near.stats["solved"] == len(r["t"]) >= 40 and near.stats.get("no_ring", 0) == 0
    assert not near.health().fault and near.health().fraction == 1.0
    e, _, c = scene.pose(r["t"])
    pos = np.column_stack([r["X"], r["Y"], r["Z"]])
    att = np.column_stack([r["pitch"], r["yaw"], r["roll"]])
    assert np.max(np.abs(pos - c)) < 2.0                      # mm, at ~1.5 m
    assert np.degrees(np.max(np.abs(att - e))) < 0.5
    # seed 001 §5.2: pitch and roll within ±1° of the tilt sensor after zero alignment
    tt = np.array([f.t_device for f in tilt])
    tv = np.array([f.data for f in tilt])
    ref = np.column_stack([np.interp(r["t"], tt, tv[:, k]) for k in range(2)])
    d = att[:, [0, 2]] - ref
    d -= np.median(d, axis=0)
    assert np.degrees(np.max(np.abs(d))) < 1.0


def test_beams_scene_spots_for_many_instants_are_those_of_each_instant():
    import time

    from devices.scene_beams import BeamsScene

    epoch = time.time()
    sc = BeamsScene(0, t0=epoch)
    ts = epoch + np.linspace(0.0, 30.0, 23).reshape(23)
    uv, cov, rel = sc.spots("wall2", ts)
    assert uv.shape == (23, 2, 2) and cov.shape == (23, 2, 2, 2) and rel.shape == (23, 2)
    for i, t in enumerate(ts):
        u1, c1, r1 = sc.spots("wall2", float(t))
        assert np.allclose(uv[i], u1, rtol=0, atol=1e-9)
        assert np.allclose(cov[i], c1, rtol=1e-12, atol=0)
        assert np.allclose(rel[i], r1, rtol=1e-12, atol=0)
    # a grid of instants keeps its shape
    uv2, cov2, rel2 = sc.spots("wall1", ts.reshape(23, 1)[:20].reshape(4, 5))
    assert uv2.shape == (4, 5, 2, 2) and cov2.shape == (4, 5, 2, 2, 2) and rel2.shape == (4, 5, 2)
