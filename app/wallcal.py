"""Nine-point wall-camera calibration wizard (System A, seed 000 §2).

Steps (one page, numbered boxes, left to right as an operator works):

1. **Image** — open a camera image (PNG/TIFF/…, read as grey) or render a simulated
   wall (``core.system_a.sim``: the nine feature marks as bright dots on a dark wall,
   the marks of a plumb line and a string dimmer) to have something to click.
2. **Feature points** — the table holds ``id, X, Y, lines`` (surveyed, mm; typed or
   imported from a CSV ``id,X,Y[,lines]``) and ``u, v`` (px).  A left click on the
   image gives the *current row* its pixel position, refined to sub-pixel by an
   intensity-weighted centroid around the click (:func:`app.wallimage.refine_click`),
   and moves on to the next row without one.
3. **Collinear sets** (optional) — import ``set,u,v,X,Y`` or switch the click mode to
   "collinear" and click points of an extra straight line (on a simulated wall their
   tape-measured X, Y come from the simulation).
4. **Check points** (optional) — ``id,u,v,X,Y`` not used in calibration; they select the
   mapping model and fill the check columns (a simulated wall brings its 95).
5. **Calibrate** — :func:`core.system_a.planecal.calibrate_plane` on a worker thread (the GUI
   stays live; a busy bar shows it runs); then the per-point residual table (observed −
   model, px) of a chosen model, and the per-model table (features RMS px, check max and
   RMS mm, the model used), as pyFAI's calibration GUI shows its residuals.
6. **Save** — ``CAMERA.json`` through :func:`core.io.fileio.write_json` (the record of
   ``posemeter calibrate plane`` plus the wizard's inputs).

Pixel convention (SYSTEM.md): the image item is shifted by half a pixel so that view
coordinates *are* pixel coordinates, with (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPoint, QPointF, Qt, Signal
from PySide6.QtGui import QFont
from PySide6.QtWidgets import (
    QButtonGroup,
    QComboBox,
    QFileDialog,
    QGroupBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QMessageBox,
    QProgressBar,
    QPushButton,
    QRadioButton,
    QScrollArea,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from app.qtbridge import Bridge
from app.wallimage import refine_click, simulated_wall_image
from app.workers import run_job

FEATURE_COLS = ("id", "X (mm)", "Y (mm)", "lines", "u (px)", "v (px)")
COLLINEAR_COLS = ("set", "u (px)", "v (px)", "X (mm)", "Y (mm)")


def _num(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def _value(item: QTableWidgetItem | None) -> float:
    """A cell's number: the full-precision value behind the displayed text, unless the
    operator has edited the text since."""
    if item is None:
        return float("nan")
    d = item.data(Qt.UserRole)
    if isinstance(d, float) and np.isfinite(d) and f"{d:.3f}" == item.text():
        return d
    return _num(item.text())


def _item(v) -> QTableWidgetItem:
    if isinstance(v, (float, np.floating)):
        v = float(v)
        it = QTableWidgetItem("" if not np.isfinite(v) else f"{v:.3f}")
        it.setData(Qt.UserRole, v)
        it.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
        return it
    return QTableWidgetItem(str(v))


def _table(cols, editable=True) -> QTableWidget:
    t = QTableWidget(0, len(cols))
    t.setHorizontalHeaderLabels(list(cols))
    t.verticalHeader().setVisible(False)
    t.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
    t.verticalHeader().setDefaultSectionSize(22)
    if not editable:
        t.setEditTriggers(QTableWidget.NoEditTriggers)
    return t


def _set_row(t: QTableWidget, r: int, values) -> None:
    for c, v in enumerate(values):
        t.setItem(r, c, _item(v))


class WallCalibrationWizard(QWidget):
    """The nine-point calibration wizard; ``calibrated`` is emitted when a run ends
    (``result`` then holds the :class:`core.system_a.planecal.PlaneCalibration`, or ``error``)."""

    calibrated = Signal()

    def __init__(self, bridge: Bridge, parent: QWidget | None = None):
        super().__init__(parent)
        self.bridge = bridge
        self.img: np.ndarray | None = None
        self.image_path = ""
        self.sim_wall = None
        self.check: tuple[np.ndarray, np.ndarray] | None = None
        self.check_source = ""
        self.result = None
        self.error: str | None = None
        self.inputs: dict | None = None
        self.busy = False
        self._build()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        self.view = pg.GraphicsLayoutWidget()
        self.view.setBackground("#202020")
        self.vb = self.view.addViewBox(lockAspect=True, invertY=True)
        self.vb.setMenuEnabled(False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.image.setPos(-0.5, -0.5)           # view coordinates = pixel coordinates
        self.vb.addItem(self.image)
        self.marks = pg.ScatterPlotItem(size=16, symbol="+", pen=pg.mkPen("#ff4040", width=2),
                                        brush=None)
        self.cmarks = pg.ScatterPlotItem(size=12, symbol="x", pen=pg.mkPen("#ffb000", width=2),
                                         brush=None)
        self.vb.addItem(self.marks)
        self.vb.addItem(self.cmarks)
        # residual vectors of the selected model, magnified (as pyFAI draws its residuals)
        self.resid_gain = 500.0
        self.resid_lines = pg.PlotDataItem(pen=pg.mkPen("#40ff40", width=2), connect="pairs")
        self.vb.addItem(self.resid_lines)
        self.labels: list[pg.TextItem] = []
        self.view.scene().sigMouseClicked.connect(self._clicked)
        self.hint = QLabel("Open an image or render a simulated wall, then click the nine "
                           "feature points in the order of the table.")
        self.hint.setWordWrap(True)
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.addWidget(self.view, 1)
        ll.addWidget(self.hint)

        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(4, 0, 0, 0)
        # 1. image
        g1 = QGroupBox("1. Camera image")
        l1 = QHBoxLayout(g1)
        b_open = QPushButton("Open image…")
        b_open.clicked.connect(self._open_image)
        self.sim_combo = QComboBox()
        self.sim_combo.addItems(["wall1", "wall2"])
        b_sim = QPushButton("Simulated wall")
        b_sim.clicked.connect(lambda: self.load_simulated(self.sim_combo.currentIndex()))
        self.image_info = QLabel("no image")
        l1.addWidget(b_open)
        l1.addWidget(b_sim)
        l1.addWidget(self.sim_combo)
        l1.addWidget(self.image_info, 1)
        rl.addWidget(g1)
        # 2. features
        g2 = QGroupBox("2. Feature points: surveyed X, Y and line labels; click to place u, v")
        l2 = QVBoxLayout(g2)
        self.features = _table(FEATURE_COLS)
        self.features.setMinimumHeight(9 * 22 + 30)
        l2.addWidget(self.features)
        row = QHBoxLayout()
        for text, fn in (("Import survey CSV…", self._import_survey), ("Add row", self._add_row),
                         ("Clear clicks", self.clear_clicks)):
            b = QPushButton(text)
            b.clicked.connect(fn)
            row.addWidget(b)
        row.addStretch(1)
        l2.addLayout(row)
        row = QHBoxLayout()
        row.addWidget(QLabel("a click on the image places:"))
        self.mode_feature = QRadioButton("feature")
        self.mode_collinear = QRadioButton("collinear point, set")
        self.mode_feature.setChecked(True)
        grp = QButtonGroup(self)
        grp.addButton(self.mode_feature)
        grp.addButton(self.mode_collinear)
        self.set_name = QLineEdit("plumb")
        self.set_name.setMaximumWidth(80)
        row.addWidget(self.mode_feature)
        row.addWidget(self.mode_collinear)
        row.addWidget(self.set_name)
        row.addStretch(1)
        l2.addLayout(row)
        rl.addWidget(g2)
        # 3. collinear sets + 4. check points
        g3 = QGroupBox("3. Collinear sets (optional)   4. Check points (optional)")
        l3 = QVBoxLayout(g3)
        self.collinear = _table(COLLINEAR_COLS)
        self.collinear.setFixedHeight(5 * 22 + 30)
        l3.addWidget(self.collinear)
        row = QHBoxLayout()
        for text, fn in (("Import COLLINEAR.csv…", self._import_collinear),
                         ("Clear sets", lambda: self.collinear.setRowCount(0) or self._redraw()),
                         ("Import CHECK.csv…", self._import_check)):
            b = QPushButton(text)
            b.clicked.connect(fn)
            row.addWidget(b)
        self.check_info = QLabel("no check points")
        row.addWidget(self.check_info, 1)
        l3.addLayout(row)
        rl.addWidget(g3)
        b_next = QPushButton("Calibrate ▶")
        b_next.clicked.connect(self.calibrate)
        rl.addWidget(b_next)
        rl.addStretch(1)
        page2 = QWidget()
        rl = QVBoxLayout(page2)
        rl.setContentsMargins(4, 4, 0, 0)
        # 5. calibrate
        g5 = QGroupBox("5. Calibrate (cross-ratio k1, ML homography, flexible target, Tsai)")
        l5 = QVBoxLayout(g5)
        row = QHBoxLayout()
        self.b_cal = QPushButton("Calibrate")
        self.b_cal.clicked.connect(self.calibrate)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.progress.setTextVisible(False)
        row.addWidget(self.b_cal)
        row.addWidget(self.progress, 1)
        row.addWidget(QLabel("residuals of:"))
        self.model_combo = QComboBox()
        self.model_combo.currentIndexChanged.connect(self._show_residuals)
        row.addWidget(self.model_combo)
        l5.addLayout(row)
        self.summary = QLabel("")
        mono = QFont("monospace")
        mono.setStyleHint(QFont.Monospace)
        self.summary.setFont(mono)
        self.summary.setWordWrap(True)
        l5.addWidget(self.summary)
        tabs = QHBoxLayout()
        self.residuals = _table(("id", "du\npx", "dv\npx", "|e|\npx"), editable=False)
        self.residuals.setMinimumHeight(4 * 22 + 40)
        self.models = _table(("model", "features\nRMS px", "check\nmax mm", "check\nRMS mm",
                              ""), editable=False)
        self.models.horizontalHeader().setSectionResizeMode(0, QHeaderView.ResizeToContents)
        tabs.addWidget(self.residuals, 1)
        tabs.addWidget(self.models, 1)
        l5.addLayout(tabs, 1)
        rl.addWidget(g5, 1)
        # 6. save
        row = QHBoxLayout()
        self.b_save = QPushButton("6. Save CAMERA.json…")
        self.b_save.setEnabled(False)
        self.b_save.clicked.connect(self._save_dialog)
        self.save_info = QLabel("")
        row.addWidget(self.b_save)
        row.addWidget(self.save_info, 1)
        rl.addLayout(row)

        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setWidget(right)
        self.steps = QTabWidget()
        self.steps.addTab(scroll, "Steps 1–4: image, points, sets")
        self.steps.addTab(page2, "Steps 5–6: calibrate, residuals, save")
        self.steps.setMinimumWidth(600)
        split = QSplitter()
        split.addWidget(left)
        split.addWidget(self.steps)
        split.setStretchFactor(0, 1)
        split.setStretchFactor(1, 1)
        lay = QHBoxLayout(self)
        lay.addWidget(split)

    # ------------------------------------------------------------------ step 1: image
    def set_image(self, img: np.ndarray, source: str) -> None:
        img = np.asarray(img)
        if img.ndim == 3:
            img = img.mean(axis=2)
        self.img = img
        self.image.setImage(img, autoLevels=True)
        H, W = img.shape
        self.vb.setRange(xRange=(-0.5, W - 0.5), yRange=(-0.5, H - 0.5), padding=0.01)
        self.image_info.setText(f"{source}: {W}×{H} px")
        self._redraw()

    def _open_image(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Camera image", "",
                                              "Images (*.png *.tif *.tiff *.bmp *.jpg)")
        if path:
            import cv2
            img = cv2.imread(path, cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)
            if img is None:
                QMessageBox.warning(self, "Image", f"{path}: not an image OpenCV can read")
                return
            self.sim_wall = None
            self.image_path = path
            self.set_image(img, Path(path).name)

    def load_simulated(self, index: int = 0, seed: int = 0) -> None:
        """Render wall ``index`` of the System A simulator and fill its survey table
        (ids, X, Y, lines; no pixels: those are the operator's clicks) and check points."""
        from core.system_a.sim import simulate_beams
        sim = simulate_beams(seed)
        w = sim.walls[index]
        self.sim_wall = w
        self.image_path = f"simulated {w.name} (seed {seed})"
        self.set_image(simulated_wall_image(w, seed=seed), w.name + " (simulated)")
        self.set_survey(w.feature_ids, w.feature_xy, w.feature_lines)
        self.check = (w.check_uv, w.check_xy)
        self.check_source = f"simulated {w.name}"
        self.check_info.setText(f"{len(w.check_uv)} check points ({self.check_source})")
        self.collinear.setRowCount(0)
        self._redraw()

    # ------------------------------------------------------------------ step 2: features
    def set_survey(self, ids, xy, lines=None) -> None:
        xy = np.asarray(xy, float)
        self.features.setRowCount(len(ids))
        for r, pid in enumerate(ids):
            lab = "" if lines is None else str(lines[r])
            _set_row(self.features, r, [str(pid), float(xy[r, 0]), float(xy[r, 1]), lab, "", ""])
        self.features.setCurrentCell(0, 4)
        self.hint.setText(f"Click feature {ids[0]} first; each click moves to the next row."
                          if len(ids) else "")

    def _import_survey(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Surveyed features", "", "CSV (*.csv)")
        if path:
            self.import_survey(path)

    def import_survey(self, path: str) -> str | None:
        """Fill the table from ``id,X,Y[,lines][,u,v]``; returns the reader's message on
        bad input (also shown in a dialog when the wizard is visible)."""
        from core.io.errors import InputError
        from core.io.fileio import read_table
        try:
            t = read_table(path, ["id", "X", "Y"], numeric=["X", "Y"],
                           optional=["lines", "u", "v"])
        except InputError as exc:
            self._warn("Survey import", str(exc))
            return str(exc)
        self.set_survey(t["id"], np.c_[t["X"], t["Y"]], t["lines"] if "lines" in t else None)
        if "u" in t and "v" in t:       # pixels already extracted elsewhere
            for r in range(len(t["id"])):
                _set_row_cells(self.features, r, {4: _num(t["u"][r]), 5: _num(t["v"][r])})
        self._redraw()
        return None

    def _warn(self, title: str, msg: str) -> None:
        self.hint.setText(f"{title}: {msg}")
        if self.isVisible():
            QMessageBox.warning(self, title, msg)

    def _add_row(self) -> None:
        r = self.features.rowCount()
        self.features.insertRow(r)
        _set_row(self.features, r, [f"F{r + 1}", "", "", "", "", ""])

    def clear_clicks(self) -> None:
        for r in range(self.features.rowCount()):
            _set_row_cells(self.features, r, {4: float("nan"), 5: float("nan")})
        self.features.setCurrentCell(0, 4)
        self._redraw()

    def feature_rows(self) -> dict:
        """The table as arrays: ids, xy (n, 2), uv (n, 2) (NaN where not clicked), lines."""
        n = self.features.rowCount()
        def cell(r, c):
            return (self.features.item(r, c).text() if self.features.item(r, c) else "")
        ids = np.array([cell(r, 0) for r in range(n)], dtype=str)
        def val(r, c):
            return _value(self.features.item(r, c))
        xy = np.array([[val(r, 1), val(r, 2)] for r in range(n)]).reshape(-1, 2)
        uv = np.array([[val(r, 4), val(r, 5)] for r in range(n)]).reshape(-1, 2)
        lines = tuple(tuple(x.strip() for x in cell(r, 3).split(";") if x.strip())
                      for r in range(n))
        return {"ids": ids, "xy": xy, "uv": uv, "lines": lines}

    # ------------------------------------------------------------------ clicks
    def widget_pos(self, u: float, v: float) -> QPoint:
        """Where pixel ``(u, v)`` is on the image view's viewport (for tests, tools)."""
        sp = self.vb.mapViewToScene(QPointF(u, v))
        return self.view.mapFromScene(sp)

    def _clicked(self, ev) -> None:
        if ev.button() != Qt.LeftButton or self.img is None:
            return
        p = self.vb.mapSceneToView(ev.scenePos())
        self.place(p.x(), p.y())

    def place(self, u: float, v: float) -> tuple[float, float] | None:
        """Refine a click at ``(u, v)`` px and put it where the click mode says."""
        H, W = self.img.shape
        if not (-0.5 <= u <= W - 0.5 and -0.5 <= v <= H - 0.5):
            return None
        ru, rv = refine_click(self.img, u, v)
        if self.mode_collinear.isChecked():
            self._add_collinear_point(ru, rv)
        else:
            r = max(self.features.currentRow(), 0)
            if r >= self.features.rowCount():
                return None
            _set_row_cells(self.features, r, {4: ru, 5: rv})
            rows = self.feature_rows()
            todo = [k for k in range(len(rows["ids"])) if not np.all(np.isfinite(rows["uv"][k]))]
            nxt = next((k for k in todo if k > r), todo[0] if todo else r)
            self.features.setCurrentCell(nxt, 4)
            self.hint.setText(f"{rows['ids'][r]} at ({ru:.2f}, {rv:.2f}) px. " + (
                f"Next: {rows['ids'][nxt]}." if todo else "All features placed: calibrate."))
        self._redraw()
        return ru, rv

    def _add_collinear_point(self, u: float, v: float) -> None:
        label, X, Y = self.set_name.text().strip() or "set", float("nan"), float("nan")
        if self.sim_wall is not None:       # the simulation's tape-measured point nearest
            best = None
            for lab, _luv, lxy in self.sim_wall.collinear_sets:
                puv = self.sim_wall.camera.project(lxy)
                d = np.hypot(puv[:, 0] - u, puv[:, 1] - v)
                k = int(np.argmin(d))
                if d[k] < 5 and (best is None or d[k] < best[0]):
                    best = (d[k], lab, lxy[k])
            if best is not None:
                label, X, Y = best[1], float(best[2][0]), float(best[2][1])
        r = self.collinear.rowCount()
        self.collinear.insertRow(r)
        _set_row(self.collinear, r, [label, u, v, X, Y])

    def _redraw(self) -> None:
        rows = self.feature_rows()
        ok = np.all(np.isfinite(rows["uv"]), 1)
        self.marks.setData(rows["uv"][ok, 0], rows["uv"][ok, 1]) if ok.any() else \
            self.marks.setData([], [])
        for t in self.labels:
            self.vb.removeItem(t)
        self.labels = []
        for pid, (u, v) in zip(rows["ids"][ok], rows["uv"][ok]):
            t = pg.TextItem(str(pid), color="#ff8080", anchor=(0, 1))
            t.setPos(u + 6, v - 6)
            self.vb.addItem(t)
            self.labels.append(t)
        c = self.collinear_rows()
        pts = np.concatenate([s[1] for s in c]) if c else np.empty((0, 2))
        self.cmarks.setData(pts[:, 0], pts[:, 1]) if len(pts) else self.cmarks.setData([], [])

    # ------------------------------------------------------------------ step 3, 4
    def collinear_rows(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """Collinear sets from the table: ``[(label, uv (n, 2), xy (n, 2))]``."""
        t = self.collinear
        def cell(r, c):
            return (t.item(r, c).text() if t.item(r, c) else "")
        sets: dict[str, list] = {}
        for r in range(t.rowCount()):
            sets.setdefault(cell(r, 0), []).append([_value(t.item(r, c)) for c in (1, 2, 3, 4)])
        return [(k, np.array(v)[:, :2], np.array(v)[:, 2:]) for k, v in sets.items()]

    def _import_collinear(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Collinear sets", "", "CSV (*.csv)")
        if path:
            self.import_collinear(path)

    def import_collinear(self, path: str) -> None:
        from core.io.errors import InputError
        from core.system_a.files import read_collinear
        try:
            sets = read_collinear(path)
        except InputError as exc:
            self._warn("Collinear sets", str(exc))
            return
        for s in sets:
            for (u, v), (X, Y) in zip(s.uv, s.xy):
                r = self.collinear.rowCount()
                self.collinear.insertRow(r)
                _set_row(self.collinear, r, [s.label, float(u), float(v), float(X), float(Y)])
        self._redraw()

    def _import_check(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Check points", "", "CSV (*.csv)")
        if path:
            self.import_check(path)

    def import_check(self, path: str) -> str | None:
        """Check points ``id,u,v,X,Y``; returns the reader's message on bad input."""
        from core.io.errors import InputError
        from core.system_a.files import read_check
        try:
            self.check = read_check(path)
        except InputError as exc:
            self._warn("Check points", str(exc))
            return str(exc)
        self.check_source = path
        self.check_info.setText(f"{len(self.check[0])} check points ({Path(path).name})")
        return None

    # ------------------------------------------------------------------ step 5: calibrate
    def calibration_inputs(self) -> dict:
        """Everything the calibration needs, copied out of the widgets (GUI thread)."""
        from core.system_a.crossratio import CollinearSet
        from core.system_a.planecal import Features
        if self.img is None:
            raise ValueError("load an image first (step 1)")
        rows = self.feature_rows()
        ok = np.all(np.isfinite(rows["uv"]), 1) & np.all(np.isfinite(rows["xy"]), 1)
        if ok.sum() < 6:
            raise ValueError(f"{int(ok.sum())} features have both pixels and surveyed X, Y; "
                             "place at least 6 (the nine-point layout gives 9)")
        feats = Features(rows["ids"][ok], rows["uv"][ok].copy(), rows["xy"][ok].copy(),
                         tuple(ls for ls, k in zip(rows["lines"], ok) if k))
        extra = []
        for lab, uv, xy in self.collinear_rows():
            good = np.all(np.isfinite(uv), 1) & np.all(np.isfinite(xy), 1)
            if good.sum() >= 4:
                extra.append(CollinearSet(lab, uv[good], xy[good]))
        H, W = self.img.shape
        return {"features": feats, "image_size": (W, H), "extra_sets": extra,
                "check": self.check}

    def calibrate(self) -> bool:
        """Start the calibration on a worker thread; False if the inputs are incomplete."""
        if self.busy:
            return False
        try:
            inp = self.calibration_inputs()
        except ValueError as exc:
            self.summary.setText(str(exc))
            return False
        from core.system_a.planecal import calibrate_plane
        self.inputs = inp
        self.busy = True
        self.b_cal.setEnabled(False)
        self.progress.setRange(0, 0)          # busy indicator
        self.steps.setCurrentIndex(1)
        self.summary.setText("calibrating…")
        run_job(self.bridge, lambda: calibrate_plane(
            inp["features"], inp["image_size"], extra_sets=inp["extra_sets"],
            check=inp["check"]), self._done, self._failed, self)
        return True

    def _finish(self) -> None:
        self.busy = False
        self.b_cal.setEnabled(True)
        self.progress.setRange(0, 1)
        self.progress.setValue(1)

    def _failed(self, msg: str) -> None:
        self._finish()
        self.result, self.error = None, msg
        self.summary.setText(f"calibration failed: {msg}")
        self.b_save.setEnabled(False)
        self.calibrated.emit()

    def _done(self, cal) -> None:
        self._finish()
        self.result, self.error = cal, None
        rec = cal.record
        ts = rec.get("tsai", {})
        tsai = (f"Tsai f = {ts['f_px']:.2f} px, Tz = {ts['T'][2]:.1f} mm" if "f_px" in ts
                else f"Tsai: {ts.get('error', 'n/a')}")
        self.summary.setText(
            f"k1 = {rec['k1']:.4e} px⁻² ± {rec['crossratio']['k1_std']:.1e}   "
            f"σ = {rec['sigma_px']:.3f} px ({rec['sigma_source']})\n{tsai}\n"
            f"mapping: {rec['mapping']} — {rec['mapping_reason']}")
        self.models.setRowCount(len(rec["methods"]))
        for r, (name, m) in enumerate(rec["methods"].items()):
            c = m.get("check")
            _set_row(self.models, r, [name, m["features_rms_px"],
                                      c["max_mm"] if c else float("nan"),
                                      c["rms_mm"] if c else float("nan"),
                                      "◀ used" if name == rec["mapping"] else ""])
        self.model_combo.blockSignals(True)
        self.model_combo.clear()
        self.model_combo.addItems(list(rec["methods"]))
        self.model_combo.setCurrentText(rec["mapping"])
        self.model_combo.blockSignals(False)
        self._show_residuals()
        self.b_save.setEnabled(True)
        self.calibrated.emit()

    def _show_residuals(self) -> None:
        if self.result is None:
            return
        rec = self.result.record
        m = rec["methods"].get(self.model_combo.currentText())
        if m is None:
            return
        res = np.asarray(m["features_residuals_px"], float).reshape(-1, 2)
        ids = rec["features"]["ids"]
        uv = np.asarray(self.inputs["features"].uv, float)
        seg = np.empty((2 * len(uv), 2))
        seg[0::2] = uv
        seg[1::2] = uv - self.resid_gain * res        # towards the model's image point
        self.resid_lines.setData(seg[:, 0], seg[:, 1])
        self.hint.setText(f"green: residuals of the {self.model_combo.currentText()} model "
                          f"×{self.resid_gain:g} (from the clicked point towards the model)")
        self.residuals.setRowCount(len(ids))
        for r, (pid, (du, dv)) in enumerate(zip(ids, res)):
            _set_row(self.residuals, r, [pid, float(du), float(dv), float(np.hypot(du, dv))])

    # ------------------------------------------------------------------ step 6: save
    def _save_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save calibration", "CAMERA.json",
                                              "JSON (*.json)")
        if path:
            self.save(path)

    def save(self, path: str) -> str:
        """Write CAMERA.json (atomic): the calibration record plus the wizard's inputs."""
        from core.io.fileio import write_json
        if self.result is None:
            raise ValueError("nothing to save: calibrate first")
        inp = self.inputs
        rec = dict(self.result.record)
        f = inp["features"]
        rec["inputs"] = {"source": "posemeter gui wall calibration wizard",
                         "image": self.image_path,
                         "features": [{"id": str(i), "u": float(u), "v": float(v), "X": float(X),
                                       "Y": float(Y), "lines": ";".join(ls)}
                                      for i, (u, v), (X, Y), ls in zip(f.ids, f.uv, f.xy,
                                                                       f.lines)],
                         "collinear_sets": [s.label for s in inp["extra_sets"]],
                         "check": self.check_source or None}
        write_json(path, rec)
        self.save_info.setText(f"saved {path}")
        return path


def _set_row_cells(t: QTableWidget, r: int, values: dict) -> None:
    for c, v in values.items():
        t.setItem(r, c, _item(float(v)))
