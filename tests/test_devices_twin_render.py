"""The boards' twin renders cheaply and exactly as before: the window-only line renderer
gives the bytes of the whole-row one (``render_full``), and frames rendered ahead in blocks
are the bytes of frames rendered tick by tick."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from devices import protocol_linecam as P
from devices.scene import LineRenderer
from devices.scene_core import make_scene
from devices.sim_board import FakeLineBoard


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 50))
def test_window_renderer_equals_the_whole_row_renderer(seed, n):
    rng = np.random.default_rng(seed)
    r = LineRenderer(512, seed=seed % 7)
    u = rng.uniform(-40, 560, n)                     # spots off both ends too
    amp = np.where(rng.random(n) < 0.7, rng.uniform(0, 6000, n), 0.0)   # some saturate
    ks = rng.integers(0, 10**6, n)
    a, sa = r.render(u, amp, ks)
    b, sb = r.render_full(u, amp, ks)
    assert a.dtype == b.dtype == np.uint16
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sa, sb)


def test_saturation_is_flagged_like_the_whole_row():
    r = LineRenderer(256, seed=1)
    u = np.array([100.3, 50.0, 3.0])
    amp = np.array([3940.0, 5000.0, 0.0])           # near, over and without the limit
    a, sa = r.render(u, amp, np.arange(3))
    b, sb = r.render_full(u, amp, np.arange(3))
    np.testing.assert_array_equal(sa, sb)
    assert sb[1] and not sb[2]


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(["raw", "peaks"]), st.lists(st.integers(1, 60), min_size=1, max_size=12))
def test_blocks_rendered_ahead_are_the_bytes_of_tick_by_tick_frames(mode, ticks):
    scene = make_scene("core", seed=0, t0=1.7e9 - 30)
    kw = dict(camera="2L", scene=scene, epoch=1.7e9, line_rate_hz=2000, mode=mode, seed=3,
              pixels=256)
    ahead = FakeLineBoard(2, block_s=0.05, **kw)
    tick = FakeLineBoard(2, block_s=0.0, **kw)       # a block per call: as before
    k = 1000
    for n in ticks:
        da, oa = ahead._prepared(k, k + n - 1)
        dt, ot = tick._prepared(k, k + n - 1)
        got = bytes(da[oa[0]:oa[-1]])
        assert got == bytes(dt[ot[0]:ot[-1]])
        assert len(oa) == n + 1
        frames = P.FrameParser().feed(got)
        assert [m.counter for m in frames] == list(range(k, k + n))
        k += n
    ahead.exposure_us = 250                          # a new exposure: a new block from here
    tick.exposure_us = 250
    da, oa = ahead._prepared(k, k + 3)
    dt, ot = tick._prepared(k, k + 3)
    assert bytes(da[oa[0]:oa[-1]]) == bytes(dt[ot[0]:ot[-1]])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 30), st.integers(1, 300))
def test_batch_encoders_equal_joined_single_frames(seed, n, px):
    rng = np.random.default_rng(seed)
    ks = rng.integers(0, 2**33, n)                     # counters wrap at 2^32
    t_us = rng.integers(0, 2**50, n)
    flags = rng.integers(0, 256, n)
    lines = rng.integers(0, 4096, (n, px)).astype(np.uint16)
    assert P.encode_raw_many(3, ks, t_us, lines, flags) == b"".join(
        P.encode_raw(3, int(k), int(t), ln, int(f)) for k, t, ln, f in zip(ks, t_us, lines, flags))
    pk = np.column_stack([rng.uniform(-5, 5000, n), rng.uniform(0, 70000, n),
                          rng.uniform(0, 300, n)])
    has = rng.random(n) < 0.6
    assert P.encode_peaks_many(3, ks, t_us, pk, has, flags) == b"".join(
        P.encode_peaks(3, int(k), int(t), pk[i:i + 1] if has[i] else pk[:0], int(f))
        for i, (k, t, f) in enumerate(zip(ks, t_us, flags)))
