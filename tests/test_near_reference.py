"""Tilt-sensor / turntable reference: resampling, zero-offset and lag estimation."""

import numpy as np
import pytest

from core.io.errors import InputError
from core.near.reference import compare, format_comparison, load_reference, resample, tilt_series
from core.near.sim import attitude_profile


def test_resampling_is_exact_for_linear_motion_and_nan_outside():
    t = np.linspace(0, 10, 11)
    ref = tilt_series(t, 0.01 * t, -0.02 * t)
    got = resample(ref, np.array([-1.0, 2.5, 9.75, 11.0]))
    assert np.isnan(got[0]).all() and np.isnan(got[3]).all()
    np.testing.assert_allclose(got[1:3, 0], 0.01 * np.array([2.5, 9.75]))
    np.testing.assert_allclose(got[1:3, 2], -0.02 * np.array([2.5, 9.75]))
    assert np.isnan(got[:, 1]).all()  # a tilt sensor has no yaw


def test_zero_offset_and_lag_are_estimated():
    tm = np.arange(0, 60, 0.05)
    true = attitude_profile(tm)
    tr = np.arange(0.013, 60, 0.02)
    lag = 0.04
    offset = np.radians([0.6, 0.0, -0.4])
    ra = attitude_profile(tr - lag) + offset
    ref = tilt_series(tr, ra[:, 0], ra[:, 2])
    c = compare(tm, true, ref, max_lag=0.2)
    assert abs(c.lag - lag) < 2e-3
    np.testing.assert_allclose(c.offset[[0, 2]], -offset[[0, 2]], atol=np.radians(2e-3))
    assert c.stats["pitch"].max_abs < 0.2 and c.stats["roll"].max_abs < 0.2  # arcmin
    assert c.stats["yaw"].n == 0
    assert "pitch" in format_comparison(c) and "yaw" not in format_comparison(c)


def test_reference_file_checks(tmp_path):
    p = tmp_path / "tilt.csv"
    p.write_text("t,pitch,roll\n0,1,2\n0.1,1.1,2.1\n0.1,1.2,2.2\n")
    with pytest.raises(InputError, match="increase"):
        load_reference(p)
    p.write_text("t,pitch,yaw,roll\n0,1,0,2\n0.1,1.1,0,2.1\n")
    r = load_reference(p)
    assert r.kind == "turntable" and r.axes == (True, True, True)
    with pytest.raises(InputError, match="overlap"):
        compare(np.array([5.0, 6.0]), np.zeros((2, 3)), r)
