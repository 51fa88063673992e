"""The wizard's click refinement (core.system_a.gaussfit.fit_mark via app.wallimage.
refine_click) against known mark centres: exact blobs, neighbours and a dark line in the
window, and the realistic wall the wall-camera twin renders."""

import numpy as np

from app.wallimage import refine_centroid, refine_click
from core.system_a.gaussfit import fit_mark


def _blob(shape, u, v, cov, A, plane=(30.0, 0.05, -0.03)):
    H, W = shape
    yy, xx = np.mgrid[:H, :W].astype(float)
    Si = np.linalg.inv(cov)
    dx, dy = xx - u, yy - v
    q = Si[0, 0] * dx * dx + 2 * Si[0, 1] * dx * dy + Si[1, 1] * dy * dy
    return plane[0] + plane[1] * xx + plane[2] * yy + A * np.exp(-0.5 * q)


def test_an_exact_blob_is_found_to_a_hundredth_of_a_pixel_from_a_click_3_px_off():
    rng = np.random.default_rng(5)
    for _ in range(30):
        u, v = rng.uniform(20, 60, 2)
        s1, s2, th = rng.uniform(0.8, 3.0), rng.uniform(0.8, 3.0), rng.uniform(0, np.pi)
        c, s = np.cos(th), np.sin(th)
        cov = np.array([[c, -s], [s, c]]) @ np.diag([s1 ** 2, s2 ** 2]) @ np.array([[c, s], [-s, c]])
        img = _blob((80, 80), u, v, cov, rng.uniform(40, 200))     # on a tilted plane
        du, dv = rng.uniform(-3, 3, 2)
        ru, rv = refine_click(img, u + du, v + dv)
        assert abs(ru - u) < 0.01 and abs(rv - v) < 0.01, (u, v, s1, s2)
        f = fit_mark(img, u + du, v + dv)
        assert f.ok and f.n_rejected == 0
        assert abs(max(f.sigma) - max(s1, s2)) < 0.01


def test_a_neighbouring_dot_and_a_dark_line_in_the_window_are_left_out():
    u, v = 40.3, 39.6
    img = _blob((80, 80), u, v, np.eye(2) * 1.1 ** 2, 60.0)
    img += _blob((80, 80), u + 5.5, v - 3.0, np.eye(2) * 0.9 ** 2, 40.0, plane=(0, 0, 0))
    img[:, 43] *= 0.75                                    # a plumb line 3 px away
    ru, rv = refine_click(img, u - 2, v + 2)
    assert np.hypot(ru - u, rv - v) < 0.02
    assert fit_mark(img, u - 2, v + 2).n_rejected > 0
    cu, cv = refine_centroid(img, u - 2, v + 2)            # what the fit replaced
    assert np.hypot(cu - u, cv - v) > 0.3


def test_blank_wall_keeps_the_click():
    flat = np.full((50, 50), 20, np.uint8)
    assert refine_click(flat, 10.0, 12.0) == (10.0, 12.0)
    assert not fit_mark(flat, 10.0, 12.0).ok


def test_on_the_twins_textured_wall_clicks_refine_within_the_measured_bound_and_calibrate():
    """tools/wallclick_accuracy.py over 20 rigs: 0.05 px RMS per coordinate, check points
    0.29 mm RMS median (the centroid: 0.50 px, 1.87 mm).  One rig here, both walls."""
    from core.system_a.chain import calibrate_wall
    from core.system_a.planecal import Features, parse_lines
    from core.system_a.render import grabbed_frame
    from core.system_a.sim import simulate_beams

    sim = simulate_beams(0)
    rng = np.random.default_rng(1000)
    err, err_c, rms_mm = [], [], []
    for wi, w in enumerate(sim.walls):
        img, truth = grabbed_frame(sim, wi, 0, rng)
        clicks = truth + rng.uniform(-3, 3, truth.shape)
        uv = np.array([refine_click(img, *c) for c in clicks])
        err.append(uv - truth)
        err_c.append(np.array([refine_centroid(img, *c) for c in clicks]) - truth)
        feats = Features(np.asarray(w.feature_ids), uv, w.feature_xy,
                         tuple(parse_lines(s) for s in w.feature_lines))
        cal = calibrate_wall(feats, w.camera.image_size, check=(w.check_uv, w.check_xy))
        rms_mm.append(cal.record["methods"][cal.record["mapping"]]["check"]["rms_mm"])
    e, ec = np.concatenate(err), np.concatenate(err_c)
    assert np.all(np.sqrt(np.mean(e ** 2, 0)) < 0.08)
    assert np.abs(e).max() < 0.3
    assert np.all(np.sqrt(np.mean(ec ** 2, 0)) > 0.3)      # the centroid was not good enough
    assert max(rms_mm) < 0.5                                # paper: check points < 1.5 mm
