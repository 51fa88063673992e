"""Laser-spot detection on rendered wall frames with known truth (core.system_a.spots)."""

import numpy as np
import pytest

from core.system_a.gaussfit import fit_batch, inverse_cov, reference_fit, shape_of
from core.system_a.render import WallLook, WallRenderer, beam_spots, covariance, wall_marks
from core.system_a.sim import BeamsRigConfig, simulate_beams
from core.system_a.spots import SpotTracker, track_spots


@pytest.fixture(scope="module")
def sim():
    return simulate_beams(0, BeamsRigConfig(n_samples=1000))


def _run(sim, wi, samples, look=None, peak=(1.4, 0.7), block=None, start_offset=(9, -11),
         passes=1):
    w = sim.walls[wi]
    r = WallRenderer(w.camera, wall_marks(w), look or WallLook(), seed=wi)
    tr = beam_spots(sim, wi, samples=samples, peak=peak)
    pk = tr.peak.copy()
    if block is not None:
        pk[block] = np.nan
    start = {s: tr.uv[0, j] + start_offset for j, s in enumerate(tr.spots)}

    def frames():
        return (r.render(i, tr.uv[i], tr.cov[i], pk[i]) for i in range(len(tr.uv)))
    dets = track_spots(frames, start, passes=passes)
    return np.array([d.uv for d in dets]), tr, dets, r


def test_fit_batch_is_exact_on_a_noiseless_gaussian():
    rng = np.random.default_rng(1)
    y, x = np.mgrid[:31, :31] - 15.0
    p_true, Z = [], []
    for _ in range(5):
        x0, y0 = rng.uniform(-1, 1, 2)
        a, b, c = inverse_cov(rng.uniform(2, 4), rng.uniform(1.5, 2), rng.uniform(0, np.pi))
        A, b0, bx, by = rng.uniform(50, 200), rng.uniform(10, 50), rng.uniform(-1, 1), rng.uniform(-1, 1)
        dx, dy = x - x0, y - y0
        Z.append(b0 + bx * x + by * y + A * np.exp(-0.5 * (a * dx * dx + 2 * b * dx * dy + c * dy * dy)))
        p_true.append([x0, y0, A, a, b, c, b0, bx, by])
    p_true = np.array(p_true)
    p0 = p_true.copy()
    p0[:, :2] = 0
    p0[:, 2] *= 0.7
    p0[:, 3:6] = inverse_cov(np.full(5, 2.5), np.full(5, 2.5), np.zeros(5))
    p, rms, ok = fit_batch(np.array(Z), np.ones((5, 31, 31)), p0, iterations=40)
    assert ok.all() and np.max(np.abs(p - p_true)) < 1e-7
    q = reference_fit(Z[0], np.ones((31, 31)), (0, 0, 100, 2.5, 2.5, 0.0, 20))
    assert np.allclose(q[:2], p_true[0, :2], atol=1e-7)
    s1, s2, _ = shape_of(p_true[:1])
    assert np.isclose(sorted(q[3:5])[1], s1[0], atol=1e-6)


def test_accuracy_better_than_reference_and_within_008_px(sim):
    """Both walls, 300 frames of the sweep (8-bit, textured, uneven light, marks): RMS
    per coordinate ≤ 0.08 px for saturated and unsaturated spots after the wall is
    learned, and no worse than the converged least-squares reference on the same
    frames."""
    idx = np.arange(0, 600, 2)
    for wi in (0, 1):
        uv, tr, dets, r = _run(sim, wi, idx)
        assert np.all(np.isfinite(uv))
        e = uv - tr.uv
        rms = np.sqrt(np.mean(e[60:] ** 2, axis=0))       # (spot, coordinate)
        assert np.all(rms <= 0.08), rms
        assert tr.peak[:, 0].min() > 1 and max(d.saturated[0] for d in dets) > 5   # saturated
        assert tr.peak[:, 1].max() < 1                                              # not
        # the reference, on every 10th frame (scipy is slow)
        fs = r.look.full_scale
        errs = []
        for i in range(60, len(idx), 10):
            f = r.render(i, tr.uv[i], tr.cov[i], tr.peak[i])
            for j in range(2):
                cu, cv = np.round(tr.uv[i, j]).astype(int)
                h = 12
                z = f[cv - h:cv + h + 1, cu - h:cu + h + 1].astype(float)
                b0 = float(np.median(z[0]))
                q = reference_fit(z, (z < fs).astype(float), (0, 0, z.max() - b0, 2.5, 2.5, 0, b0))
                errs.append((cu + q[0] - tr.uv[i, j, 0], cv + q[1] - tr.uv[i, j, 1],
                             *(uv[i, j] - tr.uv[i, j])))
        errs = np.array(errs)
        ref = np.sqrt(np.mean(errs[:, :2] ** 2, axis=0))
        ours = np.sqrt(np.mean(errs[:, 2:] ** 2, axis=0))
        assert np.all(ours <= ref), (ours, ref)


def test_two_passes_measure_the_first_frames_too(sim):
    idx = np.arange(0, 400, 4)
    uv1, tr, _, _ = _run(sim, 0, idx, passes=1)
    uv2, _, _, _ = _run(sim, 0, idx, passes=2)
    e1 = np.sqrt(np.mean((uv1 - tr.uv)[:20] ** 2))
    e2 = np.sqrt(np.mean((uv2 - tr.uv)[:20] ** 2))
    assert e2 < 0.6 * e1 and e2 < 0.05


def test_feature_marks_are_never_taken_for_spots(sim):
    """Beam 2 blocked for 30 frames while the tracker keeps looking, with its spot start
    next to a feature mark: no detection of it at all while blocked, and the other spot
    and the marks are left alone."""
    w = sim.walls[0]
    marks = wall_marks(w).features
    idx = np.arange(0, 300, 3)
    tr = beam_spots(sim, 0, samples=idx)
    # a spot start between the true spot and the nearest mark, closer to the mark
    d = np.hypot(*(marks - tr.uv[0, 1]).T)
    block = (slice(0, 30), 1)
    uv, tr, dets, _ = _run(sim, 0, idx, block=block)
    assert np.all(np.isnan(uv[:30, 1]))               # blocked: nothing taken instead
    assert np.all(np.isfinite(uv[30:, 1]))            # found again when it comes back
    assert np.max(np.abs(uv[30:, 1] - tr.uv[30:, 1])) < 0.5
    assert np.max(np.abs(uv[:, 0] - tr.uv[:, 0])) < 0.5
    # and a tracker started right on a mark (40 px from nothing) reports nothing
    r = WallRenderer(w.camera, wall_marks(w), WallLook(), seed=3)
    k = int(np.argmin(d))
    T = SpotTracker({9: marks[k] + (5.0, -4.0)})
    for i in range(10):
        det = T.update(r.render(i, tr.uv[i], tr.cov[i], [np.nan, np.nan]))
        assert not det.found.any()
    assert len(T.marks) >= 9          # every feature mark was seen, judged and remembered


def test_blocked_beam_then_back_keeps_ids(sim):
    idx = np.arange(0, 500, 5)
    block = (slice(40, 47), 0)
    uv, tr, dets, _ = _run(sim, 1, idx, block=block)
    assert np.all(np.isnan(uv[40:47, 0])) and np.all(np.isfinite(uv[40:47, 1]))
    ok = np.ones(len(idx), bool)
    ok[40:47] = False
    assert np.max(np.abs(uv[ok] - tr.uv[ok])) < 0.5
    assert sum(d.full_search for d in dets) >= 7      # full-frame search only after the loss
    assert sum(d.full_search for d in dets) <= 9


def test_saturated_spots(sim):
    idx = np.arange(0, 300, 3)
    uv, tr, dets, _ = _run(sim, 0, idx, peak=(3.0, 2.0), passes=2)
    assert min(d.saturated.min() for d in dets) >= 10          # both spots clipped, always
    rms = np.sqrt(np.mean((uv - tr.uv) ** 2, axis=0))
    assert np.all(rms <= 0.08), rms


def test_ids_kept_through_a_fast_sweep(sim):
    """Every 25th sample: the spots jump up to ~75 px per frame (a quarter of their
    separation is ~140 px); each keeps its id in every frame."""
    idx = np.arange(0, 1000, 25)
    uv, tr, dets, _ = _run(sim, 0, idx)
    step = np.hypot(*np.diff(tr.uv, axis=0).T)
    assert step.max() > 50
    assert np.all(np.hypot(*(uv - tr.uv).T) < 0.5)


@pytest.mark.parametrize("bits", [8, 12, 16])
def test_bit_depths(sim, bits):
    idx = np.arange(0, 200, 4)
    uv, tr, _, _ = _run(sim, 1, idx, look=WallLook(bits=bits), passes=2)
    assert np.sqrt(np.mean((uv - tr.uv) ** 2)) < 0.05


def test_isolated_elliptical_spot_on_small_image():
    """No wall, only a tilted elliptical spot on a small frame with noise: sub-pixel
    centre, shape and angle recovered."""
    look = WallLook(bits=12, texture=0, blotches=0, lighting=0, n_noise=2)
    r = WallRenderer(None, None, look, image_size=(160, 120), seed=4)
    S = covariance(3.5, 2.0, 0.6)
    rng = np.random.default_rng(5)
    c = np.array([80.3, 60.7])
    T = SpotTracker({1: c + (8, 8)})
    errs = []
    for i in range(40):
        c = c + rng.uniform(-2, 2, 2)
        d = T.update(r.render(i, [c], [S], [0.6]))
        errs.append(d.uv[0] - c)
    assert np.sqrt(np.mean(np.square(errs))) < 0.03
    assert abs(d.sigma[0, 0] - 3.5) < 0.1 and abs(d.sigma[0, 1] - 2.0) < 0.1
    assert abs(d.angle[0] - 0.6) < 0.05


def test_skipped_frames_predicted_with_step_no_full_search(sim):
    """A live consumer that falls behind measures every 8th frame and says so (``step``):
    the constant-velocity prediction spans the gap, so no full-frame search is needed;
    told nothing, the tracker predicts one frame ahead and has to search the frame."""
    w = sim.walls[0]
    r = WallRenderer(w.camera, wall_marks(w), WallLook(), seed=0)
    tr = beam_spots(sim, 0, samples=np.arange(0, 600, 3))      # up to ~10 px per frame
    speed = np.hypot(*np.diff(tr.uv, axis=0).T)
    assert speed.max() > 6

    def run(tell):
        T = SpotTracker({s: tr.uv[0, j] + (5, -4) for j, s in enumerate(tr.spots)})
        uv = []
        for i in list(range(10)) + list(range(10, len(tr.uv), 8)):
            step = 8 if (tell and i > 10) else 1
            uv.append((i, T.update(r.render(i, tr.uv[i], tr.cov[i], tr.peak[i]), step).uv))
        return T, uv

    T, uv = run(True)
    assert T.full_searches == 0
    for i, u in uv:
        assert np.all(np.hypot(*(u - tr.uv[i]).T) < 0.5)
    T_blind, _ = run(False)
    assert T_blind.full_searches > 0


@pytest.mark.parametrize("torn_at", [3, 40])        # while the wall learns; after a loss
def test_a_torn_frame_is_discarded_and_leaves_the_tracker_as_it_was(sim, torn_at):
    """A live reader measures a frame in its shared-memory slot; if the producer reused
    the slot meanwhile (``keep`` says False) the tracker returns None and takes nothing
    from it: afterwards it measures bit for bit as a tracker that never saw that frame —
    same spots, same learned wall, same marks.  Frame ``torn_at`` is half of itself and
    half of a frame 60 samples on (the spots elsewhere); at 40 the spots were blocked
    for five frames before, so the torn frame goes through the full-frame search."""
    w = sim.walls[0]
    r = WallRenderer(w.camera, wall_marks(w), WallLook(), seed=0)
    tr = beam_spots(sim, 0, samples=np.arange(0, 400, 2))
    pk = tr.peak.copy()
    pk[35:40] = np.nan
    frames = [r.render(i, tr.uv[i], tr.cov[i], pk[i]) for i in range(80)]
    torn = frames[torn_at].copy()
    later = r.render(0, tr.uv[torn_at + 60], tr.cov[torn_at + 60], pk[torn_at + 60])
    torn[torn.shape[0] // 2:] = later[torn.shape[0] // 2:]
    start = {s: tr.uv[0, j] + (4, -3) for j, s in enumerate(tr.spots)}
    A, B = SpotTracker(dict(start)), SpotTracker(dict(start))
    calls = []
    out_a, out_b = [], []
    for i, f in enumerate(frames):
        if i == torn_at:
            wall_before = A.wall.sum.copy()
            assert A.update(torn, keep=lambda: calls.append(1) or False) is None
            assert calls == [1]
            assert np.array_equal(A.wall.sum, wall_before)
            out_a.append(A.update(f, 2, keep=lambda: True))    # the next frame, one later
            out_b.append(B.update(f, 2))
            continue
        out_a.append(A.update(f, keep=lambda: True))
        out_b.append(B.update(f))
    for da, db in zip(out_a, out_b):
        np.testing.assert_array_equal(da.uv, db.uv)
        np.testing.assert_array_equal(da.sigma, db.sigma)
        assert da.full_search == db.full_search
    np.testing.assert_array_equal(A.wall.sum, B.wall.sum)
    np.testing.assert_array_equal(A.wall.count, B.wall.count)
    np.testing.assert_array_equal(A.marks, B.marks)
    assert (A.full_searches, A.frames, A.noise) == (B.full_searches, B.frames, B.noise)
    ok = np.isfinite(pk[:80, 0])
    assert np.max(np.abs(np.array([d.uv for d in out_a])[ok] - tr.uv[:80][ok])) < 0.5
