"""Total-station page: System B's line-camera calibration step (seed 001 §3.2, Table 1).

One page per step, as in the wall wizard (:mod:`app.wallcal`); the state is
:class:`app.surveycal_model.SurveyCalModel` (no Qt), which calls the chain of
``posemeter calibrate linecams`` (:mod:`core.far.chain`), so the RIG.json saved here is
the CLI's for the same files.

1. **Survey points** — a CSV ``id,X,Y,Z`` (mm, or ``# units: m``) or a Leica GSI-8/16
   export read by :func:`core.far.survey.read_points` (format guessed or chosen, polar
   blocks reduced from the station, the duplicate-ids policy): every point read, the
   reader's own summary, and "Save as CSV" (``id,X,Y,Z``, atomic).
2. **Observations** — the line-camera observations ``id,camera,u`` and INTRINSICS.json;
   which surveyed point each camera saw, and every id that cannot calibrate with the
   reason (not observed; observed but not surveyed; too few cameras for Table 1).
3. **Calibrate** — on a worker thread (progress per stage, Cancel); the CLI's text.
4. **Residuals** — per calibration point: surveyed and reconstructed XYZ, ΔX/ΔY/ΔZ, δ,
   the image residual; sortable; the worst five marked, δ over the paper's 0.5 % goal in
   red; the per-axis RMSE and δ max/mean above (seed 001 Table 1).
5. **Points and cameras** — three projections (X–Y, X–Z, Y–Z; pyqtgraph's OpenGL view
   needs PyOpenGL, which the project does not ship): surveyed points, the worst ones,
   the unmatched ones, each camera's position and viewing direction, and the point
   selected in the residual or match table.
6. **Save RIG.json** — atomic, asks before overwriting a file.

*Next* is blocked while a step is incomplete, with the reason beside it; bad input is the
reader's one-line error on the page it was opened from.  This module is over 400 lines
because the six pages and the worker belong together; the state is in the model.
"""

from __future__ import annotations

import html
import threading
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QThread, Signal
from PySide6.QtGui import QBrush, QColor, QFont
from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QGridLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QListWidget,
    QMessageBox,
    QPlainTextEdit,
    QProgressBar,
    QPushButton,
    QStackedWidget,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.shortcuts import bind_page_keys
from app.surveycal_model import GOAL_DELTA_PERCENT, N_WORST, STEPS, Cancelled, SurveyCalModel

RED, GREEN, GREY, AMBER = "#c62828", "#1a7f37", "#555", "#ffe0a0"
#: the page's keys (while it has the focus): keys, action, what it does (Help ▸ Keyboard
#: shortcuts lists them)
SHORTCUTS = (("Ctrl+O", "open", "open the total-station file (step 1)"),
             ("Ctrl+Return", "calibrate", "calibrate the line cameras (or say what is missing)"),
             ("Escape", "cancel", "cancel the running calibration"),
             ("Ctrl+S", "save", "save RIG.json (asks before overwriting)"),
             ("Alt+Right", "next", "next step (when not blocked)"),
             ("Alt+Left", "back", "previous step"))
RESIDUAL_COLS = ("id", "cams", "X (mm)", "Y (mm)", "Z (mm)", "ΔX (mm)", "ΔY (mm)", "ΔZ (mm)",
                 "|Δ| (mm)", "δ (%)", "RMS u (px)")


class _Num(QTableWidgetItem):
    """A cell that sorts by its number (NaN last), shown with ``fmt``."""

    def __init__(self, v, fmt: str = "{:.2f}"):
        v = float(v)
        super().__init__("—" if not np.isfinite(v) else fmt.format(v))
        self.key = v if np.isfinite(v) else np.inf
        self.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)

    def __lt__(self, other):
        if isinstance(other, _Num):
            return self.key < other.key
        return super().__lt__(other)


def _table(cols) -> QTableWidget:
    t = QTableWidget(0, len(cols))
    t.setHorizontalHeaderLabels(list(cols))
    t.verticalHeader().setVisible(False)
    t.setEditTriggers(QTableWidget.NoEditTriggers)
    t.setSelectionBehavior(QTableWidget.SelectRows)
    t.verticalHeader().setDefaultSectionSize(22)
    t.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
    return t


def _h(text) -> str:
    """Text for a rich-text label (quotes kept as they are)."""
    return html.escape(str(text), quote=False)


def _label(text: str = "") -> QLabel:
    w = QLabel(text)
    w.setWordWrap(True)
    w.setTextInteractionFlags(Qt.TextSelectableByMouse)
    return w


class CalibrationThread(QThread):
    """``SurveyCalModel.run`` off the GUI thread; its signals arrive queued on the GUI
    thread.  :meth:`cancel` stops it at the next stage boundary."""

    progressed = Signal(int, int, str)
    succeeded = Signal(object)
    failed = Signal(str)
    cancelled = Signal()

    def __init__(self, inputs, refine):
        super().__init__()
        self.inputs, self.refine = inputs, refine
        self._stop = threading.Event()

    def cancel(self) -> None:
        self._stop.set()

    def run(self) -> None:  # worker thread: no widget access
        from core.io.errors import InputError
        try:
            cal = SurveyCalModel.run(self.inputs, self.refine,
                                     lambda d, t, w: self.progressed.emit(d, t, w),
                                     self._stop.is_set)
        except Cancelled:
            self.cancelled.emit()
        except InputError as exc:
            self.failed.emit(str(exc))
        except Exception as exc:   # a bug must not pass silently: named, not swallowed
            self.failed.emit(f"{type(exc).__name__}: {exc}")
        else:
            self.succeeded.emit(cal)


_RUNNING: set = set()      # threads outlive a closed page until they end


class SurveyPage(QWidget):
    calibrated = Signal()

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.model = SurveyCalModel()
        self.thread: CalibrationThread | None = None
        self.job_revision = -1
        self.confirm = self._ask            # tests put an answering stand-in here
        self._read_choice = ("auto", "error")  # format, duplicates of the points shown
        self.selected: str | None = None    # the point selected in a table, drawn in the view
        self._sel_items: list = []
        self._build()
        self.refresh()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        self.step_list = QListWidget()
        fm = self.step_list.fontMetrics()
        self.step_list.setFixedWidth(max(fm.horizontalAdvance("✓ " + t) for _k, t in STEPS) + 24)
        self.step_list.currentRowChanged.connect(self._step_selected)
        self.pages = QStackedWidget()
        for build in (self._page_points, self._page_obs, self._page_calibrate,
                      self._page_residuals, self._page_view, self._page_save):
            self.pages.addWidget(build())
        body = QHBoxLayout()
        body.addWidget(self.step_list)
        body.addWidget(self.pages, 1)
        nav = QHBoxLayout()
        self.b_back = QPushButton("◀ Back")
        self.b_next = QPushButton("Next ▶")
        self.b_back.clicked.connect(lambda: self.go(self.pages.currentIndex() - 1))
        self.b_next.clicked.connect(lambda: self.go(self.pages.currentIndex() + 1))
        self.reason = _label()
        self.reason.setStyleSheet(f"color: {RED}")
        nav.addWidget(self.b_back)
        nav.addWidget(self.reason, 1)
        nav.addWidget(self.b_next)
        lay = QVBoxLayout(self)
        lay.addLayout(body, 1)
        lay.addLayout(nav)
        actions = {"open": self._open, "calibrate": self.calibrate, "cancel": self.cancel,
                   "save": self._save_rig_dialog,
                   "next": lambda: self.go(self.pages.currentIndex() + 1),
                   "back": lambda: self.go(self.pages.currentIndex() - 1)}
        self.shortcuts = bind_page_keys(self, SHORTCUTS, actions)
        for _key, title in STEPS:
            self.step_list.addItem(title)
        self.step_list.setCurrentRow(0)

    def _page(self, title: str, text: str) -> tuple[QWidget, QVBoxLayout]:
        w = QWidget()
        lay = QVBoxLayout(w)
        lay.setContentsMargins(4, 0, 0, 0)
        head = _label(f"<b>{title}</b> — {text}")
        lay.addWidget(head)
        return w, lay

    def _page_points(self) -> QWidget:
        w, lay = self._page("1. Survey points", "the total-station points: CSV id,X,Y,Z (mm, "
                            "or '# units: m') or a Leica GSI-8/GSI-16 export (polar blocks "
                            "are reduced from the station).")
        top = QHBoxLayout()
        b = QPushButton("Open survey file…")
        b.setToolTip("Ctrl+O")
        b.clicked.connect(self._open)
        top.addWidget(b)
        top.addWidget(QLabel("format:"))
        self.fmt = QComboBox()
        self.fmt.addItems(["auto", "csv", "gsi"])
        self.fmt.currentTextChanged.connect(self._reload)
        top.addWidget(self.fmt)
        top.addWidget(QLabel("duplicate ids:"))
        self.dup = QComboBox()
        self.dup.addItems(["error", "first", "last"])      # core.far.survey.DUPLICATES
        self.dup.setToolTip("a point id that appears twice: refuse the file (error), or keep "
                            "its first or last occurrence and drop the others (as "
                            "posemeter points --duplicates)")
        self.dup.currentTextChanged.connect(self._reload)
        top.addWidget(self.dup)
        self.b_save = QPushButton("Save as CSV (id,X,Y,Z)…")
        self.b_save.setEnabled(False)
        self.b_save.clicked.connect(self._save)
        top.addWidget(self.b_save)
        top.addStretch(1)
        lay.addLayout(top)
        self.summary = _label("No survey read yet.")
        lay.addWidget(self.summary)
        self.table = _table(["id", "X (mm)", "Y (mm)", "Z (mm)", "from", "file line"])
        lay.addWidget(self.table, 1)
        return w

    def _page_obs(self) -> QWidget:
        w, lay = self._page("2. Observations", "the sub-pixel peak u of each surveyed point "
                            "on each line camera (id,camera,u, as `calibrate linecams` "
                            "takes it) and the cameras' INTRINSICS.json.")
        row = QHBoxLayout()
        b1 = QPushButton("Open observations (id,camera,u)…")
        b1.clicked.connect(self._open_obs)
        b2 = QPushButton("Open INTRINSICS.json…")
        b2.clicked.connect(self._open_intr)
        row.addWidget(b1)
        row.addWidget(b2)
        row.addStretch(1)
        lay.addLayout(row)
        self.obs_info = _label("")
        lay.addWidget(self.obs_info)
        self.match_info = _label("")
        lay.addWidget(self.match_info)
        self.match_table = _table(["id", "X (mm)", "Y (mm)", "Z (mm)", "status"])
        self.match_table.itemSelectionChanged.connect(
            lambda: self._table_selected(self.match_table))
        lay.addWidget(self.match_table, 1)
        return w

    def _page_calibrate(self) -> QWidget:
        w, lay = self._page("3. Calibrate", "eq. (6)–(9) per camera by SVD, then the chosen "
                            "refinement; Table 1 over the calibration points.  Runs on a "
                            "worker thread.")
        from core.far.linecal import DEFAULT_REFINEMENT, REFINEMENTS
        row = QHBoxLayout()
        row.addWidget(QLabel("refinement:"))
        self.refine = QComboBox()
        self.refine.addItems(list(REFINEMENTS))
        self.refine.setCurrentText(DEFAULT_REFINEMENT)
        self.refine.setToolTip("as --refine of `calibrate linecams` (plane: eq. 10, default)")
        self.refine.currentTextChanged.connect(self._refine_changed)
        row.addWidget(self.refine)
        self.b_cal = QPushButton("Calibrate")
        self.b_cal.setToolTip("Ctrl+Return")
        self.b_cal.clicked.connect(self.calibrate)
        self.b_cancel = QPushButton("Cancel")
        self.b_cancel.setToolTip("Escape")
        self.b_cancel.setEnabled(False)
        self.b_cancel.clicked.connect(self.cancel)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.progress.setFormat("")
        row.addWidget(self.b_cal)
        row.addWidget(self.b_cancel)
        row.addWidget(self.progress, 1)
        lay.addLayout(row)
        self.cal_status = _label("")
        lay.addWidget(self.cal_status)
        self.cli_text = QPlainTextEdit()
        self.cli_text.setReadOnly(True)
        mono = QFont("monospace")
        mono.setStyleHint(QFont.Monospace)
        self.cli_text.setFont(mono)
        self.cli_text.setLineWrapMode(QPlainTextEdit.NoWrap)
        self.cli_text.setToolTip("what `posemeter calibrate linecams` prints for these inputs")
        lay.addWidget(self.cli_text, 1)
        return w

    def _page_residuals(self) -> QWidget:
        w, lay = self._page("4. Residuals", "each calibration point reconstructed with the "
                            "calibrated rig against its surveyed position (seed 001 Table "
                            f"1); click a header to sort. The {N_WORST} largest δ are marked, "
                            f"δ over {GOAL_DELTA_PERCENT} % (the paper's goal) is red.")
        self.res_summary = _label("")
        lay.addWidget(self.res_summary)
        self.residual_table = _table(RESIDUAL_COLS)
        self.residual_table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.residual_table.horizontalHeader().setStretchLastSection(True)
        self.residual_table.horizontalHeaderItem(len(RESIDUAL_COLS) - 1).setToolTip(
            "RMS over the cameras of the surveyed point projected by the calibrated camera "
            "minus its observed u: a large one points at a wrong observation")
        self.residual_table.setSortingEnabled(True)
        self.residual_table.itemSelectionChanged.connect(
            lambda: self._table_selected(self.residual_table))
        lay.addWidget(self.residual_table, 1)
        return w

    def _page_view(self) -> QWidget:
        w, lay = self._page("5. Points and cameras", "three projections of the survey frame. "
                            "Blue: calibration points; orange: the worst; grey: not used. "
                            "Cameras: ▲ and their viewing direction; the dashed line is the "
                            "cylinder axis, along which a line camera's position is not "
                            "determined (t2).")
        grid = QGridLayout()
        self.views = {}
        for k, (a, b) in enumerate(((0, 1), (0, 2), (1, 2))):
            names = "XYZ"
            pw = pg.PlotWidget()
            pw.setBackground("w")
            p = pw.getPlotItem()
            p.setTitle(f"{names[a]}–{names[b]}", color="#222", size="10pt")
            p.setLabel("bottom", f"{names[a]} (mm)")
            p.setLabel("left", f"{names[b]} (mm)")
            for side in ("left", "bottom"):
                p.getAxis(side).enableAutoSIPrefix(False)
            p.showGrid(x=True, y=True, alpha=0.25)
            self.views[(a, b)] = pw
            grid.addWidget(pw, k // 2, k % 2)
        side = QVBoxLayout()
        self.b_zoom = QPushButton("Zoom to the cameras")
        self.b_zoom.setCheckable(True)
        self.b_zoom.setToolTip("the cameras are a few hundred mm apart, the points up to tens "
                               "of metres away: show the head, or everything")
        self.b_zoom.toggled.connect(self._zoom_toggled)
        side.addWidget(self.b_zoom, 0, Qt.AlignLeft)
        self.view_info = _label("")
        side.addWidget(self.view_info)
        self.sel_info = _label("")
        self.sel_info.setStyleSheet(f"color: {RED}")
        side.addWidget(self.sel_info)
        side.addStretch(1)
        grid.addLayout(side, 1, 1)
        lay.addLayout(grid, 1)
        return w

    def _page_save(self) -> QWidget:
        w, lay = self._page("6. Save RIG.json", "the file `posemeter calibrate linecams -o` "
                            "writes; `posemeter locate`, the far pipeline and the rig "
                            "configuration (calibrations.linecams) read it.")
        self.b_save_rig = QPushButton("Save RIG.json…")
        self.b_save_rig.setToolTip("Ctrl+S")
        self.b_save_rig.clicked.connect(self._save_rig_dialog)
        row = QHBoxLayout()
        row.addWidget(self.b_save_rig)
        row.addStretch(1)
        lay.addLayout(row)
        self.save_info = _label("")
        lay.addWidget(self.save_info)
        lay.addStretch(1)
        return w

    # ------------------------------------------------------------------ steps
    def why_not_past(self, k: int) -> str | None:
        key = STEPS[k][0]
        return None if key == "save" else self.model.blocked(key)

    def go(self, index: int) -> bool:
        """Go to step ``index``; refused (False, reason shown) past a blocked step."""
        index = max(0, min(index, len(STEPS) - 1))
        self.step_list.setCurrentRow(index)
        return self.pages.currentIndex() == index

    def _step_selected(self, index: int) -> None:
        if index < 0:
            return
        for k in range(index):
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
        """Step marks, Next and its reason, the Save buttons."""
        m = self.model
        for k, (key, title) in enumerate(STEPS):
            why = self.why_not_past(k) if key != "save" else m.blocked("save")
            it = self.step_list.item(k)
            if it is not None:
                it.setText(("✓ " if not why else "• ") + title)
                it.setToolTip(why or (m.step_summary(key) or "complete"))
        cur = self.pages.currentIndex()
        last = cur >= len(STEPS) - 1
        why = None if last else self.why_not_past(cur)
        if why and self.busy and STEPS[cur][0] == "calibrate":
            why = "the calibration is running"
        self.b_next.setEnabled(not last and not why)
        self.b_back.setEnabled(cur > 0)
        self.reason.setText(f"Next is blocked: {why}" if why else "")
        self.b_save.setEnabled(m.points is not None)
        self.b_save_rig.setEnabled(m.result_valid and not self.busy)
        self.b_cal.setEnabled(not self.busy)
        self.b_cancel.setEnabled(self.busy)

    @property
    def busy(self) -> bool:
        return self.thread is not None

    def _ask(self, title: str, text: str) -> bool:
        return QMessageBox.question(self, title, text, QMessageBox.Yes | QMessageBox.No,
                                    QMessageBox.No) == QMessageBox.Yes   # Enter keeps

    def _may_discard(self, what: str) -> bool:
        """Ask before an input change discards a calibration that was not saved."""
        m = self.model
        if not m.result_valid or m.saved_path:
            return True
        return self.confirm("Discard the calibration?",
                            f"{what} makes the calibration of the line cameras outdated "
                            "(it was not saved). Continue?")

    # ------------------------------------------------------------------ step 1
    def _open(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Total-station points", "",
                                              "Survey (*.csv *.gsi *.txt);;All files (*)")
        if path:
            self.load(path)

    def _reload(self, *_):
        if self.model.points_path:
            self.load(self.model.points_path)

    def load(self, path: str, fmt: str | None = None, duplicates: str | None = None) -> bool:
        """Read the total-station file ``path``; False (the reader's one-line message
        shown) when it is not usable.  ``duplicates`` (``error``/``first``/``last``) and
        ``fmt`` set the page's choices."""
        for box, val in ((self.dup, duplicates), (self.fmt, fmt)):
            if val is not None and val != box.currentText():
                box.blockSignals(True)
                box.setCurrentText(val)
                box.blockSignals(False)
        if not self._may_discard(f"Reading {Path(path).name}"):
            for box, val in zip((self.fmt, self.dup), self._read_choice):   # as read
                box.blockSignals(True)
                box.setCurrentText(val)
                box.blockSignals(False)
            return False
        self._read_choice = (self.fmt.currentText(), self.dup.currentText())
        f = self.fmt.currentText()
        err = self.model.load_points(path, None if f == "auto" else f, self.dup.currentText())
        self._show_points(err)
        self._show_obs()
        self._results_changed()
        return err is None

    @property
    def points(self):
        return self.model.points

    def _show_points(self, err: str | None) -> None:
        pts, path = self.model.points, self.model.points_path
        if err:
            self.table.setRowCount(0)
            hint = ("<br>(the ids repeat: choose <i>first</i> or <i>last</i> under "
                    "\"duplicate ids\" to keep one occurrence)" if "--duplicates" in err else "")
            self.summary.setText(f"<b>not read</b>: {_h(err)}{hint}")
            self.summary.setStyleSheet(f"color: {RED}")
            return
        self.summary.setStyleSheet("")
        self.table.setRowCount(len(pts))
        polar = pts.polar if pts.polar is not None else np.zeros(len(pts), bool)
        for r in range(len(pts)):
            vals = ([str(pts.ids[r])] + [f"{x:.2f}" for x in pts.xyz[r]]
                    + ["polar" if polar[r] else "XYZ", str(pts.lines[r])])
            for c, v in enumerate(vals):
                it = QTableWidgetItem(v)
                if c:
                    it.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
                self.table.setItem(r, c, it)
        lo, hi = pts.xyz.min(0), pts.xyz.max(0)
        notes = "".join(f"<br>note: {_h(n)}" for n in pts.notes)
        self.summary.setText(
            f"<b>{_h(Path(path).name)}</b>: {_h(pts.summary())}.<br>Extent X "
            f"{lo[0]:.0f}…{hi[0]:.0f}, Y {lo[1]:.0f}…{hi[1]:.0f}, Z {lo[2]:.0f}…{hi[2]:.0f} mm."
            f"{notes}")

    def _save(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save points", "points.csv", "CSV (*.csv)")
        if path:
            self.save(path)

    def save(self, path: str) -> None:
        """The points read as ``id,X,Y,Z`` mm (:func:`core.io.fileio.write_table`, atomic)."""
        from core.io.fileio import write_table
        p = self.model.points
        write_table(path, {"id": p.ids, "X": p.xyz[:, 0], "Y": p.xyz[:, 1], "Z": p.xyz[:, 2]})
        self.summary.setText(self.summary.text() + f"<br>saved {_h(str(path))}")

    # ------------------------------------------------------------------ step 2
    def _open_obs(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Line-camera observations id,camera,u", "",
                                              "CSV (*.csv *.txt);;All files (*)")
        if path:
            self.load_obs(path)

    def _open_intr(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "INTRINSICS.json", "",
                                              "JSON (*.json);;All files (*)")
        if path:
            self.load_intrinsics(path)

    def load_obs(self, path: str) -> bool:
        """Read the observations; False (the one-line error on this page) if unusable."""
        if not self._may_discard(f"Reading {Path(path).name}"):
            return False
        err = self.model.load_obs(path)
        self._show_obs()
        self._results_changed()
        return err is None

    def load_intrinsics(self, path: str) -> bool:
        """Read INTRINSICS.json; False (the one-line error on this page) if unusable."""
        if not self._may_discard(f"Reading {Path(path).name}"):
            return False
        err = self.model.load_intrinsics(path)
        self._show_obs()
        self._results_changed()
        return err is None

    def _show_obs(self) -> None:
        m = self.model
        parts = []
        for what, path, obj, err in (("observations", m.obs_path, m.obs, m.obs_error),
                                     ("intrinsics", m.intr_path, m.intr, m.intr_error)):
            if err:
                parts.append(f"<span style='color:{RED}'><b>{what} not read</b>: "
                             f"{_h(err)}</span>")
            elif obj is not None:
                n = (f"{len(obj['id'])} rows" if what == "observations"
                     else f"cameras {', '.join(obj)}")
                parts.append(f"{what}: <b>{_h(Path(path).name)}</b> ({n})")
            else:
                parts.append(f"{what}: not opened yet")
        self.obs_info.setText("<br>".join(parts))
        problem = m.match_error or (m.camera_problems[0] if m.camera_problems else None)
        if problem and m.obs_error is None and m.intr_error is None:
            self.match_info.setText(f"<span style='color:{RED}'><b>cannot calibrate</b>: "
                                    f"{_h(problem)}</span>")
        elif m.inputs is not None:
            rows = m.coverage()
            bad = sum(not r.used for r in rows)
            self.match_info.setText(_h(m.match_summary()) + (
                f"<br><span style='color:{RED}'>{bad} id(s) cannot calibrate: see the status "
                "column (listed first)</span>" if bad else ""))
        else:
            self.match_info.setText("")
        self._fill_match()

    def _fill_match(self) -> None:
        m = self.model
        cams = list(m.intr) if m.intr is not None else []
        cols = ["id", "X (mm)", "Y (mm)", "Z (mm)"] + [f"u {c} (px)" for c in cams] + ["status"]
        t = self.match_table
        t.setSortingEnabled(False)
        t.setColumnCount(len(cols))
        t.setHorizontalHeaderLabels(cols)
        rows = m.coverage()
        rows = [r for r in rows if not r.used] + [r for r in rows if r.used]   # problems first
        t.setRowCount(len(rows))
        for i, r in enumerate(rows):
            items = [QTableWidgetItem(r.id)] + [_Num(v) for v in r.xyz] + \
                    [_Num(v, "{:.2f}") for v in r.u] + [QTableWidgetItem(r.reason)]
            for c, it in enumerate(items):
                if not r.used:
                    it.setForeground(QBrush(QColor(RED)))
                t.setItem(i, c, it)
        h = t.horizontalHeader()
        h.setSectionResizeMode(QHeaderView.ResizeToContents)
        h.setSectionResizeMode(len(cols) - 1, QHeaderView.Stretch)
        h.setSortIndicator(-1, Qt.AscendingOrder)      # problems first until a header click
        t.setSortingEnabled(True)

    # ------------------------------------------------------------------ step 3
    def _refine_changed(self, text: str) -> None:
        from core.far.linecal import DEFAULT_REFINEMENT
        self.model.set_refine(None if text == DEFAULT_REFINEMENT else text)
        self._results_changed()

    def calibrate(self) -> bool:
        """Start the calibration on a worker thread; False (reason shown) if incomplete."""
        if self.busy:
            return False
        self.go(2)
        try:
            inputs, refine, rev = self.model.calibration_job()
        except ValueError as exc:
            self.cal_status.setText(f"cannot calibrate: {_h(str(exc))}")
            self.cal_status.setStyleSheet(f"color: {RED}")
            self.refresh()
            return False
        self.job_revision = rev
        self.thread = CalibrationThread(inputs, refine)
        self.thread.progressed.connect(self._progressed)
        self.thread.succeeded.connect(self._done)
        self.thread.failed.connect(self._failed)
        self.thread.cancelled.connect(self._cancelled)
        th = self.thread
        _RUNNING.add(th)
        th.finished.connect(lambda: (th.wait(), _RUNNING.discard(th)))   # deleted once ended
        self.progress.setRange(0, 0)
        self.progress.setStyleSheet("")
        self.cal_status.setStyleSheet("")
        self.cal_status.setText(f"calibrating {len(inputs.cameras)} cameras from "
                                f"{len(inputs.ids)} points…")
        self.cli_text.setPlainText("")
        self.refresh()
        th.start()
        return True

    def cancel(self) -> bool:
        """Stop the running calibration at its next stage (nothing changes)."""
        if not self.busy:
            return False
        self.thread.cancel()
        self.cal_status.setText("cancelling…")
        self.b_cancel.setEnabled(False)
        return True

    def _progressed(self, done: int, total: int, what: str) -> None:
        if self.sender() is not self.thread:
            return
        self.progress.setRange(0, total)
        self.progress.setValue(done)
        self.progress.setFormat(f"{done}/{total} {what}")

    def _end_job(self, ok: bool) -> None:
        self.thread = None
        self.progress.setRange(0, 1)
        self.progress.setValue(1 if ok else 0)
        self.progress.setFormat("done" if ok else "")
        self.progress.setStyleSheet("" if ok else f"QProgressBar {{ border: 2px solid {RED} }}")

    def _cancelled(self) -> None:
        if self.sender() is not self.thread:
            return
        self._end_job(False)
        self.progress.setStyleSheet("")
        self.cal_status.setText("cancelled: nothing was changed" + (
            "; the previous calibration is kept" if self.model.result_valid else ""))
        self.cal_status.setStyleSheet(f"color: {GREY}")
        self.refresh()

    def _failed(self, msg: str) -> None:
        if self.sender() is not self.thread:
            return
        self._end_job(False)
        msg = self.model.fail(msg)
        self.cal_status.setText(f"<b>calibration failed</b>: {_h(msg)}")
        self.cal_status.setStyleSheet(f"color: {RED}")
        self._results_changed()
        self.calibrated.emit()

    def _done(self, cal) -> None:
        if self.sender() is not self.thread:
            return
        self._end_job(True)
        self.model.accept(cal, self.job_revision)
        stale = not self.model.result_valid
        self.cal_status.setText("the inputs changed while calibrating: calibrate again" if stale
                                else f"calibrated {len(cal.rig)} cameras")
        self.cal_status.setStyleSheet(f"color: {RED if stale else GREEN}")
        self._results_changed()
        self.calibrated.emit()

    # ------------------------------------------------------------------ steps 4-5
    def _results_changed(self) -> None:
        m = self.model
        if m.result_valid:
            self.cli_text.setPlainText("\n".join(m.report_lines()))
            self._fill_residuals()
        else:
            if m.result is not None or self.residual_table.rowCount():
                self.res_summary.setText("outdated — the inputs changed since this "
                                         "calibration: calibrate again")
                self.res_summary.setStyleSheet(f"color: {RED}")
                self.cli_text.setPlainText("")
            self.residual_table.setRowCount(0)
            self.save_info.setText("")
        self._draw_view()
        self.refresh()

    def _fill_residuals(self) -> None:
        m = self.model
        r = m.residuals()
        worst = set(m.worst().tolist())
        t = self.residual_table
        t.setSortingEnabled(False)
        t.setRowCount(len(r["ids"]))
        for i in range(len(r["ids"])):
            vals = [QTableWidgetItem(r["ids"][i]), _Num(r["n_cams"][i], "{:.0f}")]
            vals += [_Num(v, "{:.1f}") for v in r["surveyed"][i]]
            vals += [_Num(v, "{:.2f}") for v in r["d"][i]]
            vals += [_Num(r["dist"][i]), _Num(r["delta_percent"][i], "{:.3f}"),
                     _Num(r["image_rms_px"][i], "{:.3f}")]
            over = r["delta_percent"][i] > GOAL_DELTA_PERCENT
            for c, it in enumerate(vals):
                if i in worst:
                    it.setBackground(QBrush(QColor(AMBER)))
                    it.setToolTip(f"one of the {N_WORST} largest δ")
                if over:
                    it.setForeground(QBrush(QColor(RED)))
                t.setItem(i, c, it)
        t.setSortingEnabled(True)
        t.sortItems(RESIDUAL_COLS.index("δ (%)"), Qt.DescendingOrder)
        cal = m.result
        s = cal.stats
        names = ", ".join(f"{r['ids'][k]} {r['delta_percent'][k]:.3f} %" for k in m.worst())
        refused = int(np.sum(~np.isfinite(r["delta_percent"])))
        if s is None:
            self.res_summary.setText("no calibration point could be reconstructed (each needs ≥ "
                                     "3 cameras, both horizontal-angle cameras among them)")
            self.res_summary.setStyleSheet(f"color: {RED}")
            return
        good = 100 * s.delta_max < GOAL_DELTA_PERCENT
        self.res_summary.setStyleSheet("")
        self.res_summary.setText(
            f"<b>Table 1</b> ({cal.method} refinement, {s.n} of {len(r['ids'])} points "
            f"reconstructed{f', {refused} not' if refused else ''}): RMSE X {s.rmse[0]:.2f}, "
            f"Y {s.rmse[1]:.2f}, Z {s.rmse[2]:.2f} mm; relative error δ max "
            f"{100 * s.delta_max:.3f} %, mean {100 * s.delta_mean:.3f} % "
            f"<span style='color:{GREEN if good else RED}'>(goal &lt; {GOAL_DELTA_PERCENT} %)"
            f"</span><br>worst: {_h(names)}<br><span style='color:{GREY}'>paper: RMSE "
            "X 7.48, Y 2.35, Z 33.42 mm; δ max 0.37 %, mean 0.13 %</span>")

    def _draw_view(self) -> None:
        m = self.model
        for pw in self.views.values():
            pw.getPlotItem().clear()
        self._sel_items = []
        if m.points is None:
            self.view_info.setText("")
            self.sel_info.setText("")
            return
        xyz = m.points.xyz
        used = np.zeros(len(xyz), bool)
        if m.inputs is not None:
            used = np.isin(m.points.ids.astype(str), m.inputs.ids.astype(str))
        worst_xyz = np.zeros((0, 3))
        poses = None
        if m.result_valid:
            worst_xyz = m.result.surveyed[m.worst()]
            poses = m.camera_poses()
        ext = float(np.ptp(xyz, axis=0).max()) if len(xyz) > 1 else 1000.0
        for (a, b), pw in self.views.items():
            p = pw.getPlotItem()
            if (~used).any():
                p.addItem(pg.ScatterPlotItem(xyz[~used, a], xyz[~used, b], size=7,
                                             pen=pg.mkPen("#888"), brush=None, symbol="o"))
            p.addItem(pg.ScatterPlotItem(xyz[used, a], xyz[used, b], size=6, pen=None,
                                         brush=pg.mkBrush("#1f5fbf")))
            if len(worst_xyz):
                p.addItem(pg.ScatterPlotItem(worst_xyz[:, a], worst_xyz[:, b], size=10,
                                             pen=pg.mkPen("#e65100", width=2), brush=None))
            if poses is not None:
                L = 0.12 * ext
                for name, c, v, ax in zip(poses["names"], poses["position"], poses["view"],
                                          poses["axis"]):
                    p.plot([c[a], c[a] + L * v[a]], [c[b], c[b] + L * v[b]],
                           pen=pg.mkPen("#2e7d32", width=2))
                    p.plot([c[a] - 0.03 * ext * ax[a], c[a] + 0.03 * ext * ax[a]],
                           [c[b] - 0.03 * ext * ax[b], c[b] + 0.03 * ext * ax[b]],
                           pen=pg.mkPen("#2e7d32", width=1, style=Qt.DashLine))
                    p.addItem(pg.ScatterPlotItem([c[a]], [c[b]], size=11, symbol="t1",
                                                 brush=pg.mkBrush("#2e7d32"), pen=None))
                    txt = pg.TextItem(name, color="#2e7d32", anchor=(0, 1))
                    txt.setPos(c[a], c[b])
                    p.addItem(txt)
            p.getViewBox().setAspectLocked(True)
        self._zoom_toggled(self.b_zoom.isChecked())
        lines = [f"{int(used.sum())} calibration points, {int((~used).sum())} not used"]
        if poses is not None:
            for name, c, v in zip(poses["names"], poses["position"], poses["view"]):
                lines.append(f"camera {name}: at ({c[0]:.0f}, {c[1]:.0f}, {c[2]:.0f}) mm, "
                             f"looking ({v[0]:+.3f}, {v[1]:+.3f}, {v[2]:+.3f})")
        else:
            lines.append("cameras appear once calibrated")
        self.view_info.setText("<br>".join(_h(s) for s in lines))
        self._draw_selection()

    def _table_selected(self, t: QTableWidget) -> None:
        rows = {i.row() for i in t.selectedItems()}
        if len(rows) == 1:
            it = t.item(rows.pop(), 0)
            if it is not None:
                self.select_point(it.text())

    def select_point(self, pid: str | None) -> None:
        """Mark point ``pid`` in the three projections (a table row was selected)."""
        self.selected = pid
        self._draw_selection()

    def _draw_selection(self) -> None:
        for p, item in self._sel_items:
            p.removeItem(item)
        self._sel_items = []
        m, pid = self.model, self.selected
        if pid is None or m.points is None or pid not in set(m.points.ids.astype(str)):
            self.sel_info.setText("")
            return
        xyz = m.points.xyz[list(m.points.ids.astype(str)).index(pid)]
        for (a, b), pw in self.views.items():
            p = pw.getPlotItem()
            mark = pg.ScatterPlotItem([xyz[a]], [xyz[b]], size=18, symbol="+",
                                      pen=pg.mkPen("#c62828", width=2), brush=None)
            txt = pg.TextItem(pid, color="#c62828", anchor=(-0.2, 1.2))
            txt.setPos(xyz[a], xyz[b])
            for item in (mark, txt):
                p.addItem(item)
                self._sel_items.append((p, item))
        extra = ""
        if m.result_valid:
            r = m.residuals()
            k = np.flatnonzero(r["ids"] == pid)
            if k.size and np.isfinite(r["delta_percent"][k[0]]):
                dx, dy, dz = r["d"][k[0]]
                extra = (f"; ΔX {dx:.2f}, ΔY {dy:.2f}, ΔZ {dz:.2f} mm, δ "
                         f"{r['delta_percent'][k[0]]:.3f} %")
        self.sel_info.setText(f"selected {_h(pid)} at ({xyz[0]:.0f}, {xyz[1]:.0f}, "
                              f"{xyz[2]:.0f}) mm{_h(extra)} (red +)")

    def _zoom_toggled(self, on: bool) -> None:
        """The head (cameras ± 1 m) or all points and cameras."""
        m = self.model
        self.b_zoom.setText("Show everything" if on else "Zoom to the cameras")
        on = on and m.result_valid
        self.b_zoom.setEnabled(m.result_valid)
        head = m.camera_poses()["position"] if on else None
        for (a, b), pw in self.views.items():
            vb = pw.getPlotItem().getViewBox()
            if head is None:
                vb.autoRange()
            else:
                lo, hi = head.min(0) - 1000.0, head.max(0) + 1000.0
                vb.setRange(xRange=(lo[a], hi[a]), yRange=(lo[b], hi[b]), padding=0)

    # ------------------------------------------------------------------ step 6
    def _save_rig_dialog(self) -> None:
        if self.model.blocked("save"):
            self.go(5)
            self.save_info.setText(f"nothing to save: {_h(self.model.blocked('save'))}")
            self.save_info.setStyleSheet(f"color: {RED}")
            return
        path, _ = QFileDialog.getSaveFileName(self, "Save RIG.json", "RIG.json", "JSON (*.json)",
                                              options=QFileDialog.DontConfirmOverwrite)
        if path:
            self.save_rig(path)

    def save_rig(self, path: str) -> str | None:
        """Write RIG.json (atomic; asks before overwriting); the path, or None."""
        why = self.model.blocked("save")
        if why:
            self.save_info.setText(f"nothing to save: {_h(why)}")
            self.save_info.setStyleSheet(f"color: {RED}")
            return None
        if Path(path).exists() and not self.confirm(
                "Overwrite?", f"{path} exists. Replace it with this calibration?"):
            self.save_info.setText(f"not saved: {_h(str(path))} kept as it was")
            self.save_info.setStyleSheet(f"color: {GREY}")
            return None
        try:
            self.model.save(path)
        except OSError as exc:
            self.save_info.setText(f"not saved: {_h(str(exc))}")
            self.save_info.setStyleSheet(f"color: {RED}")
            return None
        self.save_info.setText(f"saved {_h(str(path))} — `posemeter locate "
                               f"{_h(Path(path).name)} OBS.csv -o OUT.csv` reads it")
        self.save_info.setStyleSheet(f"color: {GREEN}")
        self.refresh()
        return str(path)
