"""app.livedata.minmax_decimate: a live curve thinned to the plot's pixel columns keeps,
per column and per run between gaps, the column's smallest and largest sample, every
gap row, and the time order (issue 13: the dashboard draws ≈ 2 points per pixel).

The reference below walks the samples one by one (the definition); the function under
test is vectorised."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.livedata import break_gaps, minmax_decimate


def _groups(x, y, ncols, x0, x1):
    """(column, run) groups of the finite samples, by walking them: {key: [indices]},
    and the indices of the gap rows."""
    width = (x1 - x0) / ncols
    groups: dict[tuple[int, int], list[int]] = {}
    gaps, run = [], 0
    for i, (a, b) in enumerate(zip(x, y)):
        if not (np.isfinite(a) and np.isfinite(b)):
            gaps.append(i)
            run += 1
            continue
        c = int(min(max(np.floor((a - x0) / width), 0), ncols - 1))
        groups.setdefault((run, c), []).append(i)
    return groups, gaps


def _check(x, y, ncols, x0=None, x1=None):
    xd, yd = minmax_decimate(x, y, ncols, x0, x1)
    if len(x) <= 2 * ncols:                    # short: the curve as it is
        assert xd is not None and np.array_equal(xd, x, equal_nan=True)
        assert np.array_equal(yd, y, equal_nan=True)
        return xd, yd
    fx = np.isfinite(x)
    x0 = x[fx][0] if x0 is None else x0
    x1 = x[fx][-1] if x1 is None else x1
    if not x1 > x0:
        x1 = x0 + ncols                        # the function's width 1 for an empty span
    groups, gaps = _groups(x, y, ncols, x0, x1)
    # the definition: per group the first sample with its smallest and the first with its
    # largest value, every gap row, in input order
    want = set(gaps)
    for members in groups.values():
        vals = y[members]
        want.add(members[int(np.argmin(vals))])
        want.add(members[int(np.argmax(vals))])
    idx = sorted(want)
    assert np.array_equal(xd, x[idx], equal_nan=True)
    assert np.array_equal(yd, y[idx], equal_nan=True)
    # hence: the envelope of each group is on the curve, the gaps stay, time stays sorted
    assert int(np.sum(~np.isfinite(yd))) == len(gaps)
    assert np.all(np.diff(xd[np.isfinite(xd)]) >= 0)
    assert len(xd) <= 2 * len(groups) + len(gaps)
    return xd, yd


@st.composite
def curves(draw):
    n = draw(st.integers(1, 400))
    steps = draw(st.lists(st.floats(0, 5, allow_nan=False), min_size=n, max_size=n))
    x = np.cumsum(steps) + draw(st.floats(-1e3, 1e3))
    y = np.array(draw(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=n,
                               max_size=n)))
    holes = draw(st.lists(st.integers(0, n - 1), max_size=5))
    y[holes] = np.nan                          # gap rows (break_gaps' NaN rows)
    ncols = draw(st.integers(1, 60))
    return x, y, ncols


@settings(max_examples=300)
@given(curves())
def test_envelope_holds_every_columns_extremes(c):
    x, y, ncols = c
    _check(x, y, ncols)


@settings(max_examples=150)
@given(curves(), st.floats(-0.4, 0.4), st.floats(0.6, 1.4))
def test_envelope_on_a_given_view_range(c, a, b):
    """The plot's visible range rather than the data's: samples outside fall in the
    first / last column (the caller clips to the view ± one sample)."""
    x, y, ncols = c
    span = max(float(x[-1] - x[0]), 1.0)
    _check(x, y, ncols, float(x[0] + a * span), float(x[0] + b * span))


def test_a_one_sample_spike_stays_on_screen():
    x = np.linspace(0, 100, 100_000)
    y = np.sin(x)
    y[54_321] = 50.0
    y[12_345] = -50.0
    xd, yd = _check(x, y, 500)
    assert len(xd) <= 1000
    assert 50.0 in yd and -50.0 in yd
    assert xd[np.argmax(yd)] == x[54_321]


def test_gaps_of_break_gaps_survive_and_time_stays_sorted():
    t = np.concatenate([np.arange(0, 30, 0.01), np.arange(70, 100, 0.01)])
    rows = np.column_stack([t, np.cos(t)])
    b = break_gaps(rows, 1.0)
    xd, yd = _check(b[:, 0], b[:, 1], 300)
    assert np.isnan(yd).sum() == 1 and np.all(np.diff(xd) >= 0)
    joined = np.isfinite(yd[:-1]) & np.isfinite(yd[1:])      # the segments drawn
    assert np.all(np.diff(xd)[joined] <= 1.0)  # none across the 40 s gap


def test_short_curves_are_untouched_and_bad_arguments_named():
    x, y = np.arange(10.0), np.arange(10.0) ** 2
    xd, yd = minmax_decimate(x, y, 5)
    assert xd is x and yd is y
    with pytest.raises(ValueError, match="ncols"):
        minmax_decimate(x, y, 0)
    with pytest.raises(ValueError, match="one length"):
        minmax_decimate(x, y[:-1], 3)
