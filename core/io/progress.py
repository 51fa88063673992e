"""Progress on stderr for commands that take more than about a second.

Shown only when stderr is a terminal (contract: "stays quiet otherwise").
"""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress("calibrating", total=n) as p: ... p.update(k)``."""

    def __init__(self, label: str, total: int, stream=None, min_interval: float = 0.2):
        self.label = label
        self.total = max(int(total), 1)
        self.stream = sys.stderr if stream is None else stream
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = 0.0
        self._min = min_interval
        self._t0 = time.monotonic()

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < self._min and done < self.total:
            return
        self._last = now
        pct = 100.0 * min(done, self.total) / self.total
        self.stream.write(f"\r{self.label}: {pct:5.1f}% ({now - self._t0:.1f} s)")
        self.stream.flush()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.stream.write("\r" + " " * (len(self.label) + 24) + "\r")
            self.stream.flush()
