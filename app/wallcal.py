"""Nine-point wall-camera calibration wizard (System A, seed 000 §2): one page per step.

The state is :class:`app.wallcal_model.WallCalModel` (no Qt); the widgets here show it
and turn the operator's actions into changes of it, each one an undoable command on a
:class:`QUndoStack` (Ctrl+Z / Ctrl+Shift+Z; Delete or Backspace removes the selected
point).  Left the camera image (:class:`app.wallcal_view.WallImageView`: zoom, pan,
contrast, the expected positions of the features not yet placed); right the steps:

1. **Image** — open a camera image or render a simulated wall (``core.system_a.sim``).
2. **Features** — surveyed ``id, X, Y, lines`` (imported or typed) and the clicked
   ``u, v``.  A click is refined to the mark's centroid and *refused, with the reason*,
   when no mark is there (contrast and shape, :func:`app.wallcal_model.mark_test`).
3. **Collinear sets** (optional) — points of extra straight lines (plumb line, string).
4. **Check points** (optional) — they select the mapping model.
5. **Calibrate** — :func:`core.system_a.chain.calibrate_wall` on a worker thread; the
   residuals per point (and ×500 vectors on the image), per model, and the straightness
   of each collinear set.  A failure names the point to look at.
6. **Save** — CAMERA.json (``core.io.fileio.write_json``, atomic).

*Next* is blocked while a step is incomplete and the reason is shown beside it and under
the image.  Anything that would discard placed points asks first.  A half-done
calibration is saved and reopened as a project file (JSON); a CAMERA.json the wizard
wrote reopens the same way.  This module is over 400 lines because the six pages and
their undo commands belong together; the state and logic are in the model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QFont, QUndoCommand, QUndoStack
from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QListWidget,
    QMessageBox,
    QPlainTextEdit,
    QProgressBar,
    QPushButton,
    QRadioButton,
    QSplitter,
    QStackedWidget,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.qtbridge import Bridge
from app.shortcuts import bind_page_keys
from app.wallcal_model import CollinearPoint, WallCalModel, mark_test, parse_lines
from app.wallcal_view import WallImageView
from app.wallimage import simulated_wall_image
from app.workers import run_job

FEATURE_COLS = ("id", "X (mm)", "Y (mm)", "lines", "u (px)", "v (px)")
COLLINEAR_COLS = ("set", "u (px)", "v (px)", "X (mm)", "Y (mm)")
STEPS = (("image", "1. Image"), ("features", "2. Features"),
         ("sets", "3. Collinear sets"), ("check", "4. Check points"),
         ("calibrate", "5. Calibrate"), ("save", "6. Save"))
RED, GREEN, GREY = "#c62828", "#1a7f37", "#555"
#: the wizard's keys (while it has the focus): keys, action, what it does (Help ▸ Keyboard
#: shortcuts lists them)
SHORTCUTS = (("Ctrl+Z", "undo", "undo the last change (click, delete, clear)"),
             ("Ctrl+Shift+Z, Ctrl+Y", "redo", "redo"),
             ("Delete, Backspace", "delete", "remove the selected point's click"),
             ("Ctrl+Return", "calibrate", "calibrate (or say what is missing)"),
             ("Alt+Right", "next", "next step (when not blocked)"),
             ("Alt+Left", "back", "previous step"),
             ("Ctrl++, Ctrl+=", "zoom_in", "zoom in on the image (the mouse wheel too)"),
             ("Ctrl+-", "zoom_out", "zoom out"),
             ("Ctrl+0", "reset_view", "the whole image"),
             ("Ctrl+Shift+O", "open", "open a calibration project or CAMERA.json"),
             ("Ctrl+Shift+S", "save", "save the calibration project (half-done is fine)"))


def _item(v, editable: bool = True) -> QTableWidgetItem:
    if isinstance(v, (float, np.floating)):
        v = float(v)
        it = QTableWidgetItem("" if not np.isfinite(v) else f"{v:.3f}")
        it.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
    else:
        it = QTableWidgetItem(str(v))
    if not editable:
        it.setFlags(it.flags() & ~Qt.ItemIsEditable)
    return it


def _table(cols, editable=True) -> QTableWidget:
    t = QTableWidget(0, len(cols))
    t.setHorizontalHeaderLabels(list(cols))
    t.verticalHeader().setVisible(False)
    t.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
    t.verticalHeader().setDefaultSectionSize(22)
    t.setSelectionBehavior(QTableWidget.SelectRows)
    t.setSelectionMode(QTableWidget.SingleSelection)
    if not editable:
        t.setEditTriggers(QTableWidget.NoEditTriggers)
    return t


def _set_row(t: QTableWidget, r: int, values, editable=(True,) * 8) -> None:
    for c, v in enumerate(values):
        t.setItem(r, c, _item(v, editable[c]))


class _Text(QPlainTextEdit):
    """Read-only monospace text with a QLabel's ``text``/``setText``."""

    def __init__(self):
        super().__init__()
        self.setReadOnly(True)
        mono = QFont("monospace")
        mono.setStyleHint(QFont.Monospace)
        self.setFont(mono)
        self.setMinimumHeight(60)
        self.setLineWrapMode(QPlainTextEdit.NoWrap)     # the model table stays a table

    def text(self) -> str:
        return self.toPlainText()

    def setText(self, text: str) -> None:
        self.setPlainText(text)


class _Do(QUndoCommand):
    """An undoable model change: ``redo``/``undo`` callables, then the wizard redraws."""

    def __init__(self, wizard: "WallCalibrationWizard", text: str, redo, undo):
        super().__init__(text)
        self.w, self._redo, self._undo = wizard, redo, undo

    def redo(self) -> None:
        self._redo()
        self.w.refresh()

    def undo(self) -> None:
        self._undo()
        self.w.refresh()


class WallCalibrationWizard(QWidget):
    """The wizard; ``calibrated`` is emitted when a run ends (``result`` then holds the
    :class:`core.system_a.planecal.PlaneCalibration`, or ``error`` the message)."""

    calibrated = Signal()

    def __init__(self, bridge: Bridge, parent: QWidget | None = None):
        super().__init__(parent)
        self.bridge = bridge
        self.model = WallCalModel()
        self.img: np.ndarray | None = None
        self.sim_wall = None
        self.sim_seed = 0
        self.busy = False
        self.resid_gain = 500.0
        self.undo_stack = QUndoStack(self)
        #: asks before discarding (``(title, text) -> bool``); tests replace it
        self.confirm = self._ask
        self._filling = False
        self._build()
        self.refresh()

    # ------------------------------------------------------------------ the model's views
    @property
    def result(self):
        return self.model.result

    @property
    def error(self) -> str | None:
        return self.model.error

    @property
    def inputs(self) -> dict | None:
        return self.model.inputs

    @property
    def image_path(self) -> str:
        return self.model.image_path

    @property
    def check(self):
        return self.model.check

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        self.imview = WallImageView()
        self.view, self.vb = self.imview.view, self.imview.vb
        self.imview.clicked.connect(self.place)
        self.hint = QLabel("")
        self.hint.setWordWrap(True)
        f = QFont()
        f.setPointSize(11)
        self.hint.setFont(f)
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.addWidget(self.imview, 1)
        ll.addWidget(self.hint)

        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(4, 0, 0, 0)
        proj = QHBoxLayout()
        for text, tip, fn in (("Open…", "open a calibration project or a CAMERA.json the "
                               "wizard wrote (Ctrl+Shift+O)", self._open_project_dialog),
                              ("Save project…", "save the inputs so far, a half-done "
                               "calibration too (Ctrl+Shift+S)", self._save_project_dialog)):
            b = QPushButton(text)
            b.setToolTip(tip)
            b.clicked.connect(fn)
            proj.addWidget(b)
        self.b_undo = QPushButton("Undo")
        self.b_redo = QPushButton("Redo")
        self.b_undo.clicked.connect(self.undo_stack.undo)
        self.b_redo.clicked.connect(self.undo_stack.redo)
        self.undo_stack.canUndoChanged.connect(self.b_undo.setEnabled)
        self.undo_stack.canRedoChanged.connect(self.b_redo.setEnabled)
        self.undo_stack.undoTextChanged.connect(lambda t: self.b_undo.setToolTip(f"undo {t}"))
        self.b_undo.setEnabled(False)
        self.b_redo.setEnabled(False)
        proj.addStretch(1)
        proj.addWidget(self.b_undo)
        proj.addWidget(self.b_redo)
        rl.addLayout(proj)
        body = QHBoxLayout()
        self.step_list = QListWidget()
        fm = self.step_list.fontMetrics()
        self.step_list.setFixedWidth(max(fm.horizontalAdvance("✓ " + t) for _k, t in STEPS) + 24)
        self.step_list.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
        self.step_list.currentRowChanged.connect(self._step_selected)
        body.addWidget(self.step_list)
        self.pages = QStackedWidget()
        for build in (self._page_image, self._page_features, self._page_sets,
                      self._page_check, self._page_calibrate, self._page_save):
            self.pages.addWidget(build())
        body.addWidget(self.pages, 1)
        rl.addLayout(body, 1)
        nav = QHBoxLayout()
        self.b_back = QPushButton("◀ Back")
        self.b_next = QPushButton("Next ▶")
        self.b_back.clicked.connect(lambda: self.go(self.pages.currentIndex() - 1))
        self.b_next.clicked.connect(lambda: self.go(self.pages.currentIndex() + 1))
        self.reason = QLabel("")
        self.reason.setWordWrap(True)
        self.reason.setStyleSheet(f"color: {RED}")
        nav.addWidget(self.b_back)
        nav.addWidget(self.reason, 1)
        nav.addWidget(self.b_next)
        rl.addLayout(nav)
        split = QSplitter()
        split.addWidget(left)
        split.addWidget(right)
        split.setStretchFactor(0, 1)
        split.setStretchFactor(1, 1)
        split.setChildrenCollapsible(False)
        lay = QHBoxLayout(self)
        lay.addWidget(split)
        actions = {"undo": self.undo_stack.undo, "redo": self.undo_stack.redo,
                   "delete": self.delete_selected, "calibrate": self.calibrate,
                   "next": lambda: self.go(self.pages.currentIndex() + 1),
                   "back": lambda: self.go(self.pages.currentIndex() - 1),
                   "zoom_in": lambda: self.imview.zoom(0.5),
                   "zoom_out": lambda: self.imview.zoom(2.0),
                   "reset_view": self.imview.reset_view,
                   "open": self._open_project_dialog, "save": self._save_project_dialog}
        self.shortcuts = bind_page_keys(self, SHORTCUTS, actions)
        for _key, title in STEPS:
            self.step_list.addItem(title)
        self.step_list.setCurrentRow(0)

    def _page(self, title: str, text: str) -> tuple[QWidget, QVBoxLayout]:
        w = QWidget()
        lay = QVBoxLayout(w)
        lay.setContentsMargins(4, 0, 0, 0)
        head = QLabel(f"<b>{title}</b><br>{text}")
        head.setWordWrap(True)
        lay.addWidget(head)
        return w, lay

    def _buttons(self, lay, items) -> QHBoxLayout:
        row = QHBoxLayout()
        for text, fn in items:
            b = QPushButton(text)
            b.clicked.connect(fn)
            row.addWidget(b)
        row.addStretch(1)
        lay.addLayout(row)
        return row

    def _page_image(self) -> QWidget:
        w, lay = self._page("1. Camera image", "Open the camera's image of the wall (any grey "
                            "or colour image OpenCV reads), or render a simulated wall.")
        row = self._buttons(lay, [("Open image…", self._open_image)])
        self.sim_combo = QComboBox()
        self.sim_combo.addItems(["wall1", "wall2"])
        b = QPushButton("Simulated wall")
        b.clicked.connect(lambda: self.load_simulated(self.sim_combo.currentIndex()))
        row.insertWidget(1, b)
        row.insertWidget(2, self.sim_combo)
        self.image_info = QLabel("no image")
        lay.addWidget(self.image_info)
        lay.addStretch(1)
        return w

    def _page_features(self) -> QWidget:
        w, lay = self._page("2. Feature points", "Surveyed X, Y (mm) and line labels; a click "
                            "on the image places the selected row (then the next one). The "
                            "cyan circles show where the others should be once three are "
                            "placed. Delete / Backspace removes the selected point's click.")
        self.features = _table(FEATURE_COLS)
        self.features.setMinimumHeight(120)
        self.features.itemChanged.connect(self._feature_edited)
        lay.addWidget(self.features, 1)
        self._buttons(lay, [("Import survey CSV…", self._import_survey),
                            ("Add row", self._add_row), ("Delete point", self.delete_selected),
                            ("Clear clicks…", self.clear_clicks)])
        return w

    def _page_sets(self) -> QWidget:
        w, lay = self._page("3. Collinear sets (optional)", "Points of extra straight lines "
                            "(plumb line, string) with their tape-measured X, Y; ≥ 4 per set.")
        row = QHBoxLayout()
        row.addWidget(QLabel("a click on the image places:"))
        self.mode_feature = QRadioButton("feature")
        self.mode_collinear = QRadioButton("collinear point of set")
        self.mode_feature.setChecked(True)
        self.set_name = QLineEdit("plumb")
        self.set_name.setMaximumWidth(90)
        for x in (self.mode_feature, self.mode_collinear, self.set_name):
            row.addWidget(x)
        row.addStretch(1)
        lay.addLayout(row)
        self.collinear = _table(COLLINEAR_COLS, editable=False)
        self.collinear.setMinimumHeight(100)
        lay.addWidget(self.collinear, 1)
        self._buttons(lay, [("Import COLLINEAR.csv…", self._import_collinear),
                            ("Delete point", self.delete_selected),
                            ("Clear sets…", self.clear_sets)])
        return w

    def _page_check(self) -> QWidget:
        w, lay = self._page("4. Check points (optional)", "id,u,v,X,Y not used in the "
                            "calibration: they choose the mapping model and give the check "
                            "errors (mm).")
        self._buttons(lay, [("Import CHECK.csv…", self._import_check)])
        self.check_info = QLabel("no check points")
        lay.addWidget(self.check_info)
        lay.addStretch(1)
        return w

    def _page_calibrate(self) -> QWidget:
        w, lay = self._page("5. Calibrate", "cross-ratio k1, ML homography, flexible target, "
                            "Tsai; runs on a worker thread.")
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
        lay.addLayout(row)
        self.summary = _Text()
        self.summary.setToolTip("what `posemeter calibrate plane` prints for these inputs")
        lay.addWidget(self.summary, 2)
        self.residuals = _table(("id", "du px", "dv px", "|e| px"), editable=False)
        lay.addWidget(self.residuals, 2)
        self.straight = _table(("collinear set", "points", "RMS px", "max px"), editable=False)
        self.straight.setToolTip("distance of each set's points, undistorted by the model "
                                 "shown, from their best straight line")
        lay.addWidget(self.straight, 1)
        return w

    def _page_save(self) -> QWidget:
        w, lay = self._page("6. Save CAMERA.json", "the record of `posemeter calibrate plane` "
                            "plus the wizard's inputs; `posemeter map plane` and `measure "
                            "beams` read it, and this wizard reopens it.")
        self.b_save = QPushButton("Save CAMERA.json…")
        self.b_save.clicked.connect(self._save_dialog)
        lay.addWidget(self.b_save)
        self.save_info = QLabel("")
        self.save_info.setWordWrap(True)
        lay.addWidget(self.save_info)
        lay.addStretch(1)
        return w

    # ------------------------------------------------------------------ steps
    def why_not_past(self, k: int) -> str | None:
        """Why the operator cannot go beyond step ``k`` (``None``: they can)."""
        key = STEPS[k][0]
        why = self.model.blocked(key) if key != "save" else None
        if key == "calibrate" and not why and not self.model.result_valid:
            why = ("the inputs changed since the calibration: calibrate again"
                   if self.model.result is not None else "calibrate to go on")
        return why

    def go(self, index: int) -> bool:
        """Go to step ``index``; refused (False, reason shown) past a blocked step."""
        index = max(0, min(index, len(STEPS) - 1))
        self.step_list.setCurrentRow(index)
        return self.pages.currentIndex() == index

    def _step_selected(self, index: int) -> None:
        if index < 0:
            return
        for k in range(index):          # jumping ahead over a blocked step is refused too
            if self.why_not_past(k):
                self.step_list.blockSignals(True)
                self.step_list.setCurrentRow(k)
                self.step_list.blockSignals(False)
                self.pages.setCurrentIndex(k)
                self.refresh()
                return
        self.pages.setCurrentIndex(index)
        self.refresh()

    @property
    def step(self) -> str:
        return STEPS[self.pages.currentIndex()][0]

    def refresh(self) -> None:
        """Show the model: tables, overlays, step marks, Next and its reason."""
        m = self.model
        self._fill_features()
        self._fill_collinear()
        exp = m.expected_uv()
        cpts = np.array([[p.u, p.v] for p in m.collinear]).reshape(-1, 2)
        self.imview.show_points(m.ids, m.uv, exp, cpts)
        for k, (key, title) in enumerate(STEPS):
            why = self.why_not_past(k) if key != "save" else m.blocked("save")
            it = self.step_list.item(k)
            it.setText(("✓ " if not why else "• ") + title)
            it.setToolTip(why or "complete")
        cur = self.pages.currentIndex()
        why = self.why_not_past(cur) if cur < len(STEPS) - 1 else None
        self.b_next.setEnabled(cur < len(STEPS) - 1 and not why)
        self.b_back.setEnabled(cur > 0)
        self.reason.setText(f"Next is blocked: {why}" if why and cur < len(STEPS) - 1 else "")
        stale = m.result is not None and not m.result_valid
        self.b_save.setEnabled(m.result_valid)
        if stale:
            self.imview.show_residuals(None, None, self.resid_gain)
            self.summary.setStyleSheet(f"color: {RED}")
            if not self.summary.text().startswith("outdated"):
                self.summary.setText("outdated — the inputs changed since this calibration: "
                                     "calibrate again\n" + self.summary.text())
            self.save_info.setText("")
        n = int(m.placed.sum()) if len(m.ids) else 0
        self.check_info.setText(f"{len(m.check[0])} check points ({m.check_source})"
                                if m.check is not None else "no check points")
        if not self.hint.property("sticky"):
            self.hint.setStyleSheet(f"color: {GREY}")
            self.hint.setText(self._guidance(n))
        self.hint.setProperty("sticky", False)

    def _guidance(self, n: int) -> str:
        m = self.model
        if m.image_size is None:
            return "Step 1: open an image or render a simulated wall."
        if not m.ids:
            return "Step 2: import the surveyed features (id, X, Y)."
        if self.mode_collinear.isChecked():
            return f"Clicks place points of collinear set '{self.set_name.text()}'."
        r = self.features.currentRow()
        if 0 <= r < len(m.ids) and not m.placed[r]:
            X, Y = m.xy[r]
            where = "its expected position is circled" if m.expected_uv() is not None else (
                "place three features and the others are circled where they should be")
            return f"Click {m.ids[r]} (surveyed X = {X:.0f}, Y = {Y:.0f} mm; {where})."
        if n == len(m.ids):
            return "All features placed: go on to the collinear sets or calibrate."
        return f"{n} of {len(m.ids)} features placed; select a row to place it."

    def _say(self, text: str, color: str = RED) -> None:
        """A message under the image that stays until the next action."""
        self.hint.setText(text)
        self.hint.setStyleSheet(f"color: {color}")
        self.hint.setProperty("sticky", True)

    def _fill_features(self) -> None:
        m, t = self.model, self.features
        self._filling = True
        cur = t.currentRow()
        t.setRowCount(len(m.ids))
        for r, pid in enumerate(m.ids):
            _set_row(t, r, [pid, float(m.xy[r, 0]), float(m.xy[r, 1]), ";".join(m.lines[r]),
                            float(m.uv[r, 0]), float(m.uv[r, 1])],
                     (True, True, True, True, False, False))
        if len(m.ids) and not 0 <= cur < len(m.ids):
            t.setCurrentCell(0, 4)
        self._filling = False

    def _fill_collinear(self) -> None:
        t = self.collinear
        t.setRowCount(len(self.model.collinear))
        for r, p in enumerate(self.model.collinear):
            _set_row(t, r, [p.label, p.u, p.v, p.X, p.Y])

    def _feature_edited(self, it: QTableWidgetItem) -> None:
        if self._filling:
            return
        m, r, c = self.model, it.row(), it.column()
        if r >= len(m.ids):
            return
        text = it.text().strip()
        if c == 0:
            m.ids[r] = text
        elif c in (1, 2):
            try:
                m.xy[r, c - 1] = float(text)
            except ValueError:
                m.xy[r, c - 1] = np.nan
        elif c == 3:
            m.lines[r] = parse_lines(text)
        m.touch()
        self.refresh()

    # ------------------------------------------------------------------ step 1: image
    def _may_discard(self, what: str) -> bool:
        m = self.model
        n = int(m.placed.sum()) if len(m.ids) else 0
        if n == 0 and not m.collinear:
            return True
        res = " and the calibration made from them" if m.result is not None else ""
        return self.confirm("Discard the points placed?",
                            f"{what} discards {n} placed feature(s), "
                            f"{len(m.collinear)} collinear point(s){res}. Continue?")

    def _ask(self, title: str, text: str) -> bool:
        return QMessageBox.question(self, title, text, QMessageBox.Yes | QMessageBox.No,
                                    QMessageBox.No) == QMessageBox.Yes   # Enter keeps

    def set_image(self, img: np.ndarray, source: str, path: str | None = None) -> None:
        img = np.asarray(img)
        if img.ndim == 3:
            img = img.mean(axis=2)
        self.img = img
        self.imview.set_image(img)
        H, W = img.shape
        self.model.set_image((W, H), path if path is not None else source)
        self.image_info.setText(f"{source}: {W}×{H} px")
        self.refresh()

    def _open_image(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Camera image", "",
                                              "Images (*.png *.tif *.tiff *.bmp *.jpg)")
        if path:
            self.open_image(path)

    def open_image(self, path: str) -> bool:
        import cv2
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)
        if img is None:
            self._warn("Image", f"{path}: not an image OpenCV can read")
            return False
        self.sim_wall = None
        self.set_image(img, Path(path).name, path)
        return True

    def load_simulated(self, index: int = 0, seed: int = 0) -> bool:
        """Render wall ``index`` of the System A simulator with its survey (ids, X, Y,
        lines; no pixels: those are the operator's clicks) and check points.  Asks first
        when points are placed; False when the operator declines."""
        if not self._may_discard("Rendering a simulated wall"):
            return False
        from core.system_a.sim import simulate_beams
        w = simulate_beams(seed).walls[index]
        self.sim_wall, self.sim_seed = w, seed
        self.undo_stack.clear()
        self.set_image(simulated_wall_image(w, seed=seed), w.name + " (simulated)",
                       f"simulated {w.name} (seed {seed})")
        self.model.set_survey(w.feature_ids, w.feature_xy, w.feature_lines)
        self.model.collinear = []
        self.model.set_check(w.check_uv, w.check_xy, f"simulated {w.name}")
        self._reset_results()
        self.features.setCurrentCell(0, 4)
        self.refresh()
        return True

    # ------------------------------------------------------------------ step 2: features
    def set_survey(self, ids, xy, lines=None) -> None:
        self.model.set_survey(ids, xy, lines)
        self.undo_stack.clear()
        self.features.setCurrentCell(0, 4)
        self.refresh()

    def _import_survey(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Surveyed features", "", "CSV (*.csv)")
        if path:
            self.import_survey(path)

    def import_survey(self, path: str) -> str | None:
        """Read ``id,X,Y[,lines][,u,v]``; returns the reader's message on bad input."""
        from core.io.errors import InputError
        from core.system_a.files import read_survey
        try:
            survey = read_survey(path)
        except InputError as exc:           # a wrong file changes nothing
            self._warn("Survey import", str(exc))
            return str(exc)
        if not self._may_discard("Importing a survey"):
            return "cancelled"
        self.model.apply_survey(*survey)
        self.undo_stack.clear()
        self._reset_results()
        self.features.setCurrentCell(0, 4)
        self.refresh()
        return None

    def _warn(self, title: str, msg: str) -> None:
        self._say(f"{title}: {msg}")
        if self.isVisible() and self.confirm is self._ask:
            QMessageBox.warning(self, title, msg)

    def _add_row(self) -> None:
        m = self.model
        m.ids.append(f"F{len(m.ids) + 1}")
        m.xy = np.vstack([m.xy, [[np.nan, np.nan]]])
        m.uv = np.vstack([m.uv, [[np.nan, np.nan]]])
        m.amplitude = np.append(m.amplitude, np.nan)
        m.lines.append(())
        m.touch()
        self.refresh()

    def clear_clicks(self) -> bool:
        m = self.model
        if not m.placed.any() or not self.confirm(
                "Clear clicks?", f"Remove the {int(m.placed.sum())} placed feature(s)? "
                "(Undo brings them back.)"):
            return False
        old_uv, old_a = m.uv.copy(), m.amplitude.copy()

        def undo():
            m.uv[:], m.amplitude[:] = old_uv, old_a
            m.touch()
        self.undo_stack.push(_Do(self, "clear clicks", m.clear_clicks, undo))
        self.features.setCurrentCell(0, 4)
        return True

    def clear_sets(self) -> bool:
        m = self.model
        if not m.collinear or not self.confirm(
                "Clear collinear sets?", f"Remove all {len(m.collinear)} collinear point(s)? "
                "(Undo brings them back.)"):
            return False
        old = list(m.collinear)

        def redo():
            m.collinear = []
            m.touch()

        def undo():
            m.collinear = list(old)
            m.touch()
        self.undo_stack.push(_Do(self, "clear collinear sets", redo, undo))
        return True

    def feature_rows(self) -> dict:
        """The features as arrays: ids, xy (n, 2), uv (n, 2) (NaN where not placed), lines."""
        m = self.model
        return {"ids": np.array(m.ids, dtype=str), "xy": m.xy.copy(), "uv": m.uv.copy(),
                "lines": tuple(m.lines)}

    def collinear_rows(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        return self.model.collinear_sets()

    def delete_selected(self) -> bool:
        """Remove the selected feature's click (features page) or the selected collinear
        point (sets page), undoably."""
        m = self.model
        if self.step == "sets" or self.mode_collinear.isChecked():
            r = self.collinear.currentRow()
            if not 0 <= r < len(m.collinear):
                return False
            p = m.collinear[r]
            self.undo_stack.push(_Do(self, f"delete collinear point {r + 1}",
                                     lambda: m.remove_collinear(r),
                                     lambda: m.add_collinear(p, r)))
            return True
        r = self.features.currentRow()
        if not 0 <= r < len(m.ids) or not m.placed[r]:
            return False
        self._push_uv(r, None, np.nan, f"delete {m.ids[r]}")
        self.features.setCurrentCell(r, 4)
        self._say(f"{m.ids[r]} removed; click it again (Ctrl+Z brings it back).", GREY)
        return True

    def _push_uv(self, i: int, uv, amp: float, text: str) -> None:
        m = self.model
        old, old_a = (None if not m.placed[i] else m.uv[i].copy()), m.amplitude[i]
        self.undo_stack.push(_Do(self, text, lambda: m.set_uv(i, uv, amp),
                                 lambda: m.set_uv(i, old, old_a)))

    # ------------------------------------------------------------------ clicks
    def widget_pos(self, u: float, v: float):
        return self.imview.widget_pos(u, v)

    def place(self, u: float, v: float) -> tuple[float, float] | None:
        """A click at ``(u, v)`` px: refined to the mark there and placed where the click
        mode says, or refused with the reason under the image (returns ``None``)."""
        if self.img is None:
            return None
        H, W = self.img.shape
        if not (-0.5 <= u <= W - 0.5 and -0.5 <= v <= H - 0.5):
            return None
        m = self.model
        collinear = self.mode_collinear.isChecked()
        mk = mark_test(self.img, u, v,
                       reference_amplitude=None if collinear else m.reference_amplitude())
        if mk.refused:
            self._say(f"Click at ({u:.1f}, {v:.1f}) px refused — {mk.refused}.")
            return None
        taken = self._taken_by(mk.u, mk.v, collinear)
        if taken:
            self._say(f"Click at ({u:.1f}, {v:.1f}) px refused — that mark is {taken} already "
                      "(two points cannot share a pixel): click the point's own mark, or "
                      "delete the other first.")
            return None
        if collinear:
            p = self._collinear_point(mk.u, mk.v)
            self.undo_stack.push(_Do(self, f"collinear point {p.label}",
                                     lambda: m.add_collinear(p),
                                     lambda: m.remove_collinear(len(m.collinear) - 1)))
            self._say(f"collinear point of '{p.label}' at ({mk.u:.2f}, {mk.v:.2f}) px.", GREY)
            return mk.u, mk.v
        if not m.ids:
            self._say("Import the surveyed features first (step 2).")
            return None
        r = self.features.currentRow()
        r = r if 0 <= r < len(m.ids) else 0
        self._push_uv(r, (mk.u, mk.v), mk.amplitude, f"place {m.ids[r]}")
        nxt = m.next_unplaced(r)
        if nxt is not None:
            self.features.setCurrentCell(nxt, 4)
        self._say(f"{m.ids[r]} at ({mk.u:.2f}, {mk.v:.2f}) px. " + (
            f"Next: {m.ids[nxt]}." if nxt is not None else "All features placed."), GREEN)
        self.refresh()
        return mk.u, mk.v

    def _taken_by(self, u: float, v: float, collinear: bool) -> str | None:
        """The point already placed on the mark at ``(u, v)`` (within the core's
        :data:`core.system_a.crossratio.MIN_SEPARATION_PX` × 1.5): a feature other than
        the selected row, or, in collinear mode, a point of the same set."""
        from core.system_a.crossratio import MIN_SEPARATION_PX
        m, tol = self.model, 1.5 * MIN_SEPARATION_PX
        if collinear:
            label = self._collinear_point(u, v).label
            for k, p in enumerate(m.collinear):
                if p.label == label and np.hypot(p.u - u, p.v - v) < tol:
                    return f"point {k + 1} of set {label!r}"
            return None
        r = self.features.currentRow()
        for k in np.flatnonzero(m.placed):
            if k != r and np.hypot(*(m.uv[k] - (u, v))) < tol:
                return m.ids[k]
        return None

    def _collinear_point(self, u: float, v: float) -> CollinearPoint:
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
        return CollinearPoint(label, u, v, X, Y)

    # ------------------------------------------------------------------ steps 3, 4
    def _import_collinear(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Collinear sets", "", "CSV (*.csv)")
        if path:
            self.import_collinear(path)

    def import_collinear(self, path: str) -> str | None:
        from core.io.errors import InputError
        try:
            self.model.read_collinear(path)
        except InputError as exc:
            self._warn("Collinear sets", str(exc))
            return str(exc)
        self.refresh()
        return None

    def _import_check(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Check points", "", "CSV (*.csv)")
        if path:
            self.import_check(path)

    def import_check(self, path: str) -> str | None:
        """Check points ``id,u,v,X,Y``; returns the reader's message on bad input."""
        from core.io.errors import InputError
        try:
            self.model.read_check(path)
        except InputError as exc:
            self._warn("Check points", str(exc))
            return str(exc)
        self.refresh()
        return None

    # ------------------------------------------------------------------ step 5: calibrate
    def calibration_inputs(self) -> dict:
        return self.model.calibration_inputs()

    def calibrate(self) -> bool:
        """Start the calibration on a worker thread; False (reason shown) if incomplete."""
        if self.busy:
            return False
        try:
            inp = self.model.calibration_inputs()
        except ValueError as exc:
            self.summary.setText(f"cannot calibrate: {exc}")
            self.summary.setStyleSheet(f"color: {RED}")
            self._say(f"Cannot calibrate: {exc}.")
            self.refresh()
            return False
        rev = self.model.revision
        self.go(4)                            # the calibrate page: progress and results
        self.busy = True
        self.b_cal.setEnabled(False)
        self.progress.setRange(0, 0)          # busy indicator
        self.progress.setStyleSheet("")
        self.summary.setStyleSheet("")
        self.summary.setText("calibrating…")
        run_job(self.bridge, lambda: WallCalModel.run(inp),
                lambda cal: self._done(cal, inp, rev), self._failed, self)
        return True

    def _finish(self, ok: bool) -> None:
        self.busy = False
        self.b_cal.setEnabled(True)
        self.progress.setRange(0, 1)
        self.progress.setValue(1 if ok else 0)
        self.progress.setStyleSheet("" if ok else f"QProgressBar {{ border: 2px solid {RED} }}")

    def _reset_results(self) -> None:
        self.model.result, self.model.result_revision, self.model.error = None, -1, None
        self.summary.setText("")
        self.summary.setStyleSheet("")
        self.residuals.setRowCount(0)
        self.straight.setRowCount(0)
        self.save_info.setText("")
        self.imview.show_residuals(None, None, self.resid_gain)

    def _failed(self, msg: str) -> None:
        self._finish(False)
        self._reset_results()
        msg = self.model.fail(msg)
        self.summary.setText(f"calibration failed: {msg}".replace(" — look at ", "\nlook at "))
        self.summary.setStyleSheet(f"color: {RED}")
        self._say(f"Calibration failed: {msg}")
        self.refresh()
        self.calibrated.emit()

    def _done(self, cal, inp: dict, revision: int) -> None:
        self._finish(True)
        self.model.accept(cal, inp, revision)
        rec = cal.record
        self.summary.setText(self.model.summary())
        self.summary.setStyleSheet("")
        self.model_combo.blockSignals(True)
        self.model_combo.clear()
        self.model_combo.addItems(list(rec["methods"]))
        self.model_combo.setCurrentText(rec["mapping"])
        self.model_combo.blockSignals(False)
        self._show_residuals()
        self.save_info.setText("")
        self.refresh()
        self.calibrated.emit()

    def _show_residuals(self) -> None:
        m = self.model
        if not m.result_valid:
            return
        rec = m.result.record
        name = self.model_combo.currentText()
        meth = rec["methods"].get(name)
        if meth is None:
            return
        res = np.asarray(meth["features_residuals_px"], float).reshape(-1, 2)
        ids = rec["features"]["ids"]
        self.imview.show_residuals(m.inputs["features"].uv, res, self.resid_gain)
        self.residuals.setRowCount(len(ids))
        e = np.hypot(res[:, 0], res[:, 1])
        for r, (pid, (du, dv)) in enumerate(zip(ids, res)):
            _set_row(self.residuals, r, [pid, float(du), float(dv), float(e[r])])
        st = m.straightness(name)
        self.straight.setRowCount(len(st))
        for r, (lab, n, rms, mx) in enumerate(st):
            _set_row(self.straight, r, [lab, str(n), rms, mx])
        self._say(f"green: residuals of the {name} model ×{self.resid_gain:g} (from the "
                  f"clicked point towards the model); largest {ids[int(np.argmax(e))]} "
                  f"{e.max():.3f} px", GREY)

    # ------------------------------------------------------------------ step 6, projects
    def _save_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save calibration", "CAMERA.json",
                                              "JSON (*.json)")
        if path:
            self.save(path)

    def save(self, path: str) -> str:
        """Write CAMERA.json (atomic): the calibration record plus the wizard's inputs."""
        from core.io.fileio import write_json
        why = self.model.blocked("save")
        if why:
            raise ValueError(f"nothing to save: {why}")
        m = self.model
        rec = dict(m.result.record)
        f = m.inputs["features"]
        proj = m.to_project()
        rec["inputs"] = {"source": "posemeter gui wall calibration wizard",
                         "image": m.image_path,
                         "features": [{"id": str(i), "u": float(u), "v": float(v), "X": float(X),
                                       "Y": float(Y), "lines": ";".join(ls)}
                                      for i, (u, v), (X, Y), ls in zip(f.ids, f.uv, f.xy,
                                                                       f.lines)],
                         "collinear": proj["collinear"],
                         "collinear_sets": [s.label for s in m.inputs["extra_sets"]],
                         "check": m.check_source or None}
        write_json(path, rec)
        self.save_info.setText(f"saved {path}")
        self.save_info.setStyleSheet(f"color: {GREEN}")
        return path

    def _save_project_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save calibration project",
                                              "wallcal_project.json", "JSON (*.json)")
        if path:
            self.save_project(path)

    def save_project(self, path: str) -> str:
        """The inputs so far (a half-done calibration) as a JSON project file (atomic)."""
        from core.io.fileio import write_json
        d = self.model.to_project()
        d["simulated"] = (None if self.sim_wall is None else
                          {"wall": self.sim_combo.currentIndex(), "seed": self.sim_seed})
        write_json(path, d)
        self._say(f"project saved to {path}", GREEN)
        return path

    def _open_project_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open calibration project or CAMERA.json",
                                              "", "JSON (*.json)")
        if path:
            self.open_project(path)

    def open_project(self, path: str) -> str | None:
        """Reload a project file or a CAMERA.json the wizard wrote: the image (re-rendered
        when simulated), the survey, the clicks, the sets, the check points.  Returns the
        message when the file is not one (also shown under the image)."""
        from core.io.errors import InputError
        from core.io.fileio import read_json
        try:
            d = read_json(path)
            model = WallCalModel.from_project(d, path)
        except (InputError, ValueError) as exc:
            self._warn("Open project", str(exc))
            return str(exc)
        if not self._may_discard("Opening a project"):
            return "cancelled"
        sim = d.get("simulated")
        img_note = ""
        if sim is None and model.image_path.startswith("simulated wall"):
            parts = model.image_path.split()
            sim = {"wall": int(parts[1][-1]) - 1, "seed": int(parts[-1].rstrip(")"))}
        if sim is not None:
            from core.system_a.sim import simulate_beams
            w = simulate_beams(sim["seed"]).walls[sim["wall"]]
            self.sim_wall, self.sim_seed = w, sim["seed"]
            self.sim_combo.setCurrentIndex(sim["wall"])
            img = simulated_wall_image(w, seed=sim["seed"])
            if model.check is None:
                model.set_check(w.check_uv, w.check_xy, f"simulated {w.name}")
            self.imview.set_image(img)
            self.img = img
            self.image_info.setText(f"{w.name} (simulated): {img.shape[1]}×{img.shape[0]} px")
        else:
            import cv2
            img = cv2.imread(model.image_path, cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH) \
                if model.image_path else None
            self.sim_wall = None
            if img is not None:
                self.img = img
                self.imview.set_image(img)
                self.image_info.setText(f"{Path(model.image_path).name}: "
                                        f"{img.shape[1]}×{img.shape[0]} px")
            else:
                img_note = f" (image {model.image_path or '—'} not found: open it in step 1)"
                if model.image_size is not None:
                    self.img = np.zeros(model.image_size[::-1], np.uint8)
                    self.imview.set_image(self.img)
        if self.img is not None and model.image_size is None:
            model.image_size = (self.img.shape[1], self.img.shape[0])
        self.model = model
        self.undo_stack.clear()
        self._reset_results()
        self.refresh()
        self.features.setCurrentCell(model.next_unplaced() or 0, 4)
        n = int(model.placed.sum())
        self.refresh()
        self._say(f"opened {Path(path).name}: {n} of {len(model.ids)} features placed, "
                  f"{len(model.collinear)} collinear point(s){img_note}.", GREEN)
        return None
