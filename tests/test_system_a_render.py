"""The wall-image renderer: spots where the truth says, marks fixed, levels per bit depth."""

import numpy as np
import pytest

from core.system_a.render import (
    WallLook,
    WallMarks,
    WallRenderer,
    beam_spots,
    covariance,
    wall_marks,
)
from core.system_a.sim import BeamsRigConfig, simulate_beams


@pytest.fixture(scope="module")
def sim():
    return simulate_beams(0, BeamsRigConfig(n_samples=40))


@pytest.mark.parametrize("bits", [8, 12, 16])
def test_levels_and_dtype(sim, bits):
    r = WallRenderer(sim.walls[0].camera, wall_marks(sim.walls[0]), WallLook(bits=bits, n_noise=2))
    tr = beam_spots(sim, 0)
    f = r.render(0, tr.uv[0], tr.cov[0], tr.peak[0])
    assert f.dtype == (np.uint8 if bits == 8 else np.uint16)
    assert f.shape == (1024, 1280)
    fs = (1 << bits) - 1
    assert f.max() == fs                       # the first beam's spot saturates
    assert 0.1 * fs < np.median(f) < 0.4 * fs  # a wall, not black


def test_spot_centre_is_the_truth():
    """On a flat noiseless wall the intensity-weighted centroid of (frame − wall) is the
    given centre (the drawn Gaussian is exactly centred there)."""
    look = WallLook(bits=16, texture=0, blotches=0, lighting=0, read_noise=0, full_well=1e30,
                    n_noise=1)
    r = WallRenderer(None, None, look, image_size=(200, 160))
    rng = np.random.default_rng(3)
    for _ in range(20):
        c = rng.uniform([60, 50], [140, 110])
        S = covariance(rng.uniform(2, 4), rng.uniform(1.5, 2), rng.uniform(0, np.pi))
        f = r.render(0, [c], [S], [0.5]).astype(float) - r.bank[0]
        v, u = np.mgrid[:160, :200]
        cu, cv = (f * u).sum() / f.sum(), (f * v).sum() / f.sum()
        # rounding to integer DN is the only error: ≤ 1e-4 px at this amplitude
        assert abs(cu - c[0]) < 2e-4 and abs(cv - c[1]) < 2e-4
        # and the second moments are the covariance (the patch holds ±4.5σ)
        C = np.cov(np.stack([u.ravel(), v.ravel()]), aweights=f.ravel(), bias=True)
        assert np.allclose(C, S, rtol=0.01, atol=0.02)


def test_blocked_beam_is_not_drawn_and_marks_are_fixed(sim):
    r = WallRenderer(sim.walls[1].camera, wall_marks(sim.walls[1]), WallLook(n_noise=3))
    tr = beam_spots(sim, 1)
    a = r.render(5, tr.uv[5], tr.cov[5], [np.nan, np.nan])
    assert np.array_equal(a, r.bank[5 % 3])           # nothing drawn
    marks = np.round(wall_marks(sim.walls[1]).features).astype(int)
    wall = r.wall
    # every feature mark is a local bump of the fixed wall, dimmer than the spots
    for u, v in marks:
        assert wall[v, u] > np.median(wall[v - 8:v + 9, u - 8:u + 9]) + 0.2 * 255
    b = r.render(6, tr.uv[6], tr.cov[6], tr.peak[6])
    u, v = np.round(tr.uv[6, 1]).astype(int)
    assert b[v, u] > wall[v, u] + 0.5 * 255


def test_spots_are_elliptical_and_turn(sim):
    tr = beam_spots(sim, 0)
    ev = np.linalg.eigvalsh(tr.cov)
    sig = np.sqrt(ev)
    assert np.all((sig > 1.8) & (sig < 4.2))
    assert np.all(sig[..., 1] / sig[..., 0] > 1.3)
    ang = 0.5 * np.arctan2(2 * tr.cov[:, 0, 0, 1], tr.cov[:, 0, 0, 0] - tr.cov[:, 0, 1, 1])
    assert np.ptp(ang) > 0.02   # the orientation follows the attitude


def test_marks_only():
    r = WallRenderer(None, WallMarks(np.array([[50.0, 40.0]])), WallLook(n_noise=1),
                     image_size=(100, 80))
    assert r.wall[40, 50] > r.wall[40, 60] + 50


@pytest.mark.parametrize("slots", [6, 5])
def test_rendering_over_what_a_slot_holds_gives_the_same_frames_bit_for_bit(sim, slots):
    """A ring of slots (6: a multiple of the bank's 3, so each slot holds one bank frame
    and only the last spots' rectangles are restored; 5: not, so the whole frame is
    copied) gives every frame exactly as a fresh copy would, a blocked beam included."""
    w = sim.walls[0]
    look = WallLook(n_noise=3)
    fresh = WallRenderer(w.camera, wall_marks(w), look, seed=4)
    ring_r = WallRenderer(w.camera, wall_marks(w), look, seed=4)
    tr = beam_spots(sim, 0)
    ring = np.zeros((slots,) + fresh.bank.shape[1:], fresh.bank.dtype)
    held: dict[int, tuple] = {}
    restored = 0
    for k in range(20):
        peak = tr.peak[k].copy()
        if k == 9:
            peak[1] = np.nan                          # beam 2 blocked in this frame
        want = fresh.render(k, tr.uv[k], tr.cov[k], peak)
        h = held.get(k % slots)
        restored += h is not None and h[0] == k % look.n_noise
        got = ring_r.render(k, tr.uv[k], tr.cov[k], peak, out=ring[k % slots], held=h)
        held[k % slots] = ring_r.drawn
        assert np.shares_memory(got, ring[k % slots])
        assert np.array_equal(got, want), k
        assert len(ring_r.drawn[1]) == (1 if k == 9 else 2)
    assert restored == (20 - slots if slots % look.n_noise == 0 else 0)
    # a rebuilt bank (new renderer) is never taken for what the slot holds
    other = WallRenderer(w.camera, wall_marks(w), look, seed=5)
    k = 20
    got = other.render(k, tr.uv[k], tr.cov[k], tr.peak[k], out=ring[k % slots],
                       held=held[k % slots])
    assert np.array_equal(got, WallRenderer(w.camera, wall_marks(w), look, seed=5).render(
        k, tr.uv[k], tr.cov[k], tr.peak[k]))
