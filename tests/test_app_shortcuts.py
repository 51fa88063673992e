"""Keyboard shortcuts: the common actions have keys, listed in Help ▸ Keyboard shortcuts
from the same tables the keys are made from (issue 14, item 6)."""

import pytest

pytest.importorskip("pytestqt")
from PySide6.QtCore import Qt  # noqa: E402
from PySide6.QtWidgets import QMenu  # noqa: E402

from app.qtbridge import Bridge  # noqa: E402
from app.wallcal import SHORTCUTS, WallCalibrationWizard  # noqa: E402


def test_the_wizard_keys_do_what_the_list_says(qtbot):
    w = WallCalibrationWizard(Bridge())
    qtbot.addWidget(w)
    w.confirm = lambda *a: True
    w.resize(1400, 850)
    w.show()
    qtbot.waitExposed(w)
    w.load_simulated(0)
    uv = w.sim_wall.camera.project(w.sim_wall.feature_xy_true)
    for u, v in uv[:6]:
        w.place(u, v)
    w.go(1)
    w.features.setFocus()
    qtbot.waitUntil(w.features.hasFocus)
    (x0, x1), _ = w.vb.viewRange()
    qtbot.keyClick(w.features, Qt.Key_Plus, Qt.ControlModifier)
    (z0, z1), _ = w.vb.viewRange()
    assert (z1 - z0) == pytest.approx((x1 - x0) / 2, rel=0.05)
    qtbot.keyClick(w.features, Qt.Key_0, Qt.ControlModifier)
    (r0, r1), _ = w.vb.viewRange()
    assert (r1 - r0) > (z1 - z0)
    assert w.step == "features"
    qtbot.keyClick(w.features, Qt.Key_Right, Qt.AltModifier)
    assert w.step == "sets"
    qtbot.keyClick(w.features, Qt.Key_Left, Qt.AltModifier)
    assert w.step == "features"
    qtbot.keyClick(w.features, Qt.Key_Y, Qt.ControlModifier)   # nothing to redo: no harm
    with qtbot.waitSignal(w.calibrated, timeout=30000):
        qtbot.keyClick(w.features, Qt.Key_Return, Qt.ControlModifier)
    assert w.error is None and w.model.result_valid
    names = {n for _k, n, _t in SHORTCUTS}
    assert {"undo", "redo", "delete", "calibrate", "next", "zoom_in"} <= names


def test_window_keys_and_the_help_list(qtbot, monkeypatch):
    from app import shortcuts
    from app.main import MainWindow
    w = MainWindow()
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    w.activateWindow()
    w.tabs.setFocus()
    qtbot.waitUntil(w.tabs.hasFocus)
    try:
        assert w.act_start.shortcut().toString() == "F5"
        assert w.act_stop.shortcut().toString() == "Shift+F5"
        qtbot.keyClick(w.tabs, Qt.Key_F5)
        assert w.acq.running and w.status.text() == "starting…"
        qtbot.waitUntil(lambda: w.status.text().startswith("acquiring"), timeout=15000)
        qtbot.keyClick(w.tabs, Qt.Key_F5, Qt.ShiftModifier)
        assert not w.acq.running
        qtbot.keyClick(w.tabs, Qt.Key_3, Qt.ControlModifier)
        assert w.tabs.currentIndex() == 2
        menus = {m.title().replace("&", ""): m for m in w.menuBar().findChildren(QMenu)}
        assert "Acquisition" in menus and "Help" in menus
        assert w.shortcuts_action in menus["Help"].actions()
        d = shortcuts.ShortcutsDialog(w)
        listed = {d.table.item(r, 1).text() for r in range(d.table.rowCount())}
        assert {"F5", "Shift+F5", "Ctrl+R", "Ctrl+Z", "Ctrl+Return"} <= listed
        from app.surveypage import SHORTCUTS as SURVEY
        assert d.table.rowCount() == len(shortcuts.WINDOW) + len(SHORTCUTS) + len(SURVEY)
        assert "total station" in {d.table.item(r, 0).text() for r in range(d.table.rowCount())}
    finally:
        w.shutdown()
