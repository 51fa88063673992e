"""What every simulated instrument served on a thread shares (the line-board twin on a socket,
the inclinometer and turntable twins on a pseudo-terminal).

A twin is started and stopped (or used with ``with``), serves its protocol on one thread
(``_serve``) over a transport it opens and closes itself (``_open_transport`` /
``_close_transport``), and takes faults injected from the test's thread through a locked
queue (:meth:`Twin.inject`, :meth:`Twin._take_faults`); ``stats`` counts what it sent and
spoiled, for exact test comparisons.
"""

from __future__ import annotations

import collections
import threading
from collections import Counter
from typing import Self


class Twin:
    #: the faults the twin can be told to show (:meth:`inject`)
    FAULTS: tuple[str, ...] = ()
    thread_name = "twin"

    def __init__(self) -> None:
        self.stats: Counter[str] = Counter()
        self._faults: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Self:
        self._open_transport()
        self._thread = threading.Thread(target=self._serve, name=self.thread_name, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self._close_transport()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def inject(self, kind: str, n: float = 1) -> None:
        """Queue a fault (one of :data:`FAULTS`) for the server thread."""
        if kind not in self.FAULTS:
            raise ValueError(f"unknown fault {kind!r}")
        with self._lock:
            self._faults.append((kind, n))

    def _take_faults(self) -> list:
        with self._lock:
            f = list(self._faults)
            self._faults.clear()
        return f

    def _serve(self) -> None:
        raise NotImplementedError

    def _open_transport(self) -> None:
        raise NotImplementedError

    def _close_transport(self) -> None:
        raise NotImplementedError
