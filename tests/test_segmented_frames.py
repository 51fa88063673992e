"""survey_to_camera: the transform, its file, the rig in another frame, the health data."""

import json

import numpy as np
import pytest

from core.geometry.rotation import euler_to_matrix
from core.io.errors import InputError
from core.segmented.frames import (
    SurveyToCamera,
    estimate_from_surveyed_target,
    load_survey_to_camera,
    perturbed_rig,
    rig_in_frame,
)
from core.segmented.health import HealthMonitor
from core.segmented.sim import simulate_segmented

R = euler_to_matrix(np.radians([20.0, -35.0, 80.0]))
T = np.array([1200.0, -300.0, 4500.0])


def test_json_round_trip_and_validation(tmp_path):
    s = SurveyToCamera(R, T, np.diag([1e-8] * 3 + [0.25] * 3), {"source": "test"})
    p = tmp_path / "s.json"
    p.write_text(json.dumps(s.as_json()))
    back = load_survey_to_camera(p)
    np.testing.assert_allclose(back.R, R, atol=1e-15)
    np.testing.assert_allclose(back.apply([[1.0, 2.0, 3.0]])[0], R @ [1.0, 2.0, 3.0] + T)
    obj = s.as_json()
    obj["R"] = (2 * R).tolist()
    p.write_text(json.dumps(obj))
    with pytest.raises(InputError, match="not a rotation"):
        load_survey_to_camera(p)
    p.write_text(json.dumps({"R": R.tolist(), "t": T.tolist()}))
    with pytest.raises(InputError, match='"kind": "survey-to-camera"'):
        load_survey_to_camera(p)


def test_rig_in_another_frame_images_the_same_pixels():
    sim = simulate_segmented(1, duration_s=10.0)
    rig = sim.rig
    P_cam = np.array([[100.0, -50.0, 9000.0], [-400.0, 300.0, 20000.0]])
    P_survey = (P_cam - T) @ R                       # x_cam = R x_survey + T
    moved = rig_in_frame(rig, R, T)
    np.testing.assert_allclose(moved.project(P_survey), rig.project(P_cam), atol=1e-9)
    np.testing.assert_allclose(perturbed_rig(rig, np.zeros(5 * len(rig))).project(P_cam),
                               rig.project(P_cam), atol=1e-12)


def test_from_a_surveyed_flat_target_exact_and_noisy():
    from core.near.sim import near_camera
    cam = near_camera()
    # a flat 600 × 400 mm board of 6 surveyed points, 2.5 m in front of the camera
    board = np.array([[x, y, 0.0] for x in (-300.0, 0.0, 300.0) for y in (-200.0, 200.0)])
    Rb = euler_to_matrix(np.radians([8.0, -12.0, 3.0]))
    X_cam = board @ Rb.T + [50.0, -20.0, 2500.0]
    X_survey = (X_cam - T) @ R
    from core.geometry.camera import normalized_to_pixels
    uv = normalized_to_pixels(cam, X_cam[:, :2] / X_cam[:, 2:])[None].repeat(20, 0)
    names = [f"P{i}" for i in range(6)]
    est = estimate_from_surveyed_target(cam, names, X_survey, uv)
    np.testing.assert_allclose(est.R, R, atol=1e-9)
    np.testing.assert_allclose(est.t, T, atol=1e-6)
    rng = np.random.default_rng(0)
    noisy = uv + rng.normal(0, 0.05, uv.shape)
    est = estimate_from_surveyed_target(cam, names, X_survey, noisy, sigma_px=0.05)
    from scipy.spatial.transform import Rotation
    err = np.r_[Rotation.from_matrix(est.R @ R.T).as_rotvec(), est.t - T]
    assert np.all(np.abs(err) < 4 * np.sqrt(np.diag(est.cov))), (err, np.sqrt(np.diag(est.cov)))
    bent = X_survey.copy()
    bent[0] += 20 * R.T[:, 2]
    with pytest.raises(InputError, match="off their common plane"):
        estimate_from_surveyed_target(cam, names, bent, uv)


def test_health_monitor_faults_under_half():
    m = HealthMonitor("near", window=50, min_epochs=10)
    m.add([True] * 5)
    assert not m.health().fault                      # too few epochs to judge
    m.add([False] * 10)
    h = m.health()
    assert h.fault and h.solved == 5 and h.expected == 15 and "LED ids" in h.cause
    m.add([True] * 50)
    assert not m.health().fault and m.health().expected == 50


def test_health_monitor_is_idle_while_its_ring_is_dark_and_then_never_in_fault():
    """The far segment under the hand-over range (its outer ring off) gets batches with no
    epoch at all: after ``idle_after`` of them it is idle — no fault, whatever its last
    lit epochs were — and the first lit epoch ends it."""
    m = HealthMonitor("far", window=50, min_epochs=10, idle_after=3)
    m.add([False] * 20)
    assert m.health().fault and not m.health().idle
    m.add([])
    m.add(np.zeros(0, bool))
    assert not m.health().idle                       # two dark batches: not yet
    m.add([])
    h = m.health()
    assert h.idle and not h.fault and h.cause == "" and h.as_dict()["idle"]
    m.add([False])                                   # lit again, still failing: the fault is back
    assert m.health().fault and not m.health().idle
    for _ in range(60):                              # a full window never resets idle counting
        m.add([True])
    for _ in range(3):
        m.add([])
    assert m.health().idle
