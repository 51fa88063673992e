"""Background jobs for the GUI (calibrations, reading sessions) on Qt's thread pool.

The result comes back through the one :class:`app.qtbridge.Bridge` (a queued
signal), so the ``done``/``failed`` callbacks run on the GUI thread and are dropped
if their owner widget was destroyed meanwhile.
"""

from __future__ import annotations

import itertools
import traceback
from typing import Any, Callable

from PySide6.QtCore import QObject, QRunnable, QThreadPool

from app.qtbridge import Bridge

_ids = itertools.count(1)


class _Job(QRunnable):
    def __init__(self, bridge: Bridge, kind: str, fn: Callable[[], Any]):
        super().__init__()
        self.bridge, self.kind, self.fn = bridge, kind, fn

    def run(self) -> None:  # on a pool thread: no widget access here
        try:
            self.bridge.post(self.kind, ("ok", self.fn()))
        except Exception as exc:
            from core.io.errors import InputError
            msg = str(exc) if isinstance(exc, InputError) else \
                f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
            self.bridge.post(self.kind, ("error", msg))


def run_job(bridge: Bridge, fn: Callable[[], Any], done: Callable[[Any], None],
            failed: Callable[[str], None], owner: QObject) -> str:
    """Run ``fn()`` off the GUI thread; then ``done(result)`` or ``failed(message)``."""
    kind = f"job-{next(_ids)}"

    def deliver(payload) -> None:
        bridge.off(kind)
        status, value = payload
        (done if status == "ok" else failed)(value)

    bridge.on(kind, deliver, owner)
    QThreadPool.globalInstance().start(_Job(bridge, kind, fn))
    return kind
