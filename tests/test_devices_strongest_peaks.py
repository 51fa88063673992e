"""The strongest peak per peak-mode frame, one vectorised pass per batch (issue 13):
the same rows as ``np.argmax`` per frame (the first of equal amplitudes), NaN for frames
without peaks, the peak counts."""

import numpy as np

from devices.base import strongest_peaks


def test_same_as_argmax_per_frame():
    rng = np.random.default_rng(0)
    for _ in range(200):
        datas = []
        for _ in range(rng.integers(0, 40)):
            k = int(rng.choice([0, 1, 1, 1, 2, 3]))
            d = np.column_stack([rng.uniform(0, 2048, k), rng.integers(0, 4, k).astype(float),
                                 rng.uniform(1, 5, k)])       # amplitudes with ties
            datas.append(d)
        best, n = strongest_peaks(datas)
        assert best.shape == (len(datas), 3) and list(n) == [len(d) for d in datas]
        for i, d in enumerate(datas):
            if len(d):
                assert np.array_equal(best[i], d[np.argmax(d[:, 1])])
            else:
                assert np.all(np.isnan(best[i]))


def test_single_peaks_and_empty_batches():
    one = [np.array([[10.5, 100.0, 2.0]]), np.array([[3.0, 7.0, 1.0]])]
    best, n = strongest_peaks(one)
    assert np.array_equal(best, np.vstack(one)) and list(n) == [1, 1]
    best, n = strongest_peaks([np.empty((0, 3))] * 3)
    assert best.shape == (3, 3) and np.all(np.isnan(best)) and list(n) == [0, 0, 0]
    best, n = strongest_peaks([])
    assert best.shape == (0, 3) and len(n) == 0
