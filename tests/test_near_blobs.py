"""LED centroids on simulated images, blob rejection, ring identification."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from core.near.blobs import BlobParams, detect_blobs, detect_frame, identify_ring
from core.near.sim import render_spots, simulate_near


def test_centroid_rms_error_on_simulated_led_images_is_below_005_px():
    sim = simulate_near(2, frames_per_distance=50, n_images=16)
    b = detect_blobs(sim.images)
    errs = []
    for i, f in enumerate(sim.image_frames):
        sel = b.frame == i
        ring = identify_ring(np.stack([b.u[sel], b.v[sel]], -1))
        errs.append(ring - sim.uv_true[f])
    errs = np.array(errs)
    assert np.all(np.isfinite(errs))  # every LED found and named correctly (err ≪ 1 px)
    rms = np.sqrt(np.mean(errs ** 2))
    assert rms <= 0.05, rms
    assert np.max(np.abs(errs)) < 0.25


def test_exact_spot_without_noise_gives_its_centre():
    c = np.array([[100.37, 50.81], [300.5, 200.02]])
    img = render_spots((300, 400), c, np.array([1.5, 2.5]), np.array([200.0, 150.0]),
                       background=10, noise=0.0, rng=np.random.default_rng(0))
    b = detect_frame(img)
    got = b[np.argsort(b[:, 0]), :2]
    # quantisation to 8 bits is the only error left
    np.testing.assert_allclose(got, c, atol=0.01)


def test_wrong_size_and_shape_are_rejected():
    rng = np.random.default_rng(1)
    img = render_spots((240, 320), np.array([[60.2, 60.7]]), np.array([1.4]), np.array([180.0]),
                       noise=1.0, rng=rng)
    img[150:154, 20:120] = 200      # a streak (reflection along an edge)
    img[10, 300] = 255              # a hot pixel
    img[180:235, 200:260] = 220     # a large bright patch (more than max_area)
    b = detect_frame(img, BlobParams(max_area=2000))
    assert len(b) == 1
    np.testing.assert_allclose(b[0, :2], [60.2, 60.7], atol=0.05)


def test_ring_identified_by_geometry_among_extra_blobs():
    ring = np.array([[700.0, 360.0], [640.0, 420.0], [580.0, 360.0], [640.0, 300.0]])
    ang = np.radians(20)  # rolled by 20°
    c = ring.mean(0)
    Rz = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    rolled = (ring - c) @ Rz.T + c
    extra = np.array([[100.0, 80.0], [1200.0, 650.0]])
    uv = np.concatenate([extra[:1], rolled[[2, 0, 3, 1]], extra[1:]])
    np.testing.assert_allclose(identify_ring(uv), rolled)
    assert np.all(np.isnan(identify_ring(uv[:3])))


def test_ring_identified_from_the_previous_frame_while_tracking():
    prev = np.array([[700.0, 360.0], [640.0, 420.0], [580.0, 360.0], [640.0, 300.0]])
    # rolled by 60°: geometry alone would rename the LEDs, the previous frame does not
    # (the step between frames is small)
    now = prev + np.array([3.0, -2.0])
    uv = now[[3, 1, 0, 2]]
    np.testing.assert_allclose(identify_ring(uv, previous=prev), now)
    far = prev + 100.0
    got = identify_ring(far[[1, 0, 2, 3]], previous=prev)   # jump beyond the gate → geometry
    np.testing.assert_allclose(got, far)


def test_spots_at_the_borders_of_an_odd_sized_image_are_found():
    c = np.array([[1.8, 2.2], [154.6, 121.1], [3.0, 120.4], [155.2, 3.3], [77.7, 61.2]])
    img = render_spots((123, 157), c, np.full(5, 1.0), np.full(5, 200.0), background=10,
                       noise=0.0, rng=np.random.default_rng(0))
    b = detect_frame(img, BlobParams(margin=1))
    assert len(b) == 5
    got = b[np.lexsort((b[:, 1], b[:, 0])), :2]
    want = c[np.lexsort((c[:, 1], c[:, 0]))]
    # spots within 2 px of the border lose part of their tails (a bias of a few tenths of
    # a pixel), but they are found; the interior spot is exact
    np.testing.assert_allclose(got, want, atol=0.3)
    inner = np.argmin(np.hypot(got[:, 0] - 77.7, got[:, 1] - 61.2))
    np.testing.assert_allclose(got[inner], [77.7, 61.2], atol=0.01)


def test_16_bit_and_float_images():
    c = np.array([[50.3, 40.6]])
    img8 = render_spots((96, 128), c, np.array([1.6]), np.array([200.0]), background=10,
                        noise=0.0, rng=np.random.default_rng(0))
    for img in (img8.astype(np.uint16) * 16, img8.astype(np.float32) / 255.0 * 4000.0):
        b = detect_frame(img)
        assert len(b) == 1
        np.testing.assert_allclose(b[0, :2], c[0], atol=0.01)


def test_inner_ring_picked_among_both_rings_by_prediction_from_the_far_pose():
    # at the hand-over both rings are lit: 8 blobs, two squares; the inner LEDs'
    # positions predicted from the far segment's pose (a few px off) name them
    from core.geometry.camera import project
    from core.geometry.rotation import euler_to_matrix
    from core.near.pnp import ring_target
    from core.near.sim import near_camera
    from core.segmented.sim import outer_target
    cam = near_camera()
    R = euler_to_matrix(np.radians([[5.0, -3.0, 8.0]]))
    t = np.array([[60.0, -40.0, 4800.0]])
    inner = project(cam, R, t, ring_target(280.0).points)[0]
    outer = project(cam, R, t, outer_target().points)[0]
    blobs = np.concatenate([outer, inner])[[4, 0, 7, 1, 5, 2, 6, 3]]
    R_far = euler_to_matrix(np.radians([[5.4, -2.5, 8.3]]))   # far pose: ~0.5° and 10 mm off
    t_far = t + [[6.0, -4.0, 10.0]]
    predicted = project(cam, R_far, t_far, ring_target(280.0).points)[0]
    np.testing.assert_allclose(identify_ring(blobs, previous=predicted, gate_px=10.0), inner)


@settings(max_examples=300)
@given(st.integers(1, 80), st.integers(1, 80), st.sampled_from([np.uint8, np.uint16]),
       st.sampled_from([1, 2, 17, 255, 4095, 65535]), st.integers(0, 2 ** 32 - 1))
def test_background_from_histograms_is_the_sorting_median_exactly(h, w, dtype, top, seed):
    """The integer path of the background (medians from histograms) gives exactly what
    np.median of the float32 grid gives: odd and even grids, one level, the full range."""
    from core.near.blobs import _background

    top = min(top, np.iinfo(dtype).max)
    img = np.random.default_rng(seed).integers(0, top + 1, (h, w)).astype(dtype)
    s = img[::7, ::7].astype(np.float32)
    med = float(np.median(s))
    assert _background(img) == (med, 1.4826 * float(np.median(np.abs(s - med))))


@settings(max_examples=300)
@given(st.integers(2, 14), st.integers(2, 14), st.floats(0.2, 0.95), st.integers(0, 2 ** 32 - 1))
def test_elongation_is_that_of_the_pixels_covariance(h, w, fill, seed):
    from core.near.blobs import _elongation

    m = np.random.default_rng(seed).random((h, w)) < fill
    ys, xs = np.nonzero(m)
    if xs.size < 3:
        return
    ev = np.linalg.eigvalsh(np.cov(np.stack([xs, ys]).astype(float)))
    e = _elongation(m)
    if ev[0] > 1e-9 * ev[1]:
        assert abs(e - np.sqrt(ev[1] / ev[0])) <= 1e-9 * e
    else:                                    # collinear pixels: a line, never a spot
        assert e > 1e4


def test_elongation_of_a_line_and_a_disc():
    from core.near.blobs import _elongation

    yy, xx = np.mgrid[-6:7, -6:7]
    assert abs(_elongation(xx ** 2 + yy ** 2 <= 25) - 1.0) < 1e-12
    assert _elongation(np.eye(8, dtype=bool)) == np.inf and _elongation(np.ones((1, 9), bool)) == np.inf
