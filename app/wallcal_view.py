"""The wizard's camera-image view: image, marks, expected positions, residuals, zoom, contrast.

:class:`WallImageView` draws what :class:`app.wallcal_model.WallCalModel` holds — the
placed features (red ``+`` with their ids), the collinear points (orange ``×``), the
expected positions of the features not yet placed (cyan circles with ``id?``, from the
model's provisional map once three are placed), the residual vectors of a calibration
(green, magnified) — and gives the operator zoom in / out / reset view and black / white
contrast levels.  A left click emits :attr:`WallImageView.clicked` with the pixel
coordinates; the mouse wheel zooms and a drag pans (pyqtgraph's view box).

Pixel convention (SYSTEM.md): the image item is shifted by half a pixel so that view
coordinates *are* pixel coordinates, with (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPoint, QPointF, Qt, Signal
from PySide6.QtWidgets import QHBoxLayout, QLabel, QPushButton, QSlider, QVBoxLayout, QWidget


class WallImageView(QWidget):
    clicked = Signal(float, float)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.img: np.ndarray | None = None
        self.view = pg.GraphicsLayoutWidget()
        self.view.setBackground("#202020")
        self.view.setMinimumSize(280, 200)
        self.vb = self.view.addViewBox(lockAspect=True, invertY=True)
        self.vb.setMenuEnabled(False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.image.setPos(-0.5, -0.5)
        self.vb.addItem(self.image)
        self.expected = pg.ScatterPlotItem(size=22, symbol="o", brush=None,
                                           pen=pg.mkPen("#30d0ff", width=1.5,
                                                        style=Qt.DashLine))
        self.marks = pg.ScatterPlotItem(size=16, symbol="+", pen=pg.mkPen("#ff4040", width=2),
                                        brush=None)
        self.cmarks = pg.ScatterPlotItem(size=12, symbol="x", pen=pg.mkPen("#ffb000", width=2),
                                         brush=None)
        self.resid_lines = pg.PlotDataItem(pen=pg.mkPen("#40ff40", width=2), connect="pairs")
        for it in (self.expected, self.marks, self.cmarks, self.resid_lines):
            self.vb.addItem(it)
        self.labels: list[pg.TextItem] = []
        self.view.scene().sigMouseClicked.connect(self._clicked)

        bar = QHBoxLayout()
        for text, tip, fn in (("+", "zoom in (Ctrl++, the mouse wheel too)",
                               lambda: self.zoom(0.5)),
                              ("−", "zoom out (Ctrl+-)", lambda: self.zoom(2.0)),
                              ("Fit", "the whole image (Ctrl+0)", self.reset_view)):
            b = QPushButton(text)
            b.setToolTip(tip)
            b.setMinimumWidth(32)
            b.setMaximumWidth(48)
            b.clicked.connect(fn)
            bar.addWidget(b)
        bar.addSpacing(8)
        bar.addWidget(QLabel("black"))
        self.black = QSlider(Qt.Horizontal)
        self.white = QSlider(Qt.Horizontal)
        for s, v in ((self.black, 0), (self.white, 255)):
            s.setRange(0, 255)
            s.setValue(v)
            s.setMinimumWidth(40)
            s.valueChanged.connect(self._levels)
        bar.addWidget(self.black, 1)
        bar.addWidget(QLabel("white"))
        bar.addWidget(self.white, 1)
        b = QPushButton("Auto")
        b.setToolTip("black and white levels from the image's 1st and 99.9th percentile")
        b.clicked.connect(self.auto_levels)
        bar.addWidget(b)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(bar)
        lay.addWidget(self.view, 1)

    # ------------------------------------------------------------------ image, view
    def set_image(self, img: np.ndarray) -> None:
        self.img = np.asarray(img)
        hi = 255 if self.img.dtype == np.uint8 else int(max(self.img.max(), 1))
        for s in (self.black, self.white):
            s.blockSignals(True)
            s.setRange(0, hi)
            s.blockSignals(False)
        self.image.setImage(self.img, autoLevels=False)
        self.auto_levels()
        self.reset_view()

    def auto_levels(self) -> None:
        if self.img is None:
            return
        lo, hi = np.percentile(self.img, [1.0, 99.9])
        self.black.setValue(int(lo))
        self.white.setValue(int(max(hi, lo + 1)))
        self._levels()

    def _levels(self) -> None:
        if self.img is not None:
            b, w = self.black.value(), self.white.value()
            self.image.setLevels((b, max(w, b + 1)))

    @property
    def levels(self) -> tuple[int, int]:
        return self.black.value(), self.white.value()

    def reset_view(self) -> None:
        if self.img is not None:
            H, W = self.img.shape[:2]
            self.vb.setRange(xRange=(-0.5, W - 0.5), yRange=(-0.5, H - 0.5), padding=0.01)

    def zoom(self, factor: float, centre: tuple[float, float] | None = None) -> None:
        """Scale the visible range by ``factor`` (< 1 zooms in) about ``centre`` (px)."""
        (x0, x1), (y0, y1) = self.vb.viewRange()
        cx, cy = centre if centre is not None else ((x0 + x1) / 2, (y0 + y1) / 2)
        hx, hy = (x1 - x0) * factor / 2, (y1 - y0) * factor / 2
        self.vb.setRange(xRange=(cx - hx, cx + hx), yRange=(cy - hy, cy + hy), padding=0)

    def widget_pos(self, u: float, v: float) -> QPoint:
        """Where pixel ``(u, v)`` is on the view's viewport (for tests, tools)."""
        return self.view.mapFromScene(self.vb.mapViewToScene(QPointF(u, v)))

    def _clicked(self, ev) -> None:
        if ev.button() != Qt.LeftButton or self.img is None:
            return
        p = self.vb.mapSceneToView(ev.scenePos())
        self.clicked.emit(p.x(), p.y())

    # ------------------------------------------------------------------ overlays
    def show_points(self, ids, uv, expected=None, collinear=None) -> None:
        """Placed features ``uv`` (NaN rows not placed), their expected positions (n, 2)
        or ``None``, collinear points (m, 2)."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        ok = np.all(np.isfinite(uv), 1)
        self.marks.setData(uv[ok, 0], uv[ok, 1])
        for t in self.labels:
            self.vb.removeItem(t)
        self.labels = []
        for pid, (u, v) in zip(np.asarray(ids)[ok], uv[ok]):
            self._label(str(pid), u, v, "#ff8080")
        if expected is not None and (~ok).any():
            e = np.asarray(expected, float)[~ok]
            self.expected.setData(e[:, 0], e[:, 1])
            for pid, (u, v) in zip(np.asarray(ids)[~ok], e):
                self._label(f"{pid}?", u, v, "#30d0ff")
        else:
            self.expected.setData([], [])
        c = np.empty((0, 2)) if collinear is None else np.asarray(collinear, float).reshape(-1, 2)
        self.cmarks.setData(c[:, 0], c[:, 1])

    def _label(self, text: str, u: float, v: float, color: str) -> None:
        t = pg.TextItem(text, color=color, anchor=(0, 1))
        t.setPos(u + 6, v - 6)
        self.vb.addItem(t)
        self.labels.append(t)

    def show_residuals(self, uv, res, gain: float) -> None:
        """Vectors from the clicked points ``uv`` towards the model (``uv - gain·res``)."""
        if uv is None or res is None:
            self.resid_lines.setData([], [])
            return
        uv = np.asarray(uv, float)
        seg = np.empty((2 * len(uv), 2))
        seg[0::2] = uv
        seg[1::2] = uv - gain * np.asarray(res, float)
        self.resid_lines.setData(seg[:, 0], seg[:, 1])
