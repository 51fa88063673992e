"""Area-camera model: OpenCV-compatible projection, Newton undistortion, file reading."""

import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.geometry.camera import (
    PinholeCamera,
    camera_from_fov,
    distort,
    distort_jacobian,
    load_camera,
    normalized_to_pixels,
    project,
    undistort,
    undistort_pixels,
)
from core.geometry.rotation import euler_to_matrix
from core.io.errors import InputError

STRONG = (-0.5, 0.0, 0.0, 0.0, 0.0)


def corners(cam):
    W, H = cam.image_size
    u, v = np.meshgrid(np.linspace(0, W - 1, 9), np.linspace(0, H - 1, 7))
    return np.stack([u.ravel(), v.ravel()], -1)


def test_projection_matches_opencv():
    cam = camera_from_fov(1280, 720, 50, dist=(-0.12, 0.03, 1e-3, -5e-4, 0.01))
    rng = np.random.default_rng(3)
    P = rng.uniform([-600, -300, 1000], [600, 300, 3000], (50, 3))
    R = euler_to_matrix(np.radians([5.0, -8.0, 20.0]))
    t = np.array([10.0, -20.0, 300.0])
    uv = project(cam, R, t, P)
    rv, _ = cv2.Rodrigues(R)
    ref, _ = cv2.projectPoints(P, rv, t, cam.K, cam.dist)
    np.testing.assert_allclose(uv, ref[:, 0, :], atol=1e-9)


def test_newton_undistortion_round_trip_at_the_corners_with_strong_distortion():
    cam = camera_from_fov(1280, 720, 50, dist=STRONG)
    uv = corners(cam)
    xy = undistort_pixels(cam, uv)
    back = normalized_to_pixels(cam, xy)
    assert np.max(np.abs(back - uv)) < 1e-9
    # the PITFALLS fact this guards against: OpenCV's fixed-point iteration is worse
    cvxy = cv2.undistortPoints(uv[:, None, :], cam.K, cam.dist)[:, 0, :]
    cv_back = normalized_to_pixels(cam, cvxy)
    assert np.max(np.abs(cv_back - uv)) > 100 * np.max(np.abs(back - uv))


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.4, 0.2), st.floats(-0.05, 0.05), st.floats(-2e-3, 2e-3),
       st.floats(-2e-3, 2e-3), st.floats(-0.02, 0.02))
def test_undistort_inverts_distort(k1, k2, p1, p2, k3):
    rng = np.random.default_rng(0)
    xy = rng.uniform([-0.46, -0.26], [0.46, 0.26], (200, 2))
    d = (k1, k2, p1, p2, k3)
    np.testing.assert_allclose(undistort(distort(xy, d), d), xy, atol=1e-11)


def test_distortion_jacobian_matches_finite_differences():
    d = (-0.2, 0.05, 1e-3, -2e-3, 0.01)
    xy = np.array([[0.3, -0.2], [-0.1, 0.25]])
    _, J = distort_jacobian(xy, d)
    h = 1e-6
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        num = (distort(xy + e, d) - distort(xy - e, d)) / (2 * h)
        np.testing.assert_allclose(J[:, :, k], num, atol=1e-8)


def test_points_behind_the_camera_cannot_be_projected():
    cam = camera_from_fov(1280, 720, 50)
    with pytest.raises(InputError, match="behind the camera"):
        project(cam, np.eye(3), np.zeros(3), np.array([[0.0, 0.0, -100.0]]))


def write(tmp_path, obj):
    p = tmp_path / "cam.json"
    p.write_text(json.dumps(obj))
    return p


def test_load_camera_reads_the_contract_and_rejects_bad_files(tmp_path):
    cam = camera_from_fov(1280, 720, 50, dist=(-0.1, 0.01, 0, 0, 0))
    c = load_camera(write(tmp_path, cam.as_json()))
    assert isinstance(c, PinholeCamera) and c.image_size == (1280, 720)
    np.testing.assert_array_equal(c.K, cam.K)
    good = cam.as_json()
    for bad, msg in [({**good, "kind": "plane-camera"}, "pinhole"),
                     ({**good, "K": [[1, 0], [0, 1]]}, "shape"),
                     ({**good, "dist": [0.1, float("nan"), 0, 0, 0]}, "NaN"),
                     ({**good, "dist": [0.1]}, "k1, k2"),
                     ({**good, "image_size": [0, 720]}, "image_size"),
                     ({**good, "K": [[-5, 0, 1], [0, 5, 1], [0, 0, 1]]}, "fx, fy")]:
        with pytest.raises(InputError, match=msg):
            load_camera(write(tmp_path, bad))
