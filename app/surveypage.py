"""Total-station import page: read a CSV or Leica GSI-8/16 file and show what was read.

Uses :func:`core.far.survey.read_points` (the reader of ``posemeter points`` and
``posemeter calibrate linecams``): the table lists every point read (id, X, Y, Z in
mm, how it was obtained, source line); the summary is the reader's own
(:meth:`core.far.survey.SurveyPoints.summary`, the line ``posemeter points`` prints):
the format, how many points came with coordinates and how many were reduced from
polar observations (and from which words, units and stations), what was skipped and,
with "duplicate ids: first/last", which repeated ids were dropped.  A file whose ids
repeat (a new station numbering from 1 again) is refused under "error" with the way
out named.  "Save as CSV" writes ``id,X,Y,Z`` with :func:`core.io.fileio.write_table`
(atomic), the input of the line-camera calibration.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)


class SurveyPage(QWidget):
    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.points = None
        top = QHBoxLayout()
        b = QPushButton("Open survey file…")
        b.clicked.connect(self._open)
        top.addWidget(b)
        top.addWidget(QLabel("format:"))
        self.fmt = QComboBox()
        self.fmt.addItems(["auto", "csv", "gsi"])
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
        self.summary = QLabel("Total-station points for the line-camera calibration: CSV "
                              "id,X,Y,Z (mm, or '# units: m') or a Leica GSI-8/GSI-16 export.")
        self.summary.setWordWrap(True)
        self.path: str | None = None
        self.table = QTableWidget(0, 6)
        self.table.setHorizontalHeaderLabels(["id", "X (mm)", "Y (mm)", "Z (mm)", "from",
                                              "file line"])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QTableWidget.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        lay = QVBoxLayout(self)
        lay.addLayout(top)
        lay.addWidget(self.summary)
        lay.addWidget(self.table, 1)

    def _open(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Total-station points", "",
                                              "Survey (*.csv *.gsi *.txt);;All files (*)")
        if path:
            self.load(path)

    def _reload(self, *_):
        if self.path:
            self.load(self.path)

    def load(self, path: str, fmt: str | None = None, duplicates: str | None = None) -> bool:
        """Read ``path``; False (and the reader's message shown) when it is not usable.
        ``duplicates`` (``error``/``first``/``last``) sets the page's choice."""
        from core.far.survey import read_points
        from core.io.errors import InputError
        self.path = str(path)
        if duplicates is not None and duplicates != self.dup.currentText():
            self.dup.blockSignals(True)
            self.dup.setCurrentText(duplicates)
            self.dup.blockSignals(False)
        fmt = fmt or (None if self.fmt.currentText() == "auto" else self.fmt.currentText())
        try:
            pts = read_points(path, fmt, duplicates=self.dup.currentText())
        except InputError as exc:
            self.points = None
            self.table.setRowCount(0)
            self.b_save.setEnabled(False)
            hint = ("<br>(the ids repeat: choose <i>first</i> or <i>last</i> under "
                    "\"duplicate ids\" to keep one occurrence)"
                    if "--duplicates" in str(exc) else "")
            self.summary.setText(f"<b>not read</b>: {html.escape(str(exc))}{hint}")
            return False
        self.points = pts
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
        notes = "".join(f"<br>note: {html.escape(n)}" for n in pts.notes)
        self.summary.setText(
            f"<b>{html.escape(Path(path).name)}</b>: {html.escape(pts.summary())}.<br>Extent X {lo[0]:.0f}…{hi[0]:.0f}, "
            f"Y {lo[1]:.0f}…{hi[1]:.0f}, Z {lo[2]:.0f}…{hi[2]:.0f} mm.{notes}")
        self.b_save.setEnabled(True)
        return True

    def _save(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save points", "points.csv", "CSV (*.csv)")
        if path:
            self.save(path)

    def save(self, path: str) -> None:
        from core.io.fileio import write_table
        p = self.points
        write_table(path, {"id": p.ids, "X": p.xyz[:, 0], "Y": p.xyz[:, 1], "Z": p.xyz[:, 2]})
        self.summary.setText(self.summary.text() + f"<br>saved {path}")



