"""Sub-pixel peaks of line-CCD signals."""

from __future__ import annotations

import numpy as np
import pytest

from core.far.peaks import ESTIMATORS, find_peaks, saturation_level, simulate_lines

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
    assert saturation_level(s) == 4095.0
    pk = find_peaks(s)
    assert np.array_equal(pk.saturated, np.arange(200) % 2 == 1)
    err = pk.u - u
    assert np.sqrt(np.mean(err[pk.saturated] ** 2)) < 0.1   # the flanks still fix it
    assert saturation_level(s.astype(float)) is None


def test_float_and_integer_input_agree():
    u, s = usual_signals(50, seed=6)
    a, b = find_peaks(s), find_peaks(s.astype(np.float32))
    assert np.allclose(a.u, b.u, atol=1e-4)
