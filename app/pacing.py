"""When the window redraws: as soon as new data are there, at most ``hz`` times a second.

A fixed display timer (40 Hz) made every sample wait for its next tick, ≈ 12 ms on
average of the live path's ≈ 45 ms median latency (issue 13).  :class:`FramePacer`
draws a frame right after data arrive (the delivery's posted events are handled
first: one frame for all of them), or at the earliest moment the rate allows; with
nothing arriving it still draws every ``idle_s`` (read-outs such as the latency, the
stopped state).
"""

from __future__ import annotations

import math
import time
from typing import Callable

from PySide6.QtCore import QObject, Qt, QTimer


class FramePacer(QObject):
    """Calls ``draw()`` on the GUI thread at most ``hz`` times a second: after a
    :meth:`request` as soon as the rate allows, and every ``idle_s`` without one.

    ``timer`` is the one-shot timer that draws (the event-loop profilers name it)."""

    def __init__(self, draw: Callable[[], None], hz: float, idle_s: float = 0.25,
                 parent: QObject | None = None):
        super().__init__(parent)
        if hz <= 0 or idle_s <= 0:
            raise ValueError("the display rate and the idle period must be positive")
        self.draw = draw
        self.period_s = 1.0 / float(hz)
        self.last = -math.inf               # monotonic time (s) of the last frame
        self.frames = 0
        self.timer = QTimer(self)
        self.timer.setSingleShot(True)
        self.timer.setTimerType(Qt.PreciseTimer)
        self.timer.timeout.connect(self._frame)
        self.idle = QTimer(self)
        self.idle.setInterval(max(int(idle_s * 1000), 1))
        self.idle.timeout.connect(self.request)
        self.idle.start()
        self._stopped = False

    def request(self, *_payload) -> None:
        """A frame is wanted (new data): drawn once the events pending now are handled,
        or when the rate allows.  Takes and ignores a bridge payload."""
        if self._stopped or self.timer.isActive():
            return
        wait = self.last + self.period_s - time.monotonic()      # -inf before the first
        self.timer.start(math.ceil(wait * 1000) if wait > 0 else 0)

    def stop(self) -> None:
        self._stopped = True
        self.timer.stop()
        self.idle.stop()

    def _frame(self) -> None:
        self.last = time.monotonic()
        self.frames += 1
        self.draw()


def run_events(seconds: float) -> None:
    """Run the GUI's event loop for ``seconds`` as ``app.exec()`` does, waiting for
    events.  (A loop of ``processEvents`` calls never waits: it burns a core of the GUI
    process and holds its GIL against the worker's reader thread — the tools that drive
    the window for a while, app.measure, app.screenshots, app.longrun, use this.)"""
    from PySide6.QtCore import QEventLoop

    loop = QEventLoop()
    QTimer.singleShot(max(int(seconds * 1000), 1), loop.quit)
    loop.exec()
