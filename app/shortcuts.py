"""Keyboard shortcuts of the window and the Help ▸ Keyboard shortcuts list.

:func:`install` gives the main window an *Acquisition* menu (Start, Stop, Record, each
with its key), keys for the tabs, and *Help ▸ Keyboard shortcuts* (F1), a table of every
key — the window's, the wall-calibration wizard's (:data:`app.wallcal.SHORTCUTS`) and
the total-station page's (:data:`app.surveypage.SHORTCUTS`),
from the same tables the keys are made from, so the list cannot drift from the keys.
"""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import (
    QDialog,
    QDialogButtonBox,
    QHeaderView,
    QMainWindow,
    QMenu,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
)

#: the window's keys: keys, what they do
WINDOW = (("F5", "Start the acquisition"),
          ("Shift+F5", "Stop the acquisition"),
          ("Ctrl+R", "Record to the session file on / off"),
          ("Ctrl+1 … Ctrl+9", "Show tab 1 … 9 (Ctrl+PgDown / Ctrl+PgUp: next / previous)"),
          ("F1", "This list"),
          ("Ctrl+Q", "Quit (stops the acquisition, closes the recording)"))


def bind_page_keys(page, table, actions) -> list:
    """Shortcuts of a page (the wizard's, the total-station page's) from its ``table`` of
    (keys "A, B", action name, text) — the same table the Help list shows — each calling
    ``actions[name]`` while the focus is inside ``page``.  Returns the QShortcuts."""
    from PySide6.QtGui import QShortcut
    out = []
    for keys, name, _text in table:
        for k in keys.split(", "):
            sc = QShortcut(QKeySequence(k), page)
            sc.setContext(Qt.WidgetWithChildrenShortcut)
            sc.activated.connect(actions[name])
            out.append(sc)
    return out


def rows() -> list[tuple[str, str, str]]:
    """Every shortcut: (where, keys, what it does)."""
    from app.surveypage import SHORTCUTS as SURVEY
    from app.wallcal import SHORTCUTS
    out = [("window", k, t) for k, t in WINDOW]
    out += [("wall calibration", k, t) for k, _name, t in SHORTCUTS]
    out += [("total station", k, t) for k, _name, t in SURVEY]
    return out


class ShortcutsDialog(QDialog):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Keyboard shortcuts")
        r = rows()
        self.table = QTableWidget(len(r), 3)
        self.table.setHorizontalHeaderLabels(["where", "keys", "does"])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QTableWidget.NoEditTriggers)
        for i, row in enumerate(r):
            for j, v in enumerate(row):
                self.table.setItem(i, j, QTableWidgetItem(v))
        h = self.table.horizontalHeader()
        h.setSectionResizeMode(0, QHeaderView.ResizeToContents)
        h.setSectionResizeMode(1, QHeaderView.ResizeToContents)
        h.setSectionResizeMode(2, QHeaderView.Stretch)
        box = QDialogButtonBox(QDialogButtonBox.Close)
        box.rejected.connect(self.reject)
        lay = QVBoxLayout(self)
        lay.addWidget(self.table)
        lay.addWidget(box)
        self.resize(720, 460)


def _action(win, text: str, keys: str, fn, menu: QMenu | None = None) -> QAction:
    a = QAction(text, win)
    a.setShortcuts([QKeySequence(k) for k in keys.split(", ")])
    a.setShortcutContext(Qt.WindowShortcut)
    a.triggered.connect(fn)
    if menu is not None:
        menu.addAction(a)
    else:
        win.addAction(a)
    return a


def install(win: QMainWindow) -> None:
    """The window's keys, its Acquisition menu and Help ▸ Keyboard shortcuts."""
    bar = win.menuBar()
    acq = bar.addMenu("&Acquisition")
    for act, keys in ((win.act_start, "F5"), (win.act_stop, "Shift+F5")):
        act.setShortcut(QKeySequence(keys))
        act.setToolTip(f"{act.text().strip('▶■ ')} ({keys})")
        acq.addAction(act)
    win.act_record = _action(win, "Record to the session file", "Ctrl+R",
                             lambda: win.record_box.toggle(), acq)
    acq.addSeparator()
    _action(win, "&Quit", "Ctrl+Q", win.close, acq)
    for k in range(9):
        _action(win, f"tab {k + 1}", f"Ctrl+{k + 1}",
                lambda _checked=False, k=k: k < win.tabs.count() and win.tabs.setCurrentIndex(k))
    help_menu = next((m for m in bar.findChildren(QMenu)
                      if m.title().replace("&", "") == "Help"), None) or bar.addMenu("&Help")
    win.shortcuts_action = _action(win, "&Keyboard shortcuts", "F1",
                                   lambda: ShortcutsDialog(win).exec(), help_menu)
