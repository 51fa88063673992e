"""What makes the window a desktop application, hooked into ``app.main.main``.

* :func:`prepare` (before the window): application name, icon, the log file.
* :func:`attach` (after the window): Help ▸ About, device events into the log, and
  the self-quit used by smoke tests and start-up measurements:

  ``POSEMETER_QUIT_AFTER=S`` (seconds, ≥ 0) closes the window ``S`` seconds after it
  was first shown and the application exits with its normal code (0).  When set,
  one line ``posemeter: window shown after T s`` goes to stderr (T measured from the
  start of ``prepare``, i.e. after Python and the imports), so the bundle test and
  ``docs/packaging.md`` can time the window's cold start from outside.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from PySide6.QtCore import QTimer
from PySide6.QtGui import QAction
from PySide6.QtWidgets import QApplication, QMainWindow, QMenu

from app import applog
from app.about import AboutDialog, app_icon

QUIT_ENV = "POSEMETER_QUIT_AFTER"
_t0 = time.perf_counter()


def quit_after_s() -> float | None:
    """Seconds from ``POSEMETER_QUIT_AFTER`` (``None`` when unset or not a number ≥ 0)."""
    raw = os.environ.get(QUIT_ENV, "").strip()
    if not raw:
        return None
    try:
        s = float(raw)
    except ValueError:
        s = -1.0
    if not s >= 0:
        print(f"posemeter: warning: {QUIT_ENV}={raw!r} ignored; give seconds >= 0",
              file=sys.stderr)
        return None
    return s


def prepare(app: QApplication, rig: str | Path | None = None) -> Path:
    """Name and icon of the application, start the log; returns the log file's path."""
    global _t0
    _t0 = time.perf_counter()
    app.setApplicationName(applog.APP_NAME)
    app.setApplicationDisplayName("posemeter")
    app.setDesktopFileName("posemeter")     # matches resources/posemeter.desktop
    app.setWindowIcon(app_icon())
    return applog.install(rig)


def attach(win: QMainWindow, rig: str | Path | None = None) -> None:
    """Help ▸ About on the window's menu bar, engine events into the log, self-quit."""
    bar = win.menuBar()
    menu = next((m for m in bar.findChildren(QMenu) if m.title().replace("&", "") == "Help"),
                None)
    if menu is None:
        menu = bar.addMenu("&Help")
    act = QAction("&About posemeter", win)
    act.triggered.connect(lambda: AboutDialog(rig, win).exec())
    menu.addAction(act)
    win.about_action = act
    if hasattr(win, "bridge"):
        applog.log_events(win.bridge, win)
    app = QApplication.instance()
    if app is not None:
        app.aboutToQuit.connect(lambda: applog.log.info("exit"))
    s = quit_after_s()
    if s is not None:
        QTimer.singleShot(0, lambda: _shown(win, s))


def _shown(win: QMainWindow, s: float) -> None:
    t = time.perf_counter() - _t0
    applog.log.info("window shown after %.2f s; closing in %g s (%s)", t, s, QUIT_ENV)
    print(f"posemeter: window shown after {t:.2f} s; closing in {s:g} s ({QUIT_ENV})",
          file=sys.stderr, flush=True)
    QTimer.singleShot(int(s * 1000), win.close)
