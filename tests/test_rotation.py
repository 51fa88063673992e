"""Euler convention of SYSTEM.md (seed 001 eq. 11) and rotation helpers."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from core.geometry.rotation import (
    angle_between,
    euler_to_matrix,
    matrix_to_euler,
    matrix_to_rotvec,
    nearest_rotation,
    rotvec_to_matrix,
)

angle = st.floats(-np.pi + 1e-9, np.pi - 1e-9)
yaw = st.floats(-np.pi / 2 + 1e-9, np.pi / 2 - 1e-9)


def test_matches_the_spec_definition_via_scipy():
    rng = np.random.default_rng(1)
    a = rng.uniform(-3, 3, (50, 3))
    a[:, 1] = rng.uniform(-1.5, 1.5, 50)
    ref = Rotation.from_euler("XYZ", a).as_matrix().transpose(0, 2, 1)
    assert np.max(np.abs(euler_to_matrix(a) - ref)) < 1e-15


def test_named_elements_of_eq_11():
    al, be, ga = 0.3, -0.7, 1.1
    R = euler_to_matrix([al, be, ga])
    assert np.isclose(R[2, 0], np.sin(be))
    assert np.isclose(R[2, 1], -np.sin(al) * np.cos(be))
    assert np.isclose(R[2, 2], np.cos(al) * np.cos(be))
    assert np.isclose(R[1, 0], -np.cos(be) * np.sin(ga))
    assert np.isclose(R[0, 0], np.cos(be) * np.cos(ga))


@settings(max_examples=300)
@given(angle, yaw, angle)
def test_round_trip_angles(a, b, g):
    back = matrix_to_euler(euler_to_matrix([a, b, g]))
    assert np.max(np.abs(back - [a, b, g])) < 1e-12


@given(angle, angle, st.sampled_from([1.0, -1.0]), st.floats(0, 1e-4))
def test_round_trip_near_gimbal_lock(a, g, sign, off):
    b = sign * (np.pi / 2 - np.deg2rad(0.001) * (1 - off))   # 89.999°-ish
    back = matrix_to_euler(euler_to_matrix([a, b, g]))
    assert np.max(np.abs(back - [a, b, g])) < 1e-12


@given(angle, angle, st.sampled_from([1.0, -1.0]))
def test_exact_gimbal_lock_gives_the_same_matrix(a, g, sign):
    R = euler_to_matrix([a, sign * np.pi / 2, g])
    e = matrix_to_euler(R)
    assert np.all(np.isfinite(e))
    assert np.max(np.abs(euler_to_matrix(e) - R)) < 1e-12


@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_rotvec_round_trip(w):
    w = np.asarray(w)
    R = rotvec_to_matrix(w)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.allclose(rotvec_to_matrix(matrix_to_rotvec(R)), R, atol=1e-9)
    assert np.allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-12)


def test_nearest_rotation_and_angle_between():
    rng = np.random.default_rng(2)
    R = Rotation.random(20, random_state=3).as_matrix()
    noisy = R + 1e-4 * rng.standard_normal(R.shape)
    P = nearest_rotation(noisy)
    assert np.allclose(P @ P.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(P), 1.0)
    assert np.all(angle_between(P, R) < 1e-3)
    small = rotvec_to_matrix([1e-10, 0, 0])
    assert np.isclose(angle_between(np.eye(3), small), 1e-10, rtol=1e-6)
    # a reflection is pushed to the nearest proper rotation
    assert np.isclose(np.linalg.det(nearest_rotation(np.diag([1.0, 1.0, -1.0]))), 1.0)
