"""Line-camera model, viewing planes and the position solve (seed 001 eq. 1-5)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.far.linecam import (
    BEHIND,
    ILL_CONDITIONED,
    OK,
    TOO_FEW,
    LineIntrinsics,
    LineRig,
    locate,
    observation_matrix,
    rig_from_dict,
)
from core.far.sim import FarConfig, make_rig, sample_points
from core.geometry.rotation import rotvec_to_matrix
from core.io.errors import InputError


@pytest.fixture(scope="module")
def rig():
    return make_rig(np.random.default_rng(5))


@pytest.fixture(scope="module")
def points(rig):
    return sample_points(np.random.default_rng(6), rig, 400, FarConfig())


@pytest.mark.parametrize("k1,k2", [(0.0, 0.0), (0.1, 0.02), (-0.15, 0.03), (0.25, -0.05)])
def test_pixel_normalise_round_trip_to_the_sensor_ends(k1, k2):
    cam = LineIntrinsics("c", 2196.0, 1023.5, k1, k2, 2048)
    u = np.concatenate([[0.0, 2047.0], np.linspace(0, 2047, 101)])
    assert np.max(np.abs(cam.pixel(cam.normalise(u)) - u)) < 1e-9
    x = cam.normalise(u)
    # the derivative used to weight planes matches a finite difference
    h = 1e-6
    num = 2 * h / (cam.normalise(u + h) - cam.normalise(u - h))
    assert np.allclose(cam.px_per_xn(x), num, rtol=1e-6)


def test_projected_point_lies_on_its_viewing_plane(rig, points):
    for cam in rig.cameras:
        u = cam.project(points)
        n, d = cam.plane(u)
        dist = (np.einsum("ij,ij->i", n, points) + d) / np.linalg.norm(n, axis=1)
        assert np.max(np.abs(dist)) < 1e-8
        assert np.all(cam.depth(points) > 0)
    U = rig.project(points)
    assert np.allclose(U[:, 2], rig.cameras[2].project(points), atol=1e-9)


@pytest.mark.parametrize("method", ["paper", "ml"])
def test_exact_observations_give_exact_points(rig, points, method):
    res = locate(rig, rig.project(points), method=method)
    assert np.all(res.status == OK)
    assert np.max(np.abs(res.points - points)) < 1e-6
    assert np.all(res.n_cams == 4)
    assert np.max(res.residual_px) < 1e-6


def test_ml_solution_beats_the_paper_least_squares_on_unequal_cameras(rig, points):
    """Planes of unequal sensitivity (a long-focus vertical camera): eq. (5) weights
    them alike, the ML solution by their real pixel sensitivity.  X and Z are fixed
    by the two horizontal-angle planes alone, so the gain is in Y."""
    cams = [c.intrinsics.with_extrinsics(c.R, c.t1, c.t3) for c in rig.cameras]
    import dataclasses
    cams[1] = dataclasses.replace(cams[1], f_px=cams[1].f_px * 3)
    rig3 = LineRig(tuple(cams))
    rng = np.random.default_rng(1)
    points = points.copy()
    points[:, 1] = rng.uniform(-300, 300, len(points))   # little Z error leaks into Y
    U = rig3.project(points) + rng.normal(0, 0.1, (len(points), 4))
    e_paper = locate(rig3, U, "paper").points - points
    e_ml = locate(rig3, U, "ml").points - points
    rms = lambda e: np.sqrt(np.mean(e ** 2, axis=0))  # noqa: E731
    assert rms(e_ml)[1] < 0.8 * rms(e_paper)[1]
    assert np.sum(e_ml ** 2) < np.sum(e_paper ** 2)


def test_ml_reaches_its_predicted_uncertainty(rig, points):
    """Equal cameras: ML is no worse than eq. (5), and its error matches the
    predicted covariance (mean of |e|² / (σ_px² trace C) ≈ 1)."""
    rng = np.random.default_rng(3)
    sig = 0.1
    U = rig.project(points) + rng.normal(0, sig, (len(points), 4))
    r_ml, r_p = locate(rig, U, "ml"), locate(rig, U, "paper")
    e_ml, e_p = r_ml.points - points, r_p.points - points
    assert np.sum(e_ml ** 2) <= 1.02 * np.sum(e_p ** 2)
    chi = np.sum(e_ml ** 2, axis=1) / (sig * r_ml.sigma_mm_per_px) ** 2
    assert 0.8 < chi.mean() < 1.2


def test_three_cameras_with_both_horizontal_ones_are_solved(rig, points):
    U = rig.project(points)
    U[:, rig.index("2R")] = np.nan
    res = locate(rig, U)
    assert np.all(res.ok) and np.all(res.n_cams == 3)
    assert np.max(np.abs(res.points - points)) < 1e-6


def test_a_single_horizontal_camera_leaves_depth_free_and_is_refused(rig, points):
    rng = np.random.default_rng(2)
    U = rig.project(points) + rng.normal(0, 0.05, (len(points), 4))
    U[:, rig.index("2L")] = np.nan            # 1L, 1R, 2R: one horizontal-angle camera
    res = locate(rig, U)
    assert np.all(res.status == ILL_CONDITIONED)
    assert np.all(np.isnan(res.points))
    # while a well-posed set passes the same check
    assert np.all(locate(rig, rig.project(points)).ok)


def test_too_few_cameras_and_points_behind(rig):
    P = np.array([[0.0, 0.0, 10000.0], [0.0, 0.0, 10000.0]])
    U = rig.project(P)
    U[0, 1:3] = np.nan
    res = locate(rig, U)
    assert res.status[0] == TOO_FEW and res.status[1] == OK
    # a point behind every camera projects to valid-looking pixels; it must be refused
    Pb = np.array([[500.0, 300.0, -12000.0]])
    cam_u = np.array([[c.project(Pb)[0] for c in rig.cameras]])
    rb = locate(rig, cam_u)
    assert rb.status[0] in (BEHIND, ILL_CONDITIONED) and np.isnan(rb.points).all()




def test_rows_seen_by_too_few_cameras_leave_the_others_unchanged(rig, points):
    """``locate`` solves only the rows seen by three cameras or more (dark strobe slots
    and an LED out of view are most rows near the target): mixing such rows into a batch
    changes nothing of the others, bit for bit, and a batch of them alone is all TOO_FEW."""
    rng = np.random.default_rng(8)
    U = rig.project(points) + rng.normal(0, 0.05, (len(points), 4))
    seen = locate(rig, U)
    mixed = np.full((3 * len(points), 4), np.nan)
    where = np.arange(len(points)) * 3 + 1
    mixed[where] = U
    mixed[where + 1, :2] = U[:, :2]                   # two cameras: not enough
    res = locate(rig, mixed)
    for f in ("points", "status", "n_cams", "residual_px", "sigma_mm_per_px"):
        assert np.array_equal(getattr(res, f)[where], getattr(seen, f), equal_nan=True), f
    others = np.setdiff1d(np.arange(len(mixed)), where)
    assert np.all(res.status[others] == TOO_FEW)
    assert np.all(np.isnan(res.points[others])) and np.all(np.isnan(res.residual_px[others]))
    dark = locate(rig, np.full((7, 4), np.nan))
    assert np.all(dark.status == TOO_FEW) and np.all(dark.n_cams == 0)
@settings(max_examples=20, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       st.lists(st.floats(-5e4, 5e4), min_size=3, max_size=3))
def test_locate_follows_a_change_of_world_frame(rig_w, shift):
    """Any survey frame: moving the world by (Q, s) moves the located points by it."""
    rig0 = make_rig(np.random.default_rng(9))
    P = sample_points(np.random.default_rng(10), rig0, 20, FarConfig())
    Q = rotvec_to_matrix(np.array(rig_w))
    s = np.array(shift)
    # x_cam = R P + t = R Qᵀ (P' − s) + t with P' = Q P + s
    cams = []
    for c in rig0.cameras:
        R2 = c.R @ Q.T
        t = np.array([c.t1, 0.0, c.t3]) - R2 @ s
        cams.append(c.intrinsics.with_extrinsics(R2, t[0], t[2]))
    rig2 = LineRig(tuple(cams))
    P2 = P @ Q.T + s
    U = rig0.project(P)
    assert np.allclose(rig2.project(P2), U, atol=1e-7)
    res = locate(rig2, U)
    assert np.max(np.abs(res.points - P2)) < 1e-5


def test_rig_json_round_trip(rig, points):
    back = rig_from_dict(rig.as_dict())
    assert back.names == rig.names
    assert np.max(np.abs(back.project(points) - rig.project(points))) < 1e-12
    bad = rig.as_dict()
    bad["cameras"]["1L"]["R"] = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]
    with pytest.raises(InputError, match="rotation"):
        rig_from_dict(bad, "RIG.json")
    with pytest.raises(InputError, match="line-camera-rig"):
        rig_from_dict({"kind": "pinhole"}, "RIG.json")


def test_observation_matrix(rig):
    ids, U = observation_matrix(rig, ["b", "a", "b", "a"], ["1L", "2R", "2L", "1L"],
                                [1.0, 2.0, 3.0, 4.0])
    assert list(ids) == ["b", "a"]
    assert U[0, rig.index("1L")] == 1.0 and U[0, rig.index("2L")] == 3.0
    assert U[1, rig.index("2R")] == 2.0 and np.isnan(U[1, rig.index("1R")])
    with pytest.raises(InputError, match="unknown camera 'XX'"):
        observation_matrix(rig, ["a"], ["XX"], [1.0], "OBS.csv", [2])
    with pytest.raises(InputError, match="twice"):
        observation_matrix(rig, ["a", "a"], ["1L", "1L"], [1.0, 2.0], "OBS.csv", [2, 3])
