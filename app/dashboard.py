"""Live dashboard: position and attitude against time, their errors, running statistics.

Data come from the bridge (kinds ``sample`` and ``tilt``, see :mod:`app.acquisition`)
into preallocated ring buffers; the main window's display pacer calls
:meth:`Dashboard.refresh` (``sliced``: one plot per turn of the event loop), which hands the curves copies of the rings that changed,
thinned to the plots' width in pixels (min/max per pixel column, gaps kept), with the
ranges following the data in steps (:class:`app.plotstyle.LiveCurves`); nothing is
drawn while the dashboard is not on screen.  Statistics are kept since the last reset: position
error against the truth (simulated rig) in mm, attitude error against the chosen
reference (tilt sensor: pitch and roll; or the simulation's truth) in arcminutes.
"""

from __future__ import annotations

import datetime as _dt
import time

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QFont, QFontMetrics
from PySide6.QtWidgets import (
    QComboBox,
    QGridLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QPushButton,
    QSizePolicy,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.livedata import RingBuffer, RunningStats, break_gaps
from app.plotstyle import LiveCurves, live_curve, plot_widget
from app.qtbridge import Bridge

ARCMIN = 60.0 * 180.0 / np.pi          # rad → arcmin
COLORS = ("#d62728", "#2ca02c", "#1f77b4")   # X/pitch red, Y/yaw green, Z/roll blue
POS_AXES = ("X", "Y", "Z")
ATT_AXES = ("pitch", "yaw", "roll")
REFERENCES = {"tilt": "tilt sensor (pitch, roll)", "truth": "simulation truth (all axes)"}


#: a segment counts as active this long (s) after its last sample reached the GUI (a
#: loaded machine delivers in bursts; 0.5 s made the label flicker to "none")
SEGMENT_HOLD_S = 1.5
#: the statistics table's rows (one column per error)
STAT_ROWS = ("n", "mean", "1σ", "max |e|")
#: a step in time larger than this (s) is not bridged by a curve (segment changes, stops)
GAP_S = 1.0
#: the range and latency read-outs change this often (s), the statistics table this often
NUMBERS_S = 0.25
TABLE_S = 0.5


HEALTH_TIP = ("per segment: epochs solved of those where it should see the target (last 200); "
              "FAULT under the minimum; \"ring off\" while its LED ring is dark (the other "
              "segment's range).\nA device fault (status bar, device panels) comes "
              "first: a board that delivers nothing makes the far segment fail too.")


def _label(label: QLabel, text: str, style: str | None = None) -> None:
    """Set a label's text (and style sheet) only when they change: a style sheet set
    at every display frame re-polishes the widget every time."""
    if label.text() != text:
        label.setText(text)
    if style is not None and label.styleSheet() != style:
        label.setStyleSheet(style)


def _key(entries) -> str:
    """The curves' key as coloured text, ``entries`` = (name, colour, dashed)."""
    return "&nbsp;&nbsp;".join(
        f"<span style='color:{c}'>{'┅' if dashed else '━'}&nbsp;{n}</span>"
        for n, c, dashed in entries)


def set_title(w: pg.PlotWidget, title: str, entries=()) -> None:
    """The plot's title followed by the key of its curves (the key is in the title line,
    never a box over the curves, whatever the plot's size)."""
    key = _key(entries)
    w.getPlotItem().setTitle(f"<span style='color:#222'>{title}</span>"
                             + (f"&nbsp;&nbsp;&nbsp;{key}" if key else ""), size="10pt")
    w.key_entries = list(entries)


def _plot(title: str, ylabel: str, names, colors=COLORS) -> tuple[pg.PlotWidget, list]:
    """A live plot and its curves: 1-px pens (a wider pen takes Qt's slow wide-line
    path), no auto range and no downsampling of pyqtgraph's own (the curves come
    thinned to the plot's width and the ranges are set by :class:`LiveCurves`)."""
    w, p = plot_widget(title, ylabel)
    w.setMinimumHeight(80)
    set_title(w, title, [(n, c, False) for n, c in zip(names, colors)])
    curves = [live_curve(p, pg.mkPen(c, width=1), n) for n, c in zip(names, colors)]
    return w, curves


class Dashboard(QWidget):
    """Live plots, statistics table and the active-segment label."""

    def __init__(self, bridge: Bridge, simulated: bool = True, capacity: int = 6000,
                 parent: QWidget | None = None):
        super().__init__(parent)
        self.simulated = simulated
        # rings: position (t, X, Y, Z, eX, eY, eZ); attitude (t, 3 angles, 3 tilt errors,
        # 3 truth errors); tilt reference (t, pitch, roll)
        self.pos = RingBuffer(capacity, 7)
        self.att = RingBuffer(capacity, 10)
        self.tilt = RingBuffer(capacity, 3)
        self.pos_stats = RunningStats(3)
        self.att_stats = RunningStats(3)
        self.reference = "tilt"
        self.t_origin: float | None = None   # device time (s) at x = 0 of every plot
        self.t_start: float | None = None    # host time of the Start press
        self.last_seen = {"far": -np.inf, "near": -np.inf}
        self.last_range: float | None = None
        self.samples = 0
        self.running = False                 # set by the window at Start / Stop
        self.newest_t: float | None = None
        self.health: dict[str, dict] = {}    # segment -> SegmentHealth.as_dict()
        self._n_refresh = 0
        self._numbers_at = self._table_at = -np.inf   # last update of the labels' numbers
        self._stale: set[str] = set()        # rings with rows the curves do not show yet
        self._pending: list = []             # plots a sliced frame has still to draw
        self._piece_timer = QTimer(self)      # ... the next one at the next turn
        self._piece_timer.setSingleShot(True)
        self._piece_timer.timeout.connect(self._next_piece)
        self._build()
        bridge.on("sample", self.add_sample, self)
        bridge.on("tilt", self.add_tilt, self)
        bridge.on("health", self.add_health, self)

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        top = QHBoxLayout()
        self.segment = QLabel("Active segment: —")
        f = QFont()
        f.setPointSize(13)
        f.setBold(True)
        self.segment.setFont(f)
        # wide enough for the longest segment text: the header does not jump
        self.segment.setMinimumWidth(QFontMetrics(f).horizontalAdvance(
            "Active segment: NEAR — area camera, inner ring") + 8)
        self.range_label = QLabel("range: —")
        self.range_label.setFont(f)
        self.lag_label = QLabel("")
        self.lag_label.setToolTip("age of the newest sample on screen: device time stamp to "
                                  "display (acquisition + pipeline + GUI)")
        top.addWidget(self.segment)
        top.addWidget(self.range_label)
        top.addSpacing(20)
        top.addWidget(self.lag_label)
        top.addStretch(1)
        # a segment that should see the target and solves too little of it (issue 11):
        # the fault and its likely cause, not just a thinning curve
        # one line that never grows the header (at 1024×640 a wrapped fault text became a
        # tall column squeezing the plots): clipped at the right, the whole text in the tooltip
        self.health_label = QLabel("")
        self.health_label.setWordWrap(False)
        self.health_label.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        self.health_label.setToolTip(HEALTH_TIP)
        top.addWidget(self.health_label, 2)
        # the statistics' controls sit with the statistics, under the plots
        stats_bar = QHBoxLayout()
        self.table_note = QLabel("")
        stats_bar.addWidget(self.table_note, 1)
        stats_bar.addWidget(QLabel("attitude reference:"))
        self.ref_combo = QComboBox()
        for k, v in REFERENCES.items():
            if k == "truth" and not self.simulated:
                continue
            self.ref_combo.addItem(v, k)
        self.ref_combo.currentIndexChanged.connect(self._reference_changed)
        stats_bar.addWidget(self.ref_combo)
        self.reset_button = QPushButton("Reset statistics")
        self.reset_button.clicked.connect(self.reset_stats)
        stats_bar.addWidget(self.reset_button)

        grid = QGridLayout()
        self.w_pos, self.c_pos = _plot("Position of the target centre", "X, Y (mm)", POS_AXES)
        # Z (the range, metres to tens of metres) on its own right-hand axis
        pi = self.w_pos.getPlotItem()
        self.vb_z = pg.ViewBox()
        pi.showAxis("right")
        pi.scene().addItem(self.vb_z)
        pi.getAxis("right").linkToView(self.vb_z)
        pi.getAxis("right").setLabel("Z (mm)", color=COLORS[2])
        pi.getAxis("right").enableAutoSIPrefix(False)
        self.vb_z.setXLink(pi)
        pi.removeItem(self.c_pos[2])
        self.vb_z.addItem(self.c_pos[2])
        set_title(self.w_pos, "Position of the target centre",
                  [("X", COLORS[0], False), ("Y", COLORS[1], False),
                   ("Z (right axis)", COLORS[2], False)])
        pi.vb.sigResized.connect(lambda: self.vb_z.setGeometry(pi.vb.sceneBoundingRect()))
        self.w_att, self.c_att = _plot("Attitude", "deg", ATT_AXES)
        dashed = [pg.mkPen(c, width=1, style=Qt.DashLine) for c in (COLORS[0], COLORS[2])]
        self.c_tilt = [live_curve(self.w_att.getPlotItem(), p, f"tilt {n}")
                       for p, n in zip(dashed, ("pitch", "roll"))]
        set_title(self.w_att, "Attitude", [(n, c, False) for n, c in zip(ATT_AXES, COLORS)]
                  + [("tilt pitch", COLORS[0], True), ("tilt roll", COLORS[2], True)])
        # X, Y errors (≈ ±1 mm) and the Z error (≈ ±100 mm) on separate axes
        self.w_perr, c_xy = _plot("Position error X, Y (measured − truth)", "mm", POS_AXES[:2])
        self.w_perr_z, c_z = _plot("Range error Z (measured − truth)", "mm", POS_AXES[2:],
                                   COLORS[2:])
        self.c_perr = c_xy + c_z
        perr = QWidget()
        pl = QVBoxLayout(perr)
        pl.setContentsMargins(0, 0, 0, 0)
        pl.setSpacing(2)
        pl.addWidget(self.w_perr, 3)
        pl.addWidget(self.w_perr_z, 2)
        self.w_aerr, self.c_aerr = _plot("Attitude error (measured − reference)", "arcmin",
                                         ATT_AXES)
        self._aerr_title = ""
        grid.addWidget(self.w_pos, 0, 0)
        grid.addWidget(perr, 0, 1)
        grid.addWidget(self.w_att, 1, 0)
        grid.addWidget(self.w_aerr, 1, 1)
        grid.setRowStretch(0, 1)
        grid.setRowStretch(1, 1)
        self.w_perr.setXLink(self.w_pos)
        # the X, Y error plot sits on the Z error plot: one time label for the pair
        self.w_perr.getPlotItem().setLabel("bottom", "")
        self.w_perr_z.setXLink(self.w_pos)
        self.w_att.setXLink(self.w_pos)
        self.w_aerr.setXLink(self.w_pos)
        for w in (self.w_pos, self.w_perr, self.w_perr_z, self.w_att, self.w_aerr):
            self._time_tooltip(w)
        views = [w.getPlotItem().vb for w in (self.w_pos, self.w_perr, self.w_perr_z,
                                                self.w_att, self.w_aerr)]
        self.live = LiveCurves(views)
        for vb in views + [self.vb_z]:
            self.live.add_view(vb)
        self.live.follow(0.0, 0.0)     # the first time range, laid out before any data

        # one column per error (its unit in the header), one row per statistic: four
        # short rows leave the height to the plots
        self.table = QTableWidget(len(STAT_ROWS), 6)
        self.table.setHorizontalHeaderLabels([f"{a} error (mm)" for a in POS_AXES]
                                             + [f"{a} error (′)" for a in ATT_AXES])
        self.table.setVerticalHeaderLabels(list(STAT_ROWS))
        self.table.setEditTriggers(QTableWidget.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        self.table.verticalHeader().setDefaultSectionSize(20)
        self.table.setVerticalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
        self.table.setFixedHeight(len(STAT_ROWS) * 20
                                  + self.table.horizontalHeader().sizeHint().height() + 4)

        lay = QVBoxLayout(self)
        lay.addLayout(top)
        lay.addLayout(grid, 1)
        lay.addWidget(self.table)
        lay.addLayout(stats_bar)
        self._update_table()                 # "0" and "—" before the first sample

    # ------------------------------------------------------------------ data in (GUI thread)
    def _time_tooltip(self, w: pg.PlotWidget) -> None:
        """Hovering a plot shows the time under the cursor since the start and as UTC."""
        vb = w.getPlotItem().vb

        def moved(pos) -> None:
            if self.t_origin is None or not vb.sceneBoundingRect().contains(pos):
                return
            x = vb.mapSceneToView(pos).x()
            utc = _dt.datetime.fromtimestamp(self.t_origin + x, _dt.timezone.utc)
            w.setToolTip(f"t = {x:.2f} s since start\n{utc:%Y-%m-%d %H:%M:%S.%f}"[:-3] + " UTC")

        w.scene().sigMouseMoved.connect(moved)

    def _rel(self, t: np.ndarray) -> np.ndarray:
        if self.t_origin is None:
            t0 = self.t_start
            # the start of the acquisition when the device clock runs on the host's
            # epoch (the twins, most drivers); otherwise the first sample
            self.t_origin = t0 if t0 is not None and abs(float(t[0]) - t0) < 3600 \
                else float(t[0])
        return t - self.t_origin

    def add_sample(self, s: dict) -> None:
        t = self._rel(np.asarray(s["t"], float))
        pos, perr = np.asarray(s["pos"]), np.asarray(s["pos_err"])
        ok = np.all(np.isfinite(pos), 1)
        if not self.simulated:
            perr = np.zeros_like(perr)
        ok &= np.all(np.isfinite(perr), 1)
        self.pos.extend(np.column_stack([t, pos, perr])[ok])
        if self.simulated:
            self.pos_stats.add(np.asarray(s["pos_err"])[ok])
        att = np.asarray(s["att"])
        et, eu = np.asarray(s["att_err_tilt"]), np.asarray(s["att_err_truth"])
        ok = np.all(np.isfinite(att), 1) & np.isfinite(et[:, 0]) & np.isfinite(et[:, 2])
        if self.simulated:
            ok &= np.all(np.isfinite(eu), 1)
        else:
            eu = np.zeros_like(eu)
        if ok.any():
            self.att.extend(np.column_stack([t, att, et, eu])[ok])
            self.att_stats.add((et if self.reference == "tilt" else eu)[ok] * ARCMIN)
            self._stale.add("att")
        self.last_seen[s["segment"]] = time.monotonic()
        if len(pos):
            self.last_range = float(pos[-1, 2])
        self.samples += len(t)
        self.newest_t = float(np.max(s["t"]))
        self._stale.add("pos")

    def add_tilt(self, d: dict) -> None:
        t = self._rel(np.asarray(d["t"], float))
        self.tilt.extend(np.column_stack([t, d["pitch"], d["roll"]]))
        self._stale.add("tilt")

    def add_health(self, h: dict) -> None:
        """A segment's health (``core.segmented.health.SegmentHealth.as_dict``)."""
        self.health[str(h["segment"])] = dict(h)
        self._show_health()

    def _show_health(self) -> None:
        faults = [h for h in self.health.values() if h.get("fault") and not h.get("idle")]
        if faults:
            text = "; ".join(
                f"{h['segment'].upper()} segment FAULT: "
                f"{100 * h['solved'] / max(h['expected'], 1):.0f} % solved "
                f"({h['solved']} of {h['expected']})"
                + (f" — likely {h['cause']}" if h.get("cause") else "") for h in faults)
            _label(self.health_label, text, "color: #b00020; font-weight: bold")
            tip = text.replace("; ", "\n") + "\n\n" + HEALTH_TIP
        elif self.health:
            # a segment whose ring is dark says so, not the figure of its last lit epochs
            _label(self.health_label, "  ".join(
                f"{k}: ring off" if h.get("idle") else
                f"{k}: {100 * h['solved'] / max(h['expected'], 1):.0f} % solved"
                for k, h in sorted(self.health.items()) if h.get("expected")), "color: #444")
            tip = HEALTH_TIP
        else:
            _label(self.health_label, "")
            tip = HEALTH_TIP
        if self.health_label.toolTip() != tip:
            self.health_label.setToolTip(tip)

    def reset_stats(self) -> None:
        self.pos_stats.reset()
        self.att_stats.reset()
        self._update_table()

    def clear(self, t_start: float | None = None) -> None:
        """Forget everything (a new acquisition started at host time ``t_start``, s)."""
        for r in (self.pos, self.att, self.tilt):
            r.clear()
        self.t_start = t_start
        self.t_origin = None
        self.last_range = None
        self.newest_t = None
        self.samples = 0
        self.last_seen = {"far": -np.inf, "near": -np.inf}
        self.health = {}
        self._show_health()
        self.reset_stats()
        self.live.follow(0.0, 0.0)     # the axes of a new run laid out before its data
        self._stale |= {"pos", "att", "tilt"}

    def _reference_changed(self) -> None:
        self.reference = self.ref_combo.currentData()
        self.att_stats.reset()
        a = self.att.view()
        if len(a):
            self.att_stats.add((a[:, 4:7] if self.reference == "tilt" else a[:, 7:10]) * ARCMIN)
        self._stale.add("att")

    # ------------------------------------------------------------------ display timer
    def active_segment(self) -> str:
        now = time.monotonic()
        recent = [k for k, t in self.last_seen.items() if now - t < SEGMENT_HOLD_S]
        if len(recent) == 2:
            return "hand-over"
        if recent:
            return recent[0]
        return "none"

    def refresh(self, sliced: bool = False) -> None:
        """The display frame: read-outs, then the plots with what changed.

        ``sliced`` (the window's frames): one plot per turn of the event loop — the
        position plot at once, the others from zero-timers — so that input and timers
        are handled between the plots' paints: drawn together, the five paints of a
        frame whose time axis stepped blocked the GUI thread for 50–80 ms on a loaded
        2-core machine (issue 13).  Without, everything is drawn before returning."""
        seg = self.active_segment()
        text = {"far": ("FAR — line CCDs, outer ring", "#1f5fa8"),
                "near": ("NEAR — area camera, inner ring", "#1a7f37"),
                "hand-over": ("HAND-OVER — both rings", "#b35900"),
                "none": ("none (no measurement)", "#777")}[seg]
        _label(self.segment, f"Active segment: {text[0]}", f"color: {text[1]}")
        if not self.running:
            # nothing is measured: no latency counting up, the range marked as the last one
            _label(self.lag_label, "latency — (stopped)", "color: #444")
            _label(self.range_label, "range: —" if self.last_range is None else
                   f"last range Z = {self.last_range / 1000:.2f} m (stopped)")
        elif time.monotonic() - self._numbers_at >= NUMBERS_S:
            # numbers that change at every frame, at a rate one can read (each new text
            # repaints part of the window)
            self._numbers_at = time.monotonic()
            if self.last_range is not None:
                _label(self.range_label, f"range Z = {self.last_range / 1000:.2f} m")
            if self.newest_t is not None and seg != "none":
                lag = time.time() - self.newest_t    # device clocks on the host's epoch only
                _label(self.lag_label, f"latency {lag:.2f} s" if 0 <= lag < 3600 else "",
                       "color: #c62828" if lag > 1.0 else "color: #444")
        if self._stale or self._n_refresh == 0 or self.live.drawn_x != self.live.view_x():
            self._draw(sliced)
        self._n_refresh += 1
        if time.monotonic() - self._table_at >= TABLE_S:
            self._table_at = time.monotonic()
            self._update_table()

    def _draw(self, sliced: bool = False) -> None:
        """Hand the curves what changed since the last frame, thinned to the plots'
        width; the time range follows the data in steps, each value range its curves.
        Nothing while the dashboard is not on screen (drawn when it is shown)."""
        self.finish_frame()                     # what a sliced frame still owes, first
        if not self.isVisible():
            return
        stale, self._stale = self._stale, set()
        p = break_gaps(self.pos.snapshot(), GAP_S)
        a = break_gaps(self.att.snapshot(), GAP_S)
        tl = break_gaps(self.tilt.snapshot(), GAP_S)
        # the time range: from the oldest row of the position ring (every segment's
        # samples are there: once full it covers the least time) to the newest
        # measurement; what the attitude and tilt rings hold before it scrolls off the
        # left edge (in a long run they reach minutes further back and squeezed the
        # position curves into the right fifth of the plots); before any position the
        # attitude's, before any measurement the tilt sensor's
        first = next((r for r in (p, a, tl) if len(r)), None)
        lo = float(first[0, 0]) if first is not None else np.nan
        meas = [r for r in (p, a) if len(r)] or [r for r in (tl,) if len(r)]
        hi = max((r[-1, 0] for r in meas), default=np.nan)
        if self.live.follow(lo, hi, alone=True):    # a new time range: every curve again
            stale = {"pos", "att", "tilt"}
        vz = self.vb_z
        vb = {k: getattr(self, k).getPlotItem().vb
              for k in ("w_pos", "w_perr", "w_perr_z", "w_att", "w_aerr")}
        # one piece per plot: (its view boxes, what draws its curves); every plot gets
        # its piece (at least its time range) however little of it changed
        pieces = [
            ([vb["w_pos"], vz], lambda: self._draw_pos(p) if "pos" in stale else None),
            ([vb["w_perr"], vb["w_perr_z"]],
             lambda: self._draw_perr(p) if "pos" in stale else None),
            ([vb["w_att"]], lambda: self._draw_att(a, tl, stale)),
            ([vb["w_aerr"]], lambda: self._draw_aerr(a) if "att" in stale else None),
        ]
        self._pending = list(pieces)
        if sliced:
            self._next_piece()
        else:
            self.finish_frame()

    def finish_frame(self) -> None:
        """Draw at once the plots a sliced frame has not drawn yet."""
        while self._pending:
            self._run_piece(self._pending.pop(0))

    def _next_piece(self) -> None:
        if self._pending:
            self._run_piece(self._pending.pop(0))
        if self._pending:
            self._piece_timer.start(0)

    def _run_piece(self, piece) -> None:
        views, draw = piece
        self.live.place(views)                  # this plot's time range, now
        draw()
        self.live.fit_y(views)

    def _draw_pos(self, p) -> None:
        live, vb = self.live, self.w_pos.getPlotItem().vb
        for j, c in enumerate(self.c_pos):
            live.draw(c, vb if j < 2 else self.vb_z, p[:, 0], p[:, 1 + j])

    def _draw_perr(self, p) -> None:
        if not self.simulated:                  # no position reference on a real rig
            return
        for j, c in enumerate(self.c_perr):
            w = self.w_perr if j < 2 else self.w_perr_z
            self.live.draw(c, w.getPlotItem().vb, p[:, 0], p[:, 4 + j])

    def _draw_att(self, a, tl, stale) -> None:
        deg = 180.0 / np.pi
        vb_att = self.w_att.getPlotItem().vb
        if "att" in stale:
            for j, c in enumerate(self.c_att):
                self.live.draw(c, vb_att, a[:, 0], a[:, 1 + j] * deg)
        if "tilt" in stale:
            for j, c in enumerate(self.c_tilt):
                self.live.draw(c, vb_att, tl[:, 0], tl[:, 1 + j] * deg)

    def _draw_aerr(self, a) -> None:
        title = ("Attitude error (measured − reference)" if len(a) else
                 "Attitude error — none yet (the near segment measures it, below 5 m)")
        if title != self._aerr_title:
            self._aerr_title = title
            set_title(self.w_aerr, title, self.w_aerr.key_entries)
        vb_aerr = self.w_aerr.getPlotItem().vb
        off = 4 if self.reference == "tilt" else 7
        for j, c in enumerate(self.c_aerr):
            if self.reference == "tilt" and j == 1:       # the tilt sensor has no yaw
                self.live.clear(c)
                continue
            self.live.draw(c, vb_aerr, a[:, 0], a[:, off + j] * ARCMIN)

    def _update_table(self) -> None:
        cols = [(self.pos_stats, j) for j in range(3)] + [(self.att_stats, j) for j in range(3)]
        for c, (st, j) in enumerate(cols):
            n = int(st.n[j])
            vals = [str(n)] + (["—"] * 3 if n == 0 else
                               [f"{st.mean[j]:.3f}", f"{st.std[j]:.3f}", f"{st.mx[j]:.3f}"])
            for r, v in enumerate(vals):
                it = self.table.item(r, c)
                if it is None:
                    it = QTableWidgetItem(v)
                    it.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
                    self.table.setItem(r, c, it)
                elif it.text() != v:            # a changed cell repaints, not the table
                    it.setText(v)
        ref = REFERENCES.get(self.reference, self.reference)
        _label(self.table_note, f"Statistics since the last reset; attitude against the {ref}.")
        self.table_note.setToolTip(
            "Statistics since the last reset. Position error: far segment per outer LED against "
            "the simulated truth, near segment the ring centre"
            + ("" if self.simulated else " (no truth on a real rig)")
            + f". Attitude error against the {ref}; the tilt sensor's mounting offset shows in "
            "the mean until it is zeroed.")
