"""Far dashboard samples at a low line rate: every bin holds the whole ring."""

from __future__ import annotations

import numpy as np
import pytest

from app.acquisition import far_samples


def _result(n: int, rate_hz: float, phase: int, t0: float = 1.797e9, jitter_s: float = 0.0):
    rng = np.random.default_rng(phase)
    t = t0 + np.arange(n) / rate_hz + rng.uniform(-jitter_s, jitter_s, n)
    led = np.array([0, 1, 2, 3, -1])[(np.arange(n) + phase) % 5]
    ring = np.array([[30.0, 0, 0], [0, 30.0, 0], [-30.0, 0, 0], [0, -30.0, 0]])
    P = np.where(led[:, None] >= 0, ring[np.maximum(led, 0)] + [0, 0, 20000.0], np.nan)
    return {"t": t, "led": led, "status": np.where(led >= 0, 0, 1),
            "X": P[:, 0], "Y": P[:, 1], "Z": P[:, 2]}


@pytest.mark.parametrize("phase", range(5))
@pytest.mark.parametrize("jitter_s", [0.0, 2e-4])
def test_a_250_hz_call_gives_samples_whatever_the_strobe_phase(phase, jitter_s):
    # 50 frames at 250 Hz = 200 ms: 20 ms bins are one strobe cycle, which a bin edge
    # (device time stamps near 1.8e9 s, jitter) can split; bins of two cycles cannot
    out = far_samples(_result(50, 250.0, phase, jitter_s=jitter_s), None)
    assert len(out) >= 4
    for s in out:
        np.testing.assert_allclose(s["pos"][0], [0, 0, 20000.0], atol=1e-9)


def test_at_2_khz_the_bins_stay_20_ms():
    out = far_samples(_result(400, 2000.0, 0), None)       # 200 ms
    assert len(out) == 10


def test_calls_shorter_than_a_strobe_cycle_still_give_samples():
    """At 250 Hz a 10 ms dispatch holds 2-3 frames: the sampler carries the incomplete
    bin into the next call, so the dashboard gets a sample every two cycles."""
    from app.acquisition import FarSampler
    full = _result(500, 250.0, 2)                     # 2 s
    sampler, out = FarSampler(None), []
    for a in range(0, 500, 3):
        out += sampler({k: v[a:a + 3] for k, v in full.items()})
    assert not far_samples({k: v[:3] for k, v in full.items()}, None)   # one call: none
    assert len(out) >= 45                             # 2 s / 40 ms bins = 50
    t = np.concatenate([s["t"] for s in out])
    assert np.all(np.diff(t) > 0)
    for s in out:
        np.testing.assert_allclose(s["pos"][0], [0, 0, 20000.0], atol=1e-9)
