"""The application's log file: what a support request attaches.

One rotating file, ``posemeter.log`` (1 MB, five old copies ``posemeter.log.1`` …
``.5``), in the user's data directory as Qt names it (``QStandardPaths``
``AppLocalDataLocation`` for the application name ``posemeter``):

=========  ==========================================================
Linux      ``$XDG_DATA_HOME/posemeter`` (default ``~/.local/share/posemeter``)
Windows    ``%LOCALAPPDATA%\\posemeter``
macOS      ``~/Library/Application Support/posemeter``
=========  ==========================================================

``POSEMETER_LOG_DIR`` replaces that directory (a roaming profile, a shared drive; the
test suite points it at a temporary folder).

:func:`install` (called once by ``app.main.main``) writes a start line (version,
Python, Qt, platform, rig, executable), then everything the ``posemeter`` logger
receives: device events from the engine (``state``, ``error``, ``warning``, ``drop``, ``info``), Qt's
warnings, and any uncaught exception — from the GUI thread or a worker thread —
with its traceback.  Nothing here touches a widget, so it is safe from any thread.
"""

from __future__ import annotations

import logging
import logging.handlers
import os
import platform
import sys
import threading
from pathlib import Path

APP_NAME = "posemeter"
LOG_NAME = "posemeter.log"
MAX_BYTES = 1_000_000
BACKUPS = 5
FORMAT = "%(asctime)s %(levelname)-7s %(threadName)s %(name)s: %(message)s"

log = logging.getLogger("posemeter")
_handler: logging.Handler | None = None


def log_dir() -> Path:
    """The per-user data directory the log file lives in (created on :func:`install`)."""
    from PySide6.QtCore import QCoreApplication, QStandardPaths

    if os.environ.get("POSEMETER_LOG_DIR"):
        return Path(os.environ["POSEMETER_LOG_DIR"])
    if not QCoreApplication.applicationName() or QCoreApplication.applicationName() == "python":
        QCoreApplication.setApplicationName(APP_NAME)
    loc = QStandardPaths.writableLocation(QStandardPaths.AppLocalDataLocation)
    return Path(loc) if loc else Path.home() / f".{APP_NAME}"


def log_path() -> Path:
    """The current log file (``log_dir() / "posemeter.log"``)."""
    if isinstance(_handler, logging.FileHandler):
        return Path(_handler.baseFilename)
    return log_dir() / LOG_NAME


def install(rig: str | Path | None = None) -> Path:
    """Start logging to the rotating file (idempotent); returns the file's path.

    Also routes uncaught exceptions (``sys.excepthook``, ``threading.excepthook``)
    and Qt's own messages into the log; the previous hooks still run after."""
    global _handler
    if _handler is None:
        d = log_dir()
        d.mkdir(parents=True, exist_ok=True)
        _handler = logging.handlers.RotatingFileHandler(
            d / LOG_NAME, maxBytes=MAX_BYTES, backupCount=BACKUPS, encoding="utf-8")
        _handler.setFormatter(logging.Formatter(FORMAT))
        log.addHandler(_handler)
        log.setLevel(logging.INFO)
        _hook_exceptions()
        _hook_qt_messages()
    log.info("start: %s", describe(rig))
    return log_path()


def describe(rig: str | Path | None = None) -> str:
    """One line naming what runs: version, Python, Qt, OS, rig, executable."""
    import PySide6
    from PySide6.QtCore import qVersion

    import core
    frozen = " (bundle)" if getattr(sys, "frozen", False) else ""
    return (f"posemeter {core.__version__}{frozen}; Python {platform.python_version()}; "
            f"Qt {qVersion()} / PySide6 {PySide6.__version__}; {platform.platform()}; "
            f"rig {rig if rig else 'simulated (default)'}; executable {sys.executable}")


def log_events(bridge, owner=None) -> None:
    """Write every engine event the bridge delivers (``kind == "event"``) to the log."""
    def on_event(ev) -> None:
        level = {"error": logging.ERROR, "warning": logging.WARNING,
                 "drop": logging.WARNING}.get(ev.kind, logging.INFO)
        log.log(level, "device %s %s: %s", ev.device, ev.kind, ev.message)
    bridge.on("event", on_event, owner)


def _hook_exceptions() -> None:
    prev_sys, prev_thread = sys.excepthook, threading.excepthook

    def sys_hook(typ, value, tb):
        log.critical("uncaught exception", exc_info=(typ, value, tb))
        prev_sys(typ, value, tb)

    def thread_hook(args):
        log.critical("uncaught exception in thread %s",
                     args.thread.name if args.thread else "?",
                     exc_info=(args.exc_type, args.exc_value, args.exc_traceback))
        prev_thread(args)

    sys.excepthook = sys_hook
    threading.excepthook = thread_hook


def _hook_qt_messages() -> None:
    from PySide6.QtCore import QtMsgType, qInstallMessageHandler

    levels = {QtMsgType.QtDebugMsg: logging.DEBUG, QtMsgType.QtInfoMsg: logging.INFO,
              QtMsgType.QtWarningMsg: logging.WARNING, QtMsgType.QtCriticalMsg: logging.ERROR,
              QtMsgType.QtFatalMsg: logging.CRITICAL}

    def handler(mode, context, message):
        logging.getLogger("posemeter.qt").log(levels.get(mode, logging.WARNING), "%s", message)
        if mode != QtMsgType.QtDebugMsg:
            print(message, file=sys.stderr)

    qInstallMessageHandler(handler)
