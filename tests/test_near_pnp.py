"""Planar P4P: exact data → exact pose, both candidates, covariance, OpenCV comparison."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.geometry.camera import camera_from_fov, project, undistort_pixels
from core.geometry.rotation import angle_between, euler_to_matrix, matrix_to_euler
from core.near.pnp import (
    BEHIND,
    COLLINEAR,
    OK,
    TOO_FEW,
    flip_candidate,
    linear_pose,
    ring_target,
    solve_planar_pose,
)
from core.near.sim import near_camera, simulate_near

CAM = near_camera()
RING = ring_target(280.0)


def random_poses(n, seed, zmin=1000, zmax=5000, att=30):
    rng = np.random.default_rng(seed)
    e = np.radians(rng.uniform(-att, att, (n, 3)))
    t = np.stack([rng.uniform(-300, 300, n), rng.uniform(-150, 150, n),
                  rng.uniform(zmin, zmax, n)], -1)
    return e, euler_to_matrix(e), t


def test_exact_observations_give_the_exact_pose_for_every_frame():
    e, R, t = random_poses(400, 1)
    uv = project(CAM, R, t, RING.points)
    res = solve_planar_pose(CAM, RING, uv)
    assert np.all(res.status == OK)
    assert np.max(np.abs(res.euler - e)) < 1e-9
    assert np.max(np.abs(res.t - t)) < 1e-7
    assert np.max(res.rms_px) < 1e-9
    # the linear start alone is exact on exact data too (4 points fix H exactly)
    assert np.max(angle_between(res.linear_R, R)) < 1e-9


@settings(max_examples=30, deadline=None)
@given(st.floats(-35, 35), st.floats(-35, 35), st.floats(-180, 180), st.floats(600, 6000),
       st.integers(5, 8))
def test_exact_pose_for_any_ring_size_attitude_and_range(a, b, g, z, n):
    target = ring_target(280.0, names=tuple(f"P{k}" for k in range(n)))
    R = euler_to_matrix(np.radians([[a, b, g]]))
    t = np.array([[50.0, -40.0, z]])
    uv = project(CAM, R, t, target.points)
    res = solve_planar_pose(CAM, target, uv)
    assert res.status[0] == OK
    assert angle_between(res.R[0], R[0]) < 1e-8
    assert np.max(np.abs(res.t[0] - t[0])) < 1e-6 * z


def test_linear_start_puts_the_target_in_front_and_is_a_rotation():
    e, R, t = random_poses(50, 2)
    uv = project(CAM, R, t, RING.points)
    xy = undistort_pixels(CAM, uv)
    R0, t0 = linear_pose(RING.points[:, :2], xy, np.ones(uv.shape[:2], bool))
    assert np.all(t0[:, 2] > 0)
    np.testing.assert_allclose(R0 @ np.swapaxes(R0, 1, 2), np.broadcast_to(np.eye(3), R0.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R0), 1.0, atol=1e-12)


def test_flip_candidate_images_like_the_pose_under_weak_perspective():
    R = euler_to_matrix(np.radians([[20.0, 10.0, 5.0]]))
    t = np.array([[0.0, 0.0, 50000.0]])  # far away: nearly orthographic
    Rf = flip_candidate(R, t)
    assert angle_between(R[0], Rf[0]) > np.radians(30)
    uv, uvf = project(CAM, R, t, RING.points), project(CAM, Rf, t, RING.points)
    assert np.max(np.abs(uv - uvf)) < 0.05


def test_both_candidates_are_refined_and_the_better_one_kept():
    # a tilted target at 4 m: the flipped candidate is a distinct, worse local minimum
    R = euler_to_matrix(np.radians([[25.0, -15.0, 10.0]]))
    t = np.array([[100.0, 50.0, 4000.0]])
    uv = project(CAM, R, t, RING.points)
    res = solve_planar_pose(CAM, RING, uv)
    assert angle_between(res.R[0], R[0]) < 1e-9
    assert angle_between(res.alt_R[0], R[0]) > np.radians(20)
    assert res.alt_rms_px[0] > 0.01 and res.rms_px[0] < 1e-9
    # with noise comparable to the flip's residual the frame is flagged ambiguous
    res2 = solve_planar_pose(CAM, RING, uv, sigma_px=res.alt_rms_px[0])
    assert res2.ambiguous[0]


def test_tracking_keeps_the_candidate_continuous_with_the_previous_frame():
    # a slow sequence at 5 m, nearly frontal, noisy: without continuity some frames flip
    n = 300
    tt = np.linspace(0, 1, n)
    e = np.radians(np.stack([12 * np.sin(2 * np.pi * tt), 8 + 0 * tt, 5 * tt], -1))
    R = euler_to_matrix(e)
    t = np.stack([0 * tt, 0 * tt, 5000 + 0 * tt], -1)
    rng = np.random.default_rng(5)
    uv = project(CAM, R, t, RING.points) + rng.normal(0, 0.2, (n, 4, 2))
    free = solve_planar_pose(CAM, RING, uv, sigma_px=0.2)
    tracked = solve_planar_pose(CAM, RING, uv, sigma_px=0.2, track=True)
    flips_free = np.sum(angle_between(free.R, R) > np.radians(8))
    flips_tracked = np.sum(angle_between(tracked.R, R) > np.radians(8))
    assert free.ambiguous.sum() > 0
    assert flips_tracked < flips_free


def test_covariance_predicts_the_actual_scatter():
    sim = simulate_near(4, frames_per_distance=300, n_images=0, centroid_sigma_px=0.05)
    res = solve_planar_pose(CAM, sim.target, sim.uv, sigma_px=0.05, track=True)
    z = (res.euler - sim.euler) / res.sd[:, :3]
    zt = (res.t - sim.t_mm) / res.sd[:, 3:]
    rms_z = np.sqrt(np.mean(np.concatenate([z, zt], 1) ** 2, axis=0))
    assert np.all((rms_z > 0.8) & (rms_z < 1.25)), rms_z


def opencv_ippe_lm(cam, target, uv):
    R, t = [], []
    for f in range(len(uv)):
        ok, rv, tv = cv2.solvePnP(target.points, uv[f], cam.K, cam.dist, flags=cv2.SOLVEPNP_IPPE)
        rv, tv = cv2.solvePnPRefineLM(target.points, uv[f], cam.K, cam.dist, rv, tv)
        R.append(cv2.Rodrigues(rv)[0])
        t.append(tv.ravel())
    return np.array(R), np.array(t)


def test_no_worse_than_opencv_ippe_refine_lm_and_no_flips():
    sim = simulate_near(7, frames_per_distance=300, n_images=0, centroid_sigma_px=0.03)
    res = solve_planar_pose(CAM, sim.target, sim.uv, sigma_px=0.03, track=True)
    Rc, tc = opencv_ippe_lm(CAM, sim.target, sim.uv)
    for d in (1000.0, 3000.0):
        m = sim.distance_mm == d
        ours = np.degrees(angle_between(res.R[m], sim.R[m]))
        theirs = np.degrees(angle_between(Rc[m], sim.R[m]))
        assert np.sqrt(np.mean(ours ** 2)) <= 1.001 * np.sqrt(np.mean(theirs ** 2))
        pos, pos_cv = res.t[m] - sim.t_mm[m], tc[m] - sim.t_mm[m]
        assert np.sqrt(np.mean(pos ** 2)) <= 1.001 * np.sqrt(np.mean(pos_cv ** 2))
        assert ours.max() < 5.0  # no flip


def test_refined_beats_the_linear_start_under_noise():
    sim = simulate_near(8, frames_per_distance=200, n_images=0, centroid_sigma_px=0.05)
    res = solve_planar_pose(CAM, sim.target, sim.uv, sigma_px=0.05, track=True)
    lin = np.degrees(angle_between(res.linear_R, sim.R))
    ref = np.degrees(angle_between(res.R, sim.R))
    assert np.sqrt(np.mean(ref ** 2)) < 0.8 * np.sqrt(np.mean(lin ** 2))
    assert np.all(res.rms_px <= res.linear_rms_px + 1e-12)


def test_unsolvable_frames_get_a_status_not_numbers():
    cam = camera_from_fov(1280, 720, 50)
    e, R, t = random_poses(5, 9)
    uv = project(cam, R, t, RING.points)
    uv[1, 2] = np.nan                                   # three points left
    uv[2] = uv[2, 0] + np.linspace(0, 1, 4)[:, None] * (uv[2, 1] - uv[2, 0])  # collinear
    # frame 3: a pose with an LED behind the camera, projected through the pinhole
    uv[3] = behind_camera_observation(cam)
    res = solve_planar_pose(cam, RING, uv)
    assert list(res.status) == [OK, TOO_FEW, COLLINEAR, BEHIND, OK]
    assert np.all(np.isnan(res.R[1:4])) and np.all(np.isfinite(res.R[[0, 4]]))


def behind_camera_observation(cam):
    """Pixels of the ring at yaw 80°, 60 mm away: one LED has negative depth."""
    Rb = euler_to_matrix(np.radians([0.0, 80.0, 0.0]))
    xc = RING.points @ Rb.T + np.array([0.0, 0.0, 60.0])
    assert np.sum(xc[:, 2] < 0) == 1
    xn = xc[:, :2] / xc[:, 2:]
    return xn @ cam.K[:2, :2].T + cam.K[:2, 2]


def test_covariance_and_euler_are_consistent_with_matrix():
    e, R, t = random_poses(20, 11)
    uv = project(CAM, R, t, RING.points) + np.random.default_rng(1).normal(0, 0.03, (20, 4, 2))
    res = solve_planar_pose(CAM, RING, uv)
    np.testing.assert_allclose(matrix_to_euler(res.R), res.euler, atol=1e-12)
    assert np.all(np.isfinite(res.cov)) and np.all(res.sd > 0)
    with pytest.raises(ValueError):
        solve_planar_pose(CAM, RING, uv, method="dls")


def test_exactly_fronto_parallel_target_is_solved_exactly():
    # the case where OpenCV's IPPE may return NaN with success=True (PITFALLS)
    cam = camera_from_fov(1280, 720, 50)
    t = np.array([[0.0, 0.0, 2000.0], [30.0, -20.0, 1500.0]])
    R = np.broadcast_to(np.eye(3), (2, 3, 3))
    res = solve_planar_pose(cam, RING, project(cam, R, t, RING.points))
    assert np.all(res.status == OK) and np.all(np.isfinite(res.R))
    assert np.max(angle_between(res.R, R)) < 1e-9
    assert np.max(np.abs(res.t - t)) < 1e-7


def test_non_planar_target_is_refused():
    from core.near.pnp import PlanarTarget
    bad = PlanarTarget(RING.names, RING.points + [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="Z = 0"):
        solve_planar_pose(CAM, bad, np.zeros((1, 4, 2)))


def test_a_mirror_that_falls_into_the_first_minimum_stops_there_with_the_same_results(monkeypatch):
    """The mirror candidate of a near-frontal target converges to the linear start's
    minimum, slowly; it is stopped once within MERGE_RAD of it.  Poses, ambiguity flags
    and the alternative are those of refining it to the end (MERGE_RAD = 0)."""
    import core.near.pnp as pnp

    sim = simulate_near(1, distances_mm=(500.0, 5000.0), frames_per_distance=150)
    fast = pnp.solve_planar_pose(sim.camera, sim.target, sim.uv, sigma_px=0.05, track=True)
    merges = []
    orig = pnp._refine_lm
    monkeypatch.setattr(pnp, "_refine_lm", lambda *a: (r := orig(*a), merges.append(r[4]))[0])
    pnp.solve_planar_pose(sim.camera, sim.target, sim.uv, sigma_px=0.05, track=True)
    assert np.concatenate(merges).sum() > 100          # most mirrors merge on this target
    monkeypatch.setattr(pnp, "MERGE_RAD", 0.0)
    full = pnp.solve_planar_pose(sim.camera, sim.target, sim.uv, sigma_px=0.05, track=True)
    ok = full.ok
    assert ok.sum() > 250 and np.array_equal(fast.status, full.status)
    assert np.array_equal(fast.ambiguous, full.ambiguous) and full.ambiguous.sum() > 5
    assert np.nanmax(angle_between(fast.R[ok], full.R[ok])) < 1e-7
    assert np.nanmax(np.abs(fast.t[ok] - full.t[ok])) < 1e-4                 # mm
    assert np.nanmax(np.abs(fast.rms_px[ok] - full.rms_px[ok])) < 1e-9
    assert np.nanmax(angle_between(fast.alt_R[ok], full.alt_R[ok])) < 1e-6
    assert np.nanmax(np.abs(fast.alt_rms_px[ok] - full.alt_rms_px[ok])) < 1e-9
