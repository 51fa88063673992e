"""Sub-pixel peaks of line-CCD signals."""

from __future__ import annotations

import numpy as np
import pytest

from core.far.peaks import ESTIMATORS, centre_bound, find_peaks, simulate_lines

USUAL = dict(amplitude=(1500.0, 3500.0), width=(1.6, 2.4))   # the simulator's LED


def usual_signals(n, seed=0, **kw):
    rng = np.random.default_rng(seed)
    u = rng.uniform(20, 2027, n)
    s = simulate_lines(u, rng.uniform(*USUAL["amplitude"], n), rng.uniform(*USUAL["width"], n),
                       rng=rng, **kw)
    return u, s


def test_default_estimator_reaches_a_twentieth_of_a_pixel():
    u, s = usual_signals(3000)
    pk = find_peaks(s)
    assert len(pk) == len(u) and not pk.saturated.any()
    err = pk.u - u[pk.frame]
    assert np.sqrt(np.mean(err ** 2)) <= 0.05
    assert abs(err.mean()) < 0.005                   # no bias


def test_estimators_ranked_on_the_usual_led():
    u, s = usual_signals(3000, seed=1)
    rms = {}
    for e in ESTIMATORS:
        pk = find_peaks(s, e)
        rms[e] = np.sqrt(np.mean((pk.u - u[pk.frame]) ** 2))
    assert rms["fit"] < rms["gauss3"] < rms["parabola"]
    assert rms["fit"] < rms["centroid"]


@pytest.mark.parametrize("estimator", ["fit", "gauss3"])
def test_exact_gaussian_gives_the_exact_centre(estimator):
    x = np.arange(2048.0)
    u = np.array([100.0, 333.3, 1024.77, 1999.5])
    s = 50.0 + 1000.0 * np.exp(-0.5 * ((x - u[:, None]) / 2.0) ** 2)
    pk = find_peaks(s, estimator)
    assert np.max(np.abs(pk.u - u)) < 1e-9
    assert np.allclose(pk.amplitude, 1000.0, rtol=1e-3)


def test_frames_without_led_give_no_row_and_order_is_kept():
    rng = np.random.default_rng(3)
    u = np.array([300.0, np.nan, 900.0, np.nan, np.nan, 1500.0])
    s = simulate_lines(u, 2500.0, 2.0, rng=rng)
    pk = find_peaks(s)
    assert list(pk.frame) == [0, 2, 5]
    assert np.allclose(pk.u, u[[0, 2, 5]], atol=0.1)


def test_vectorised_equals_row_by_row():
    u, s = usual_signals(40, seed=4)
    whole = find_peaks(s)
    rows = np.array([find_peaks(s[i]).u[0] for i in range(len(s))])
    assert np.allclose(whole.u, rows, atol=1e-12)


def test_saturated_frames_are_flagged_and_still_located():
    rng = np.random.default_rng(5)
    u = rng.uniform(50, 2000, 200)
    amp = np.where(np.arange(200) % 2 == 0, 2000.0, 9000.0)   # odd frames clip at 4095
    s = simulate_lines(u, amp, 2.0, rng=rng)
    pk = find_peaks(s)
    assert np.array_equal(pk.saturated, np.arange(200) % 2 == 1)
    err = pk.u - u
    assert np.sqrt(np.mean(err[pk.saturated] ** 2)) < 0.03   # the flanks fix it


def saturated_signals(n, seed, over=(1.2, 6.0), width=(1.6, 2.4), bits=12):
    """LED lines whose peak exceeds the ADC's full scale by the factor ``over``."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(20, 2027, n)
    amp = rng.uniform(*over, n) * (2 ** bits - 1 - 60)
    return u, simulate_lines(u, amp, rng.uniform(*width, n), rng=rng, bits=bits)


@pytest.mark.parametrize("dtype", [np.uint16, np.int32, np.int64, np.float32, np.float64])
def test_saturation_is_read_from_the_signal_in_every_dtype(dtype):
    u, s = saturated_signals(300, seed=8)
    ref = find_peaks(s)
    assert ref.saturated.mean() > 0.95
    got = find_peaks(s.astype(dtype))
    assert np.array_equal(got.frame, ref.frame) and np.array_equal(got.saturated, ref.saturated)
    np.testing.assert_allclose(got.u, ref.u, atol=1e-6, rtol=0)
    # a full scale no ADC table knows (a 12-bit camera clipped at 3000 by its gain)
    s3 = np.minimum(s.astype(np.float64) * 0.7, 3000.0).astype(dtype)
    pk3 = find_peaks(s3)
    assert pk3.saturated.mean() > 0.9
    assert np.sqrt(np.mean((pk3.u - u[pk3.frame])[pk3.saturated] ** 2)) < 0.05


def test_unsaturated_frames_are_not_flagged_in_any_dtype():
    u, s = usual_signals(3000, seed=9)
    for a in (s, s.astype(np.float32)):
        assert not find_peaks(a).saturated.any()


def test_full_scale_option_flags_a_single_clipped_sample():
    x = np.arange(256.0)
    u = np.array([100.2, 150.0])
    s = np.minimum(60 + 4200 * np.exp(-0.5 * ((x - u[:, None]) / 1.0) ** 2), 4095.0)
    s[1] = 60 + 1000 * np.exp(-0.5 * ((x - u[1]) / 1.0) ** 2)
    assert np.sum(s[0] == 4095.0) == 1                       # one clipped sample: no plateau
    assert not find_peaks(s).saturated.any()
    pk = find_peaks(s, full_scale=4095.0)
    assert list(pk.saturated) == [True, False]
    assert np.max(np.abs(pk.u - u)) < 0.01


def test_saturated_peaks_are_fitted_leaving_the_clipped_samples_out():
    """Frames clipped 2–6× over full scale: the fit without the clipped samples sits at
    the Cramér–Rao bound of those samples (0.0129 px at 1 e⁻/count, computed for this
    set in docs/benchmarks.md); the plateau centroid used before gave 0.077 px on them."""
    u, s = saturated_signals(3000, seed=10, over=(2.0, 6.0))
    fit = find_peaks(s)
    assert fit.saturated.all()
    err = fit.u - u[fit.frame]
    assert np.sqrt(np.mean(err ** 2)) < 0.015 and abs(np.mean(err)) < 0.002
    # less shot noise (4 e⁻ per count, 1 count read noise): the 1/100 px regime
    rng = np.random.default_rng(12)
    u2 = rng.uniform(20, 2027, 3000)
    s2 = simulate_lines(u2, rng.uniform(2.0, 6.0, 3000) * 4035, rng.uniform(1.6, 2.4, 3000),
                        gain=4.0, read_noise=1.0, rng=rng)
    pk2 = find_peaks(s2)
    assert pk2.saturated.all()
    assert np.sqrt(np.mean((pk2.u - u2[pk2.frame]) ** 2)) < 0.009


@pytest.mark.parametrize("gain, read_noise", [(1.0, 3.0), (4.0, 1.0)])
def test_heavily_clipped_peaks_reach_the_cramer_rao_bound(gain, read_noise):
    """2–6× over full scale the plateau is wide and the amplitude, extrapolated from the
    flanks, grows like exp(½(plateau/σ)²): the fit must still converge to the bound of
    the unclipped samples (within 5 %; 8 Gauss–Newton steps in ``a`` gave 1.29× at
    4 e⁻/count)."""
    rng = np.random.default_rng(31)
    n = 3000
    u = rng.uniform(20, 2027, n)
    amp = rng.uniform(2.0, 6.0, n) * 4035
    width = rng.uniform(1.6, 2.4, n)
    s = simulate_lines(u, amp, width, gain=gain, read_noise=read_noise, rng=rng)
    pk = find_peaks(s)
    assert pk.saturated.all() and len(pk) == n
    rms = np.sqrt(np.mean((pk.u - u) ** 2))
    bound = np.sqrt(np.mean(centre_bound(u, amp, width, gain, read_noise) ** 2))
    assert 0.95 * bound < rms < 1.05 * bound
