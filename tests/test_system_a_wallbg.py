"""The learned wall of a System A camera (core.system_a.wallbg.StaticWall): what it
averages, and when its full-frame model is made (issue 13: at every learning frame it
was the tracker's start-up cost at 100 fps)."""

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from core.system_a.spots import SpotTracker
from core.system_a.wallbg import StaticWall, squares_to_boxes

H, W = 96, 128
SPOTS = np.array([[30.0, 40.0], [90.0, 60.0]])
R = 6


def _frames(n, seed=0):
    rng = np.random.default_rng(seed)
    wall = rng.uniform(60, 160, (H, W))
    return [np.clip(wall + rng.normal(0, 3, (H, W)), 0, 255).astype(np.uint8) for _ in range(n)]


def _reference_model(w: StaticWall):
    """The model as written plainly (np.where over whole frames)."""
    ok = w.count >= w.n_min
    B = np.where(ok, w.sum / np.maximum(w.count, 1), 0).astype(np.float32)
    small, sig = (max(W // 8, 1), max(H // 8, 1)), w.smooth_px / 8
    num = cv2.GaussianBlur(cv2.resize(B, small, interpolation=cv2.INTER_AREA), (0, 0), sig)
    den = cv2.GaussianBlur(cv2.resize(ok.astype(np.float32), small,
                                      interpolation=cv2.INTER_AREA), (0, 0), sig)
    light = np.maximum(cv2.resize(num / np.maximum(den, 1e-3), (W, H),
                                  interpolation=cv2.INTER_LINEAR), 1e-6)
    return B, np.where(ok, B / light, 1).astype(np.float32), light, ok


def test_the_wall_is_the_average_of_the_frames_away_from_the_spots():
    frames = _frames(16)
    w = StaticWall((H, W))
    for f in frames:
        w.learn(f, SPOTS, R)
    w._update()
    mean = np.mean(np.stack(frames).astype(np.float64), axis=0)
    far = np.ones((H, W), bool)
    for u, v in SPOTS:
        far[int(v) - R - 1:int(v) + R + 2, int(u) - R - 1:int(u) + R + 2] = False
    np.testing.assert_allclose(w._B[far], mean[far], rtol=1e-5)
    assert np.all(w.count[far] == 16)
    assert len(w.boxes) == 2                  # the squares the spots covered, still learning


def test_the_model_is_made_when_its_frames_grow_by_half_and_at_the_last_whole_frame():
    frames = _frames(20)
    w = StaticWall((H, W), n_learn=16, n_min=6)
    z = np.zeros((11, 11), np.float32)
    made = []
    for f in frames:
        w.learn(f, SPOTS, R)
        before = w._model_frames
        w.correct(z, 60, 10)                  # the tracker corrects a window every frame
        if w._model_frames != before:
            made.append(w._model_frames)
    assert made == [6, 9, 14, 16]             # not 6, 7, 8, …, 16: 4 full passes, not 11
    # at the last whole frame the model is exactly the one made from all of them
    B, F, light, ok = _reference_model(w)
    assert np.array_equal(w._B, B) and np.array_equal(w._F, F)
    assert np.array_equal(w._light, light) and np.array_equal(w._ok, ok)


def test_a_model_made_in_place_equals_the_plain_formula():
    w = StaticWall((H, W))
    for f in _frames(9, seed=3):
        w.learn(f, SPOTS, R)
    w._dirty = True
    w._update()
    B, F, light, ok = _reference_model(w)
    assert w._B.dtype == np.float32 and w._F.dtype == np.float32
    assert np.array_equal(w._B, B) and np.array_equal(w._F, F) and np.array_equal(w._light, light)


def _cc_boxes(mask):
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return sorted((int(y), int(y + h), int(x), int(x + w)) for x, y, w, h, _ in stats[1:n])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 40), st.integers(1, 9), st.integers(0, 50),
                          st.integers(1, 9)), min_size=0, max_size=12))
def test_the_boxes_of_the_squares_are_the_connected_components_bounding_boxes(rects):
    # the union of the squares as a pixel mask, labelled by OpenCV (8-connectivity),
    # against the groups of touching rectangles — edge, corner, overlap, or apart
    squares = [(v, v + h, u, u + w) for v, h, u, w in rects]
    mask = np.zeros((60, 70), bool)
    for v0, v1, u0, u1 in squares:
        mask[v0:v1, u0:u1] = True
    assert sorted(squares_to_boxes(squares)) == _cc_boxes(mask)


def test_the_boxes_after_learning_are_those_of_the_pixels_still_short_of_samples():
    rng = np.random.default_rng(5)
    w = StaticWall((H, W))
    for f in _frames(16, seed=2):
        w.learn(f, SPOTS + rng.normal(0, 4, SPOTS.shape), R)
    assert sorted(w.boxes) == _cc_boxes(w.count < w.n_learn)


def test_a_tracker_told_the_image_size_has_its_wall_before_the_first_frame():
    tr = SpotTracker({1: (30.0, 40.0)}, shape=(H, W))
    assert tr.wall is not None and tr.wall.shape == (H, W) and tr.wall.frames == 0
    # a camera that sends another size: the unused wall is built again for it
    vv, uu = np.mgrid[:80, :100]
    spot = 90 * np.exp(-((uu - 31.2) ** 2 + (vv - 40.6) ** 2) / (2 * 2.5 ** 2))
    f = (70 + np.random.default_rng(1).normal(0, 2, (80, 100)) + spot).astype(np.uint8)
    det = tr.update(f)
    assert np.allclose(det.uv[0], (31.2, 40.6), atol=0.2)
    assert tr.wall.shape == (80, 100) and tr.wall.frames == 1
