"""The look every live plot of the application shares (dashboard and device panels), and
the cheap way to keep live curves on screen (:class:`LiveCurves`, :class:`Follow`).

Issue 13 measured ≈ 25 ms of the GUI's CPU per dashboard frame; most of it went to
pen width 1.5 (Qt's wide-line path: drawn segment by segment, 7× the cost of a 1-px
line), to pyqtgraph's auto range (every item's bounds recomputed at each ``setData``,
the axes' tick labels regenerated at every frame, and a second paint per frame because
the range is applied while painting) and to curves holding more points than the plot
has pixels.  Live curves are therefore 1 px wide, thinned to the plot's width, and
their ranges follow the data in steps.
"""

from __future__ import annotations

import contextlib

import numpy as np
import pyqtgraph as pg
from PySide6.QtGui import QFontMetrics
from PySide6.QtWidgets import QApplication


def plot_widget(title: str, left: str, bottom: str = "time since start (s)"
                ) -> tuple[pg.PlotWidget, pg.PlotItem]:
    """A white plot with its title, axis labels (the unit is in the label, so the axes get no
    SI prefix: no "ks" after 1000 s, no "+1.7e9") and a light grid; returns widget and item."""
    w = pg.PlotWidget()
    w.setBackground("w")
    p = w.getPlotItem()
    p.setTitle(title, color="#222", size="11pt")
    p.setLabel("left", left)
    p.setLabel("bottom", bottom)
    for side in ("left", "bottom"):
        p.getAxis(side).enableAutoSIPrefix(False)
    steady_axes(p)
    p.showGrid(x=True, y=True, alpha=0.25)
    return w, p


def steady_axes(p: pg.PlotItem) -> None:
    """The value axes of ``p`` widen for a longer tick label and never narrow again.

    pyqtgraph narrows an axis by default when its labels get 10 px shorter: on a live
    plot whose range follows the data ("0.5" ↔ "0.25") the width changed back and forth,
    and every change re-laid the plot out and painted it a second time in the same
    frame — the longest GUI-thread stalls of issue 13 (a frame's paints twice over)."""
    for side in ("left", "right"):
        ax = p.getAxis(side)
        ax.setStyle(autoReduceTextSpace=False)
        # room for the usual labels from the start ("-0000.00"): the first data then do
        # not widen the axes, each width change re-laid a plot out and painted it again —
        # all of them at once in the first frames after Start (a GUI-thread stall)
        font = ax.style.get("tickFont") or QApplication.font()
        ax.textWidth = max(ax.textWidth, QFontMetrics(font).horizontalAdvance(LABEL_ROOM))
        ax._updateWidth()


# ---------------------------------------------------------------------- live curves
#: the time axis of a live plot moves in steps of about this fraction of its span
#: (its tick labels are redrawn when it moves, not at every display frame)
X_STEP_FRACTION = 1 / 25
#: a live time axis spans at least this (s): while the data's span grew from nothing its
#: step changed every few frames, and every change re-laid out and re-lettered each
#: plot's axes — 80–100 ms GUI-thread stalls in the first second after Start (issue 13)
MIN_X_SPAN_S = 10.0
#: the y range leaves this much room (fraction of the data's span) above and below
Y_PAD = 0.12
#: the tick label a value axis has room for before any data (see steady_axes)
LABEL_ROOM = "-0000.00"


def nice_step(span: float, fraction: float = X_STEP_FRACTION) -> float:
    """1, 2 or 5 × 10^k, the smallest not under ``span * fraction`` (> 0)."""
    want = max(float(span) * fraction, 1e-9)
    e = 10.0 ** np.floor(np.log10(want))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * e >= want * (1 - 1e-12):
            return m * e
    return 10.0 * e                                         # pragma: no cover


class Follow:
    """One axis of one or more (linked) view boxes following the data, set by the
    application instead of pyqtgraph's auto range.

    pyqtgraph's auto range recomputes every item's bounds on every ``setData`` and
    moves the view by a hair at every frame, which redraws the axes' tick labels and
    paints the plot twice (the range is applied while painting, which asks for another
    paint).  Here the range changes only when the data leave it (or shrink well inside
    it): the time axis in steps (:func:`nice_step`), the value axis with some room.

    Zooming or panning an axis with the mouse stops the following (of that axis); the
    plot's "A" button or its menu's "auto" turns it back on."""

    def __init__(self, views, axis: int):
        self.views = list(views)
        self.axis = axis
        self.on = True
        self.shown: tuple[float, float] | None = None
        for vb in self.views:
            vb.enableAutoRange(axis=axis, enable=False)
            vb.sigRangeChangedManually.connect(self._manual)

    def _manual(self, mask) -> None:
        if mask[self.axis]:
            self.on = False

    def active(self) -> bool:
        for vb in self.views:
            if vb.state["autoRange"][self.axis]:        # "A" pressed, or the menu's auto
                vb.enableAutoRange(axis=self.axis, enable=False)
                self.on, self.shown = True, None
        return self.on

    def set(self, lo: float, hi: float, alone: bool = False) -> bool:
        """Show ``[lo, hi]`` (when following and it is not shown already).  Linked views
        follow the first one at once unless ``alone``: then only the first view moves
        and each of the others when :meth:`place` is called for it."""
        if not self.active() or self.shown == (lo, hi):
            return False
        self._set_range(self.views[0], lo, hi, alone)
        self.shown = (lo, hi)
        return True

    def place(self, vb) -> None:
        """Give ``vb`` (one of the views) the range shown by the first one, the others
        left where they are (a frame drawn a plot at a time, see Dashboard.refresh).

        A view linked to the first gets it the way pyqtgraph's link does (views one
        above the other lined up on screen: the same time at the same x however wide
        their axes), so following alone looks as following linked did."""
        if not self.on or self.shown is None:
            return
        first = self.views[0]
        if vb.linkedView(self.axis) is first:
            vb.linkedViewChanged(first, self.axis)   # blocks first's echo itself
            return
        lo, hi = self.shown
        if tuple(vb.viewRange()[self.axis]) != (lo, hi):
            self._set_range(vb, lo, hi, True)

    def _set_range(self, vb, lo: float, hi: float, alone: bool) -> None:
        """``vb``'s range on this axis, the other views left alone when ``alone``."""
        with self._unlinked(vb, alone):
            if self.axis == 0:
                vb.setXRange(lo, hi, padding=0)
            else:
                vb.setYRange(lo, hi, padding=0)

    @contextlib.contextmanager
    def _unlinked(self, vb, alone: bool):
        """The other views ignore ``vb``'s change meanwhile (pyqtgraph's linked views
        copy each other's range at once, in both directions) when ``alone``."""
        others = [v for v in self.views if v is not vb] if alone else []
        for v in others:
            v.blockLink(True)
        try:
            yield
        finally:
            for v in others:
                v.blockLink(False)

    def follow_x(self, lo: float, hi: float, alone: bool = False) -> bool:
        """A time axis: ``[lo, hi]`` widened to whole steps, and to at least
        :data:`MIN_X_SPAN_S`."""
        if not (np.isfinite(lo) and np.isfinite(hi)):
            return False
        hi = max(hi, np.floor(lo) + MIN_X_SPAN_S)    # [0, 10] from 0.3 s on, as preset
        step = nice_step(max(hi - lo, 1e-3))
        a, b = np.floor(lo / step) * step, np.ceil(hi / step) * step
        if b <= a:
            b = a + step
        return self.set(float(a), float(b), alone)

    def follow_y(self, lo: float, hi: float) -> bool:
        """A value axis: kept while it holds ``[lo, hi]`` and is under twice what they
        need; else ``[lo, hi]`` with :data:`Y_PAD` of room."""
        if not (np.isfinite(lo) and np.isfinite(hi)):
            return False
        span = hi - lo
        if span <= 0:
            span = max(abs(hi) * 1e-3, 1e-9)
        need = span * (1 + 2 * Y_PAD)
        if self.shown is not None and self.on:
            r0, r1 = self.shown
            if r0 <= lo and hi <= r1 and (r1 - r0) <= 2 * need:
                return False
        pad = (need - (hi - lo)) / 2
        return self.set(float(lo - pad), float(hi + pad))


class LiveCurve(pg.PlotCurveItem):
    """A curve whose data bounds come with its data (:meth:`set_live`): pyqtgraph
    recomputed them (NaN-aware min and max of both axes, under a warnings guard) after
    every ``setData`` when Qt asked for the bounding rectangle."""

    _live_bounds: tuple | None = None

    def set_live(self, x, y, bounds, **kw) -> None:
        self._live_bounds = bounds
        self.setData(x, y, **kw)

    def dataBounds(self, ax, frac=1.0, orthoRange=None):      # noqa: N802 - pyqtgraph's
        b = self._live_bounds
        if b is not None and frac >= 1.0 and orthoRange is None:
            return b[ax]
        return super().dataBounds(ax, frac, orthoRange)


def live_curve(plot: pg.PlotItem, pen, name: str | None = None) -> LiveCurve:
    """A bare curve on ``plot`` (not the ``PlotDataItem`` that ``plot.plot`` makes:
    its data set layer cost more per ``setData`` than the curve itself, for transforms
    a live plot does not use)."""
    c = LiveCurve(pen=pen, name=name, connect="finite")
    plot.addItem(c)
    return c


class LiveCurves:
    """The curves of live plots sharing one time axis (x-linked view boxes).

    :meth:`draw` hands a curve its data thinned to the plot's width in pixels
    (:func:`app.livedata.minmax_decimate` on the visible time range: the extremes of
    every pixel column stay) with the cheapest drawing path (no finite check when
    there is no gap); :meth:`follow` sets the time range from the data and each view
    box's value range from its curves (:class:`Follow`).  No per-frame auto range."""

    def __init__(self, x_views):
        self.x = Follow(x_views, 0)
        self.master = self.x.views[0]
        self.y: dict[int, Follow] = {}
        self._extent: dict[int, tuple] = {}      # id(curve) -> (vb, lo, hi)
        self.drawn_x: tuple | None = None        # (x0, x1, ncols) the curves were thinned for

    def add_view(self, vb) -> None:
        if id(vb) not in self.y:
            self.y[id(vb)] = Follow([vb], 1)

    def view_x(self) -> tuple[float, float, int]:
        """The visible time range and the plots' width in pixels."""
        (x0, x1), _ = self.master.viewRange()
        ncols = int(self.master.width()) or 1000
        return float(x0), float(x1), max(ncols, 50)

    def draw(self, curve, vb, x: np.ndarray, y: np.ndarray) -> None:
        from app.livedata import minmax_decimate
        x0, x1, ncols = self.drawn_x or self.view_x()
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        if len(x) > 2 * ncols:                     # only what is visible, ± one sample
            i0 = max(int(np.searchsorted(x, x0, "left")) - 1, 0)
            i1 = min(int(np.searchsorted(x, x1, "right")) + 1, len(x))
            x, y = x[i0:i1], y[i0:i1]
            x, y = minmax_decimate(x, y, ncols, x0, x1)
        fin = np.isfinite(y)
        everywhere = bool(fin.all())
        if len(y) and (everywhere or fin.any()):
            yf = y if everywhere else y[fin]
            lo, hi = float(np.min(yf)), float(np.max(yf))
            self._extent[id(curve)] = (id(vb), lo, hi)
            xb = (float(np.nanmin(x)), float(np.nanmax(x)))
            bounds = (xb, (lo, hi))
        else:
            self._extent.pop(id(curve), None)
            bounds = ((None, None), (None, None))
        kw = {"connect": "all", "skipFiniteCheck": True} if everywhere else {"connect": "finite"}
        if isinstance(curve, LiveCurve):
            curve.set_live(x, y, bounds, **kw)
        else:
            curve.setData(x, y, **kw)

    def clear(self, curve) -> None:
        if isinstance(curve, LiveCurve):
            curve.set_live([], [], None)
        else:
            curve.setData([], [])
        self._extent.pop(id(curve), None)

    def follow(self, t_lo: float, t_hi: float, alone: bool = False) -> bool:
        """Set the time range from the data's ``[t_lo, t_hi]``; True when the visible
        time range or the width changed since the curves were drawn (draw them all).

        ``alone``: only the first (master) view moves now, each other view when
        :meth:`place` is called for it — a frame drawn one plot at a time."""
        if np.isfinite(t_lo) and np.isfinite(t_hi):
            if self.x.follow_x(t_lo, t_hi, alone):
                self.apply([self.master] if alone else None)
        now = self.view_x()
        changed = now != self.drawn_x
        self.drawn_x = now
        return changed

    def place(self, views) -> None:
        """The time range :meth:`follow` set (``alone``) given to ``views`` now."""
        for vb in views:
            if vb is not self.master and any(vb is v for v in self.x.views):
                self.x.place(vb)
        self.apply(views)

    def fit_y(self, views=None) -> None:
        """Each view box's value range from the extents of its curves (of ``views``
        only, when given)."""
        per: dict[int, list] = {}
        for vbid, lo, hi in self._extent.values():
            per.setdefault(vbid, []).append((lo, hi))
        only = None if views is None else {id(v) for v in views}
        moved = False
        for vbid, f in self.y.items():
            if only is not None and vbid not in only:
                continue
            if vbid in per:
                lo = min(a for a, _ in per[vbid])
                hi = max(b for _, b in per[vbid])
                moved |= f.follow_y(lo, hi)
        if moved:
            self.apply(views)

    def apply(self, views=None) -> None:
        """Give every view box its new range's transform now, before the paint.

        pyqtgraph defers it to the paint (``ViewBox.prepareForPaint``): the transform
        then changes while the scene is painted, which asks for a second paint — every
        plot painted twice in the frame its range moved (10 paints instead of 5 on the
        dashboard's time steps)."""
        for vb in self._views() if views is None else views:
            vb.updateMatrix()

    def _views(self):
        seen = {id(v): v for v in self.x.views}
        for f in self.y.values():
            for v in f.views:
                seen.setdefault(id(v), v)
        return seen.values()
