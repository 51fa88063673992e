"""Without a window manager (offscreen here, Xvfb for the operator) the window had no
focus after a modal dialog closed: its shortcuts did nothing until a click.  App-level
fix in app/focus.py; these tests fail without it."""

import pytest

pytest.importorskip("pytestqt")
from PySide6.QtCore import QTimer  # noqa: E402
from PySide6.QtWidgets import QApplication, QDialog, QMainWindow, QMessageBox  # noqa: E402

from app.focus import return_focus_after_dialogs  # noqa: E402


def _close_dialog_soon(cls=QDialog, how="reject"):
    def close():
        for d in QApplication.topLevelWidgets():
            if isinstance(d, cls) and d.isVisible() and d.isModal():
                getattr(d, how)()
                return
        QTimer.singleShot(50, close)
    QTimer.singleShot(100, close)


@pytest.fixture
def window(qtbot):
    w = QMainWindow()
    qtbot.addWidget(w)
    w.resize(400, 300)
    w.show()
    qtbot.waitExposed(w)
    w.activateWindow()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is w)
    return w


def test_a_confirmation_closed_gives_the_window_its_focus_back(window, qtbot):
    f = return_focus_after_dialogs(window)
    try:
        _close_dialog_soon(QMessageBox)
        QMessageBox.question(window, "Discard?", "Discard the points placed?")
        qtbot.waitUntil(lambda: QApplication.activeWindow() is window, timeout=2000)
    finally:
        QApplication.instance().removeEventFilter(f)


def test_without_the_filter_the_focus_is_lost_the_bug_it_fixes(window, qtbot):
    _close_dialog_soon(QMessageBox)
    QMessageBox.question(window, "Discard?", "Discard the points placed?")
    qtbot.wait(300)
    assert QApplication.activeWindow() is None


def test_the_main_window_gets_f1_after_the_shortcuts_dialog(qtbot):
    from app.main import MainWindow
    from app.shortcuts import ShortcutsDialog
    w = MainWindow(worker=False)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    w.activateWindow()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is w)
    try:
        for _ in range(2):                       # Help ▸ Keyboard shortcuts, twice
            _close_dialog_soon(ShortcutsDialog)
            ShortcutsDialog(w).exec()
            qtbot.waitUntil(lambda: QApplication.activeWindow() is w, timeout=2000)
    finally:
        w.shutdown()
