"""Live-plot buffers and running statistics (numpy only, no Qt).

:class:`RingBuffer` is a preallocated ring of rows that hands out its newest rows
as one *contiguous view* without copying (every row is written twice, at ``i`` and
``i + capacity``); nothing is concatenated per sample (PITFALLS.md, pyqtgraph).  A
plot gets :meth:`RingBuffer.snapshot` (one copy per display refresh, not per sample),
never the view itself: pyqtgraph keeps the arrays it is given and the next
``extend`` would rewrite them under it (see :meth:`RingBuffer.snapshot`).

:func:`break_gaps` inserts a NaN row where time jumps by more than a gap, so that a
curve drawn with ``connect="finite"`` is not joined across a segment change.

:func:`minmax_decimate` thins a curve to what a plot ``ncols`` pixels wide can show: per
pixel column the smallest and the largest sample (both, in time order, so a spike of
one sample stays on screen), gap rows kept, nothing when the curve is already short.
A wide live plot draws at most ≈ 2 points per pixel whatever the ring holds.

:class:`RunningStats` keeps, per axis, the count, sum, sum of squares and the largest
|value| since the last reset, updated a batch at a time (NaN entries skipped), so the
dashboard's mean, 1σ and max|e| cost O(axes) to show however long the run.
"""

from __future__ import annotations

import numpy as np


class RingBuffer:
    """The newest ``capacity`` rows of ``ncols`` float64 columns."""

    def __init__(self, capacity: int, ncols: int):
        if capacity < 1 or ncols < 1:
            raise ValueError("capacity and ncols must be at least 1")
        self.capacity = int(capacity)
        self.buf = np.full((2 * self.capacity, ncols), np.nan)
        self.head = 0          # next write position in [0, capacity)
        self.n = 0
        self.total = 0         # rows ever appended

    def extend(self, rows) -> None:
        """Append rows ``(k, ncols)`` (or one row ``(ncols,)``), vectorised."""
        rows = np.asarray(rows, float)
        if rows.ndim == 1:
            rows = rows[None, :]
        k = len(rows)
        if k == 0:
            return
        self.total += k
        cap = self.capacity
        if k > cap:
            rows = rows[-cap:]
            k = cap
        idx = (self.head + np.arange(k)) % cap
        self.buf[idx] = rows
        self.buf[idx + cap] = rows
        self.head = (self.head + k) % cap
        self.n = min(self.n + k, cap)

    def view(self) -> np.ndarray:
        """The rows in time order, oldest first: a view (do not keep it across extends)."""
        start = (self.head - self.n) % self.capacity
        return self.buf[start:start + self.n]

    def snapshot(self) -> np.ndarray:
        """The rows in time order, oldest first, as a *copy* the caller may keep.

        This is what a plot gets: pyqtgraph keeps the arrays handed to ``setData`` and
        reads them again whenever it repaints (and when it clips to the view or
        downsamples).  Once the ring is full every :meth:`extend` writes *inside* the
        window that :meth:`view` returned, so a kept view turns into a sequence whose
        newest rows sit at its start: time no longer increases and the curve is drawn as
        criss-cross lines, a vertical stroke or nothing (``searchsorted`` on unsorted
        x).  Before the ring fills the writes land beyond the view, which is why the
        plots were right for the first ``capacity`` rows only.
        """
        return self.view().copy()

    def last(self) -> np.ndarray | None:
        return None if self.n == 0 else self.buf[(self.head - 1) % self.capacity]

    def clear(self) -> None:
        self.buf[:] = np.nan
        self.head = self.n = self.total = 0


def break_gaps(rows: np.ndarray, gap_s: float, tcol: int = 0) -> np.ndarray:
    """``rows`` in time order (column ``tcol``; a stable sort when they are not: the two
    segments' pipelines deliver with different delays, so a ring can hold a later far
    sample before an earlier near one, and a curve drawn in arrival order ran back across
    the plot) with a row of NaN values (time kept, so the time column stays sorted) after
    every step in time larger than ``gap_s``."""
    if len(rows) < 2:
        return rows
    if np.any(np.diff(rows[:, tcol]) < 0):
        rows = rows[np.argsort(rows[:, tcol], kind="stable")]
    jump = np.flatnonzero(np.diff(rows[:, tcol]) > gap_s) + 1
    if not len(jump):
        return rows
    filler = np.full((len(jump), rows.shape[1]), np.nan)
    filler[:, tcol] = rows[jump - 1, tcol]
    return np.insert(rows, jump, filler, axis=0)


def minmax_decimate(x, y, ncols: int, x0: float | None = None, x1: float | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The min/max envelope of the curve ``(x, y)`` over ``ncols`` columns of
    ``[x0, x1]`` (default: the range of ``x``); ``x`` sorted (non-decreasing).

    Per column and per finite run (the samples between two non-finite ``y`` rows, the
    gaps of :func:`break_gaps`), the first sample holding the column's smallest ``y``
    and the first holding its largest, in time order; every non-finite row is kept
    where it was, so a curve drawn with ``connect="finite"`` keeps its gaps.  Every
    returned point is one of the input's.  Samples outside ``[x0, x1]`` fall in the
    first / last column.  A curve of at most ``2 * ncols`` points is returned as it is
    (the same arrays).  Vectorised: O(n), no Python per sample.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    n = len(x)
    if y.shape != x.shape or x.ndim != 1:
        raise ValueError(f"x and y must be 1-d arrays of one length, got {x.shape} and {y.shape}")
    ncols = int(ncols)
    if ncols < 1:
        raise ValueError(f"ncols must be at least 1, got {ncols}")
    if n <= 2 * ncols:
        return x, y
    fx = np.isfinite(x)
    if x0 is None or x1 is None:
        if not fx.any():
            return x, y
        lo, hi = float(x[fx][0]), float(x[fx][-1])
        x0 = lo if x0 is None else x0
        x1 = hi if x1 is None else x1
    gap = ~(np.isfinite(y) & fx)
    width = (float(x1) - float(x0)) / ncols
    if not width > 0:
        width = 1.0
    with np.errstate(invalid="ignore"):
        col = np.clip(np.floor((np.where(fx, x, x0) - x0) / width), 0, ncols - 1)
    # a new group at every column change and around every gap row (a gap row is a
    # group of its own)
    new = np.ones(n, bool)
    new[1:] = (col[1:] != col[:-1]) | gap[1:] | gap[:-1]
    starts = np.flatnonzero(new)
    gid = np.cumsum(new) - 1

    def first_where(hit: np.ndarray) -> np.ndarray:
        cand = np.flatnonzero(hit)
        g = gid[cand]
        keep = np.ones(len(cand), bool)
        keep[1:] = g[1:] != g[:-1]
        return cand[keep]

    ylo = np.where(gap, np.inf, y)        # a gap group's "min" and "max" is its gap row
    yhi = np.where(gap, -np.inf, y)
    imin = first_where(ylo == np.minimum.reduceat(ylo, starts)[gid])
    imax = first_where(yhi == np.maximum.reduceat(yhi, starts)[gid])
    keep = np.zeros(n, bool)              # in time order; a lone sample once
    keep[imin] = True
    keep[imax] = True
    return x[keep], y[keep]


class RunningStats:
    """Per-axis count, mean, 1σ (population) and max |x| of everything added since reset."""

    def __init__(self, naxes: int):
        self.naxes = naxes
        self.reset()

    def reset(self) -> None:
        self.n = np.zeros(self.naxes, np.int64)
        self.s = np.zeros(self.naxes)
        self.ss = np.zeros(self.naxes)
        self.mx = np.full(self.naxes, np.nan)

    def add(self, rows) -> None:
        x = np.asarray(rows, float).reshape(-1, self.naxes)
        if not len(x):
            return
        ok = np.isfinite(x)
        z = np.where(ok, x, 0.0)
        self.n += ok.sum(0)
        self.s += z.sum(0)
        self.ss += (z * z).sum(0)
        m = np.where(ok, np.abs(x), -np.inf).max(0)
        self.mx = np.where(m > -np.inf, np.fmax(self.mx, m), self.mx)

    @property
    def mean(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n > 0, self.s / self.n, np.nan)

    @property
    def std(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            m = self.mean
            var = np.where(self.n > 0, self.ss / self.n - m * m, np.nan)
        return np.sqrt(np.maximum(var, 0.0))
