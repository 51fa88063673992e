"""Keyboard focus back to the window after its modal dialogs close.

Without a window manager (Xvfb, a kiosk session, the offscreen platform) nobody gives the
input focus back when a modal dialog (a confirmation, a file dialog, Help ▸ Keyboard
shortcuts) closes: the application has no active window and its shortcuts (F1, F5, …) do
nothing until the operator clicks.  :func:`return_focus_after_dialogs` installs an
application event filter that, when a modal dialog of the main window (or of a window
it owns) is hidden, activates the window the dialog belongs to (its parent's window, else
the main window) — what a window manager does
anyway, so with one nothing changes.  It does not take the focus from another window of
the application that became active meanwhile.
"""

from __future__ import annotations

from PySide6.QtCore import QEvent, QObject, QTimer
from PySide6.QtWidgets import QApplication, QDialog, QWidget


class _FocusReturn(QObject):
    def __init__(self, main: QWidget):
        super().__init__(main)
        self.main = main

    def eventFilter(self, obj, ev) -> bool:      # noqa: N802 (Qt's name)
        if ev.type() == QEvent.Hide and isinstance(obj, QDialog) and obj.isWindow() \
                and obj.isModal():
            parent = obj.parentWidget()
            target = parent.window() if parent is not None else self.main
            if self._mine(target):
                QTimer.singleShot(0, lambda t=target, d=obj: self._activate(t, d))
        return False

    def _mine(self, w: QWidget | None) -> bool:
        """``w`` is the main window or one of its (window) descendants."""
        while w is not None:
            if w is self.main:
                return True
            w = w.parentWidget()
        return False

    @staticmethod
    def _activate(target: QWidget, dialog: QDialog) -> None:
        try:
            active = QApplication.activeWindow()
            if not target.isVisible() or active not in (None, dialog):
                return
        except RuntimeError:                      # the target was deleted meanwhile
            return
        target.raise_()
        target.activateWindow()


def return_focus_after_dialogs(main: QWidget) -> QObject:
    """Install the filter (see the module docstring) for ``main``'s application; it lives
    as long as ``main``.  Returns it (``QApplication.removeEventFilter`` undoes it)."""
    f = _FocusReturn(main)
    QApplication.instance().installEventFilter(f)
    return f
