"""Session report page: open a recorded session (.h5), show its summary, export HTML
and the data (CSV, JSON).

Reading (:func:`core.session.read_session`, which checks every chunk) and the
summary (:func:`core.session.report.summary_text`) run on a worker thread, as
does the HTML export (:func:`core.session.report.write_report`, plots embedded);
results come back through the bridge.  A damaged or foreign file shows the
reader's one-line message.  *Export data…* writes the results and their errors through
:func:`core.session.export.export_session` — what ``posemeter export`` writes: a ``.json``
file (one object), a ``.csv`` file (one group) or a folder of CSV files, one per group.
"""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtGui import QFont
from PySide6.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QPlainTextEdit,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from app.qtbridge import Bridge
from app.workers import run_job


def _load(path: str):
    from core.session import read_session
    from core.session.report import build_model, summary_text
    s = read_session(path, streams="1d")
    return s, summary_text(s, build_model(s))


class ReportView(QWidget):
    finished = Signal()      # a load or export ended (see ``status``)

    def __init__(self, bridge: Bridge, parent: QWidget | None = None):
        super().__init__(parent)
        self.bridge = bridge
        self.session = None
        self.path = ""
        self.text = ""
        self.error: str | None = None
        top = QHBoxLayout()
        b = QPushButton("Open session…")
        b.clicked.connect(self._open)
        self.b_html = QPushButton("Export HTML report…")
        self.b_html.setEnabled(False)
        self.b_html.clicked.connect(self._export_dialog)
        self.b_data = QPushButton("Export data (CSV/JSON)…")
        self.b_data.setToolTip("the session's results and errors, as `posemeter export` "
                               "writes them: a .json file, a .csv file (one group) or a "
                               "folder of CSV files")
        self.b_data.setEnabled(False)
        self.b_data.clicked.connect(self._export_data_dialog)
        self.status = QLabel("Open a session file (.h5) recorded by the dashboard, "
                             "posemeter acquire or posemeter simulate.")
        self.status.setWordWrap(True)
        top.addWidget(b)
        top.addWidget(self.b_html)
        top.addWidget(self.b_data)
        top.addWidget(self.status, 1)
        self.view = QPlainTextEdit()
        self.view.setReadOnly(True)
        mono = QFont("monospace")
        mono.setStyleHint(QFont.Monospace)
        self.view.setFont(mono)
        lay = QVBoxLayout(self)
        lay.addLayout(top)
        lay.addWidget(self.view, 1)

    def _open(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Session", "", "posemeter session (*.h5)")
        if path:
            self.open_session(path)

    def open_session(self, path: str) -> None:
        self.status.setText(f"reading {path} …")
        self.b_html.setEnabled(False)
        self.b_data.setEnabled(False)
        self.path = path
        run_job(self.bridge, lambda: _load(path), self._loaded, self._failed, self)

    def _loaded(self, result) -> None:
        self.session, self.text = result
        self.error = None
        self.view.setPlainText(self.text)
        self.status.setText(f"{self.path}: {self.session.kind} session, {self.session.status}")
        self.b_html.setEnabled(True)
        self.b_data.setEnabled(True)
        self.finished.emit()

    def _failed(self, msg: str) -> None:
        self.error = msg
        self.status.setText(f"error: {msg}")
        self.finished.emit()

    def _export_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "HTML report", "report.html", "HTML (*.html)")
        if path:
            self.export_html(path)

    def export_html(self, path: str) -> None:
        from core.session import read_session
        from core.session.report import write_report
        src = self.path
        self.status.setText(f"writing {path} …")

        def job():
            return write_report(read_session(src, streams="1d"), path, "html")

        run_job(self.bridge, job, self._exported, self._failed, self)

    def _exported(self, files) -> None:
        self.error = None
        self.status.setText(f"report written: {', '.join(files)}")
        self.finished.emit()

    def _export_data_dialog(self) -> None:
        path, filt = QFileDialog.getSaveFileName(
            self, "Export data", "results.json",
            "JSON, one file (*.json);;CSV, one group (*.csv);;Folder of CSV files (*)")
        if path:
            self.export_data(path)

    def export_data(self, path: str) -> None:
        """Write the session's data to ``path`` (``.json``, ``.csv`` or a folder) on a
        worker thread; the files written, or the reason, in the status line."""
        from core.session import read_session
        from core.session.export import export_session
        src = self.path
        self.status.setText(f"writing {path} …")

        def job():
            return export_session(read_session(src, streams="1d"), path)

        run_job(self.bridge, job, self._exported, self._failed, self)
