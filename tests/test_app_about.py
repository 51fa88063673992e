"""Help ▸ About, the application log file and the self-quit (app/about.py, applog.py,
desktop.py)."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
from PySide6.QtGui import QGuiApplication
from PySide6.QtWidgets import QMainWindow

import core
from app import about, applog, desktop
from devices.rigconfig import DEFAULT_RIG, RESOURCES

ROOT = Path(__file__).resolve().parent.parent


def test_about_dialog_names_version_licence_rig_and_log(qtbot, tmp_path):
    rig = tmp_path / "lab_rig.json"
    dlg = about.AboutDialog(str(rig))
    qtbot.addWidget(dlg)
    rows = dict(dlg.rows)
    assert rows["Version"] == f"posemeter {core.__version__}"
    assert rows["Licence"] and rows["Licence"] != "see the distribution's licence file"
    assert rows["Rig file"] == str(rig.resolve())
    assert rows["Log file"] == str(applog.log_path())
    assert rows["Log file"].endswith("posemeter.log")
    assert dlg.labels["Rig file"].text() == str(rig.resolve())
    dlg.copy()
    text = QGuiApplication.clipboard().text()
    for name, value in dlg.rows:
        assert f"{name}: {value}" in text
    assert dict(about.info(None))["Rig file"] == str(DEFAULT_RIG)


def test_icon_has_every_png_size():
    icon = about.app_icon()
    sizes = sorted(s.width() for s in icon.availableSizes())
    assert sizes == [16, 24, 32, 48, 64, 128, 256, 512]
    assert (RESOURCES / "icons" / "posemeter.svg").is_file()
    desktop_file = (RESOURCES / "posemeter.desktop").read_text()
    assert "Exec=posemeter gui" in desktop_file and "Icon=posemeter" in desktop_file


def test_log_file_rotates_at_its_size_limit(monkeypatch):
    path = applog.install()
    assert path == applog.log_path() and path.is_file()
    assert "start: posemeter" in path.read_text(encoding="utf-8")
    chunk = "x" * 999
    for _ in range(applog.MAX_BYTES // 1000 + 50):
        applog.log.info(chunk)
    rotated = path.with_name(path.name + ".1")
    assert rotated.is_file()
    assert path.stat().st_size <= applog.MAX_BYTES
    assert rotated.stat().st_size <= applog.MAX_BYTES + 2000


def test_uncaught_thread_exception_reaches_the_log(tmp_path):
    code = ("import threading; from app import applog; applog.install(); "
            "t = threading.Thread(target=lambda: 1 / 0, name='worker-7'); t.start(); t.join()")
    env = dict(os.environ, POSEMETER_LOG_DIR=str(tmp_path), PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "posemeter.log").read_text(encoding="utf-8")
    assert "uncaught exception in thread worker-7" in text
    assert "ZeroDivisionError" in text and "Traceback" in text
    assert "ZeroDivisionError" in r.stderr        # the default hook still reports it


def test_help_about_menu_and_quit_after(qtbot, monkeypatch, capsys):
    monkeypatch.setenv(desktop.QUIT_ENV, "0")
    win = QMainWindow()
    qtbot.addWidget(win)
    desktop.attach(win, None)
    menus = [a.text() for a in win.menuBar().actions()]
    assert menus == ["&Help"]
    assert win.about_action.text() == "&About posemeter"
    desktop.attach(win, None)                 # a second hook reuses the Help menu
    assert len(win.menuBar().actions()) == 1
    win.show()
    qtbot.waitUntil(lambda: not win.isVisible(), timeout=10_000)
    assert "posemeter: window shown after" in capsys.readouterr().err


@pytest.mark.parametrize("raw, expected", [("", None), ("2.5", 2.5), ("0", 0.0),
                                           ("-1", None), ("soon", None), ("nan", None)])
def test_quit_after_parsing(monkeypatch, raw, expected):
    monkeypatch.setenv(desktop.QUIT_ENV, raw)
    assert desktop.quit_after_s() == expected


def test_device_events_are_logged(qtbot):
    from app.qtbridge import Bridge
    from devices.base import Event
    win = QMainWindow()
    qtbot.addWidget(win)
    bridge = Bridge(win)
    applog.install()
    applog.log_events(bridge, win)
    records = []

    class Grab(logging.Handler):
        def emit(self, record):
            records.append((record.levelno, record.getMessage()))

    h = Grab()
    applog.log.addHandler(h)
    try:
        bridge.post("event", Event("tilt", "error", "no reply within 0.25 s", 0.0))
        qtbot.waitUntil(lambda: bool(records), timeout=5000)
    finally:
        applog.log.removeHandler(h)
    assert records[0] == (logging.ERROR, "device tilt error: no reply within 0.25 s")
