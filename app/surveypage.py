"""Total-station import page: read a CSV or Leica GSI-8/16 file and show what was read.

Uses :func:`core.far.survey.read_points` (the reader of ``posemeter points`` and
``posemeter calibrate linecams``): the table lists every point read (id, X, Y, Z in
mm, source line); the summary says the format, how many points were read and how
many blocks were skipped (angle/distance-only GSI blocks, which carry no
coordinates), and any notes of the reader.  "Save as CSV" writes ``id,X,Y,Z`` with
:func:`core.io.fileio.write_table` (atomic), the input of the line-camera calibration.
"""

from __future__ import annotations

from pathlib import Path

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
        self.b_save = QPushButton("Save as CSV (id,X,Y,Z)…")
        self.b_save.setEnabled(False)
        self.b_save.clicked.connect(self._save)
        top.addWidget(self.b_save)
        top.addStretch(1)
        self.summary = QLabel("Total-station points for the line-camera calibration: CSV "
                              "id,X,Y,Z (mm, or '# units: m') or a Leica GSI-8/GSI-16 export.")
        self.summary.setWordWrap(True)
        self.table = QTableWidget(0, 5)
        self.table.setHorizontalHeaderLabels(["id", "X (mm)", "Y (mm)", "Z (mm)", "file line"])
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

    def load(self, path: str, fmt: str | None = None) -> bool:
        """Read ``path``; False (and the reader's message shown) when it is not usable."""
        from core.far.survey import read_points
        from core.io.errors import InputError
        fmt = fmt or (None if self.fmt.currentText() == "auto" else self.fmt.currentText())
        try:
            pts = read_points(path, fmt)
        except InputError as exc:
            self.points = None
            self.table.setRowCount(0)
            self.b_save.setEnabled(False)
            self.summary.setText(f"<b>not read</b>: {exc}")
            return False
        self.points = pts
        self.table.setRowCount(len(pts))
        for r in range(len(pts)):
            vals = [str(pts.ids[r])] + [f"{x:.2f}" for x in pts.xyz[r]] + [str(pts.lines[r])]
            for c, v in enumerate(vals):
                it = QTableWidgetItem(v)
                if c:
                    it.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
                self.table.setItem(r, c, it)
        lo, hi = pts.xyz.min(0), pts.xyz.max(0)
        notes = "".join(f"<br>note: {n}" for n in pts.notes)
        self.summary.setText(
            f"<b>{Path(path).name}</b>: format {pts.format.upper()}, <b>{len(pts)} points read</b>, "
            f"{pts.skipped} block(s) without coordinates skipped. Extent X {lo[0]:.0f}…{hi[0]:.0f}, "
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



