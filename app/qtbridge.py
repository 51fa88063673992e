"""The one adaptor between worker threads and the GUI thread: callbacks → GUI-thread handlers.

The acquisition engine calls its subscribers on its dispatch thread, the
measurement pipelines call back on their own threads, calibration workers on a
thread pool.  None of them may touch a widget (PITFALLS.md, Qt threads).  They
call :meth:`Bridge.post` (or a callable from :meth:`Bridge.callback`) instead;
the handler runs later on the GUI thread, in the order of posting.

How a payload crosses: ``post`` appends it to a deque (under a Python lock) and, when
the deque was empty, writes one byte to a socket pair; a ``QSocketNotifier`` on the
other end wakes the GUI thread, which takes the deque's contents and calls the handlers
(at most ``DRAIN_S`` per turn of the event loop, then it wakes itself for the rest).
A posting thread therefore never calls into Qt.  It used to emit a queued Qt signal
with Python payloads, so Qt's own locks were taken by threads that also need the GIL,
and the GUI thread, deleting Qt objects (its garbage collector), took them too while
holding the GIL: the suite hung now and then with every thread waiting (issue 13).

Two delivery policies, chosen per post:

* **keep** (default): every payload is delivered, in order (results, events,
  tilt samples).  Nothing is dropped while the bridge is open.
* **latest** (``latest=True`` with a ``key``): display-only data (the newest raw
  line of a board, the newest camera image).  If a payload for the same key is
  still waiting, it is replaced; the GUI sees the newest one and the replaced
  ones are counted (``stats["coalesced"]``).  This bounds the queue when a device
  delivers faster than the screen can show.

Handlers are registered on the GUI thread with an *owner* QObject
(:meth:`Bridge.on`); when the owner is destroyed its handlers are removed, so a
queued payload never reaches a destroyed widget.  :meth:`Bridge.close` stops
delivery: payloads posted or still queued after it are counted
(``stats["after_close"]``) and discarded.
"""

from __future__ import annotations

import socket
import threading
import time
from collections import Counter, deque
from typing import Any, Callable

from PySide6.QtCore import QObject, QSocketNotifier

_LATEST = object()      # marker: the payload waits in the bridge's latest-slot
#: seconds of handlers per turn of the GUI thread's event loop; the rest waits one turn
DRAIN_S = 0.008


class Bridge(QObject):
    """Thread-safe ``post(kind, payload)`` → handlers ``fn(payload)`` on the GUI thread."""

    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self._lock = threading.Lock()
        self._latest: dict[tuple[str, Any], Any] = {}
        self._handlers: dict[str, list[tuple[int, Callable[[Any], None]]]] = {}
        self._closed = False
        self.stats: Counter[str] = Counter()
        self._queue: deque = deque()       # (kind, key, payload or the latest-slot marker)
        self._armed = False                # a wake-up byte is on its way
        self._rx, self._tx = socket.socketpair()
        self._rx.setblocking(False)
        self._tx.setblocking(False)
        self._notifier = QSocketNotifier(self._rx.fileno(), QSocketNotifier.Read, self)
        self._notifier.activated.connect(self._drain)

    # ------------------------------------------------------------------ any thread
    def post(self, kind: str, payload: Any, key: Any = None, latest: bool = False) -> None:
        """Queue ``payload`` for the handlers of ``kind`` (callable from any thread)."""
        with self._lock:
            if self._closed:
                self.stats["after_close"] += 1
                return
            self.stats["posted"] += 1
            if latest:
                slot = (kind, key)
                if slot in self._latest:            # one is already on its way: replace it
                    self._latest[slot] = payload
                    self.stats["coalesced"] += 1
                    return
                self._latest[slot] = payload
                payload = _LATEST
            self._queue.append((kind, key, payload))
            wake = not self._armed
            self._armed = True
        if wake:
            self._wake()

    def _wake(self) -> None:
        try:
            self._tx.send(b"\0")
        except (BlockingIOError, OSError):      # full (a wake-up is pending) or closed
            pass

    def callback(self, kind: str, key: Any = None, latest: bool = False) -> Callable[[Any], None]:
        """A plain function ``fn(payload)`` that posts to ``kind`` (for subscriber lists)."""
        def fn(payload: Any) -> None:
            self.post(kind, payload, key, latest)
        fn.__name__ = f"bridge:{kind}"
        return fn

    def close(self) -> None:
        """Stop delivering; everything posted or queued from now on is discarded."""
        with self._lock:
            self._closed = True
            self.stats["after_close"] += len(self._latest)
            self._latest.clear()

    @property
    def closed(self) -> bool:
        return self._closed

    # ------------------------------------------------------------------ GUI thread
    def on(self, kind: str, fn: Callable[[Any], None], owner: QObject | None = None) -> None:
        """Call ``fn(payload)`` on the GUI thread for every delivery of ``kind``.

        With ``owner``, the handler is removed when ``owner`` is destroyed."""
        tag = id(owner) if owner is not None else 0
        self._handlers.setdefault(kind, []).append((tag, fn))
        if owner is not None:
            owner.destroyed.connect(lambda *_a, t=tag: self._forget(t))

    def off(self, kind: str) -> None:
        """Remove every handler of ``kind`` (one-shot kinds such as a worker's result)."""
        self._handlers.pop(kind, None)

    def _forget(self, tag: int) -> None:
        for kind, lst in self._handlers.items():
            self._handlers[kind] = [(t, f) for t, f in lst if t != tag]

    def _drain(self, *_args) -> None:
        """GUI thread: deliver what was posted (in order), for at most ``DRAIN_S``."""
        try:
            while self._rx.recv(4096):
                pass
        except (BlockingIOError, OSError):
            pass
        with self._lock:
            items = list(self._queue)
            self._queue.clear()
            self._armed = False
        end = time.perf_counter() + DRAIN_S
        for i, (kind, key, payload) in enumerate(items):
            if i and time.perf_counter() > end:
                with self._lock:               # the rest next turn, still first in line
                    self._queue.extendleft(reversed(items[i:]))
                    self._armed = True
                self._wake()
                return
            self._deliver(kind, key, payload)

    def _deliver(self, kind: str, key: Any, payload: Any) -> None:
        with self._lock:
            if self._closed:
                self.stats["after_close"] += 1
                return
            if payload is _LATEST:
                payload = self._latest.pop((kind, key), _LATEST)
                if payload is _LATEST:      # cleared meanwhile
                    return
            self.stats["delivered"] += 1
        for _tag, fn in list(self._handlers.get(kind, ())):
            try:
                fn(payload)
            except Exception as exc:        # a broken view must not stop the others
                self.stats["handler_errors"] += 1
                self.last_error = exc
