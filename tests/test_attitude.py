"""core.geometry.attitude: Attitude/Pose are the rotation module's convention, vectorised."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from core.geometry.attitude import Attitude, Pose
from core.geometry.rotation import euler_to_matrix, matrix_to_euler

angle = st.floats(-3.1, 3.1)
yaw = st.floats(-1.55, 1.55)     # away from gimbal lock (|yaw| = 90°)


@settings(max_examples=60, deadline=None)
@given(angle, yaw, angle)
def test_matrix_round_trip_and_scipy_convention(p, y, r):
    a = Attitude.from_euler(p, y, r)
    assert a.single
    R = a.as_matrix()
    # the project's convention (core.geometry.rotation): scipy "XYZ", transposed
    np.testing.assert_allclose(R, Rotation.from_euler("XYZ", [p, y, r]).as_matrix().T,
                               atol=1e-12)
    np.testing.assert_allclose(Attitude.from_matrix(R).euler, [p, y, r], atol=1e-9)


def test_vectorised_like_rotation():
    rng = np.random.default_rng(1)
    e = rng.uniform(-1, 1, (50, 3))
    a = Attitude(e)
    assert len(a) == 50 and not a.single
    np.testing.assert_array_equal(a.as_matrix(), euler_to_matrix(e))
    np.testing.assert_array_equal(Attitude.from_matrix(a.as_matrix()).euler,
                                  matrix_to_euler(euler_to_matrix(e)))
    np.testing.assert_array_equal(a[3:5].euler, e[3:5])
    np.testing.assert_array_equal(a[e[:, 0] > 0].pitch, e[e[:, 0] > 0, 0])
    assert a[7].single and np.array_equal(a[7].euler, e[7])


def test_columns_are_the_files_and_sessions_columns():
    e = np.array([[0.1, -0.2, 0.3], [np.nan, np.nan, np.nan]])
    a = Attitude(e)
    cols = a.columns()
    assert list(cols) == ["pitch", "yaw", "roll"]
    np.testing.assert_array_equal(cols["yaw"], e[:, 1])
    deg = a.columns(degrees=True, prefix="sd_")
    assert list(deg) == ["sd_pitch", "sd_yaw", "sd_roll"]
    np.testing.assert_array_equal(deg["sd_roll"], np.degrees(e[:, 2]))
    back = Attitude.from_columns(a.columns(degrees=True), degrees=True)
    np.testing.assert_allclose(back.euler, e, atol=1e-15)
    assert np.isnan(a.as_matrix()[1]).all()          # NaN: not measured


def test_frozen():
    a = Attitude([0.1, 0.2, 0.3])
    with pytest.raises(ValueError):
        a.euler[0] = 1.0
    with pytest.raises(AttributeError):
        a.euler = np.zeros(3)
    with pytest.raises(ValueError):
        Attitude(np.zeros((4, 2)))


def test_pose_columns_and_shapes():
    t = np.arange(6.0).reshape(2, 3)
    p = Pose(t, Attitude(np.zeros((2, 3))))
    assert list(p.columns()) == ["X", "Y", "Z", "pitch", "yaw", "roll"]
    np.testing.assert_array_equal(p[1].t_mm, t[1])
    assert len(p) == 2
    with pytest.raises(ValueError):
        Pose(np.zeros((3, 3)), Attitude(np.zeros((2, 3))))
