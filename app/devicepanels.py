"""One panel per device: state, counters and what the device sees.

* :class:`LinePanel` — a line-CCD board: the newest raw line (or the board's peaks
  in peak mode) and the sub-pixel peak (``core.far.peaks.find_peaks``, the far
  pipeline's estimator).
* :class:`CameraPanel` — the area camera: the newest image with the detected LED
  blobs (``core.near.blobs.detect_frame``, the near pipeline's detector).
* :class:`TiltPanel` — the tilt sensor: pitch and roll read-out, a zero button.

Frames arrive through the bridge with the ``latest`` policy (kinds ``line``,
``peaks``, ``image``; ``tilt`` keeps every sample); the display timer calls
``refresh`` and the panels do their (small) computations only when visible and a new
frame came.  State and counters come from the engine's ``stats()`` (polled by the
main window twice a second).
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtGui import QFont
from PySide6.QtWidgets import (
    QGridLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from app.livedata import RingBuffer
from app.plotstyle import plot_widget
from app.qtbridge import Bridge

STATE_COLORS = {"disconnected": "#777777", "connecting": "#b35900", "streaming": "#1a7f37",
                "fault": "#c62828", "closed": "#777777", "connected": "#1a7f37",
                "faulted": "#c62828", "reconnecting": "#c62828"}
#: the driver's states as the operator reads them (the engine's ``link`` words)
LINK_OF_STATE = {"streaming": "connected", "fault": "faulted", "closed": "disconnected"}
#: counters shown first (others follow alphabetically)
KEY_COUNTERS = ("received", "delivered", "frames", "missing", "ring_dropped", "crc_error",
                "truncated", "bad_header", "timeouts", "stalls", "connects", "open_failures",
                "connection_lost")


class DevicePanel(QWidget):
    """Header (name, type, state) + counters table + a body for subclasses."""

    def __init__(self, name: str, kind: str, parent: QWidget | None = None):
        super().__init__(parent)
        self.name = name
        self.state = "disconnected"
        self._new = False
        self.frame = None
        head = self.head = QHBoxLayout()
        self.control = None                 # app.devicecontrol.DeviceControl, when attached
        self._enabled = True
        title = QLabel(f"{name}  ({kind})")
        f = QFont()
        f.setPointSize(13)
        f.setBold(True)
        title.setFont(f)
        self.state_label = QLabel()
        self.state_label.setFont(f)
        head.addWidget(title)
        head.addStretch(1)
        head.addWidget(QLabel("state:"))
        head.addWidget(self.state_label)
        self.info = QLabel("no frame yet")
        fi = QFont("monospace")
        fi.setStyleHint(QFont.Monospace)
        fi.setPointSize(10)
        self.info.setFont(fi)
        self.counters = QTableWidget(0, 2)
        self.counters.setHorizontalHeaderLabels(["counter", "value"])
        self.counters.verticalHeader().setVisible(False)
        self.counters.setEditTriggers(QTableWidget.NoEditTriggers)
        self.counters.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        self.side = QTabWidget()             # counters; the device's parameters when attached
        self.side.addTab(self.counters, "Counters")
        self.side.setMaximumWidth(320)
        self.side.setMinimumWidth(250)
        self.body = QVBoxLayout()
        mid = QHBoxLayout()
        mid.addLayout(self.body, 1)
        mid.addWidget(self.side)
        lay = QVBoxLayout(self)
        lay.addLayout(head)
        lay.addLayout(mid, 1)
        lay.addWidget(self.info)
        self.set_state("disconnected")

    def attach_control(self, control) -> None:
        """Connect / Disconnect / Restart in the header, the parameter form beside the
        counters (:class:`app.devicecontrol.DeviceControl`)."""
        self.control = control
        self.head.insertWidget(1, control.buttons)
        self.side.addTab(control, "Parameters")

    def set_state(self, state: str) -> None:
        """Show the device's state: the engine's link words (connected, connecting,
        reconnecting, faulted, disconnected); a driver state is translated."""
        if self.control is not None:
            state = LINK_OF_STATE.get(state, state)
            if state == "disconnected" and self._enabled and self.state not in (
                    "disconnected", "closed"):
                state = "reconnecting"        # lost, not asked for: the engine retries
        if self.control is not None and state != self.state and self.frame is not None and \
                state in ("reconnecting", "faulted", "disconnected"):
            self.info.setText(f"{state}: no new frames — the last one received "
                              f"(frame {self.frame.counter}) is shown")
        self.state = state
        self.state_label.setText(state)
        self.state_label.setStyleSheet(f"color: {STATE_COLORS.get(state, '#000')}")

    def update_stats(self, c: dict) -> None:
        if isinstance(c.get("enabled"), bool):
            self._enabled = c["enabled"]
        if self.control is not None:
            self.control.update_stats(c)
        self.set_state(str(c.get("link", c.get("state", self.state))))
        keys = [k for k in KEY_COUNTERS if k in c] + sorted(
            k for k in c if k not in KEY_COUNTERS and k != "state"
            and isinstance(c[k], (int, float)) and not isinstance(c[k], bool))
        self.counters.setRowCount(len(keys))
        for r, k in enumerate(keys):
            self.counters.setItem(r, 0, QTableWidgetItem(k))
            it = QTableWidgetItem(f"{c[k]:g}" if isinstance(c[k], float) else str(c[k]))
            it.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
            self.counters.setItem(r, 1, it)

    def reset(self, t_start: float | None = None) -> None:
        """A new acquisition (Start) started at host time ``t_start`` (s)."""
        self.frame = None
        self._new = False

    def take(self, frame) -> None:
        """A new frame (GUI thread, from the bridge)."""
        self.frame = frame
        self._new = True

    def refresh(self) -> None:
        if self._new and self.isVisible():
            self._new = False
            self.draw(self.frame)

    def draw(self, frame) -> None:  # pragma: no cover - overridden
        pass


class LinePanel(DevicePanel):
    def __init__(self, name: str, bridge: Bridge, parent: QWidget | None = None):
        super().__init__(name, "line-CCD board", parent)
        # fixed units and a fixed scale: DN (never kDN), 0 to the ADC's full scale (a
        # 12-bit board: 4095; grows to 16 bit only if a sample exceeds it), so the axis
        # does not rescale with every frame
        self.plot, p = plot_widget("raw line signal", "signal (DN)", "pixel u")
        self.full_scale = 4095
        p.setYRange(0, self.full_scale, padding=0.02)
        p.vb.disableAutoRange(pg.ViewBox.YAxis)
        p.setDownsampling(auto=True, mode="peak")
        p.setClipToView(True)
        self.curve = p.plot(pen=pg.mkPen("#1f77b4", width=1))
        self.peaks = pg.ScatterPlotItem(size=9, brush=pg.mkBrush("#d62728"), pen=None)
        p.addItem(self.peaks)
        self.peak_line = pg.InfiniteLine(angle=90, pen=pg.mkPen("#d62728", width=1,
                                                                  style=Qt.DashLine))
        p.addItem(self.peak_line)
        self.peak_line.hide()
        self.body.addWidget(self.plot)
        self.peak_u: float | None = None
        self._n_pixels = 0
        bridge.on("line", self._take_if_mine, self)
        bridge.on("peaks", self._take_if_mine, self)

    def _take_if_mine(self, frame) -> None:
        if frame.device == self.name:
            self.take(frame)

    def draw(self, f) -> None:
        strobe = f.meta.get("strobe")
        if f.kind == "line":
            from core.far.peaks import find_peaks
            y = np.asarray(f.data)
            if len(y) and float(y.max()) > self.full_scale:
                self.full_scale = 65535
                self.plot.getPlotItem().setYRange(0, self.full_scale, padding=0.02)
            if len(y) and self._n_pixels != len(y):
                self._n_pixels = len(y)
                self.plot.getPlotItem().setXRange(0, len(y) - 1, padding=0.01)
            self.curve.setData(np.arange(len(y), dtype=float), y.astype(float),
                               skipFiniteCheck=True)
            pk = find_peaks(y[None, :])
            if len(pk.u):
                self.peak_u = float(pk.u[0])
                amp = float(pk.amplitude[0]) if hasattr(pk, "amplitude") else float("nan")
                self.peak_line.setValue(self.peak_u)
                self.peak_line.show()
                self.peaks.setData([self.peak_u], [float(y[int(round(self.peak_u))])])
                txt = f"peak u = {self.peak_u:9.3f} px   amplitude {amp:7.1f} DN"
            else:
                self.peak_u = None
                self.peak_line.hide()
                self.peaks.setData([], [])
                txt = "no peak (no LED lit in this frame)"
        else:
            d = np.asarray(f.data).reshape(-1, 3)
            self.curve.setData([], [])
            self.peaks.setData(d[:, 0], d[:, 1])
            self.peak_u = float(d[np.argmax(d[:, 1]), 0]) if len(d) else None
            txt = (f"{len(d)} peak(s) from the board; strongest u = {self.peak_u:9.3f} px"
                   if len(d) else "no peak from the board")
        self.info.setText(f"frame {f.counter}   strobe LED {strobe if strobe is not None else '-'}"
                          f"   {txt}")


class CameraPanel(DevicePanel):
    def __init__(self, name: str, bridge: Bridge, parent: QWidget | None = None):
        super().__init__(name, "area camera", parent)
        self.view = pg.GraphicsLayoutWidget()
        self.vb = self.view.addViewBox(lockAspect=True, invertY=True)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.vb.addItem(self.image)
        self.blobs = pg.ScatterPlotItem(size=18, pen=pg.mkPen("#ff3030", width=2),
                                        brush=None, symbol="o")
        self.vb.addItem(self.blobs)
        self.body.addWidget(self.view)
        self.n_blobs = 0
        bridge.on("image", self._take_if_mine, self)

    def _take_if_mine(self, frame) -> None:
        if frame.device == self.name:
            self.take(frame)

    def draw(self, f) -> None:
        from core.near.blobs import detect_frame
        img = np.asarray(f.data)
        self.image.setImage(img, autoLevels=False, levels=(0, 255))
        b = detect_frame(img)
        self.n_blobs = len(b)
        self.blobs.setData(b[:, 0], b[:, 1]) if len(b) else self.blobs.setData([], [])
        cen = "  ".join(f"({u:.2f}, {v:.2f})" for u, v in b[:4, :2])
        self.info.setText(f"frame {f.counter}   {img.shape[1]}×{img.shape[0]} px   "
                          f"{len(b)} blob(s) {cen}")


class TiltPanel(DevicePanel):
    def __init__(self, name: str, bridge: Bridge, zero=None, parent: QWidget | None = None):
        super().__init__(name, "tilt sensor", parent)
        grid = QGridLayout()
        big = QFont()
        big.setPointSize(26)
        big.setBold(True)
        self.values = {}
        for r, axis in enumerate(("pitch (X)", "roll (Y)")):
            lab = QLabel(axis)
            f = QFont()
            f.setPointSize(14)
            lab.setFont(f)
            val = QLabel("—")
            val.setFont(big)
            val.setAlignment(Qt.AlignRight | Qt.AlignVCenter)
            val.setMinimumWidth(260)
            grid.addWidget(lab, r, 0)
            grid.addWidget(val, r, 1)
            grid.addWidget(QLabel("deg"), r, 2)
            self.values[r] = val
        self.zero_button = QPushButton("Zero (relative)")
        self.zero_button.setToolTip("set the current attitude as zero (device command, or in "
                                    "software for ASCII sensors)")
        self._zero = zero
        self.zero_button.clicked.connect(self._on_zero)
        grid.addWidget(self.zero_button, 2, 0, 1, 3)
        box = QWidget()
        box.setLayout(grid)
        self.body.addWidget(box)
        self.plot, p = plot_widget("pitch and roll, last 60 s", "deg")
        p.addLegend(offset=(8, 8))
        self.history = RingBuffer(1200, 3)
        self.curves = [p.plot(pen=pg.mkPen(c, width=1.5), name=n)
                       for c, n in (("#d62728", "pitch"), ("#1f77b4", "roll"))]
        self.body.addWidget(self.plot, 1)
        self.last = None
        self.counter = None
        self._t0 = None
        self._t_start: float | None = None
        bridge.on("tilt", self._take_batch, self)

    def reset(self, t_start: float | None = None) -> None:
        super().reset(t_start)
        self.history.clear()
        self._t_start = t_start
        self._t0 = None
        self.last = None

    def _on_zero(self) -> None:
        if self._zero is not None:
            ok = self._zero(self.name)
            self.info.setText("zero requested: applied at the next reading" if ok
                              else "zeroing not available")

    def _take_batch(self, d: dict) -> None:
        if d["device"] == self.name and len(d["t"]):
            self.last = (float(d["pitch"][-1]), float(d["roll"][-1]))
            self.counter = d.get("counter")
            if self._t0 is None:       # the Start press, when the device clock is the host's
                t0, ts = float(d["t"][0]), self._t_start
                self._t0 = ts if ts is not None and abs(t0 - ts) < 3600 else t0
            self.history.extend(np.column_stack([np.asarray(d["t"]) - self._t0,
                                                 np.degrees(d["pitch"]), np.degrees(d["roll"])]))
            self._new = True

    def draw(self, _frame) -> None:
        if self.last is None:
            return
        for r, v in enumerate(self.last):
            self.values[r].setText(f"{np.degrees(v):+9.4f}")
        h = self.history.snapshot()          # a copy: the plot keeps what it is given
        for j, c in enumerate(self.curves):
            c.setData(h[:, 0], h[:, 1 + j], skipFiniteCheck=True)
        self.info.setText(f"sample {self.counter}   (after zeroing; X is the target's pitch, "
                          "Y its roll)")
