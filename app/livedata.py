"""Live-plot buffers and running statistics (numpy only, no Qt).

:class:`RingBuffer` is a preallocated ring of rows that hands out its newest rows
as one *contiguous view* without copying (every row is written twice, at ``i`` and
``i + capacity``); nothing is concatenated per sample (PITFALLS.md, pyqtgraph).  A
plot gets :meth:`RingBuffer.snapshot` (one copy per display refresh, not per sample),
never the view itself: pyqtgraph keeps the arrays it is given and the next
``extend`` would rewrite them under it (see :meth:`RingBuffer.snapshot`).

:func:`break_gaps` inserts a NaN row where time jumps by more than a gap, so that a
curve drawn with ``connect="finite"`` is not joined across a segment change.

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
